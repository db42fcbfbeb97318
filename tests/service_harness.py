"""Start the real service pieces as separate processes: migrations, API (uvicorn), worker."""

from __future__ import annotations

import io
import itertools
import json
import os
import signal
import socket
import subprocess
import sys
import time
from contextlib import closing
from pathlib import Path
from typing import TYPE_CHECKING
from urllib.parse import urlsplit

import httpx
import numpy as np
import trimesh
from sqlalchemy.engine import URL, make_url

if TYPE_CHECKING:
    import psycopg

ROOT = Path(__file__).resolve().parents[1]

# ``make test`` runs the suite in two pytest-xdist workers. Each worker past the first gets a
# database and a Redis database of its own, so that one test's migrations, table drops,
# flushes and queued jobs never reach a test running beside it.
_WORKER = int(os.environ.get("PYTEST_XDIST_WORKER", "gw0").removeprefix("gw") or 0)
_BASE_POSTGRES = make_url(os.environ.get("FOURDEFORM_TEST_POSTGRES",
                                         "postgresql+psycopg://postgres@127.0.0.1:5432/test"))
_POSTGRES = (_BASE_POSTGRES if not _WORKER
             else _BASE_POSTGRES.set(database=f"{_BASE_POSTGRES.database}_gw{_WORKER}"))
POSTGRES_URL = _POSTGRES.render_as_string(hide_password=False)
_BASE_REDIS = urlsplit(os.environ.get("FOURDEFORM_TEST_REDIS") or "redis://127.0.0.1:6379/15")
_REDIS_DB = (int(_BASE_REDIS.path.strip("/") or 0) - _WORKER) % 16  # no path: Redis's db 0
REDIS_URL = _BASE_REDIS._replace(path=f"/{_REDIS_DB}").geturl()


def postgres_url(port: int | None = None) -> str:
    """This worker's database URL, optionally through another port (a proxy in front)."""
    url = _POSTGRES if port is None else _POSTGRES.set(host="127.0.0.1", port=port)
    return url.render_as_string(hide_password=False)


def postgres_address() -> tuple[str, int]:
    """Where this worker's PostgreSQL listens."""
    return _address(_POSTGRES)


def _address(url: URL) -> tuple[str, int]:
    return url.host or "127.0.0.1", url.port or 5432


def postgres_connect(base: bool = False, **kw) -> psycopg.Connection:
    """A psycopg connection to this worker's database (or to the one it was made from)."""
    import psycopg
    url = _BASE_POSTGRES if base else _POSTGRES
    host, port = _address(url)
    return psycopg.connect(host=host, port=port, user=url.username, password=url.password,
                           dbname=url.database, **kw)


# Ports for the servers the tests start come from a block of this worker's own, below Linux's
# ephemeral range (32768–60999, where port 0 is drawn from and outgoing connections take
# theirs): two xdist workers drawing port 0 could get the same port, one of them between
# choosing it and the server binding it.
_PORT_BLOCK = 1000
_PORTS = itertools.cycle(range(20_000 + _WORKER % 12 * _PORT_BLOCK,
                               20_000 + (_WORKER % 12 + 1) * _PORT_BLOCK))


def free_port() -> int:
    """A loopback port nothing is bound to, from this worker's block, not given out since
    the block last came round."""
    for _ in range(_PORT_BLOCK):
        port = next(_PORTS)
        with closing(socket.socket()) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
            return port
    raise RuntimeError(f"no free port in this test worker's block of {_PORT_BLOCK}")


def postgres_available() -> bool:
    """PostgreSQL answers, and this worker's database exists (made here if need be)."""
    try:
        if _POSTGRES is not _BASE_POSTGRES:
            from psycopg import sql
            with postgres_connect(base=True, autocommit=True, connect_timeout=2) as conn:
                known = conn.execute("SELECT 1 FROM pg_database WHERE datname = %s",
                                     (_POSTGRES.database,)).fetchone()
                if not known:
                    conn.execute(sql.SQL("CREATE DATABASE {}").format(
                        sql.Identifier(_POSTGRES.database)))
        with postgres_connect(connect_timeout=2):
            return True
    except Exception:
        return False


def redis_available() -> bool:
    try:
        import redis
        return bool(redis.Redis.from_url(REDIS_URL, socket_timeout=2).ping())
    except Exception:
        return False


