"""The Python client and the CLI's --server mode, against the live embedded service."""

from __future__ import annotations

import json
import signal
import subprocess
import sys

import numpy as np
import pytest
import trimesh

from client import Client, ProblemError
from core import artifact
from service_harness import Service, unmatchable_clouds

DRAFT = {"preset": "draft", "budget_s": 4}


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    svc = Service(tmp_path_factory.mktemp("client"), api_key="s3cret")
    svc.start()
    yield svc
    svc.stop()


@pytest.fixture(scope="module")
def sphere():
    return trimesh.creation.icosphere(subdivisions=2, radius=0.3)


def test_upload_arrays_wait_with_progress_and_fetch_every_result(service, sphere, capsys):
    with Client(service.url, api_key="s3cret") as api:
        keys = [(sphere.vertices, sphere.faces), (sphere.vertices + [0.3, 0, 0], sphere.faces)]
        seq = api.upload(keys, times=[0, 1], correspondences="same_order", options=DRAFT)
        assert seq["status"] == "queued" and seq["keyframes"][0]["faces"] == 320
        done = api.wait(seq["id"], timeout=120, poll_s=0.3, progress=True)
        assert done["status"] == "ready"
        bar = capsys.readouterr().err
        assert "100.0% ready" in bar and "[" in bar
        sid = seq["id"]
        points = api.frame(sid, 0.5, kind="points")
        assert points.shape == (162, 3)
        assert points.mean(0)[0] == pytest.approx(0.15, abs=0.06)
        mesh = api.frame(sid, 0.5, kind="mesh", resolution=32, as_mesh=True)
        assert isinstance(mesh, trimesh.Trimesh) and len(mesh.faces) > 50
        moved = api.deform(sid, sphere.vertices[:20], t=[0.0, 1.0])
        assert moved.shape == (2, 20, 3)
        np.testing.assert_allclose(moved[1] - moved[0], np.tile([0.3, 0, 0], (20, 1)), atol=0.06)
        assert api.animation(sid, fps=4).startswith(b"glTF")
        assert api.model(sid).startswith(b"4DEFORM")
        assert api.webhook_deliveries(sid) == []        # it asked for none
        assert any(s["id"] == sid for s in api.list(status="ready")["items"])
        api.delete(sid)
        with pytest.raises(ProblemError) as gone:
            api.get(sid)
        assert gone.value.status == 404 and sid in gone.value.detail


def test_problems_raise_with_the_service_s_detail_and_cancel_works(service, sphere):
    with Client(service.url, api_key="s3cret") as api:
        with pytest.raises(ProblemError) as bad:
            api.upload([sphere.vertices])                    # one keyframe is no sequence
        assert bad.value.status == 422 and "at least 2 keyframes, got 1" in bad.value.detail
        with pytest.raises(ProblemError) as no_hooks:   # this server has no webhook secret
            api.upload([sphere.vertices, sphere.vertices + 0.1], correspondences="same_order",
                       webhook={"url": "https://93.184.216.34/hook"})
        assert no_hooks.value.status == 422 and "FOURDEFORM_WEBHOOK_SECRET" in no_hooks.value.detail
        with pytest.raises(ValueError, match="expected a path, a mesh or an"):
            api.upload([np.zeros(3), np.zeros(3)])
        seq = api.upload([sphere.vertices, sphere.vertices + 0.1], correspondences="same_order",
                         options={"preset": "default", "budget_s": 600})
        api.cancel(seq["id"])
        with pytest.raises(ProblemError, match="cancelled"):
            api.wait(seq["id"], timeout=120, poll_s=0.3, progress=False)
    with Client(service.url, api_key="wrong") as api, pytest.raises(ProblemError) as denied:
        api.list()
    assert denied.value.status == 401


def _keyframe_files(sphere: trimesh.Trimesh, tmp_path) -> tuple[str, str]:
    """Two keyframe files in one vertex order: the sphere, and the sphere moved 0.3 in x."""
    sphere.export(tmp_path / "k0.ply")
    trimesh.Trimesh(sphere.vertices + [0.3, 0, 0], sphere.faces).export(tmp_path / "k1.ply")
    return str(tmp_path / "k0.ply"), str(tmp_path / "k1.ply")


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "app.cli", *args], capture_output=True,
                          text=True, timeout=300)


