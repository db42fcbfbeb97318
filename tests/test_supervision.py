"""No job stalls: the worker's parent forks from one thread, a stuck pool process is replaced,
and ``fourdeform serve`` restarts a worker that died. Real processes, real HTTP."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import pytest

from app.embedded import WorkerSupervisor
from worker.reaper import children

from conftest import needs
from service_harness import (POSTGRES_URL, REDIS_URL, ROOT, Service, alive, draft_manifest,
                             free_port, pool_processes, sphere_files, upload, wait_status)

# Short, so the stuck-pool test is quick, yet longer than a pool process's set-up on an idle
# machine (about 4 s: it imports torch and what a job needs), which the restarted worker's
# first job waits for.
START_TIMEOUT_S = 8


@pytest.fixture(scope="module", params=["embedded", "postgres+redis"])
def service(request, tmp_path_factory):
    settings = {"job_start_timeout_s": START_TIMEOUT_S}
    if request.param == "embedded":
        svc = Service(tmp_path_factory.mktemp("embedded"), **settings)
    else:
        needs("postgres", "redis")
        from test_service import _reset_postgres, _reset_redis
        _reset_postgres()
        _reset_redis()
        svc = Service(tmp_path_factory.mktemp("prod"), POSTGRES_URL, REDIS_URL, **settings)
    svc.start()
    yield svc
    svc.stop()


def _wait_ready(client: httpx.Client, timeout: float = 60) -> dict:
    deadline = time.time() + timeout
    while time.time() < deadline:
        r = client.get("/readyz")
        if r.status_code == 200:
            return r.json()
        time.sleep(0.3)
    raise AssertionError(f"never ready: {r.json()}")


def _maps(pid: int) -> bytes:
    """What a process has mapped (its shared libraries among it); nothing once it is gone."""
    try:
        return Path(f"/proc/{pid}/maps").read_bytes()
    except OSError:
        return b""


def _has_imported_torch(pid: int) -> bool:
    """Whether a pool process has begun its set-up (``worker_process_init`` imports torch)."""
    return b"libtorch" in _maps(pid)


def _is_set_up(pid: int) -> bool:
    """Whether a pool process is past its set-up, which ends importing ``worker.service``: its
    scipy.spatial (``_ckdtree``) comes after torch, which does not load it."""
    maps = _maps(pid)
    return b"libtorch" in maps and b"_ckdtree" in maps


def _idle_pool_process(worker_pid: int, timeout: float = 60) -> int:
    """The one pool process, once it is set up and the same one has waited for work for two
    seconds (a child that ran the last job is replaced after it: one task per child).

    Set up matters: a child stopped before it told Celery it was up is not handed the job, and
    used to be killed and replaced by Celery itself (see the slow-start test below)."""
    deadline = time.time() + timeout
    candidate, since = None, time.time()
    while time.time() < deadline:
        pool = pool_processes(worker_pid)
        if len(pool) != 1 or pool[0] != candidate or not _is_set_up(candidate):
            candidate, since = (pool[0] if len(pool) == 1 else None), time.time()
        elif time.time() - since > 2:
            return candidate
        time.sleep(0.2)
    raise AssertionError(f"no single pool process: {pool_processes(worker_pid)}")


def _next_pool_process(worker_pid: int, after: int, timeout: float = 120) -> int:
    """The pool process forked to replace ``after``, caught as soon as it is forked."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        pool = [p for p in pool_processes(worker_pid) if p != after]
        if pool:
            return pool[0]
        time.sleep(0.005)
    raise AssertionError(f"pool process {after} was not replaced")


def test_the_reaper_is_a_process_of_its_own_and_not_a_thread_of_the_worker(service):
    # A thread of ours in the parent (the reaper used to be one) can hold an import lock at the
    # fork, and the child then waits for it for ever.
    with service.client() as c:
        _wait_ready(c)
        sid = upload(c, sphere_files(), draft_manifest(2)).json()["id"]
        assert wait_status(c, sid, {"ready", "failed"})["status"] == "ready"
    pid = service.worker.pid
    assert any(b"worker.reaper" in Path(f"/proc/{c}/cmdline").read_bytes()
               for c in children(pid))
    if service.env["FOURDEFORM_BROKER_URL"].startswith("redis"):
        # On Redis, Celery's parent is an event loop: nothing but its main thread may run.
        # (The filesystem broker has no event loop, so billiard drives its pool from threads.)
        threads = os.listdir(f"/proc/{pid}/task")
        assert len(threads) == 1, f"the Celery parent runs {len(threads)} threads"


def _niceness(pid: int) -> set[int]:
    """The niceness of every thread of a process (on Linux it is per thread)."""
    return {os.getpriority(os.PRIO_PROCESS, int(tid)) for tid in os.listdir(f"/proc/{pid}/task")}


