"""Job turnaround: how long a small job takes from upload to ready, beyond its own training.

    python -m bench.turnaround [--jobs 6] [--budget-s 2] [--pause-s 5]

Starts ``fourdeform serve`` (embedded) and uploads draft jobs of a 6,146-vertex bar one after
another, each once the one before is ready: first each after a pause (the worker idle, its
next pool process set up meanwhile), then each at once (the pool process forked to replace
the last one still setting up). From the job's own timestamps (created, started when the
worker claimed it, finished) it prints, per batch, the medians of the wait before training
(upload to claim), of the whole turnaround (upload to ready) and of the attempt's own wall
time (``train_seconds``: set-up and training), and the turnaround as a ratio to that
attempt's wall time, measured on the same job.
"""

from __future__ import annotations

import argparse
import time
from datetime import datetime

import httpx
import numpy as np

from bench.service import serve, upload_bar, wait_for


def _seconds(a: str, b: str) -> float:
    return (datetime.fromisoformat(b) - datetime.fromisoformat(a)).total_seconds()


def run_jobs(c: httpx.Client, n: int, budget_s: float, pause_s: float) -> list[dict]:
    """``n`` jobs one after another, each ``pause_s`` after the one before was ready."""
    out = []
    for _ in range(n):
        time.sleep(pause_s)
        sid = upload_bar(c, 0.3, budget_s)
        body = wait_for(c, sid, {"ready", "failed"}, 300, poll_s=0.1)
        if body["status"] != "ready":
            raise SystemExit(f"job {sid} ended {body['status']}: {body['error']}")
        out.append({"wait": _seconds(body["created_at"], body["started_at"]),
                    "turnaround": _seconds(body["created_at"], body["finished_at"]),
                    "attempt": body["train_seconds"]})
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--jobs", type=int, default=6, help="jobs per batch")
    ap.add_argument("--budget-s", type=float, default=2.0, help="each job's training budget")
    ap.add_argument("--pause-s", type=float, default=5.0,
                    help="idle time before each job of the first batch")
    args = ap.parse_args(argv)
    with serve() as url, httpx.Client(base_url=url, timeout=60) as c:
        wait_for_worker(c)
        batches = {f"after {args.pause_s:g} s idle": run_jobs(c, args.jobs, args.budget_s,
                                                               args.pause_s),
                   "back to back": run_jobs(c, args.jobs, args.budget_s, 0.0)}
    print(f"embedded service, draft jobs of a 6,146-vertex bar, budget {args.budget_s:g} s, "
          f"{args.jobs} per batch, medians\n")
    print("| jobs | upload → claimed (s) | upload → ready (s) | attempt (s) "
          "| upload → ready × attempt |")
    print("|---|---|---|---|---|")
    for name, jobs in batches.items():
        med = {k: float(np.median([j[k] for j in jobs])) for k in jobs[0]}
        ratio = float(np.median([j["turnaround"] / j["attempt"] for j in jobs]))
        print(f"| {name} | {med['wait']:.2f} | {med['turnaround']:.2f} | {med['attempt']:.2f} "
              f"| {ratio:.2f} |")


def wait_for_worker(c: httpx.Client, timeout: float = 120.0) -> None:
    """Until ``/readyz`` says a worker takes jobs (its first pool process set up)."""
    deadline = time.time() + timeout
    while c.get("/readyz").status_code != 200:
        if time.time() > deadline:
            raise SystemExit("no worker became ready")
        time.sleep(0.3)


if __name__ == "__main__":
    main()
