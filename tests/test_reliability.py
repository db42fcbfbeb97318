"""Crashes lose nothing: a killed worker's job resumes from its checkpoint; migrations go both
ways; the API key and the body limit hold."""

from __future__ import annotations

import json
import time

import pytest
from sqlalchemy import create_engine, inspect, text

from conftest import needs
from service_harness import (POSTGRES_URL, REDIS_URL, Service, draft_manifest,
                             postgres_address, postgres_url, sphere_files, upload, wait_status)


def _kill_mid_training(svc: Service) -> dict:
    manifest = draft_manifest(14)
    with svc.client() as c:
        sid = upload(c, sphere_files(), manifest).json()["id"]
        deadline = time.time() + 90
        while time.time() < deadline:  # wait until a checkpoint can exist, then kill
            body = c.get(f"/sequences/{sid}").json()
            if body["status"] == "training" and body["progress"].get("elapsed_s", 0) > 6:
                break
            time.sleep(0.3)
        percent_at_kill = body["progress"]["percent"]
        svc.kill_worker()
        svc.start_worker()
        final = wait_status(c, sid, {"ready", "failed"}, timeout=180)
    final["percent_at_kill"] = percent_at_kill
    return final


def _run_kill_scenario(svc: Service) -> dict:
    svc.start()
    try:
        return _kill_mid_training(svc)
    finally:
        svc.stop()


def test_sigkilled_worker_job_resumes_and_finishes_embedded(tmp_path):
    final = _run_kill_scenario(Service(tmp_path))
    assert final["status"] == "ready", final
    assert final["attempts"] == 2
    assert final["percent_at_kill"] > 20
    # Resumed, not restarted: checkpoints come every 2 s and the kill came after 6 s of a
    # 14 s budget, so the second attempt has at most ~10 s of training left.
    assert final["train_seconds"] < 12.5


@pytest.mark.needs("postgres", "redis")
def test_sigkilled_worker_job_resumes_and_finishes_on_redis(tmp_path):
    from test_service import _reset_postgres, _reset_redis
    _reset_postgres()
    _reset_redis()
    final = _run_kill_scenario(Service(tmp_path, POSTGRES_URL, REDIS_URL))
    assert final["status"] == "ready" and final["attempts"] == 2


def test_an_unexpected_error_fails_the_job_at_once_with_a_reason(tmp_path):
    # A stored checkpoint this build cannot read: a bug-like failure, not the client's input.
    # The job must say so on its first attempt, not stay "training" until its retries run out.
    svc = Service(tmp_path).start(worker=False)
    try:
        with svc.client() as c:
            sid = upload(c, sphere_files(), draft_manifest(3)).json()["id"]
        engine = create_engine(f"sqlite:///{tmp_path / 'fourdeform.db'}")
        with engine.begin() as conn:
            conn.execute(text("INSERT INTO blobs (sequence_id, name, data, size, created_at) "
                              "VALUES (:sid, 'checkpoint', :data, 9, '2026-12-13 00:00:00')"),
                         {"sid": sid, "data": b"not torch"})
        engine.dispose()
        svc.start_worker()
        with svc.client() as c:
            final = wait_status(c, sid, {"ready", "failed"}, timeout=120)
    finally:
        svc.stop()
    assert final["status"] == "failed" and final["attempts"] == 1
    assert "internal error while training" in final["error"]


def test_migrations_upgrade_and_downgrade_sqlite(tmp_path):
    svc = Service(tmp_path)
    svc.migrate()
    url = f"sqlite:///{tmp_path / 'fourdeform.db'}"
    assert {"sequences", "blobs", "workers"} <= set(inspect(create_engine(url)).get_table_names())
    _assert_schema_is_the_models(url)
    svc.migrate("base", "downgrade")
    assert set(inspect(create_engine(url)).get_table_names()) <= {"alembic_version"}
    svc.migrate()


def _assert_schema_is_the_models(url: str) -> None:
    """What the migrations build is what ``app.db`` declares (alembic's autogenerate diff)."""
    from alembic.autogenerate import compare_metadata
    from alembic.migration import MigrationContext

    from app.db import Base
    with create_engine(url).connect() as conn:
        assert compare_metadata(MigrationContext.configure(conn), Base.metadata) == []


