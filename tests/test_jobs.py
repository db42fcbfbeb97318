"""The job state machine on a real database: every transition is a conditional UPDATE."""

from __future__ import annotations

import pytest
from sqlalchemy import event
from sqlalchemy.orm import sessionmaker

from app.db import Base, SequenceRow, make_engine
from app.jobs import JobStore
from service_harness import POSTGRES_URL, postgres_available


@pytest.fixture(params=["sqlite", "postgres"])
def store(request, tmp_path):
    if request.param == "sqlite":
        engine = make_engine(f"sqlite:///{tmp_path / 'jobs.db'}")
    else:
        if not postgres_available():
            pytest.skip("PostgreSQL on 127.0.0.1:5432 (db test) is needed")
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


@pytest.mark.skipif(not postgres_available(), reason="PostgreSQL on 127.0.0.1:5432 is needed")
def test_a_forked_process_gets_its_own_database_connections():
    # Celery's pool processes are forked from a parent whose reaper keeps its connections
    # busy; a child must never talk through one of them.
    import multiprocessing
    parent = _backend_pid()  # that connection now waits in the parent's pool
    with multiprocessing.get_context("fork").Pool(1) as pool:
        child = pool.apply(_backend_pid)
    assert child != parent
    assert _backend_pid() == parent  # and the parent's own connection still works
