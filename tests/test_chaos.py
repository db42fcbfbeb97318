"""Chaos: kill the worker again and again while jobs train; no job may be lost.

Slow (minutes): run with ``pytest -m slow tests/test_chaos.py -s`` to see the figures.
"""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import pytest

from conftest import needs
from service_harness import (POSTGRES_URL, REDIS_URL, Service, draft_manifest, pool_processes,
                             sphere_files, upload, wait_status)

pytestmark = pytest.mark.slow
MANIFEST = draft_manifest(10)
KILLS = int(os.environ.get("FOURDEFORM_CHAOS_KILLS", "10"))


def _service(tmp_path: Path, backend: str, **settings) -> Service:
    if backend == "redis":
        needs("postgres", "redis")
        from test_service import _reset_postgres, _reset_redis
        _reset_postgres()
        _reset_redis()
        return Service(tmp_path, POSTGRES_URL, REDIS_URL, **settings)
    return Service(tmp_path, **settings)


@pytest.mark.parametrize("backend", ["embedded", "redis"])
def test_repeated_kills_lose_no_job(tmp_path, backend):
    svc = _service(tmp_path, backend, max_attempts=20)
    svc.start()
    kills = {"pool child": 0, "whole worker": 0}
    try:
        with svc.client() as c:
            ids = [upload(c, sphere_files(0.1 * (i + 1)), MANIFEST).json()["id"]
                   for i in range(3)]
            deadline = time.time() + 600
            last_kill = time.time()
            while sum(kills.values()) < 6 and time.time() < deadline:
                states = [c.get(f"/sequences/{i}").json() for i in ids]
                training = [s for s in states if s["status"] == "training"
                            and s["progress"].get("elapsed_s", 0) > 3]
                if training and time.time() - last_kill > 4:
                    if sum(kills.values()) % 2 == 0 and pool_processes(svc.worker.pid):
                        for child in pool_processes(svc.worker.pid):
                            os.kill(child, signal.SIGKILL)
                        kills["pool child"] += 1
                    else:
                        svc.kill_worker()
                        svc.start_worker()
                        kills["whole worker"] += 1
                    last_kill = time.time()
                if all(s["status"] == "ready" for s in states):
                    break
                time.sleep(0.5)
            finals = [wait_status(c, i, {"ready", "failed", "cancelled"}, timeout=600)
                      for i in ids]
    finally:
        svc.stop()
    finished = sum(f["status"] == "ready" for f in finals)
    attempts = [f["attempts"] for f in finals]
    print(f"\n[{backend}] kills: {kills}; jobs finished {finished}/{len(ids)}; "
          f"attempts {attempts}")
    assert sum(kills.values()) >= 5
    assert finished == len(ids), finals


def test_killing_the_pool_process_again_and_again_stalls_no_job(tmp_path):
    # The deadlock this guards against: a pool process forked while another thread of the
    # worker held an import lock waited for it for ever, and every job queued behind it.
    svc = _service(tmp_path, "redis", max_attempts=30)
    svc.start()
    import redis
    broker = redis.Redis.from_url(REDIS_URL)
    kills, waits, deepest, killed = 0, [], 0, set()
    try:
        with svc.client() as c:
            ids = [upload(c, sphere_files(0.1 * (i + 1)), MANIFEST).json()["id"]
                   for i in range(3)]
            deadline = time.time() + 600
            killed_at = time.time()
            while kills < KILLS and time.time() < deadline:
                deepest = max(deepest, broker.llen("train"))
                states = [c.get(f"/sequences/{i}").json() for i in ids]
                # A job that a pool process is training now: this attempt, not an old one
                # whose row still says "training" until its lease lapses.
                running = [(s["id"], s["attempts"]) for s in states
                           if s["status"] == "training" and s["progress"].get("elapsed_s", 0) > 1
                           and s["progress"].get("attempt") == s["attempts"]
                           and (s["id"], s["attempts"]) not in killed]
                if running:
                    waits.append(time.time() - killed_at)  # kill to the next job training
                    for child in pool_processes(svc.worker.pid):
                        os.kill(child, signal.SIGKILL)
                    killed.add(running[0])
                    kills += 1
                    killed_at = time.time()
                elif time.time() - killed_at > 60:
                    raise AssertionError(f"no job trained for 60 s after kill {kills}: {states}")
                if all(s["status"] == "ready" for s in states):
                    break
                time.sleep(0.2)
            finals = [wait_status(c, i, {"ready", "failed", "cancelled"}, timeout=600)
                      for i in ids]
    finally:
        svc.stop()
    print(f"\n[redis] pool process killed {kills} times; kill to next training "
          f"{max(waits[1:], default=0):.1f} s at most; deepest queue {deepest}; "
          f"attempts {[f['attempts'] for f in finals]}")
    assert kills >= min(KILLS, 8)
    assert sum(f["attempts"] for f in finals) >= len(ids) + kills  # every kill cost an attempt
    assert all(f["status"] == "ready" for f in finals), finals
    assert deepest <= len(ids), f"{deepest} messages queued for {len(ids)} jobs"


def test_poison_job_stops_after_max_attempts(tmp_path):
    svc = _service(tmp_path, "embedded", max_attempts=2)
    svc.start()
    try:
        with svc.client() as c:
            sid = upload(c, sphere_files(), json.dumps(
                {"correspondences": "same_order", "options": {"budget_s": 120}})).json()["id"]
            deadline = time.time() + 300
            while time.time() < deadline:
                body = c.get(f"/sequences/{sid}").json()
                if body["status"] == "failed":
                    break
                if body["status"] == "training":
                    svc.kill_worker()  # every attempt dies: a poison job
                    svc.start_worker()
                    time.sleep(2)
                time.sleep(0.5)
    finally:
        svc.stop()
    assert body["status"] == "failed" and body["attempts"] == 2
    assert "gave up after 2 attempts" in body["error"]
