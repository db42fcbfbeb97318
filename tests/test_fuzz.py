"""Schemathesis against the live service's OpenAPI document: no 5xx, responses as documented.

Two runs: every operation but delete and cancel on one ready sequence, then every operation
with generated ids (mostly 404s and 422s). The first reaches frames, deform and the model
download with real answers (its HAR report proves they were). ``FOURDEFORM_FUZZ_EXAMPLES``
bounds the examples per operation (CI runs fewer).
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from service_harness import Service, draft_manifest, sphere_files, upload, wait_status

pytestmark = [pytest.mark.slow, pytest.mark.needs("schemathesis")]
EXAMPLES = int(os.environ.get("FOURDEFORM_FUZZ_EXAMPLES", "100"))
CHECKS = ("not_a_server_error,status_code_conformance,content_type_conformance,"
          "response_schema_conformance")


def _fuzz(svc: Service, workdir: Path, *extra: str, config: str = "") -> tuple[int, int, str]:
    workdir.mkdir(parents=True, exist_ok=True)
    st = Path(sys.executable).parent / "st"
    cmd = [str(st)]
    if config:
        (workdir / "schemathesis.toml").write_text(config)
        cmd += ["--config-file", str(workdir / "schemathesis.toml")]
    cmd += ["run", svc.url + "/openapi.json", "--max-examples", str(EXAMPLES), "--seed", "1",
            "--checks", CHECKS, "--no-color", "--report", "har",
            "--report-har-path", str(workdir / "run.har"), *extra]
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=1200, cwd=workdir)
    summary = re.search(r"(\d+) generated, (\d+) passed", run.stdout)
    assert run.returncode == 0 and summary, run.stdout[-6000:]
    generated, passed = map(int, summary.groups())
    return generated, passed, (workdir / "run.har").read_text()


def _answered(har: str, path_part: str, status: int) -> int:
    entries = json.loads(har)["log"]["entries"]
    return sum(path_part in e["request"]["url"] and e["response"]["status"] == status
               for e in entries)


def test_generated_requests_get_documented_answers_and_no_server_error(tmp_path):
    # Meshes at most 64³ and short animations, so that generated requests keep the run short.
    svc = Service(tmp_path / "data", max_resolution=64, max_animation_meshes=4,
                  max_animation_frames=24)
    svc.start()
    try:
        with svc.client() as c:
            sid = upload(c, sphere_files(), draft_manifest(3)).json()["id"]
            assert wait_status(c, sid, {"ready", "failed"})["status"] == "ready"
        # The ready sequence first: the free run follows links and may delete it.
        on_ready = _fuzz(svc, tmp_path / "ready", "--exclude-method", "DELETE",
                         "--exclude-path-regex", "cancel",
                         config=f'[parameters]\n"path.sequence_id" = "{sid}"\n')
        anywhere = _fuzz(svc, tmp_path / "any")
    finally:
        svc.stop()
    for generated, passed, _ in (anywhere, on_ready):
        assert passed == generated
    total = anywhere[0] + on_ready[0]
    frames = _answered(on_ready[2], f"/sequences/{sid}/frame", 200)
    models = _answered(on_ready[2], f"/sequences/{sid}/model", 200)
    print(f"schemathesis: {total} cases generated, all passed; {frames} frames and {models} "
          f"model downloads answered 200 on the ready sequence")
    assert total >= 10 * EXAMPLES
    assert frames > 0 and models > 0, "the fuzzer never reached a ready sequence's answers"