def test_pool_processes_train_at_a_lower_priority_than_the_worker_and_its_reaper(service):
    # An API on the same CPUs answers frames first; the parent, which talks to the broker,
    # and the reaper, which must notice a dead worker, keep the ordinary priority.
    ours = os.getpriority(os.PRIO_PROCESS, 0)  # what the worker inherits from this run
    pid = service.worker.pid
    pool = _idle_pool_process(pid)
    assert _niceness(pool) == {max(ours, int(service.env["FOURDEFORM_WORKER_NICE"]))}
    reapers = [c for c in children(pid) if c != pool]
    assert reapers and all(_niceness(r) == {ours} for r in reapers)
    assert _niceness(pid) == {ours}


def test_threads_started_after_lowering_the_priority_take_it():
    # Why it is done before torch starts its intra-op threads.
    script = ("import os; from worker.celery_app import lower_priority; "
              "lower_priority(7); lower_priority(3); import torch; torch.set_num_threads(2); "
              "a = torch.rand(512, 512); [a @ a for _ in range(20)]; "
              "print(len(os.listdir('/proc/self/task')), sorted({os.getpriority("
              "os.PRIO_PROCESS, int(t)) for t in os.listdir('/proc/self/task')}))")
    out = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True,
                         text=True, check=True, env=dict(os.environ, OMP_NUM_THREADS="2"))
    threads, nice = out.stdout.split(maxsplit=1)
    expected = max(os.getpriority(os.PRIO_PROCESS, 0), 7)  # never raised back: needs privileges
    assert int(threads) >= 2 and nice.strip() == f"[{expected}]"


def test_a_pool_process_slow_to_set_up_is_given_time_and_then_trains(service):
    # On a loaded machine a pool process, which imports torch at the training's lower
    # priority, took 24 s to come up; Celery's own limit (4 s on Redis) killed each one
    # before it did, so no job ever started. Held stopped for 6 s here, it must survive.
    with service.client() as c:
        _wait_ready(c)
        first = _idle_pool_process(service.worker.pid)
        done = upload(c, sphere_files(), draft_manifest(2)).json()["id"]
        # Its replacement (one task per child): Celery times the set-up of the children it
        # forks to replace others, not of the one it forked at start-up (measured).
        child = _next_pool_process(service.worker.pid, after=first)
        os.kill(child, signal.SIGSTOP)
        try:
            assert not _has_imported_torch(child), "caught the pool process after its set-up"
            time.sleep(6)
        finally:
            with contextlib.suppress(ProcessLookupError):  # Celery killed it: asserted below
                os.kill(child, signal.SIGCONT)
        assert wait_status(c, done, {"ready", "failed"})["status"] == "ready"
    assert _idle_pool_process(service.worker.pid) == child, "the slow pool process was replaced"
    with service.client() as c:
        sid = upload(c, sphere_files(), draft_manifest(2)).json()["id"]
        body = wait_status(c, sid, {"ready", "failed"}, timeout=120)
    assert body["status"] == "ready", body
    assert body["attempts"] == 1


def test_a_worker_whose_pool_never_starts_its_job_is_stopped_and_the_job_survives(service):
    with service.client() as c:
        _wait_ready(c)
        stuck = _idle_pool_process(service.worker.pid)
        os.kill(stuck, signal.SIGSTOP)  # as good as deadlocked: it takes the job and hangs
        sid = upload(c, sphere_files(), draft_manifest(2)).json()["id"]
        said = set()
        deadline = time.time() + 60
        while service.worker.poll() is None and time.time() < deadline:
            said.add(c.get("/readyz").json()["checks"]["worker"].split(":")[0])
            time.sleep(0.2)
        assert service.worker.poll() is not None, "the stuck worker was left running"
        said.add(c.get("/readyz").json()["checks"]["worker"].split(":")[0])
        assert "stalled" in said, f"/readyz never said the worker was stalled: {said}"
        assert c.get(f"/sequences/{sid}").json()["status"] == "queued"
        service.start_worker()  # what fourdeform serve or a container's restart policy does
        body = wait_status(c, sid, {"ready", "failed"}, timeout=120)
        health = _wait_ready(c)
    assert body["status"] == "ready", body
    assert body["attempts"] == 1  # the stuck process never claimed it
    assert health["checks"]["worker"] == "ok"


