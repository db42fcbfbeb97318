"""The job state machine on a real database: every transition is a conditional UPDATE."""

from __future__ import annotations

import pytest
from sqlalchemy import event
from sqlalchemy.orm import sessionmaker

from app.db import Base, SequenceRow, make_engine
from app.jobs import JobStore
from conftest import needs
from service_harness import POSTGRES_URL


@pytest.fixture(params=["sqlite", "postgres"])
def store(request, tmp_path):
    if request.param == "sqlite":
        engine = make_engine(f"sqlite:///{tmp_path / 'jobs.db'}")
    else:
        needs("postgres")
        from test_service import _reset_postgres
        _reset_postgres()
        engine = make_engine(POSTGRES_URL)
    Base.metadata.create_all(engine)
    yield JobStore(sessionmaker(engine, expire_on_commit=False))
    Base.metadata.drop_all(engine)
    engine.dispose()


def _expired_training_job(store: JobStore) -> str:
    with store.sessions.begin() as s:
        row = SequenceRow(times=[0.0, 1.0], keyframes=[], options={}, progress={})
        s.add(row)
    # A negative lease is already over: as if the worker had stopped answering.
    assert store.claim(row.id, "w1", lease_s=-1.0, max_attempts=3) is not None
    return row.id


def _status(store: JobStore, sid: str) -> str:
    with store.sessions() as s:
        return s.get(SequenceRow, sid).status


def test_an_expired_lease_is_requeued_once_and_sent_again(store):
    sid = _expired_training_job(store)
    assert store.reap(max_attempts=3, requeue_after_s=3600) == [sid]
    assert _status(store, sid) == "queued"
    assert store.reap(max_attempts=3, requeue_after_s=3600) == []


def test_out_of_attempts_the_job_fails_with_a_reason(store):
    sid = _expired_training_job(store)
    assert store.reap(max_attempts=1, requeue_after_s=3600) == []
    with store.sessions() as s:
        row = s.get(SequenceRow, sid)
    assert row.status == "failed" and "gave up after 1 attempts" in row.error


def _reap_with(store: JobStore, meanwhile) -> list[str]:
    """Reap, running ``meanwhile()`` after the reaper's read and before its first write."""
    engine = store.sessions.kw["bind"]
    fired = []

    def first_update(conn, cursor, statement, *args):
        if not fired and statement.lstrip().upper().startswith("UPDATE SEQUENCES"):
            fired.append(True)
            meanwhile()

    event.listen(engine, "before_cursor_execute", first_update)
    try:
        resent = store.reap(max_attempts=3, requeue_after_s=3600)
    finally:
        event.remove(engine, "before_cursor_execute", first_update)
    assert fired, "the reaper wrote nothing"
    return resent


def test_a_heartbeat_between_the_reapers_read_and_write_wins(store):
    # The worker renews its lease after the reaper has read the row as expired and before it
    # writes: the job must stay with that worker, not go back to the queue.
    sid = _expired_training_job(store)
    renewed = []
    assert _reap_with(store, lambda: renewed.append(
        store.heartbeat(sid, "w1", lease_s=600.0, progress={"step": 5}))) == []
    assert renewed == [False] and _status(store, sid) == "training"
    assert store.finish(sid, "w1", "ready") and _status(store, sid) == "ready"


def test_a_cancel_between_the_reapers_read_and_write_is_not_lost(store):
    sid = _expired_training_job(store)
    asked = []
    assert _reap_with(store, lambda: asked.append(store.request_cancel(sid))) == []
    assert asked == ["training"] and _status(store, sid) == "training"  # not re-queued
    assert store.reap(max_attempts=3, requeue_after_s=3600) == []
    assert _status(store, sid) == "cancelled"  # the next round honours it


def _backend_pid() -> int:
    from sqlalchemy import text

    from app.db import engine_for
    with engine_for(POSTGRES_URL).connect() as conn:
        return conn.execute(text("SELECT pg_backend_pid()")).scalar_one()


@pytest.mark.needs("postgres")
def test_a_forked_process_gets_its_own_database_connections():
    # Celery's pool processes are forked from a parent whose reaper keeps its connections
    # busy; a child must never talk through one of them.
    import multiprocessing
    parent = _backend_pid()  # that connection now waits in the parent's pool
    with multiprocessing.get_context("fork").Pool(1) as pool:
        child = pool.apply(_backend_pid)
    assert child != parent
    assert _backend_pid() == parent  # and the parent's own connection still works


def _queued_jobs(store: JobStore, n: int) -> list[str]:
    with store.sessions.begin() as s:
        rows = [SequenceRow(times=[0.0, 1.0], keyframes=[], options={}, progress={})
                for _ in range(n)]
        s.add_all(rows)
    return [r.id for r in rows]


def test_stale_queued_jobs_are_sent_only_as_far_as_the_broker_is_short(store):
    # A stuck worker leaves three jobs queued whose two messages still wait in the broker:
    # one message is missing, and only one is sent, once, however many rounds pass.
    ids = _queued_jobs(store, 3)
    sent = store.reap(max_attempts=3, requeue_after_s=-1, in_broker=2)
    assert len(sent) == 1 and sent[0] in ids
    for _ in range(5):
        assert store.reap(max_attempts=3, requeue_after_s=-1, in_broker=3) == []
    # The broker lost everything (a restart without persistence): each job is sent once more.
    assert sorted(store.reap(max_attempts=3, requeue_after_s=-1, in_broker=0)) == sorted(ids)


def test_an_expired_lease_whose_message_came_back_is_not_sent_twice(store):
    # Its job's message waits in the broker already (sent again by another reaper, or left
    # by a worker killed whole): the job is re-queued, and nothing more is sent.
    sid = _expired_training_job(store)
    assert store.reap(max_attempts=3, requeue_after_s=3600, in_broker=1) == []
    assert _status(store, sid) == "queued"


def test_unclaimed_lists_jobs_received_but_never_claimed_since(store):
    from app.db import utcnow
    waiting, taken = _queued_jobs(store, 2)
    received = {waiting: utcnow(), taken: utcnow()}
    assert store.claim(taken, "w1", lease_s=60, max_attempts=3) is not None
    assert store.unclaimed(received) == [waiting]
    assert store.unclaimed({}) == []


def test_worker_health_counts_stalled_workers_and_reaper_errors(store):
    from app.db import utcnow
    store.worker_report("a")
    store.worker_report("b", stalled_since=utcnow(), reaper_errors=2, last_error="boom")
    health = store.worker_health(within_s=60)
    assert (health.live, health.stalled, health.reaper_errors, health.last_error) == \
        (2, 1, 2, "boom")
    store.worker_report("b")  # the pool took a job again
    assert store.worker_health(within_s=60).stalled == 0


def test_a_worker_that_lost_the_job_cannot_overwrite_the_new_owners_checkpoint(store):
    sid = _expired_training_job(store)  # w1's lease lapsed
    assert store.reap(max_attempts=3, requeue_after_s=3600) == [sid]
    assert store.claim(sid, "w2", lease_s=60, max_attempts=3) is not None
    assert store.put_checkpoint(sid, "w2", "checkpoint", b"new owner")
    assert not store.put_checkpoint(sid, "w1", "checkpoint", b"stale worker")
    assert store.get_blob(sid, "checkpoint") == b"new owner"
