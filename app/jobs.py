"""The job table's state machine, shared by the API, the worker and the reaper.

    queued ──claim──▶ training ──▶ ready | failed | cancelled
      ▲                  │ lease expired (worker died)
      └──── reaper ──────┘ (until max_attempts, then failed)

Every transition is one conditional UPDATE, so two workers handed the same message (a broker
redelivery, the reaper's re-send) cannot both train: the second claim matches no row.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime, timedelta

from sqlalchemy import delete, func, select, update
from sqlalchemy.orm import sessionmaker

from .db import BlobRow, SequenceRow, WebhookDeliveryRow, WorkerRow, session_factory, utcnow
from .webhooks import emit


@dataclass
class WorkerHealth:
    live: int              # workers whose reaper reported within the window
    stalled: int           # of those, how many hold a job they could not start in time
    reaper_errors: int     # errors their reapers logged, summed
    last_error: str | None


@dataclass
class Claim:
    id: str
    attempt: int
    times: list
    options: dict
    n_keyframes: int


class JobStore:
    def __init__(self, sessions: sessionmaker) -> None:
        self.sessions = sessions

    # --- blobs -------------------------------------------------------------------------------
    def put_blob(self, sequence_id: str, name: str, data: bytes) -> None:
        with self.sessions.begin() as s:
            self._put(s, sequence_id, name, data)

    @staticmethod
    def _put(s, sequence_id: str, name: str, data: bytes) -> None:
        row = s.get(BlobRow, (sequence_id, name))
        if row is None:
            s.add(BlobRow(sequence_id=sequence_id, name=name, data=data, size=len(data)))
        else:
            row.data, row.size, row.created_at = data, len(data), utcnow()

    def put_checkpoint(self, sequence_id: str, worker: str, name: str, data: bytes) -> bool:
        """Store a blob only while ``worker`` holds the job; False if it no longer does."""
        with self.sessions.begin() as s:
            # A no-op UPDATE takes the row's write lock until commit, so no claim by another
            # worker can slip in between the check and the write.
            res = s.execute(update(SequenceRow).where(
                SequenceRow.id == sequence_id, SequenceRow.worker == worker,
                SequenceRow.status == "training").values(lease_until=SequenceRow.lease_until))
            if res.rowcount != 1:
                return False
            self._put(s, sequence_id, name, data)
            return True

    def get_blob(self, sequence_id: str, name: str) -> bytes | None:
        with self.sessions() as s:
            row = s.get(BlobRow, (sequence_id, name))
            return None if row is None else bytes(row.data)

    # --- transitions ---------------------------------------------------------------------------
    def claim(self, sequence_id: str, worker: str, lease_s: float, max_attempts: int) -> Claim | None:
        now = utcnow()
        with self.sessions.begin() as s:
            res = s.execute(
                update(SequenceRow)
                .where(SequenceRow.id == sequence_id,
                       SequenceRow.cancel_requested.is_(False),
                       SequenceRow.attempts < max_attempts,
                       (SequenceRow.status == "queued")
                       | ((SequenceRow.status == "training") & (SequenceRow.lease_until < now)))
                .values(status="training", attempts=SequenceRow.attempts + 1, worker=worker,
                        lease_until=now + timedelta(seconds=lease_s), updated_at=now,
                        started_at=now, version=SequenceRow.version + 1, error=None))
            if res.rowcount != 1:
                return None
            row = s.get(SequenceRow, sequence_id)
            emit(s, row, "training", now)
            return Claim(row.id, row.attempts, list(row.times), dict(row.options or {}),
                         len(row.keyframes))

    def heartbeat(self, sequence_id: str, worker: str, lease_s: float, progress: dict) -> bool:
        """Renew the lease and store progress; True means stop (cancelled, deleted, lost)."""
        now = utcnow()
        with self.sessions.begin() as s:
            res = s.execute(
                update(SequenceRow)
                .where(SequenceRow.id == sequence_id, SequenceRow.worker == worker,
                       SequenceRow.status == "training")
                .values(lease_until=now + timedelta(seconds=lease_s), progress=progress,
                        updated_at=now, version=SequenceRow.version + 1))
            if res.rowcount != 1:
                return True
            cancel, hook = s.execute(select(SequenceRow.cancel_requested, SequenceRow.webhook)
                                     .where(SequenceRow.id == sequence_id)).one()
            if hook:  # the whole row only for a sequence that has a webhook
                emit(s, s.get(SequenceRow, sequence_id), "progress", now)
            return bool(cancel)

    def finish(self, sequence_id: str, worker: str, status: str, error: str | None = None,
               progress: dict | None = None, train_seconds: float | None = None,
               matches: list[dict] | None = None) -> bool:
        now = utcnow()
        values = dict(status=status, error=error, lease_until=None, updated_at=now,
                      finished_at=now, version=SequenceRow.version + 1)
        if progress is not None:
            values["progress"] = progress
        if train_seconds is not None:
            values["train_seconds"] = train_seconds
        if matches is not None:
            values["matches"] = matches
        with self.sessions.begin() as s:
            res = s.execute(update(SequenceRow)
                            .where(SequenceRow.id == sequence_id, SequenceRow.worker == worker,
                                   SequenceRow.status == "training")
                            .values(**values))
            if res.rowcount != 1:
                return False
            emit(s, s.get(SequenceRow, sequence_id), status, now)
            return True

    def request_cancel(self, sequence_id: str) -> str | None:
        """Cancel a queued job at once; ask a training one to stop. Returns the new status."""
        now = utcnow()
        with self.sessions.begin() as s:
            row = s.get(SequenceRow, sequence_id, with_for_update=True)
            if row is None:
                return None
            if row.status == "queued":
                row.status, row.finished_at = "cancelled", now
                emit(s, row, "cancelled", now)
            elif row.status == "training":
                row.cancel_requested = True
            row.updated_at, row.version = now, row.version + 1
            return row.status

    def delete(self, sequence_id: str) -> bool:
        with self.sessions.begin() as s:
            s.execute(delete(BlobRow).where(BlobRow.sequence_id == sequence_id))
            s.execute(delete(WebhookDeliveryRow).where(
                WebhookDeliveryRow.sequence_id == sequence_id))
            res = s.execute(delete(SequenceRow).where(SequenceRow.id == sequence_id))
            return res.rowcount == 1

    # --- webhook deliveries ------------------------------------------------------------------
    def claim_deliveries(self, limit: int, hold_s: float) -> list[WebhookDeliveryRow]:
        """Due deliveries, each claimed for ``hold_s`` by one conditional UPDATE, so two
        senders never post the same attempt; a sender that dies lets the claim lapse."""
        now = utcnow()
        d = WebhookDeliveryRow
        due = ((d.status == "pending") & (d.next_attempt_at <= now)
               & (d.claimed_until.is_(None) | (d.claimed_until < now)))
        claimed = []
        with self.sessions.begin() as s:
            ids = s.scalars(select(d.id).where(due).order_by(d.next_attempt_at)
                            .limit(limit)).all()
            for did in ids:
                res = s.execute(update(d).where(d.id == did, due).values(
                    claimed_until=now + timedelta(seconds=hold_s), attempts=d.attempts + 1))
                if res.rowcount == 1:
                    claimed.append(s.get(d, did))
        return claimed

    def record_attempt(self, delivery_id: str, attempt: int, status_code: int | None,
                       error: str | None, delivered: bool, retry_at: datetime | None) -> None:
        """Delivered, to be retried at ``retry_at``, or failed for good (no retry_at)."""
        now = utcnow()
        values = dict(last_status=status_code, last_error=error, claimed_until=None)
        if delivered:
            values.update(status="delivered", delivered_at=now)
        elif retry_at is None:
            values.update(status="failed")
        else:
            values.update(next_attempt_at=retry_at)
        with self.sessions.begin() as s:
            s.execute(update(WebhookDeliveryRow).where(
                WebhookDeliveryRow.id == delivery_id, WebhookDeliveryRow.attempts == attempt,
                WebhookDeliveryRow.status == "pending").values(**values))

    def deliveries(self, sequence_id: str) -> list[WebhookDeliveryRow]:
        with self.sessions() as s:
            return list(s.scalars(select(WebhookDeliveryRow).where(
                WebhookDeliveryRow.sequence_id == sequence_id)
                .order_by(WebhookDeliveryRow.created_at, WebhookDeliveryRow.id)).all())

    # --- the reaper ----------------------------------------------------------------------------
    def reap(self, max_attempts: int, requeue_after_s: float, in_broker: int = 0) -> list[str]:
        """Re-queue jobs whose lease expired; fail those out of attempts.

        Returns the ids to (re)send to the broker: expired ones first, then queued ones nobody
        has touched for ``requeue_after_s`` (a broker that lost the message), but never more
        than the broker is short: ``in_broker`` messages wait there already, so at most
        (queued jobs − in_broker) are sent. Re-sending every stale job on every round piled
        up hundreds of copies behind a stuck worker.
        """
        now = utcnow()
        requeued: list[str] = []
        with self.sessions.begin() as s:
            expired = s.execute(select(SequenceRow.id, SequenceRow.cancel_requested,
                                       SequenceRow.attempts).where(
                SequenceRow.status == "training", SequenceRow.lease_until < now)).all()
            for sid, cancel_requested, attempts in expired:
                if cancel_requested:
                    values = dict(status="cancelled", finished_at=now)
                elif attempts >= max_attempts:
                    values = dict(status="failed", finished_at=now, error=(
                        f"gave up after {attempts} attempts: the worker stopped responding "
                        f"each time (killed, out of memory, or crashed)"))
                else:
                    values = dict(status="queued")
                # Conditional, like every transition: a heartbeat, finish or cancel that
                # committed since the SELECT above wins, and the row waits for the next round.
                res = s.execute(update(SequenceRow).where(
                    SequenceRow.id == sid, SequenceRow.status == "training",
                    SequenceRow.lease_until < now, SequenceRow.attempts == attempts,
                    SequenceRow.cancel_requested.is_(bool(cancel_requested))).values(
                    lease_until=None, updated_at=now, version=SequenceRow.version + 1,
                    **values))
                if res.rowcount == 1 and values["status"] == "queued":
                    requeued.append(sid)
                elif res.rowcount == 1:
                    emit(s, s.get(SequenceRow, sid), values["status"], now)
            queued = s.scalar(select(func.count()).select_from(SequenceRow).where(
                SequenceRow.status == "queued")) or 0
            room = max(0, queued - in_broker)
            resend = requeued[:room]
            cutoff = now - timedelta(seconds=requeue_after_s)
            stale = s.scalars(select(SequenceRow.id).where(
                SequenceRow.status == "queued", SequenceRow.updated_at < cutoff)
                .order_by(SequenceRow.updated_at)).all()
            for sid in stale:
                if len(resend) >= room:
                    break
                res = s.execute(update(SequenceRow).where(
                    SequenceRow.id == sid, SequenceRow.status == "queued",
                    SequenceRow.updated_at < cutoff).values(updated_at=now))
                if res.rowcount == 1:
                    resend.append(sid)
        return resend

    def worker_report(self, name: str, stalled_since: datetime | None = None,
                      reaper_errors: int = 0, last_error: str | None = None) -> None:
        """The reaper's heartbeat for its worker: alive now, and how healthy."""
        with self.sessions.begin() as s:
            row = s.get(WorkerRow, name)
            if row is None:
                row = WorkerRow(name=name)
                s.add(row)
            row.seen_at = utcnow()
            row.stalled_since, row.reaper_errors, row.last_error = (
                stalled_since, reaper_errors, last_error)

    def worker_health(self, within_s: float) -> WorkerHealth:
        with self.sessions() as s:
            cutoff = utcnow() - timedelta(seconds=within_s)
            rows = s.scalars(select(WorkerRow).where(WorkerRow.seen_at >= cutoff)).all()
            return WorkerHealth(
                live=len(rows), stalled=sum(r.stalled_since is not None for r in rows),
                reaper_errors=sum(r.reaper_errors or 0 for r in rows),
                last_error=next((r.last_error for r in rows if r.last_error), None))

    def unclaimed(self, received: dict[str, datetime]) -> list[str]:
        """Of the jobs handed to a worker (id → when), those still queued and not claimed
        since: a worker that received a message and never claimed its row."""
        if not received:
            return []
        with self.sessions() as s:
            rows = s.execute(select(SequenceRow.id, SequenceRow.status, SequenceRow.started_at)
                             .where(SequenceRow.id.in_(list(received)))).all()
        return [sid for sid, status, started in rows
                if status == "queued" and (started is None or started < received[sid])]


def job_store(database_url: str) -> JobStore:
    return JobStore(session_factory(database_url))
