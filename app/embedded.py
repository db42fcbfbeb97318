"""Embedded mode: API and worker on one machine, no servers to install.

SQLite (WAL) and Celery's filesystem broker live under one data directory. The job table plus
the reaper make up for what the filesystem broker cannot do (redeliver a killed worker's job).
"""

from __future__ import annotations

import contextlib
import functools
import logging
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Callable

log = logging.getLogger(__name__)


def prepare_environment(data_dir: str | Path) -> Path:
    data = Path(data_dir).resolve()
    data.mkdir(parents=True, exist_ok=True)
    os.environ.setdefault("FOURDEFORM_DATA_DIR", str(data))
    from .settings import get_settings
    get_settings.cache_clear()
    return data


def migrate() -> None:
    from alembic import command
    from alembic.config import Config

    cfg = Config()
    cfg.set_main_option("script_location", str(Path(__file__).resolve().parents[1] / "migrations"))
    command.upgrade(cfg, "head")


def parse_cpus(spec: str) -> set[int]:
    """CPU numbers from a list such as ``1``, ``0,2`` or ``2-3`` (as taskset writes them)."""
    cpus: set[int] = set()
    for part in spec.replace(" ", "").split(","):
        lo, sep, hi = part.partition("-")
        if not lo.isdigit() or (sep and not hi.isdigit()):
            raise ValueError(f"not a CPU list: {spec!r} (write e.g. '1', '0,2' or '2-3')")
        cpus.update(range(int(lo), int(hi if sep else lo) + 1))
    return cpus


def split_cpus(worker_spec: str) -> tuple[set[int], set[int]] | None:
    """(API CPUs, worker CPUs) for ``FOURDEFORM_WORKER_CPUS``; None when it is empty.

    Measured with ``bench.load --pin-cores`` on two cores (one run each way, README): with
    the API on a core of its own a cached frame cost what ``/healthz`` did, p99 36 ms, and
    the job training meanwhile made 4× the steps; sharing both, p99 275 ms.
    """
    if not worker_spec.strip():
        return None
    available = os.sched_getaffinity(0)
    worker = parse_cpus(worker_spec)
    if not worker <= available:
        raise ValueError(f"FOURDEFORM_WORKER_CPUS={worker_spec!r} names CPUs this process may "
                         f"not use (it may use {sorted(available)})")
    api = available - worker
    if not api:
        raise ValueError(f"FOURDEFORM_WORKER_CPUS={worker_spec!r} leaves no CPU for the API")
    return api, worker


def start_worker(concurrency: int = 1, cpus: set[int] | None = None) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "celery", "-A", "worker.celery_app", "worker",
           "--loglevel", "WARNING", "--queues", "train", "--concurrency", str(concurrency),
           "--pool", "prefork"]
    if cpus:
        cmd = [sys.executable, "-m", "app.pinned_exec", ",".join(map(str, sorted(cpus))), "--",
               *cmd]
    # Its own process group: stopping it reaches its pool processes and its reaper too. Its
    # reaper stops it should this process die without stopping it (SIGKILL, an OOM kill).
    env = dict(os.environ, FOURDEFORM_STOP_WITH_PID=str(os.getpid()))
    return subprocess.Popen(cmd, env=env, start_new_session=True)