def test_a_sequence_stored_before_a_migration_survives_it_both_ways(tmp_path):
    svc = Service(tmp_path)
    svc.migrate("0001")
    engine = create_engine(f"sqlite:///{tmp_path / 'fourdeform.db'}")
    row = {"id": "old", "status": "ready", "t": "2026-12-01 00:00:00", "times": "[0.0, 1.0]",
           "json": "{}", "keyframes": "[]"}
    with engine.begin() as conn:
        conn.execute(text(
            "INSERT INTO sequences (id, status, created_at, updated_at, times, options, "
            "keyframes, progress, attempts, cancel_requested, version) VALUES "
            "(:id, :status, :t, :t, :times, :json, :keyframes, :json, 1, 0, 1)"), row)
        conn.execute(text("INSERT INTO blobs (sequence_id, name, data, size, created_at) "
                          "VALUES ('old', 'model', :data, 5, :t)"),
                     {"data": b"bytes", "t": row["t"]})
    svc.migrate()
    with engine.connect() as conn:
        assert conn.execute(text("SELECT status, matches FROM sequences")).all() == \
            [("ready", None)]
    svc.migrate("0001", "downgrade")
    with engine.connect() as conn:
        assert conn.execute(text("SELECT id, times FROM sequences")).all() == \
            [("old", "[0.0, 1.0]")]
        # A table rebuilt by batch mode must not take its children with it.
        assert conn.execute(text("SELECT name, data FROM blobs")).all() == [("model", b"bytes")]
    engine.dispose()


@pytest.mark.needs("postgres")
def test_migrations_upgrade_and_downgrade_postgres(tmp_path):
    from test_service import _reset_postgres
    _reset_postgres()
    svc = Service(tmp_path, POSTGRES_URL)
    svc.migrate()
    engine = create_engine(POSTGRES_URL)
    assert {"sequences", "blobs", "workers"} <= set(inspect(engine).get_table_names())
    _assert_schema_is_the_models(POSTGRES_URL)
    svc.migrate("base", "downgrade")
    assert "sequences" not in inspect(engine).get_table_names()
    engine.dispose()


def test_api_key_and_body_limit(tmp_path):
    svc = Service(tmp_path, api_key="s3cret", max_upload_bytes=50_000)
    svc.migrate()
    svc.start_api()
    try:
        with svc.client() as c:
            assert c.get("/healthz").status_code == 200
            r = c.get("/sequences")
            assert r.status_code == 401 and r.headers["content-type"] == "application/problem+json"
            assert c.get("/sequences", headers={"X-API-Key": "wrong"}).status_code == 401
            assert c.get("/sequences", headers={"X-API-Key": "s3cret"}).status_code == 200
            big = upload(c, sphere_files(subdivisions=4), None, {"X-API-Key": "s3cret"})
            assert big.status_code == 413
            assert big.headers["content-type"] == "application/problem+json"
            # A chunked body has no length to check: refused before it is read, not let past.
            chunks = (b"x" * 10_000 for _ in range(20))
            streamed = c.post("/sequences", content=chunks,
                              headers={"X-API-Key": "s3cret",
                                       "Content-Type": "multipart/form-data"})
            assert streamed.status_code == 411, streamed.text
            assert streamed.headers["content-type"] == "application/problem+json"
    finally:
        svc.stop()


def test_per_client_upload_quota_answers_429_with_retry_after(tmp_path):
    size = len(b"".join(b for _, b in sphere_files()))
    svc = Service(tmp_path, client_upload_bytes_per_hour=int(size * 1.5))
    svc.migrate()
    svc.start_api()
    try:
        with svc.client() as c:
            first = upload(c, sphere_files(), json.dumps({"correspondences": "same_order"}))
            assert first.status_code == 202, first.text
            second = upload(c, sphere_files(), json.dumps({"correspondences": "same_order"}))
            assert second.status_code == 429
            assert second.headers["content-type"] == "application/problem+json"
            assert 0 < int(second.headers["retry-after"]) <= 3600
            assert "quota" in second.json()["detail"]
            assert c.get("/sequences").json()["total"] == 1  # reading is not limited
    finally:
        svc.stop()


