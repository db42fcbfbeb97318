"""What a training job does: claim the row, train through the core engine, store the model.

The lease and progress are written every ``heartbeat_s`` by a thread of their own; a
checkpoint is stored on the same schedule as the engine makes them (only while this worker
still holds the job), so a job whose worker is killed resumes where it stopped.
A database that is briefly unreachable does not stop training: a heartbeat or checkpoint
that cannot be written is skipped (the next one follows within seconds), and the final
writes are retried until the database answers again or ``db_retry_s`` runs out.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Callable, TypeVar

from celery.exceptions import SoftTimeLimitExceeded
from sqlalchemy.exc import IntegrityError, OperationalError

from app import jobs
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
    return jobs.job_store(get_settings().resolved_database_url())


class LeaseKeeper:
    """Renews the job's lease every ``heartbeat_s`` for as long as this worker holds it,
    whatever the job is doing: a set-up that builds sampling pools or matches one large pair
    for longer than the lease used to let it lapse, and the reaper gave the job away.

    The training thread only hands over its latest progress; the keeper writes it with the
    lease and keeps the answer (cancelled, deleted or no longer ours) for the next callback.
    """

    def __init__(self, store: jobs.JobStore, sequence_id: str, worker: str, lease_s: float,
                 every_s: float) -> None:
        self.store, self.sequence_id, self.worker = store, sequence_id, worker
        self.lease_s, self.every_s = lease_s, every_s
        self.stop_asked = threading.Event()
        self._progress: dict = {}
        self._lock = threading.Lock()
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True,
                                        name=f"lease-{sequence_id[:8]}")

    def __enter__(self) -> "LeaseKeeper":
        self._thread.start()
        return self

    def __exit__(self, *_exc) -> None:
        self._done.set()
        self._thread.join(timeout=10)

    def report(self, progress: dict) -> None:
        with self._lock:
            self._progress = progress

    def renew(self) -> None:
        with self._lock:
            progress = dict(self._progress)
        if _skip_if_unreachable(lambda: self.store.heartbeat(
                self.sequence_id, self.worker, self.lease_s, progress), False, "heartbeat"):
            self.stop_asked.set()

    def _run(self) -> None:
        while not self._done.wait(self.every_s):
            try:
                self.renew()
            except Exception:  # never let the keeper die while training goes on
                log.exception("lease renewal for %s failed", self.sequence_id)


class Outcome:
    """What ``run_training`` returns, by name."""

    NOT_CLAIMED = "not claimed"  # finished, cancelled, deleted, or another worker holds it
    READY = "ready"
    FAILED = "failed"
    CANCELLED = "cancelled"
    SUPERSEDED = "superseded"    # deleted, cancelled or re-queued while it trained


class JobRun:
    """One attempt at one job: progress for the dashboard, checkpoints, the final writes."""

    def __init__(self, store: jobs.JobStore, claim: jobs.Claim, worker: str) -> None:
        self.store, self.claim, self.worker = store, claim, worker
        self.settings = get_settings()
        self.latest: dict = {}
        self.curve: list[list[float]] = []  # (step, total loss) for the dashboard's loss plot
        self._last_point = 0.0
        self.lease = LeaseKeeper(store, claim.id, worker, self.settings.lease_s,
                                 self.settings.heartbeat_s)

    def on_progress(self, p: Progress) -> bool:
        self.latest.pop("matched", None)  # only while matching
        self.latest.update(progress_dict(p, self.claim.attempt))
        now = time.monotonic()
        # A zero loss while matching would skew the log plot: points come from training only.
        if "total" in p.losses and (now - self._last_point >= self.settings.heartbeat_s
                                    or p.fraction >= 1.0):
            self._last_point = now
            self.curve.append([p.step, float(f"{p.losses['total']:.4g}")])
            if len(self.curve) > CURVE_POINTS:
                del self.curve[1::2]  # keep the whole run at half the density
            self.latest["curve"] = list(self.curve)
        self.lease.report(dict(self.latest))
        return self.lease.stop_asked.is_set()

    def on_checkpoint(self, blob: bytes) -> None:
        # Conditional on still holding the job: a worker that lost its lease must not
        # overwrite the checkpoint of the worker that holds it now.
        _skip_if_unreachable(lambda: self.store.put_checkpoint(
            self.claim.id, self.worker, CHECKPOINT, blob), None, "checkpoint")

    def fail(self, error: str, keep_progress: bool = True) -> str:
        self.store.finish(self.claim.id, self.worker, "failed", error=error,
                          progress=(self.latest or None) if keep_progress else None)
        return Outcome.FAILED

    def train(self) -> str:
        c = self.claim
        t0 = time.perf_counter()
        try:
            seq = load_sequence(self.store, c.id, c.n_keyframes, c.times, c.options)
            cfg = train_config(c.options).with_overrides(
                checkpoint_every_s=self.settings.checkpoint_every_s)
            result = train(seq, cfg, on_progress=self.on_progress,
                           on_checkpoint=self.on_checkpoint,
                           resume_from=self.store.get_blob(c.id, CHECKPOINT))
        except TrainingCancelled:
            self.store.finish(c.id, self.worker, "cancelled", progress=self.latest or None)
            return Outcome.CANCELLED
        except InvalidInput as exc:  # the client's input: the stored progress stays
            return self.fail(str(exc), keep_progress=False)
        except SoftTimeLimitExceeded:
            return self.fail(f"training ran past the worker's time limit of "
                             f"{self.settings.train_time_limit_s:g} s")
        except OperationalError:
            raise  # the database is away: nothing can be recorded; the lease lapses, the reaper retries
        except Exception as exc:
            # A bug, not the client's input: say so on the job at once, rather than leave it
            # "training" until its lease lapses and the retries end as "stopped responding".
            log.exception("training %s failed", c.id)
            return self.fail(f"internal error while training ({type(exc).__name__}: {exc}); "
                             f"the server log has the details")
        return self.store_result(result, time.perf_counter() - t0)

    def store_result(self, result, train_seconds: float) -> str:
        c, retry_s = self.claim, self.settings.db_retry_s
        model = artifact.dumps(result.model)
        done = dict(self.latest, phase="done", percent=100.0, eta_s=0.0)
        try:
            _retry_until_reachable(lambda: self.store.put_blob(c.id, MODEL, model),
                                   "model write", retry_s)
        except IntegrityError:  # the sequence was deleted while it trained
            log.warning("sequence %s was deleted while training; its model is dropped", c.id)
            return Outcome.SUPERSEDED
        matches = [m.to_dict() for m in result.matches]
        finished = _retry_until_reachable(
            lambda: self.store.finish(c.id, self.worker, "ready", progress=done,
                                      train_seconds=train_seconds, matches=matches),
            "finish", retry_s)
        if not finished:  # cancelled, deleted or re-queued meanwhile: that state stands
            log.warning("sequence %s was no longer this worker's when training ended", c.id)
            return Outcome.SUPERSEDED
        return Outcome.READY


def run_training(sequence_id: str, worker: str) -> str:
    settings = get_settings()
    store = job_store()
    claim = store.claim(sequence_id, worker, settings.lease_s, settings.max_attempts)
    if claim is None:
        return Outcome.NOT_CLAIMED
    run = JobRun(store, claim, worker)
    with run.lease:  # held to the last write: a final write retried through an outage included
        return run.train()


def progress_dict(p: Progress, attempt: int) -> dict:
    return {"phase": p.phase, "step": p.step, "percent": round(100 * p.fraction, 1),
            "elapsed_s": round(p.elapsed_s, 1),
            "eta_s": None if p.eta_s is None else round(p.eta_s, 1),
            "losses": {k: float(f"{v:.4g}") for k, v in p.losses.items()},
            "attempt": attempt,
            **({} if p.matched is None else {"matched": list(p.matched)})}