class Service:
    """One API process and (optionally) one worker process over one database and broker."""

    def __init__(self, data_dir: Path, database_url: str = "", broker_url: str = "",
                 **settings: str) -> None:
        self.data_dir = data_dir
        self.env = dict(os.environ)
        self.env.update({
            "FOURDEFORM_DATA_DIR": str(data_dir),
            "FOURDEFORM_DATABASE_URL": database_url,
            "FOURDEFORM_BROKER_URL": broker_url,
            "FOURDEFORM_LEASE_S": "6",
            "FOURDEFORM_HEARTBEAT_S": "1",
            "FOURDEFORM_REAPER_INTERVAL_S": "1",
            "FOURDEFORM_REQUEUE_AFTER_S": "8",
            "FOURDEFORM_WORKER_THREADS": "1",
            "FOURDEFORM_CHECKPOINT_EVERY_S": "2",
            "FOURDEFORM_WORKER_NICE": "10",
            "PYTHONUNBUFFERED": "1",
        })
        self.env.update({f"FOURDEFORM_{k.upper()}": str(v) for k, v in settings.items()})
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.api: subprocess.Popen | None = None
        self.worker: subprocess.Popen | None = None

    def migrate(self, target: str = "head", direction: str = "upgrade") -> None:
        subprocess.run([sys.executable, "-m", "alembic", direction, target], cwd=ROOT,
                       env=self.env, check=True, capture_output=True, timeout=120)

    def start_api(self) -> None:
        self.api = subprocess.Popen(
            [sys.executable, "-m", "uvicorn", "app.main:create_app", "--factory",
             "--host", "127.0.0.1", "--port", str(self.port), "--log-level", "warning"],
            cwd=ROOT, env=self.env)
        deadline = time.time() + 60
        while time.time() < deadline:
            try:
                if httpx.get(self.url + "/healthz", timeout=1).status_code == 200:
                    return
            except httpx.HTTPError:
                time.sleep(0.2)
        raise RuntimeError("API did not start")

    def start(self, worker: bool = True) -> "Service":
        """Migrate, start the API and (unless told not to) one worker."""
        self.migrate()
        self.start_api()
        if worker:
            self.start_worker()
        return self

    def start_worker(self) -> None:
        self.worker = subprocess.Popen(
            [sys.executable, "-m", "celery", "-A", "worker.celery_app", "worker",
             "--loglevel", "WARNING", "--queues", "train", "--concurrency", "1",
             "--pool", "prefork"],
            cwd=ROOT, env=self.env, start_new_session=True)

    def kill_worker(self) -> None:
        """SIGKILL the whole worker: the parent and its pool child."""
        if self.worker is not None:
            os.killpg(self.worker.pid, signal.SIGKILL)
            self.worker.wait(timeout=10)
            self.worker = None

    def stop(self) -> None:
        if self.worker is not None:
            try:
                os.killpg(self.worker.pid, signal.SIGTERM)
                self.worker.wait(timeout=15)
            except Exception:
                self.kill_worker()
        if self.api is not None:
            self.api.terminate()
            self.api.wait(timeout=15)

    def client(self, **kw) -> httpx.Client:
        return httpx.Client(base_url=self.url, timeout=120, **kw)


def pool_processes(worker_pid: int) -> list[int]:
    """The worker's Celery pool processes (its children, less its reaper process)."""
    from worker.reaper import children
    return [p for p in children(worker_pid) if b"worker.reaper" not in _cmdline(p)]


def alive(pid: int) -> bool:
    """True while the process runs; a zombie is dead, only not yet waited for."""
    from worker.reaper import alive as running
    return running(pid)


def unmatchable_clouds() -> tuple[np.ndarray, np.ndarray]:
    """A sphere's 642 vertices and a box of random points: no estimate passes the checks."""
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.3).vertices
    return sphere, np.random.default_rng(0).uniform(-0.3, 0.3, (600, 3))


def _cmdline(pid: int) -> bytes:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return b""


def draft_manifest(budget_s: float) -> str:
    """A manifest for a quick draft training of a same-vertex-order pair."""
    return json.dumps({"correspondences": "same_order",
                       "options": {"preset": "draft", "budget_s": budget_s}})


def sphere_files(shift: float = 0.3, subdivisions: int = 2) -> list[tuple[str, bytes]]:
    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=0.3)
    a = m.export(file_type="ply")
    b = trimesh.Trimesh(m.vertices + [shift, 0.0, 0.0], m.faces).export(file_type="ply")
    return [("k0.ply", a), ("k1.ply", b)]


def upload(client: httpx.Client, files: list[tuple[str, bytes]], manifest: str | None = None,
           headers: dict | None = None) -> httpx.Response:
    parts = [("keyframes", (name, io.BytesIO(data), "application/octet-stream"))
             for name, data in files]
    data = {"manifest": manifest} if manifest is not None else None
    return client.post("/sequences", files=parts, data=data, headers=headers or {})


def wait_status(client: httpx.Client, sid: str, statuses: set[str], timeout: float = 180,
                seen: list | None = None) -> dict:
    deadline = time.time() + timeout
    body = {}
    while time.time() < deadline:
        body = client.get(f"/sequences/{sid}").json()
        if seen is not None:
            seen.append(body)
        if body["status"] in statuses:
            return body
        time.sleep(0.5)
    raise AssertionError(f"sequence {sid} stuck in {body.get('status')}: {body}")


def npy(body: bytes) -> np.ndarray:
    return np.load(io.BytesIO(body))


def gltf_accessor(gltf, index: int) -> np.ndarray:
    """An accessor of a pygltflib document as a numpy array (uint32 or float32)."""
    acc = gltf.accessors[index]
    view = gltf.bufferViews[acc.bufferView]
    dtype = np.uint32 if acc.componentType == 5125 else np.float32
    width = {"SCALAR": 1, "VEC3": 3}[acc.type]
    data = np.frombuffer(gltf.binary_blob(), dtype, acc.count * width,
                         view.byteOffset + (acc.byteOffset or 0))
    return data.reshape(acc.count, width) if width > 1 else data
