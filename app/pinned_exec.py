"""``python -m app.pinned_exec CPUS -- COMMAND...``: run COMMAND on those CPUs only.

The affinity is set in this process and then it execs COMMAND, so COMMAND's first
instruction already runs pinned and every thread and child it makes inherits the set. Setting
it from the parent after the start left a window in which the new worker (and anything that
read its affinity) still had the parent's CPUs; ``preexec_fn`` would close that window but is
unsafe in a parent that runs threads, as ``serve`` does when it restarts a worker.
"""

from __future__ import annotations

import os
import sys


def main(argv: list[str]) -> None:
    if len(argv) < 3 or argv[1] != "--":
        raise SystemExit("usage: python -m app.pinned_exec CPU[,CPU...] -- COMMAND...")
    os.sched_setaffinity(0, {int(c) for c in argv[0].split(",")})
    os.execvp(argv[2], argv[2:])


if __name__ == "__main__":
    main(sys.argv[1:])
