"""What a training job does: claim the row, train through the core engine, store the model.

Progress and the lease are written every ``heartbeat_s``; a checkpoint is stored on the same
schedule as the engine makes them, so a job whose worker is killed resumes where it stopped.
A database that is briefly unreachable does not stop training: a heartbeat or checkpoint
that cannot be written is skipped (the next one follows within seconds), and the final
writes are retried until the database answers again or ``db_retry_s`` runs out.
"""

from __future__ import annotations

import logging
import time
from typing import Callable, TypeVar

from celery.exceptions import SoftTimeLimitExceeded
from sqlalchemy.exc import IntegrityError, OperationalError

from app import jobs
from app.db import session_factory
from app.sequences import load_sequence, train_config
from app.settings import get_settings
from core import artifact
from core.keyframes import InvalidInput
from core.train import Progress, TrainingCancelled, train

log = logging.getLogger(__name__)
CHECKPOINT = "checkpoint"
MODEL = "model"
CURVE_POINTS = 200
T = TypeVar("T")


def _skip_if_unreachable(fn: Callable[[], T], default: T, what: str) -> T:
    try:
        return fn()
    except OperationalError as exc:
        log.warning("database unreachable, %s skipped: %s", what, exc.__class__.__name__)
        return default


def _retry_until_reachable(fn: Callable[[], T], what: str, within_s: float) -> T:
    deadline = time.monotonic() + within_s
    delay = 0.5
    while True:
        try:
            return fn()
        except OperationalError:
            if time.monotonic() + delay > deadline:
                raise
            log.warning("database unreachable, retrying %s in %.1f s", what, delay)
            time.sleep(delay)
            delay = min(2 * delay, 5.0)


def job_store() -> jobs.JobStore:
    return jobs.JobStore(session_factory(get_settings().resolved_database_url()))


def reap_once(store: jobs.JobStore) -> list[str]:
    settings = get_settings()
    resend = store.reap(settings.max_attempts, settings.requeue_after_s)
    if resend:
        from worker.tasks import train_sequence
        for sid in resend:
            train_sequence.delay(sid)
    return resend


def run_training(sequence_id: str, worker: str) -> str:
    settings = get_settings()
    store = job_store()
    claim = store.claim(sequence_id, worker, settings.lease_s, settings.max_attempts)
    if claim is None:
        return "not claimed"  # finished, cancelled, deleted, or another worker holds it
    last = [0.0]
    latest: dict = {}
    curve: list[list[float]] = []  # (step, total loss) for the dashboard's loss plot

    def on_progress(p: Progress) -> bool:
        latest.pop("matched", None)  # only while matching
        latest.update(progress_dict(p, claim.attempt))
        now = time.monotonic()
        if now - last[0] < settings.heartbeat_s and p.fraction < 1.0:
            return False
        last[0] = now
        if "total" in p.losses:  # none while matching (a zero would skew the log plot)
            curve.append([p.step, float(f"{p.losses['total']:.4g}")])
            if len(curve) > CURVE_POINTS:
                del curve[1::2]  # keep the whole run at half the density
            latest["curve"] = list(curve)
        return _skip_if_unreachable(
            lambda: store.heartbeat(sequence_id, worker, settings.lease_s, dict(latest)),
            False, "heartbeat")

    def on_checkpoint(blob: bytes) -> None:
        _skip_if_unreachable(lambda: store.put_blob(sequence_id, CHECKPOINT, blob), None,
                             "checkpoint")

    t0 = time.perf_counter()
    try:
        seq = load_sequence(store, sequence_id, claim.n_keyframes, claim.times, claim.options)
        cfg = train_config(claim.options).with_overrides(
            checkpoint_every_s=settings.checkpoint_every_s)
        result = train(seq, cfg, on_progress=on_progress, on_checkpoint=on_checkpoint,
                       resume_from=store.get_blob(sequence_id, CHECKPOINT))
    except TrainingCancelled:
        store.finish(sequence_id, worker, "cancelled", progress=latest or None)
        return "cancelled"
    except InvalidInput as exc:
        store.finish(sequence_id, worker, "failed", error=str(exc))
        return "failed"
    except SoftTimeLimitExceeded:
        store.finish(sequence_id, worker, "failed", progress=latest or None,
                     error=f"training ran past the worker's time limit of "
                           f"{settings.train_time_limit_s:g} s")
        return "failed"
    except OperationalError:
        raise  # the database is away: nothing can be recorded; the lease lapses, the reaper retries
    except Exception as exc:
        # A bug, not the client's input: say so on the job at once, rather than leave it
        # "training" until its lease lapses and the retries end as "stopped responding".
        log.exception("training %s failed", sequence_id)
        store.finish(sequence_id, worker, "failed", progress=latest or None,
                     error=f"internal error while training ({type(exc).__name__}: {exc}); "
                           f"the server log has the details")
        return "failed"
    train_seconds = time.perf_counter() - t0
    model = artifact.dumps(result.model)
    done = dict(latest, phase="done", percent=100.0, eta_s=0.0)
    try:
        _retry_until_reachable(lambda: store.put_blob(sequence_id, MODEL, model), "model write",
                               settings.db_retry_s)
    except IntegrityError:  # the sequence was deleted while it trained
        log.warning("sequence %s was deleted while training; its model is dropped", sequence_id)
        return "superseded"
    matches = [m.to_dict() for m in result.matches]
    finished = _retry_until_reachable(
        lambda: store.finish(sequence_id, worker, "ready", progress=done,
                             train_seconds=train_seconds, matches=matches),
        "finish", settings.db_retry_s)
    if not finished:  # cancelled, deleted or re-queued meanwhile: that state stands
        log.warning("sequence %s was no longer this worker's when training ended", sequence_id)
        return "superseded"
    return "ready"


def progress_dict(p: Progress, attempt: int) -> dict:
    return {"phase": p.phase, "step": p.step, "percent": round(100 * p.fraction, 1),
            "elapsed_s": round(p.elapsed_s, 1),
            "eta_s": None if p.eta_s is None else round(p.eta_s, 1),
            "losses": {k: float(f"{v:.4g}") for k, v in p.losses.items()},
            "attempt": attempt,
            **({} if p.matched is None else {"matched": list(p.matched)})}