def _serve_worker(serve_pid: int, timeout: float = 60) -> int:
    """The Celery worker that ``fourdeform serve`` started (a child of the serve process),
    once it runs Celery (a pinned one starts as ``app.pinned_exec`` and execs it)."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        for pid in children(serve_pid):
            try:
                argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
            except OSError:
                continue
            if argv[1:3] == [b"-m", b"celery"] and alive(pid):
                return pid
        time.sleep(0.2)
    raise AssertionError("serve started no worker")


@contextlib.contextmanager
def _embedded_serve(tmp_path: Path, **settings: str):
    """``fourdeform serve`` on a free port with a fresh data directory: (process, port);
    stopped with SIGINT, its output in tmp_path/serve.log."""
    port = free_port()
    env = dict(os.environ, FOURDEFORM_WORKER_THREADS="1", PYTHONUNBUFFERED="1")
    for key in ("FOURDEFORM_DATABASE_URL", "FOURDEFORM_BROKER_URL", "FOURDEFORM_DATA_DIR"):
        env.pop(key, None)
    env.update({f"FOURDEFORM_{k.upper()}": v for k, v in settings.items()})
    log = open(tmp_path / "serve.log", "wb")
    serve = subprocess.Popen([sys.executable, "-m", "app.cli", "serve", "--port", str(port),
                              "--data-dir", str(tmp_path / "data")], cwd=ROOT, env=env,
                             stdout=log, stderr=subprocess.STDOUT)
    try:
        yield serve, port
    finally:
        serve.send_signal(signal.SIGINT)
        try:
            serve.wait(timeout=30)
        except subprocess.TimeoutExpired:
            serve.kill()
        log.close()


def test_serve_restarts_a_killed_worker(tmp_path):
    with _embedded_serve(tmp_path, reaper_interval_s="1") as (serve, port):
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=30) as c:
            deadline = time.time() + 60
            while time.time() < deadline:
                try:
                    c.get("/healthz")
                    break
                except httpx.HTTPError:
                    time.sleep(0.3)
            _wait_ready(c)
            first = _serve_worker(serve.pid)
            os.kill(first, signal.SIGKILL)
            said = set()
            deadline = time.time() + 30
            while time.time() < deadline and not any(s.startswith("restarting") for s in said):
                said.add(c.get("/readyz").json()["checks"].get("worker_process", ""))
                time.sleep(0.1)
            second = _serve_worker(serve.pid)
            assert second != first
            assert not Path(f"/proc/{first}").exists(), "the dead worker was left a zombie"
            # A fresh worker row: wait until the new worker's reaper reports.
            _wait_ready(c, timeout=90)
            sid = upload(c, sphere_files(), draft_manifest(2)).json()["id"]
            assert wait_status(c, sid, {"ready", "failed"})["status"] == "ready"
    text = (tmp_path / "serve.log").read_text()
    assert any(s.startswith("restarting: the worker exited (killed by SIGKILL)") for s in said), said
    assert "the worker exited (killed by SIGKILL); starting it again" in text, text


def test_worker_cpus_parse_as_taskset_writes_them():
    from app.embedded import parse_cpus, split_cpus

    assert parse_cpus("1") == {1}
    assert parse_cpus("0, 2") == {0, 2}
    assert parse_cpus("2-4,7") == {2, 3, 4, 7}
    for bad in ("", "a", "1-", "-1", "1;2"):
        with pytest.raises(ValueError, match="not a CPU list"):
            parse_cpus(bad)
    assert split_cpus("") is None
    available = os.sched_getaffinity(0)
    with pytest.raises(ValueError, match="no CPU for the API"):
        split_cpus(",".join(map(str, sorted(available))))
    with pytest.raises(ValueError, match="may not use"):
        split_cpus(str(max(available) + 1))


def test_pinned_exec_runs_the_command_on_the_cpus_it_names():
    cpu = max(os.sched_getaffinity(0))
    out = subprocess.run([sys.executable, "-m", "app.pinned_exec", str(cpu), "--", sys.executable,
                          "-c", "import os; print(sorted(os.sched_getaffinity(0)))"],
                         cwd=ROOT, capture_output=True, text=True, check=True).stdout
    assert out.strip() == f"[{cpu}]"
    bad = subprocess.run([sys.executable, "-m", "app.pinned_exec", str(cpu)], cwd=ROOT,
                         capture_output=True, text=True)
    assert bad.returncode != 0 and "usage" in bad.stderr


def _allowed_cpus(pid: int) -> str:
    status = Path(f"/proc/{pid}/status").read_text()
    return next(line.split(":")[1].strip() for line in status.splitlines()
                if line.startswith("Cpus_allowed_list"))


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="needs two CPUs to split")
def test_serve_puts_the_worker_on_its_cpus_and_the_api_on_the_others(tmp_path):
    cpus = sorted(os.sched_getaffinity(0))
    with _embedded_serve(tmp_path, worker_cpus=str(cpus[-1])) as (serve, _port):
        worker = _serve_worker(serve.pid)
        assert _allowed_cpus(worker) == str(cpus[-1])
        # Its pool process and reaper, forked later, inherit the set.
        deadline = time.time() + 60
        while not children(worker) and time.time() < deadline:
            time.sleep(0.2)
        assert children(worker)
        assert all(_allowed_cpus(child) == str(cpus[-1]) for child in children(worker))
        if len(cpus) == 2:
            assert _allowed_cpus(serve.pid) == str(cpus[0])
    assert f"worker on [{cpus[-1]}]" in (tmp_path / "serve.log").read_text()


@pytest.mark.parametrize("stop", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_a_serve_stopped_while_it_starts_exits_cleanly_and_stops_its_worker(tmp_path, stop):
    """A SIGTERM while the API is still being imported (a service manager giving up on a slow
    start), or a Ctrl-C. Raised there as SystemExit, a SIGTERM once crossed torch's C++ (its
    imports call back into Python) and the process aborted with SIGABRT (CI, two workers on
    two cores). That needs the signal to land inside such a call, so the old handler passes
    this most times; what it checks is that the signal, now held until the imports are done,
    is acted on: a clean exit and no worker left. A Ctrl-C there used to end the process with
    a KeyboardInterrupt traceback from inside torch's imports and exit code -2."""
    with _embedded_serve(tmp_path) as (serve, _port):
        worker = _serve_worker(serve.pid)  # started before the API's imports
        serve.send_signal(stop)
        code = serve.wait(timeout=60)
        deadline = time.time() + 30
        while alive(worker) and time.time() < deadline:
            time.sleep(0.2)
        log = (tmp_path / "serve.log").read_text()
        assert not alive(worker), log
    assert code == 0, log
    assert "terminate called" not in log
    assert "Traceback" not in log