class WorkerSupervisor:
    """Keeps the embedded worker running: a worker that dies is started again, with backoff.

    Without it a killed worker meant no job ran again until a person restarted the service
    (and the dead process was left a zombie).
    """

    def __init__(self, start: Callable[[], subprocess.Popen] = start_worker,
                 backoff_s: tuple[float, ...] = (1, 2, 5, 10, 30), healthy_after_s: float = 60,
                 poll_s: float = 0.5) -> None:
        self._start, self.backoff_s, self.healthy_after_s = start, backoff_s, healthy_after_s
        self.poll_s = poll_s
        self.restarts = 0
        self.last_exit: int | None = None
        self.restart_at: float | None = None  # monotonic time of the next start, while down
        self._failures = 0
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self.process = self._start()
        self._started = time.monotonic()
        self._thread = threading.Thread(target=self._watch, daemon=True,
                                        name="fourdeform-worker-supervisor")
        self._thread.start()

    def _watch(self) -> None:
        while not self._stop.wait(self.poll_s):
            with self._lock:
                if self.restart_at is None:
                    code = self.process.poll()  # also reaps the dead process (no zombie)
                    if code is None:
                        if time.monotonic() - self._started > self.healthy_after_s:
                            self._failures = 0
                        continue
                    self.last_exit = code
                    delay = self.backoff_s[min(self._failures, len(self.backoff_s) - 1)]
                    self._failures += 1
                    self.restart_at = time.monotonic() + delay
                    log.error("fourdeform: the worker exited (%s); starting it again in %g s",
                              _exit_text(code), delay)
                elif time.monotonic() >= self.restart_at:
                    self.process = self._start()
                    self._started = time.monotonic()
                    self.restart_at = None
                    self.restarts += 1
                    log.warning("fourdeform: worker started again (restart %d)", self.restarts)

    def describe(self) -> str:
        """"ok" while the worker process runs; otherwise what happened and what comes next."""
        with self._lock:
            if self.restart_at is not None:
                wait = max(0.0, self.restart_at - time.monotonic())
                return (f"restarting: the worker exited ({_exit_text(self.last_exit)}); "
                        f"next start in {wait:.0f} s")
            return "ok"

    def stop(self, timeout_s: float = 20) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        with self._lock:
            proc = self.process
        if proc.poll() is not None:
            return
        try:
            os.killpg(proc.pid, signal.SIGTERM)
            proc.wait(timeout=timeout_s)
        except (ProcessLookupError, subprocess.TimeoutExpired, KeyboardInterrupt, SystemExit):
            # A second Ctrl-C or SIGTERM while the worker winds down means "now": it is
            # killed rather than left to finish on its own (its job is requeued either way).
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=5)


def _exit_text(code: int | None) -> str:
    if code is None:
        return "still running"
    if code < 0:
        return f"killed by {signal.Signals(-code).name}"
    return f"exit code {code}"


def _exit_on_sigterm(signum: int, _frame: object) -> None:
    raise SystemExit(0)


class _StopsHeld:
    """Holds a SIGTERM or a Ctrl-C (SIGINT) that comes while the service is still starting.
    Raised there, as SystemExit or KeyboardInterrupt, a SIGTERM once crossed torch's C++ (its
    imports call back into Python) and aborted the process (SIGABRT, seen under a loaded CI),
    and a Ctrl-C printed a traceback from inside the imports; noted here, either is acted on
    once the imports are done: a clean exit, the worker stopped."""

    SIGNALS = (signal.SIGTERM, signal.SIGINT)

    def __init__(self) -> None:
        self.received = False
        # A signal its parent told it to ignore (SIGINT, for a job a shell put in the
        # background) stays ignored.
        self._before = {signum: signal.getsignal(signum) for signum in self.SIGNALS}
        for signum, before in self._before.items():
            if before is not signal.SIG_IGN:
                signal.signal(signum, self)

    def __call__(self, signum: int, _frame: object) -> None:
        self.received = True

    def release(self) -> None:
        """Signals act at once from here on."""
        # uvicorn shuts down gracefully on SIGTERM, then raises the signal again under the
        # handler it found. The default one would end this process before serve's finally
        # stops the worker, which was left running on its own; this one unwinds through it.
        signal.signal(signal.SIGTERM, _exit_on_sigterm)
        signal.signal(signal.SIGINT, self._before[signal.SIGINT])


def serve(host: str = "127.0.0.1", port: int = 8000, data_dir: str = "./fourdeform-data") -> int:
    stops = _StopsHeld()
    import uvicorn

    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(levelname)s %(message)s")
    data = prepare_environment(data_dir)
    from .settings import get_settings
    try:
        cpus = split_cpus(get_settings().worker_cpus)
    except ValueError as exc:
        print(f"fourdeform: {exc}", file=sys.stderr)
        return 2
    if cpus is not None:
        # This thread only, before any other starts: uvicorn's and the pool's threads inherit.
        os.sched_setaffinity(0, cpus[0])
    migrate()
    if stops.received:
        return 0
    supervisor = WorkerSupervisor(start=functools.partial(
        start_worker, cpus=None if cpus is None else cpus[1]))
    print(f"fourdeform: data in {data}; API on http://{host}:{port}/ (docs at /docs)"
          + ("" if cpus is None else f"; API on CPUs {sorted(cpus[0])}, worker on "
             f"{sorted(cpus[1])}"), flush=True)
    try:
        from .main import create_app
        app = create_app()
        app.state.worker_supervisor = supervisor
        stops.release()
        if stops.received:
            return 0
        uvicorn.run(app, host=host, port=port, log_level="warning")
    finally:
        supervisor.stop()
    return 0
