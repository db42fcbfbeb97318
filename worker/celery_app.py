"""The Celery application, configured from the one settings object.

The parent process stays single-threaded and does no torch work. It forks a pool process for
every job, and a fork copies only the calling thread: a lock another thread held at that moment
(an import lock, a connection pool's mutex) stays locked in the child for ever. So the reaper
is a process of its own (``worker.reaper``), and torch's threads are set per child in
``worker_process_init`` (with torch 2.13 CPU a parallel op before fork() hangs the child).
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys

from celery import Celery
from celery.signals import task_received, worker_process_init, worker_ready, worker_shutdown
from kombu import Queue

from app.settings import get_settings

TRAIN_QUEUE = "train"

settings = get_settings()


def _transport_options() -> dict:
    if settings.resolved_broker_url().startswith("filesystem"):
        folder = settings.broker_folder
        for sub in ("in", "processed", "control"):
            (folder / sub).mkdir(parents=True, exist_ok=True)
        return {"data_folder_in": str(folder / "in"), "data_folder_out": str(folder / "in"),
                "processed_folder": str(folder / "processed"), "store_processed": False,
                # Without this kombu keeps its exchange table in ./control of the cwd.
                "control_folder": str(folder / "control")}
    # Redis: redeliver an unacknowledged job only after the longest training could run.
    return {"visibility_timeout": int(settings.train_time_limit_s * 1.5),
            "unacked_restore_interval": 10}


celery = Celery("fourdeform", broker=settings.resolved_broker_url())
celery.conf.update(
    task_serializer="json",
    accept_content=["json"],
    result_backend=None,
    task_ignore_result=True,
    task_acks_late=True,
    # A killed pool process's message is acknowledged, not put back: its job's row is
    # re-queued and sent again by the reaper once the lease lapses, which is the only way
    # a redelivery can claim it anyway. Put back as well, it made a second copy whenever
    # the reaper sent the job while the worker held the first (chaos test: 4 for 3 jobs).
    task_reject_on_worker_lost=False,
    worker_prefetch_multiplier=1,
    worker_max_tasks_per_child=1,
    worker_proc_alive_timeout=settings.pool_start_timeout_s,
    task_default_queue=TRAIN_QUEUE,
    task_queues=[Queue(TRAIN_QUEUE)],
    task_time_limit=settings.train_time_limit_s + 60,
    task_soft_time_limit=settings.train_time_limit_s,
    broker_transport_options=_transport_options(),
    broker_connection_retry_on_startup=True,
    worker_hijack_root_logger=False,
    imports=("worker.tasks",),
)

WORKER_NAME = f"{socket.gethostname()}:{os.getpid()}"
_reaper: subprocess.Popen | None = None


def lower_priority(nice: int) -> None:
    """Run this thread, and the threads it starts from now on, at niceness ``nice`` or lower
    priority; never raises it (that needs privileges)."""
    current = os.getpriority(os.PRIO_PROCESS, 0)
    if nice > current:
        os.setpriority(os.PRIO_PROCESS, 0, nice)


@worker_process_init.connect
def _init_child(**_kwargs) -> None:
    # First, before torch starts its threads: on Linux niceness is per thread, and threads
    # take their creator's.
    lower_priority(settings.worker_nice)
    from core.runtime import configure_torch
    import torch

    # The CPUs this process may run on (a cpuset, FOURDEFORM_WORKER_CPUS), not the machine's.
    threads = settings.worker_threads or max(1, len(os.sched_getaffinity(0)))
    configure_torch(threads)
    torch.set_num_interop_threads(1)
    # What a job imports (the engine, the job table, trimesh, scipy: 1.9 s on an idle machine),
    # here rather than in the task: one task per child, so the next child is set up while the
    # worker waits for work, and a job handed to it starts training that much sooner.
    import worker.service  # noqa: F401


def _drop_reaper_pipe() -> None:
    # A pool process must not keep the reaper's pipe open: the reaper takes the pipe's end of
    # file for the worker's death. /dev/null takes the descriptor's place, so that the pipe
    # object's eventual close cannot hit a descriptor the child opened since.
    if _reaper is not None and _reaper.stdin is not None:
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, _reaper.stdin.fileno())
        os.close(null)


os.register_at_fork(after_in_child=_drop_reaper_pipe)


@worker_ready.connect
def _start_reaper(**_kwargs) -> None:
    global _reaper
    # fork+exec in one C call (subprocess), so no lock of this process reaches the reaper.
    _reaper = subprocess.Popen(
        [sys.executable, "-m", "worker.reaper", "--worker", WORKER_NAME,
         "--parent", str(os.getpid())], stdin=subprocess.PIPE)
    os.set_blocking(_reaper.stdin.fileno(), False)


@task_received.connect
def _tell_reaper(request=None, **_kwargs) -> None:
    """Hand the reaper the job id of each message, so it can time the job's start."""
    if _reaper is None or _reaper.stdin is None or request is None or not request.args:
        return
    try:
        os.write(_reaper.stdin.fileno(), f"{request.args[0]}\n".encode())
    except (BlockingIOError, BrokenPipeError, OSError):
        pass  # a reaper that is gone or behind misses one start to time, nothing more


@worker_shutdown.connect
def _stop_reaper(**_kwargs) -> None:
    if _reaper is not None:
        try:
            _reaper.stdin.close()
            _reaper.wait(timeout=10)
        except Exception:
            _reaper.kill()