def test_a_second_stop_while_the_worker_winds_down_kills_it_at_once():
    """A second Ctrl-C (or SIGTERM) while ``serve`` waits for its worker's warm shutdown
    means "now". It used to interrupt that wait and leave the worker to finish on its own."""
    def start() -> subprocess.Popen:  # a worker that notes the stop and goes on running
        return subprocess.Popen(
            [sys.executable, "-c", "import signal, time; signal.signal(signal.SIGTERM, "
             "lambda *_: print('stopping', flush=True)); print('ready', flush=True); "
             "time.sleep(120)"], start_new_session=True, stdout=subprocess.PIPE)

    def second_stop() -> None:  # once the worker has its SIGTERM, this process gets a Ctrl-C
        if worker.stdout.readline() == b"stopping\n":
            os.kill(os.getpid(), signal.SIGINT)

    supervisor = WorkerSupervisor(start=start, poll_s=0.05)
    worker = supervisor.process
    assert worker.stdout.readline() == b"ready\n"
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    second = threading.Thread(target=second_stop, daemon=True)
    try:
        second.start()
        began = time.monotonic()
        try:
            supervisor.stop(timeout_s=60)
        except KeyboardInterrupt:
            pytest.fail("the second stop interrupted stop() and left the worker running")
        took = time.monotonic() - began
    finally:
        signal.signal(signal.SIGINT, previous)
        with contextlib.suppress(ProcessLookupError):
            os.killpg(worker.pid, signal.SIGKILL)
        second.join(timeout=5)
        worker.stdout.close()
    assert worker.returncode == -signal.SIGKILL
    assert took < 10, took


def _family(pid: int) -> set[int]:
    """A process and all its descendants."""
    found, todo = set(), [pid]
    while todo:
        p = todo.pop()
        found.add(p)
        todo += children(p)
    return found


@pytest.mark.parametrize("stop", [signal.SIGTERM, signal.SIGKILL], ids=["SIGTERM", "SIGKILL"])
def test_a_stopped_serve_leaves_no_worker_behind(tmp_path, stop):
    """SIGTERM is how service managers and benchmarks stop it; uvicorn then re-raised it past
    the worker's shutdown, and the worker, its pool process and its reaper ran on (and kept
    taking jobs from the data directory). SIGKILL leaves it no say: the reaper notices."""
    with _embedded_serve(tmp_path, reaper_interval_s="1") as (serve, _port):
        worker = _serve_worker(serve.pid)
        deadline = time.time() + 60
        while len(_family(worker)) < 3 and time.time() < deadline:  # its pool and its reaper
            time.sleep(0.2)
        family = _family(worker)
        assert len(family) >= 3, family
        serve.send_signal(stop)
        code = serve.wait(timeout=30)
        deadline = time.time() + 30
        while any(alive(p) for p in family) and time.time() < deadline:
            time.sleep(0.2)
        assert not [p for p in family if alive(p)], (tmp_path / "serve.log").read_text()
    assert code == (0 if stop == signal.SIGTERM else -signal.SIGKILL)
