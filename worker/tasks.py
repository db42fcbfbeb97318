"""Celery tasks: names and arguments only; the work is in ``worker.service``."""

from __future__ import annotations

from worker.celery_app import WORKER_NAME, celery


@celery.task(name="fourdeform.train_sequence", bind=True)
def train_sequence(self, sequence_id: str) -> str:
    from worker.service import run_training

    return run_training(sequence_id, f"{WORKER_NAME}/{self.request.id}")
