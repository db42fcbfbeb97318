"""The Celery application, configured from the one settings object.

No torch work happens in the parent process: with torch 2.13 CPU a parallel op before fork()
makes the forked pool child hang on its first parallel op. Threads are set per child in
``worker_process_init``; the reaper runs in the parent as a plain thread (no torch).
"""

from __future__ import annotations

import os
import socket
import threading

from celery import Celery
from celery.signals import worker_process_init, worker_ready, worker_shutdown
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
    task_reject_on_worker_lost=True,
    worker_prefetch_multiplier=1,
    worker_max_tasks_per_child=1,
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
_stop = threading.Event()


@worker_process_init.connect
def _init_child(**_kwargs) -> None:
    from core.runtime import configure_torch
    import torch

    threads = settings.worker_threads or max(1, (os.cpu_count() or 2))
    configure_torch(threads)
    torch.set_num_interop_threads(1)


def reaper_loop(interval_s: float, name: str) -> None:
    """Heartbeat this worker and re-queue jobs whose lease expired, until stopped."""
    from worker.service import job_store, reap_once

    store = job_store()
    while not _stop.is_set():
        try:
            store.worker_seen(name)
            reap_once(store)
        except Exception:  # the database may be briefly away: try again next round
            pass
        _stop.wait(interval_s)


@worker_ready.connect
def _start_reaper(**_kwargs) -> None:
    threading.Thread(target=reaper_loop, args=(settings.reaper_interval_s, WORKER_NAME),
                     daemon=True, name="fourdeform-reaper").start()


@worker_shutdown.connect
def _stop_reaper(**_kwargs) -> None:
    _stop.set()
