"""The reaper process's rounds, on a real SQLite database and real processes."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest
from sqlalchemy.orm import sessionmaker

from app.db import Base, SequenceRow, make_engine, utcnow
from app.jobs import JobStore
from service_harness import alive
from worker.reaper import Reaper, pool_processes


@pytest.fixture
def store(tmp_path):
    engine = make_engine(f"sqlite:///{tmp_path / 'jobs.db'}")
    Base.metadata.create_all(engine)
    yield JobStore(sessionmaker(engine, expire_on_commit=False))
    engine.dispose()


def _queued(store: JobStore) -> str:
    with store.sessions.begin() as s:
        row = SequenceRow(times=[0.0, 1.0], keyframes=[], options={}, progress={})
        s.add(row)
    return row.id


def _status(store: JobStore, sid: str) -> str:
    with store.sessions() as s:
        return s.get(SequenceRow, sid).status


@pytest.fixture
def parent_with_a_child():
    """A process with one child, standing in for a Celery worker and its pool process."""
    proc = subprocess.Popen([sys.executable, "-c",
                             "import subprocess, time; subprocess.Popen(['sleep', '60']); "
                             "time.sleep(60)"])
    deadline = time.time() + 10
    while not pool_processes(proc.pid) and time.time() < deadline:
        time.sleep(0.05)
    yield proc
    proc.kill()
    proc.wait()


def test_a_job_received_and_not_claimed_in_time_stops_the_stuck_worker(
        store, parent_with_a_child):
    worker = parent_with_a_child.pid
    (child,) = pool_processes(worker)
    reaper = Reaper(store, "w1", worker, count_queued=lambda: 0, send=lambda sid: None)
    sid = _queued(store)
    reaper.took(sid)
    assert reaper.watch_starts(timeout_s=60) == [] and reaper.stalled_since is None
    reaper.round(timeout_s=-1)
    assert reaper.stalled_since is not None
    assert store.worker_health(within_s=60).stalled == 1  # /readyz says so
    parent_with_a_child.wait(timeout=10)  # killed, for its supervisor to start a new one
    deadline = time.time() + 10
    while alive(child) and time.time() < deadline:
        time.sleep(0.05)
    assert not alive(child), "the stuck pool process lives on"
    assert _status(store, sid) == "queued"  # for the next worker's reaper to send again


def test_a_claimed_job_is_not_a_stall(store):
    reaper = Reaper(store, "w1", parent=-1, count_queued=lambda: 0, send=lambda sid: None)
    sid = _queued(store)
    reaper.took(sid)
    store.claim(sid, "w1/x", lease_s=60, max_attempts=3)
    assert reaper.watch_starts(timeout_s=-1) == [] and reaper.received == {}


def test_failed_rounds_are_logged_counted_and_reported_once_the_database_answers(
        tmp_path, caplog):
    engine = make_engine(f"sqlite:///{tmp_path / 'late.db'}")  # no tables yet: every query fails
    store = JobStore(sessionmaker(engine, expire_on_commit=False))
    reaper = Reaper(store, "w1", parent=-1, count_queued=lambda: 0, send=lambda sid: None)
    reaper.took("x")
    reaper.round(timeout_s=60)
    reaper.round(timeout_s=60)
    assert reaper.errors == 2 and "OperationalError" in reaper.last_error
    assert "reaper round failed (2 so far)" in caplog.text
    Base.metadata.create_all(engine)
    reaper.round(timeout_s=60)
    health = store.worker_health(within_s=60)
    assert (health.live, health.reaper_errors) == (1, 2)
    assert "OperationalError" in health.last_error


def test_a_message_the_worker_holds_counts_as_waiting_in_the_broker(store):
    # Between one pool process and the next the worker holds a job's message, out of the
    # broker's queue: that job is not lost, and a stale one is not sent again beside it.
    sent: list[str] = []
    held, other = _queued(store), _queued(store)
    with store.sessions.begin() as s:
        for sid in (held, other):
            s.get(SequenceRow, sid).updated_at = utcnow().replace(year=2000)
    reaper = Reaper(store, "w1", parent=-1, count_queued=lambda: 1, send=sent.append)
    reaper.took(held)
    reaper.round(timeout_s=60)
    assert sent == [] and reaper.held == {held}
    store.claim(held, "w1/x", lease_s=60, max_attempts=3)  # started: no longer held
    reaper.round(timeout_s=60)
    assert reaper.held == set() and sent == []  # the other job's message still waits
    loses = Reaper(store, "w2", parent=-1, count_queued=lambda: 0, send=sent.append)
    loses.round(timeout_s=60)
    assert sent == [other]  # nothing waits and nothing is held: the message was lost


def test_reap_sends_what_the_store_says_and_no_more(store):
    sent: list[str] = []
    with store.sessions.begin() as s:
        s.add(SequenceRow(times=[0.0, 1.0], keyframes=[], options={}, progress={},
                          updated_at=utcnow().replace(year=2000)))
    waiting = [1]
    reaper = Reaper(store, "w1", parent=-1, count_queued=lambda: waiting[0], send=sent.append)
    assert reaper.reap() == [] and sent == []  # its message still waits in the broker
    waiting[0] = None  # the broker cannot be asked: nothing is sent
    assert reaper.reap() == [] and sent == []
    waiting[0] = 0
    assert len(reaper.reap()) == 1 and len(sent) == 1
