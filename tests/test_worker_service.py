"""The worker's job run in this process, on a real SQLite database: the lease holds through a
set-up slower than the lease itself."""

from __future__ import annotations

import threading
import time

import pytest
import trimesh

from app.db import Base, SequenceRow, make_engine
from app.settings import get_settings
from app.sequences import Manifest, blobs_for, build_sequence, keyframe_summary
from core.keyframes import Keyframe


@pytest.fixture
def short_lease(tmp_path, monkeypatch):
    url = f"sqlite:///{tmp_path / 'jobs.db'}"
    for key, value in {"DATABASE_URL": url, "LEASE_S": "1", "HEARTBEAT_S": "0.2",
                       "CHECKPOINT_EVERY_S": "60", "DATA_DIR": str(tmp_path)}.items():
        monkeypatch.setenv(f"FOURDEFORM_{key}", value)
    get_settings.cache_clear()
    Base.metadata.create_all(make_engine(url))
    from worker.service import job_store
    yield job_store()
    get_settings.cache_clear()


def _stored_sequence(store) -> str:
    m = trimesh.creation.icosphere(subdivisions=2, radius=0.3)
    kfs = [Keyframe(m.vertices, m.faces), Keyframe(m.vertices + [0.2, 0, 0], m.faces)]
    manifest = Manifest.model_validate(
        {"correspondences": "same_order", "options": {"preset": "draft", "steps": 20}})
    seq = build_sequence(kfs, manifest)
    with store.sessions.begin() as s:
        row = SequenceRow(times=[0.0, 1.0], options=manifest.options.model_dump(),
                          keyframes=[keyframe_summary(k, f"k{i}") for i, k in enumerate(kfs)],
                          progress={})
        s.add(row)
    for name, blob in blobs_for(seq).items():
        store.put_blob(row.id, name, blob)
    return row.id


def _run_with_a_reaper(store, sid: str) -> tuple[str, list[list[str]]]:
    """Run the job while a reaper races it every 0.3 s; (outcome, what each round re-sent)."""
    import worker.service as service
    reaped: list[list[str]] = []
    stop = threading.Event()

    def reaper() -> None:
        while not stop.wait(0.3):
            reaped.append(store.reap(max_attempts=3, requeue_after_s=3600, in_broker=0))

    thread = threading.Thread(target=reaper)
    thread.start()
    try:
        return service.run_training(sid, "w1"), reaped
    finally:
        stop.set()
        thread.join()


def _assert_kept(store, sid: str, outcome: str, reaped: list[list[str]]) -> None:
    from worker.service import Outcome
    with store.sessions() as s:
        row = s.get(SequenceRow, sid)
    assert not any(reaped), f"the reaper took the job away: {reaped}"
    assert outcome == Outcome.READY and row.status == "ready" and row.attempts == 1


def test_a_set_up_slower_than_the_lease_keeps_the_job(short_lease, monkeypatch):
    import worker.service as service
    store = short_lease
    sid = _stored_sequence(store)
    real_load = service.load_sequence

    def slow_load(*args, **kwargs):  # as slow as building large pools or matching a big pair
        time.sleep(3.0)              # three leases, and no progress callback meanwhile
        return real_load(*args, **kwargs)

    monkeypatch.setattr(service, "load_sequence", slow_load)
    _assert_kept(store, sid, *_run_with_a_reaper(store, sid))


def test_a_final_write_retried_through_an_outage_longer_than_the_lease_keeps_the_job(
        short_lease, monkeypatch):
    from sqlalchemy.exc import OperationalError
    store = short_lease
    sid = _stored_sequence(store)
    real_put = store.put_blob
    back_at = []

    def put_during_outage(sequence_id, name, data):
        back_at.append(back_at[0] if back_at else time.monotonic() + 3.0)
        if name == "model" and time.monotonic() < back_at[0]:
            raise OperationalError("INSERT", {}, Exception("the database is away"))
        return real_put(sequence_id, name, data)

    monkeypatch.setattr(store, "put_blob", put_during_outage)
    monkeypatch.setattr("worker.service.job_store", lambda: store)
    _assert_kept(store, sid, *_run_with_a_reaper(store, sid))
