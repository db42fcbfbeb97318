from __future__ import annotations

import os
from pathlib import Path

import pytest

SHARED_DATA = Path(os.environ.get("FOURDEFORM_SHARED_DATA",
                                  Path(__file__).resolve().parents[1] / ".." / "shared" / "data"))


@pytest.fixture(scope="session")
def shared_data() -> Path:
    if not (SHARED_DATA / "human-5k").exists():
        pytest.skip(f"benchmark data not found at {SHARED_DATA} (set FOURDEFORM_SHARED_DATA)")
    return SHARED_DATA
