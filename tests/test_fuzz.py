"""Schemathesis against the live service's OpenAPI document: no 5xx, responses as documented."""

from __future__ import annotations

import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from service_harness import Service

pytestmark = [pytest.mark.slow, pytest.mark.needs("schemathesis")]


def test_a_thousand_generated_requests_get_documented_answers_and_no_server_error(tmp_path):
    st = Path(sys.executable).parent / "st"
    svc = Service(tmp_path)
    svc.start()  # /readyz answers 503 (documented) until a worker is alive
    time.sleep(8)
    try:
        run = subprocess.run(
            [str(st), "run", svc.url + "/openapi.json", "--max-examples", "100", "--seed", "1",
             "--checks", "not_a_server_error,status_code_conformance,"
                         "content_type_conformance,response_schema_conformance",
             "--no-color"],
            capture_output=True, text=True, timeout=900, cwd=tmp_path)  # its cache stays there
    finally:
        svc.stop()
    summary = re.search(r"(\d+) generated, (\d+) passed", run.stdout)
    assert run.returncode == 0 and summary, run.stdout[-6000:]
    generated, passed = map(int, summary.groups())
    print(f"schemathesis: {generated} cases generated, {passed} passed")
    assert generated >= 1000 and passed == generated
