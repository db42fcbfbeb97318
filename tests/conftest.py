"""What the tests need from the machine, and why a missing piece fails CI instead of skipping.

A test that needs PostgreSQL, Redis, Chromium, Blender or the benchmark data declares it with
``@pytest.mark.needs("postgres", ...)`` (or calls ``needs(...)``). On a user's machine a missing
piece skips the test with the reason; under ``CI=true`` it fails the run, since there every one
of them must be present and a skip would only hide a broken set-up.
"""

from __future__ import annotations

import os
import shutil
import sys
from functools import lru_cache
from pathlib import Path

import pytest

from service_harness import postgres_available, redis_available

SHARED_DATA = Path(os.environ.get("FOURDEFORM_SHARED_DATA",
                                  Path(__file__).resolve().parents[1] / ".." / "shared" / "data"))
IN_CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")

REQUIREMENTS = {
    "postgres": ("PostgreSQL on 127.0.0.1:5432 (database test; test_gwN made per extra worker)",
                 postgres_available),
    "redis": ("Redis on 127.0.0.1:6379", redis_available),
    "redis-server": ("the redis-server program", lambda: shutil.which("redis-server") is not None),
    "chromium": ("Debian's chromium (scripts/ensure-debian.sh chromium chromium installs it)",
                 lambda: chromium() is not None),
    "blender": ("Blender with numpy (scripts/ensure-debian.sh blender blender python3-numpy)",
                lambda: shutil.which("blender") is not None),
    "shared-data": (f"the benchmark data at {SHARED_DATA} (set FOURDEFORM_SHARED_DATA)",
                    lambda: (SHARED_DATA / "human-5k").exists()),
    "schemathesis": ("schemathesis (pip install -e '.[dev]')",
                     lambda: (Path(sys.executable).parent / "st").exists()),
}


def chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


@lru_cache
def _available(what: str) -> bool:
    return bool(REQUIREMENTS[what][1]())


def needs(*what: str) -> None:
    """Skip (fail under CI=true) unless every named requirement is present."""
    missing = [REQUIREMENTS[w][0] for w in what if not _available(w)]
    if not missing:
        return
    if IN_CI:
        pytest.fail(f"CI must have {', '.join(missing)}; a skip here would hide it",
                    pytrace=False)
    pytest.skip(f"needs {', '.join(missing)}")


def pytest_configure(config) -> None:
    config.addinivalue_line("markers", "needs(*what): requirements; see tests/conftest.py")


def pytest_runtest_setup(item) -> None:
    for mark in item.iter_markers("needs"):
        needs(*mark.args)


@pytest.fixture(scope="session")
def shared_data() -> Path:
    needs("shared-data")
    return SHARED_DATA