@pytest.mark.needs("postgres", "redis")
def test_database_outage_gives_503_then_recovers_and_the_job_finishes(tmp_path):
    from tcp_proxy import TcpProxy
    from test_service import _reset_postgres, _reset_redis
    _reset_postgres()
    _reset_redis()
    proxy = TcpProxy(postgres_address())
    proxy.start()
    url = postgres_url(port=proxy.port)
    svc = Service(tmp_path, url, REDIS_URL)
    svc.start()
    manifest = draft_manifest(12)
    try:
        with svc.client() as c:
            sid = upload(c, sphere_files(), manifest).json()["id"]
            wait_status(c, sid, {"training"}, timeout=90)
            proxy.cut()
            outage_end = time.time() + 5
            answers = []
            while time.time() < outage_end:
                answers.append(c.get(f"/sequences/{sid}"))
                time.sleep(0.5)
            refused_upload = upload(c, sphere_files(), manifest)
            ready = c.get("/readyz")
            proxy.start()
            for r in answers + [refused_upload]:
                assert r.status_code == 503, r.text
                assert r.headers["content-type"].startswith("application/problem+json")
                assert r.headers["retry-after"]
                assert "database" in r.json()["detail"]
            assert ready.status_code == 503
            assert ready.json()["checks"]["database"].startswith("unreachable")
            final = wait_status(c, sid, {"ready", "failed"}, timeout=150)
            assert final["status"] == "ready", final
            # The refused upload left nothing behind: one sequence only.
            assert [s["id"] for s in c.get("/sequences").json()["items"]] == [sid]
            assert c.get(f"/sequences/{sid}/frame", params={"t": 0.5}).status_code == 200
    finally:
        svc.stop()
        proxy.cut()


class _OwnRedis:
    """A redis-server of the test's own, with append-only persistence, that can be killed."""

    def __init__(self, folder) -> None:
        from service_harness import free_port
        self.port = free_port()
        self.folder = folder
        self.proc = None

    def start(self) -> None:
        import subprocess
        import redis
        self.proc = subprocess.Popen(
            ["redis-server", "--port", str(self.port), "--bind", "127.0.0.1", "--save", "",
             "--appendonly", "yes", "--appendfsync", "always", "--dir", str(self.folder)],
            stdout=subprocess.DEVNULL)
        deadline = time.time() + 20
        while time.time() < deadline:
            try:
                if redis.Redis(port=self.port, socket_timeout=1).ping():
                    return
            except redis.exceptions.ConnectionError:
                time.sleep(0.1)
        raise RuntimeError("redis-server did not start")

    def kill(self) -> None:
        self.proc.kill()
        self.proc.wait(timeout=10)

    @property
    def url(self) -> str:
        return f"redis://127.0.0.1:{self.port}/0"


@pytest.mark.needs("postgres")
def test_redis_killed_and_restarted_with_jobs_queued_and_one_running_loses_none(tmp_path):
    needs("redis-server")
    from test_service import _reset_postgres
    _reset_postgres()
    broker = _OwnRedis(tmp_path)
    broker.start()
    svc = Service(tmp_path / "svc", POSTGRES_URL, broker.url)
    svc.start()
    manifest = draft_manifest(5)
    try:
        with svc.client() as c:
            ids = [upload(c, sphere_files(0.2 + 0.05 * i), manifest).json()["id"]
                   for i in range(3)]
            wait_status(c, ids[0], {"training"}, timeout=90)
            queued = [c.get(f"/sequences/{i}").json()["status"] for i in ids[1:]]
            broker.kill()          # SIGKILL: no shutdown save, only the append-only file
            time.sleep(3)
            broker.start()
            finals = [wait_status(c, i, {"ready", "failed"}, timeout=240) for i in ids]
    finally:
        svc.stop()
        broker.kill()
    assert queued == ["queued", "queued"]
    assert [f["status"] for f in finals] == ["ready"] * 3, [f["error"] for f in finals]
