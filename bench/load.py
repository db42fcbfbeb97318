"""Service load run: frame requests against the embedded service while a job trains.

    python -m bench.load [--requests 200] [--concurrency 4] [--max-s 120] [--pin-cores]
                         [--worker-nice N]

Starts ``fourdeform serve`` on a free loopback port with a fresh data directory, trains one
small sequence to ``ready``, starts a second, longer job, and while that one trains sends
bounded batches of requests (count and wall time both capped): cached frames (the same t
again and again, after one untimed request that fills the cache: ``points`` and a 64³
``mesh``) and uncached ones (a new t each time:
``points``, ``advected`` and 64³ ``mesh``).
Prints requests per second and p50/p99 latency, each as a ratio to the p50 of ``/healthz``
measured in the same run, and how far the training job advanced meanwhile. Traffic goes to
127.0.0.1 only. ``--pin-cores`` starts the service with ``FOURDEFORM_WORKER_CPUS=1``: the
worker (with the pool processes it forks) on core 1, the API on the others, so that what a
frame costs can be told from what the training job sharing the cores costs it.
"""

from __future__ import annotations

import argparse
import os
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import httpx
import numpy as np

from bench.service import serve, upload_bar, wait_for


def _step(c: httpx.Client, sid: str) -> int | None:
    return c.get(f"/sequences/{sid}").json()["progress"].get("step")


def _burst(url: str, paths: list[str], concurrency: int, max_s: float) -> dict:
    """Send every path (stopping at max_s); latency per request, failures counted."""
    deadline = time.perf_counter() + max_s
    lat: list[float] = []
    failed = 0

    local = threading.local()

    def one(path: str) -> tuple[float, bool]:
        if time.perf_counter() > deadline:
            return float("nan"), False
        if not hasattr(local, "client"):  # one keep-alive connection per client thread
            local.client = httpx.Client(base_url=url, timeout=60)
        t0 = time.perf_counter()
        ok = local.client.get(path).status_code == 200
        return time.perf_counter() - t0, ok

    t0 = time.perf_counter()
    with ThreadPoolExecutor(concurrency) as pool:
        for dt, ok in pool.map(one, paths):
            if ok and np.isfinite(dt):
                lat.append(dt)
            else:
                failed += 1
    wall = time.perf_counter() - t0
    arr = np.array(lat) if lat else np.array([np.nan])
    return {"n": len(lat), "failed": failed, "rps": len(lat) / wall,
            "p50": float(np.percentile(arr, 50)), "p99": float(np.percentile(arr, 99))}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--requests", type=int, default=400, help="requests per batch (≤)")
    ap.add_argument("--concurrency", type=int, default=4)
    ap.add_argument("--max-s", type=float, default=120.0, help="wall-time cap per batch")
    ap.add_argument("--train-s", type=float, default=90.0, help="budget of the job under load")
    ap.add_argument("--pin-cores", action="store_true",
                    help="worker on core 1, API on the others (FOURDEFORM_WORKER_CPUS=1)")
    ap.add_argument("--worker-nice", type=int, default=None, choices=range(20), metavar="0..19",
                    help="FOURDEFORM_WORKER_NICE for the service (0: training at the API's "
                         "priority; default: the setting's default)")
    args = ap.parse_args(argv)

    env: dict[str, str] = {}
    if args.pin_cores:
        if len(os.sched_getaffinity(0)) < 2:
            raise SystemExit("--pin-cores needs at least two cores")
        env["FOURDEFORM_WORKER_CPUS"] = "1"
    if args.worker_nice is not None:
        env["FOURDEFORM_WORKER_NICE"] = str(args.worker_nice)
    with serve(env) as url:
        with httpx.Client(base_url=url, timeout=60) as c:
            ready = upload_bar(c, 0.3, 8.0)
            wait_for(c, ready, {"ready"}, 300)
            busy = upload_bar(c, 0.5, args.train_s)
            wait_for(c, busy, {"training"}, 120)
            deadline = time.time() + 120
            while (step_before := _step(c, busy)) is None:
                if time.time() > deadline:
                    raise SystemExit("the training job made no progress")
                time.sleep(0.5)
            t_before = time.perf_counter()

        n = args.requests
        frame = f"/sequences/{ready}/frame"
        batches = {
            "GET /healthz (baseline)": ["/healthz"] * n,
            "cached frame (points, same t)": [f"{frame}?t=0.5&kind=points&format=npy"] * n,
            "uncached frame (points, new t)": [f"{frame}?t={0.001 * i:.3f}&kind=points&format=npy"
                                               for i in range(1, n + 1)],
            "uncached frame (advected, new t)": [f"{frame}?t={0.3 + 0.001 * i:.3f}"
                                                 f"&kind=advected&format=ply"
                                                 for i in range(1, n + 1)],
            "cached frame (mesh 64³, same t)": [f"{frame}?t=0.25&kind=mesh&resolution=64"
                                                f"&format=ply"] * n,
            "uncached frame (mesh 64³, new t)": [f"{frame}?t={0.5 + 0.001 * i:.3f}&kind=mesh"
                                                 f"&resolution=64&format=ply"
                                                 for i in range(1, max(n // 10, 5) + 1)],
        }
        results = {}
        for name, paths in batches.items():
            if name.startswith("cached"):
                # One untimed request first: a cached batch measures hits, not its first miss
                # (with 4 clients, 4 concurrent misses would be the batch's p99 by themselves).
                with httpx.Client(base_url=url, timeout=120) as c:
                    c.get(paths[0]).raise_for_status()
            results[name] = _burst(url, paths, args.concurrency, args.max_s)
        load_s = time.perf_counter() - t_before
        with httpx.Client(base_url=url, timeout=60) as c:
            status_then = c.get(f"/sequences/{busy}").json()["status"]
            time.sleep(6)  # progress is written every heartbeat (5 s by default)
            after = c.get(f"/sequences/{busy}").json()

    base = results["GET /healthz (baseline)"]["p50"]
    print(f"embedded service on loopback, frames of a 6,146-vertex mesh, "
          f"{args.concurrency} concurrent clients, "
          f"{'worker on core 1 and API on the others, ' if args.pin_cores else ''}"
          f"training at niceness {env.get('FOURDEFORM_WORKER_NICE', 'of the setting')}, "
          f"while sequence {busy[:8]} trained (status {status_then} as the load ended, "
          f"{after['status']} 6 s later, "
          f"steps {step_before} → {after['progress'].get('step')} from before the "
          f"{load_s:.0f} s of load to 6 s after it)\n")
    print("| requests | done | failed | req/s | p50 (ms) | p99 (ms) | p50 × healthz p50 |")
    print("|---|---|---|---|---|---|---|")
    for name, r in results.items():
        print(f"| {name} | {r['n']} | {r['failed']} | {r['rps']:.1f} | {1e3 * r['p50']:.1f} "
              f"| {1e3 * r['p99']:.1f} | {r['p50'] / base:.1f} |")


if __name__ == "__main__":
    main()