def test_the_command_line_trains_and_queries_through_the_service(service, sphere, tmp_path):
    k0, k1 = _keyframe_files(sphere, tmp_path)
    server = ["--server", service.url, "--api-key", "s3cret"]
    trained = _cli("train", k0, k1, "--same-order", "--preset", "draft", "--budget-s", "4",
                   "-o", str(tmp_path / "m.fdm"), "--weight", "volume=0.375", *server)
    assert trained.returncode == 0, trained.stderr
    sid = trained.stdout.strip()
    assert "pair 0→1: 162 given matches" in trained.stderr
    assert (tmp_path / "m.fdm").read_bytes().startswith(b"4DEFORM")
    assert artifact.loads((tmp_path / "m.fdm").read_bytes()).config.weights.volume == 0.375
    got = _cli("frame", sid, "--t", "0.5", "--kind", "points", "-o", str(tmp_path / "p.npy"),
               *server)
    assert got.returncode == 0, got.stderr
    assert np.load(tmp_path / "p.npy").shape == (162, 3)
    anim = _cli("animate", sid, "--fps", "4", "-o", str(tmp_path / "a.glb"), *server)
    assert anim.returncode == 0 and (tmp_path / "a.glb").read_bytes().startswith(b"glTF")
    # A series of frames through the service, as the offline model file gives them.
    for where, extra, out in ((sid, server, "remote"), (str(tmp_path / "m.fdm"), (), "local")):
        got = _cli("frames", where, "--fps", "2", "--kind", "points", "-o",
                   str(tmp_path / out / "f_{i}.npy"), *extra)
        assert got.returncode == 0, got.stderr
    for i in range(3):  # t = 0, 0.5, 1 (the keyframes span 0..1)
        assert np.allclose(np.load(tmp_path / "remote" / f"f_{i}.npy"),
                           np.load(tmp_path / "local" / f"f_{i}.npy"), atol=1e-5)
    assert sorted(p.name for p in (tmp_path / "remote").iterdir()) == [
        "f_0.npy", "f_1.npy", "f_2.npy"]
    beyond = _cli("frames", sid, "--fps", "2", "--t1", "9", "-o",
                  str(tmp_path / "beyond" / "f_{i}.ply"), *server)
    assert beyond.returncode == 2 and "leave the span the service serves" in beyond.stderr
    assert not (tmp_path / "beyond").exists()
    # Scored here on the model the service trained, as the offline model file scores.
    scored = [_cli("score", where, k1, "--times", "1", "--same-order", "--samples", "500",
                   "--json", *extra) for where, extra in ((sid, server),
                                                          (str(tmp_path / "m.fdm"), ()))]
    assert scored[0].returncode == 0, scored[0].stderr
    assert json.loads(scored[0].stdout) == json.loads(scored[1].stdout)
    # Every correspondence choice of the API is there: "none" for bare clouds, too.
    for i, pts in enumerate(unmatchable_clouds()):
        np.save(tmp_path / f"c{i}.npy", pts)
    none = _cli("train", str(tmp_path / "c0.npy"), str(tmp_path / "c1.npy"), "--no-corr",
                "--preset", "draft", "--budget-s", "2", "-o", str(tmp_path / "n.fdm"),
                "--no-coverage", *server)
    assert none.returncode == 0 and "pair 0→1: 0 none matches" in none.stderr, none.stderr
    assert artifact.loads((tmp_path / "n.fdm").read_bytes()).config.coverage_checks == ()
    missing = _cli("frame", "no-such-sequence", "--t", "0.5", "-o", str(tmp_path / "x.ply"),
                   *server)
    assert missing.returncode == 2 and "error: no sequence no-such-sequence (404" in missing.stderr


def test_a_ctrl_c_while_the_command_line_waits_leaves_the_job_training(service, sphere,
                                                                       tmp_path):
    k0, k1 = _keyframe_files(sphere, tmp_path)
    train = subprocess.Popen(
        [sys.executable, "-m", "app.cli", "train", k0, k1, "--same-order", "--budget-s", "600",
         "-o", str(tmp_path / "m.fdm"), "--server", service.url, "--api-key", "s3cret"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        queued = train.stderr.readline()  # "sequence <id> queued on <url>": now it waits
        train.send_signal(signal.SIGINT)
        _, rest = train.communicate(timeout=60)
    finally:
        train.kill()
    assert train.returncode == 130, queued + rest
    sid = queued.split()[1]
    assert f"sequence {sid} goes on training on {service.url}" in rest
    assert "Traceback" not in rest and not (tmp_path / "m.fdm").exists()
    with Client(service.url, api_key="s3cret") as api:
        assert api.get(sid)["status"] in ("queued", "training")
        api.cancel(sid)
