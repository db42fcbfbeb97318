"""The reaper: a process of its own beside each Celery worker, never a thread in it.

Why a process: the Celery parent forks a pool process for every job (one task per child). A
thread of the parent that holds any lock at that moment (a module import lock, a connection
pool's mutex) hands the child a lock nobody will ever release: seen, a child stuck for good in
``importlib``'s module lock while importing psycopg's dialect, with every job queued behind it.
So the parent keeps a single thread, and this process does the periodic work:

- reports the worker alive (and how healthy) in the workers table;
- re-queues jobs whose lease expired and re-sends queued jobs the broker lost, never more
  messages than the broker is short (``JobStore.reap``);
- sends webhook events (``worker.webhook_sender``, a thread of this process);
- watches that every job handed to its worker is claimed within ``job_start_timeout_s``. If
  one is not, the pool is stuck: the worker is marked stalled (``/readyz`` says so), and its
  pool processes and the worker itself are killed, for its supervisor to start a new one
  (``fourdeform serve`` does; in containers, the restart policy).

The parent writes one line per message it receives, the job id, to this process's standard
input. End of file, or a new parent process id, means the worker is gone: the reaper exits.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import select
import signal
import time
from datetime import datetime
from pathlib import Path
from typing import Callable

from app.db import utcnow
from app.jobs import JobStore, job_store
from app.settings import get_settings
from worker.webhook_sender import WebhookSender

log = logging.getLogger("fourdeform.reaper")


def queued_in_broker() -> int | None:
    """Messages waiting in the train queue, or None when the broker cannot be asked."""
    from worker.celery_app import TRAIN_QUEUE, celery

    try:
        with celery.connection_for_write() as conn:
            conn.ensure_connection(max_retries=1, timeout=2)
            return int(conn.default_channel.queue_declare(TRAIN_QUEUE).message_count)
    except Exception as exc:
        log.warning("could not count the broker's queue (%s)", type(exc).__name__)
        return None


def children(pid: int) -> list[int]:
    """A process's children, whichever of its threads forked them (Linux /proc)."""
    found: list[int] = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            found += [int(p) for p in (task / "children").read_text().split()]
        except OSError:
            continue
    return found


def pool_processes(parent: int) -> list[int]:
    """The worker's pool processes: its children, less this reaper."""
    return [p for p in children(parent) if p != os.getpid()]


def send_training(sequence_id: str) -> None:
    from app.queue import enqueue_training

    enqueue_training(sequence_id)


