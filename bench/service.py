"""The embedded service for the benchmarks that talk to it over HTTP (``load``, ``turnaround``).

``serve`` starts ``fourdeform serve`` on a free loopback port with a fresh data directory,
waits until it answers, and stops it (API, worker, pool and reaper) on the way out.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator

import httpx
import trimesh


def free_port() -> int:
    with contextlib.closing(socket.socket()) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def serve(env: dict[str, str] | None = None, start_timeout_s: float = 90.0) -> Iterator[str]:
    """The service's base URL while it runs; ``env``: extra environment (``FOURDEFORM_*``)."""
    port = free_port()
    data = tempfile.mkdtemp(prefix="fourdeform-bench-")
    full_env = dict(os.environ, FOURDEFORM_DATA_DIR=data, **(env or {}))
    log = open(os.path.join(data, "service.log"), "w")  # noqa: SIM115 (lives as the server)
    server = subprocess.Popen([sys.executable, "-m", "app.cli", "serve", "--port", str(port),
                               "--data-dir", data], env=full_env, start_new_session=True,
                              stdout=log, stderr=subprocess.STDOUT)
    url = f"http://127.0.0.1:{port}"
    try:
        with httpx.Client(base_url=url, timeout=60) as c:
            deadline = time.time() + start_timeout_s
            while True:
                try:
                    if c.get("/healthz").status_code == 200:
                        break
                except httpx.HTTPError:
                    pass
                if time.time() > deadline:
                    raise SystemExit("the service did not start")
                time.sleep(0.3)
        yield url
    finally:
        # Not SIGKILL after a short grace, to save waiting for a job still training: serve
        # killed while it stopped its worker left that worker hung for good (seen once).
        os.killpg(server.pid, signal.SIGTERM)
        server.wait(timeout=30)
        log.close()


def bar_files(bend: float) -> list[tuple[str, bytes]]:
    """Two keyframes of a bar, 6,146 vertices each (frames of a realistic size), the second
    bent by ``bend``; they share their vertex order."""
    bar = trimesh.creation.box(extents=(1.0, 0.2, 0.2))
    for _ in range(5):
        bar = bar.subdivide()
    v = bar.vertices.copy()
    bent = v.copy()
    bent[:, 1] += bend * v[:, 0] ** 2
    return [("k0.ply", bar.export(file_type="ply")),
            ("k1.ply", trimesh.Trimesh(bent, bar.faces).export(file_type="ply"))]


def upload_bar(c: httpx.Client, bend: float, budget_s: float) -> str:
    """A draft job on ``bar_files`` with the given budget; its id."""
    manifest = json.dumps({"correspondences": "same_order",
                           "options": {"preset": "draft", "budget_s": budget_s}})
    files = [("keyframes", (n, io.BytesIO(b), "application/octet-stream"))
             for n, b in bar_files(bend)]
    r = c.post("/sequences", files=files, data={"manifest": manifest})
    r.raise_for_status()
    return r.json()["id"]


def wait_for(c: httpx.Client, sid: str, statuses: set[str], timeout: float,
             poll_s: float = 0.5) -> dict:
    deadline = time.time() + timeout
    while time.time() < deadline:
        body = c.get(f"/sequences/{sid}").json()
        if body["status"] in statuses:
            return body
        time.sleep(poll_s)
    raise SystemExit(f"sequence {sid} did not reach {statuses} in {timeout} s")
