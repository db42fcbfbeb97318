"""Handing jobs to the broker. The job row is already committed: if the broker is away, the
reaper sends the job later, so a failed send is logged, not raised."""

from __future__ import annotations

import logging

log = logging.getLogger(__name__)
TRAIN_TASK = "fourdeform.train_sequence"


def enqueue_training(sequence_id: str) -> bool:
    from worker.celery_app import TRAIN_QUEUE, celery

    try:
        celery.send_task(TRAIN_TASK, args=[sequence_id], queue=TRAIN_QUEUE,
                         retry=True, retry_policy={"max_retries": 2, "interval_start": 0.2})
        return True
    except Exception as exc:  # broker down: the reaper re-sends queued jobs
        log.warning("could not enqueue %s now (%s); the reaper will retry", sequence_id, exc)
        return False