class Reaper:
    def __init__(self, store: JobStore, worker: str, parent: int,
                 count_queued: Callable[[], int | None] = queued_in_broker,
                 send: Callable[[str], None] = send_training) -> None:
        self.store, self.worker, self.parent = store, worker, parent
        self.count_queued, self.send = count_queued, send
        self.received: dict[str, datetime] = {}  # job id → when the worker got its message
        self.stalled_since: datetime | None = None
        self.errors = 0
        self.last_error: str | None = None

    @property
    def held(self) -> set[str]:
        """The messages the worker holds and has not started (``received`` as the last
        ``watch_starts`` left it): out of the broker's queue, still to be delivered."""
        return set(self.received)

    def took(self, sequence_id: str) -> None:
        self.received.setdefault(sequence_id, utcnow())

    def watch_starts(self, timeout_s: float) -> list[str]:
        """Jobs the worker received but did not claim within ``timeout_s``."""
        unclaimed = set(self.store.unclaimed(self.received))
        for sid in list(self.received):
            if sid not in unclaimed:  # claimed (or finished elsewhere, or deleted)
                del self.received[sid]
        now = utcnow()
        late = [sid for sid in unclaimed
                if (now - self.received[sid]).total_seconds() > timeout_s]
        if late:
            self.stalled_since = self.stalled_since or now
        return late

    def stop_stuck_worker(self, late: list[str]) -> None:
        """Kill the pool processes and the worker itself, for its supervisor to restart.

        Killing only the stuck pool process is not enough: Celery forks a new one, but a job
        that was handed over and never acknowledged stays reserved in the parent, which then
        takes no other message (seen on Redis and the filesystem broker alike). The job row is
        still queued, so the next worker's reaper sends it again.
        """
        victims = pool_processes(self.parent)
        log.error("worker %s received %s but did not start it in time: its pool is stuck; "
                  "killing pool processes %s and the worker (pid %d) so that its supervisor "
                  "starts a new one", self.worker, ", ".join(late), victims, self.parent)
        _signal_all([*victims, self.parent], signal.SIGKILL)

    def reap(self) -> list[str]:
        """Re-queue expired leases and re-send lost messages; returns the ids sent."""
        settings = get_settings()
        waiting = self.count_queued()
        # A message the worker has taken from the queue but not started (between a pool
        # process and the next) is missing from the count, not lost: counted as waiting, or
        # a stale queued job was sent again beside it (4 messages for 3 jobs, chaos test).
        # A broker that cannot be asked cannot take a message either: transitions only.
        resend = self.store.reap(settings.max_attempts, settings.requeue_after_s,
                                 in_broker=waiting + len(self.held) if waiting is not None
                                 else 2**31)
        for sid in resend:
            self.send(sid)
        return resend

    def round(self, timeout_s: float) -> None:
        try:
            late = self.watch_starts(timeout_s)
            self.store.worker_report(self.worker, self.stalled_since, self.errors,
                                     self.last_error)
            if late:
                self.stop_stuck_worker(late)
                return
            self.reap()
        except Exception as exc:  # the database may be away: logged, counted, tried again
            self.errors += 1
            self.last_error = f"{type(exc).__name__}: {exc}"[:500]
            log.exception("reaper round failed (%d so far)", self.errors)


def _signal_all(pids: list[int], sig: signal.Signals) -> None:
    """Send ``sig`` to each process; one already gone is no error."""
    for pid in pids:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, sig)


def alive(pid: int) -> bool:
    """Whether the process runs; a zombie (killed, not yet waited for) does not."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError):  # gone, or going while read
        return False
    except OSError:
        return True
    return stat.rpartition(")")[2].split()[0] != "Z"


def run(worker: str, parent: int) -> int:
    settings = get_settings()
    store = job_store(settings.resolved_database_url())
    reaper = Reaper(store, worker, parent)
    WebhookSender(store, settings).start()  # a daemon thread: it ends with this process
    fd = 0
    os.set_blocking(fd, False)
    pending = b""
    next_round = 0.0
    while True:
        wait = max(0.0, next_round - time.monotonic())
        readable, _, _ = select.select([fd], [], [], wait)
        if readable:
            try:
                data = os.read(fd, 65536)
            except BlockingIOError:
                data = None
            if data == b"":
                return 0  # the worker closed the pipe or died
            pending += data or b""
            *lines, pending = pending.split(b"\n")
            for line in lines:
                if line.strip():
                    reaper.took(line.strip().decode())
        if os.getppid() != parent:
            return 0
        if settings.stop_with_pid is not None and not alive(settings.stop_with_pid):
            log.warning("the process that started worker %s (%d) is gone; stopping the worker",
                        worker, settings.stop_with_pid)
            # As fourdeform serve stops it: the pool processes too, so a job is cut short
            # (and resumed from its checkpoint by the next worker) rather than run unwatched.
            _signal_all([*pool_processes(parent), parent], signal.SIGTERM)
            return 0
        if time.monotonic() >= next_round:
            reaper.round(settings.job_start_timeout_s)
            next_round = time.monotonic() + settings.reaper_interval_s


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worker", required=True, help="the worker's name in the workers table")
    ap.add_argument("--parent", type=int, required=True, help="the worker's process id")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    signal.signal(signal.SIGTERM, lambda *_: os._exit(0))
    return run(args.worker, args.parent)


if __name__ == "__main__":
    raise SystemExit(main())
