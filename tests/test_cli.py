"""The offline command line, as a user runs it: real files in, real files out."""

import json
import os
import signal
import stat
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
import trimesh

from core import artifact
from core.cli import series_progress, write_output
from core.config import LossWeights
from core.io import read_keyframe_file
from service_harness import unmatchable_clouds


def _run(*args, check=True):
    proc = subprocess.run([sys.executable, "-m", "core.cli", *args], capture_output=True,
                          text=True, timeout=300)
    if check:
        assert proc.returncode == 0, proc.stderr
    return proc


def test_train_then_frames_of_every_kind(tmp_path):
    m = trimesh.creation.icosphere(subdivisions=2, radius=0.3)
    m.export(tmp_path / "k0.ply")
    trimesh.Trimesh(m.vertices + [0.3, 0, 0], m.faces).export(tmp_path / "k1.obj")
    pairs = np.stack([np.arange(len(m.vertices))] * 2, 1)
    np.save(tmp_path / "corr.npy", pairs)
    model = tmp_path / "model.fdm"
    trained = _run("train", str(tmp_path / "k0.ply"), str(tmp_path / "k1.obj"), "-o",
                   str(model), "--corr", str(tmp_path / "corr.npy"), "--corr-fraction", "0.5",
                   "--steps", "80", "--budget-s", "60", "--times", "0", "10",
                   "--weight", "distortion=0.5", "--weight", "stretching=0.125")
    weights = artifact.loads(model.read_bytes()).config.weights
    assert (weights.distortion, weights.stretching) == (0.5, 0.125)
    assert weights.volume == LossWeights().volume      # the others keep their defaults
    assert f"pair 0→1: {len(m.vertices) // 2} given matches" in trained.stderr
    assert model.stat().st_size > 1000
    _run("frame", str(model), "--t", "5", "--kind", "points", "-o", str(tmp_path / "p.ply"))
    _run("frame", str(model), "--t", "5", "--kind", "advected", "-o", str(tmp_path / "a.obj"))
    plain = _run("frame", str(model), "--t", "5", "--resolution", "32", "-o",
                 str(tmp_path / "m.glb"))
    assert "kind: advected" in plain.stderr          # mesh keyframes trained with matches
    anim = _run("animate", str(model), "--fps", "0.5", "-o", str(tmp_path / "walk.glb"))
    assert "6 frames (advected) from t=0 to t=10" in anim.stderr
    scene = trimesh.load(tmp_path / "walk.glb")      # base pose: keyframe 0
    assert np.allclose(next(iter(scene.geometry.values())).vertices, m.vertices, atol=1e-5)
    too_many = _run("animate", str(model), "--fps", "200", "--max-frames", "100", "-o",
                    str(tmp_path / "x.glb"), check=False)
    assert too_many.returncode == 2 and "exceed the limit of 100" in too_many.stderr
    pts = read_keyframe_file(tmp_path / "p.ply")
    assert len(pts.vertices) == len(m.vertices) and pts.faces is None
    assert len(read_keyframe_file(tmp_path / "a.obj").faces) == len(m.faces)
    proc = _run("frame", str(model), "--t", "12", "--kind", "points", "-o",
                str(tmp_path / "x.npy"))
    assert "extrapolated" in proc.stderr
    np.save(tmp_path / "mine.npy", m.vertices[:10] * 1.01)
    _run("frame", str(model), "--t", "10", "--points", str(tmp_path / "mine.npy"),
         "--keyframe", "0", "-o", str(tmp_path / "mine_out.npy"))
    assert np.load(tmp_path / "mine_out.npy").shape == (10, 3)
    # A series of frames, one file each, all carried from keyframe 0: one vertex order.
    series = _run("frames", str(model), "--fps", "0.5", "--kind", "points", "-o",
                  str(tmp_path / "series" / "f_{i:02d}_{t:g}.npy"))
    assert "6 frames (points) from t=0 to t=10" in series.stderr
    names = sorted(p.name for p in (tmp_path / "series").iterdir())
    assert names == ["f_00_0.npy", "f_01_2.npy", "f_02_4.npy", "f_03_6.npy", "f_04_8.npy",
                     "f_05_10.npy"]
    first, last = (np.load(tmp_path / "series" / n) for n in (names[0], names[-1]))
    assert np.allclose(first, m.vertices, atol=1e-5) and last.shape == first.shape
    _run("frame", str(model), "--t", "2", "--kind", "points", "-o", str(tmp_path / "p2.npy"))
    assert np.allclose(np.load(tmp_path / "series" / "f_01_2.npy"), np.load(tmp_path / "p2.npy"))
    for pattern, said in (("same.ply", "names one file for several frames"),
                          ("f_{n}.ply", "its fields are {i}"), ("f_{i}.xyz", "written as")):
        bad = _run("frames", str(model), "--fps", "0.5", "-o", str(tmp_path / pattern),
                   check=False)
        assert bad.returncode == 2 and said in bad.stderr, bad.stderr
    # Scored against the truth half-way and beyond the keyframes, beside the baselines.
    for t, name in ((5, "t5.ply"), (12, "t12.ply")):
        trimesh.Trimesh(m.vertices + [0.03 * t, 0, 0], m.faces).export(tmp_path / name)
    truths = [str(tmp_path / "t5.ply"), str(tmp_path / "t12.ply")]
    table = _run("score", str(model), *truths, "--times", "5", "12", "--same-order").stdout
    assert table.splitlines()[0].startswith("| method | CD | HD | SAσ | vertex RMSE |")
    assert "| ours (advected) |" in table and "| linear interpolation |" in table
    figures = json.loads(_run("score", str(model), *truths, "--times", "5", "12", "--json",
                              "--kind", "points", "--samples", "2000").stdout)
    assert figures["kind"] == "points" and "linear interpolation" not in figures["methods"]
    assert len(figures["methods"]["ours (points)"]["per_time"]["cd"]) == 2
    odd = _run("score", str(model), truths[0], "--times", "5", "12", check=False)
    assert odd.returncode == 2 and "1 shape(s), 2 time(s)" in odd.stderr


def test_a_series_of_frames_says_how_far_it_is_and_not_after_its_last(capsys):
    written = series_progress(3, every_s=0.0)
    for i in range(3):
        written(i)
    lines = capsys.readouterr().err.splitlines()
    assert [line.split()[:4] for line in lines] == [["frame", "1", "of", "3"],
                                                    ["frame", "2", "of", "3"]]


def test_bad_input_is_a_clear_error_not_a_traceback(tmp_path):
    (tmp_path / "bad.ply").write_bytes(b"ply\ngarbage")
    (tmp_path / "ok.xyz").write_text("0 0 0\n1 0 0\n0 1 0\n0 0 1\n")
    proc = _run("train", str(tmp_path / "bad.ply"), str(tmp_path / "ok.xyz"), "-o",
                str(tmp_path / "m"), check=False)
    assert proc.returncode == 2
    assert "bad.ply" in proc.stderr and "Traceback" not in proc.stderr
    for weight, said in (("rigidity=1", "unknown regulariser(s) rigidity"),
                         ("distortion", "expected NAME=VALUE"),
                         ("volume=-1", "weight of volume must be between 0 and 10000")):
        proc = _run("train", str(tmp_path / "ok.xyz"), str(tmp_path / "ok.xyz"), "-o",
                    str(tmp_path / "m"), "--weight", weight, check=False)
        assert proc.returncode == 2 and said in proc.stderr and "Traceback" not in proc.stderr
    proc = _run("frame", str(tmp_path / "ok.xyz"), "--t", "0", "-o", str(tmp_path / "o.ply"),
                check=False)
    assert proc.returncode == 2 and "not a fourdeform model" in proc.stderr


def test_a_ctrl_c_while_training_ends_cleanly_and_writes_no_model(tmp_path):
    m = trimesh.creation.icosphere(subdivisions=2, radius=0.3)
    m.export(tmp_path / "k0.ply")
    trimesh.Trimesh(m.vertices + [0.3, 0, 0], m.faces).export(tmp_path / "k1.ply")
    model = tmp_path / "model.fdm"
    train = subprocess.Popen(
        [sys.executable, "-m", "app.cli", "train", str(tmp_path / "k0.ply"),
         str(tmp_path / "k1.ply"), "-o", str(model), "--same-order", "--budget-s", "120"],
        stderr=subprocess.PIPE, text=True)
    try:
        seen = []
        for line in train.stderr:  # the first progress line: training is under way
            seen.append(line)
            if " step " in line:
                break
        train.send_signal(signal.SIGINT)
        _, rest = train.communicate(timeout=60)
    finally:
        train.kill()
    err = "".join(seen) + rest
    assert train.returncode == 130, err
    assert "interrupted: nothing was written" in err and "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["k0.ply", "k1.ply"]  # no model


def test_an_output_is_written_whole_or_not_at_all(tmp_path, monkeypatch):
    path = tmp_path / "model.fdm"
    write_output(path, b"the earlier model")

    def fail(*_):  # the new bytes are written aside, then this step fails (a Ctrl-C, say)
        raise KeyboardInterrupt

    monkeypatch.setattr("core.cli.os.replace", fail)
    with pytest.raises(KeyboardInterrupt):
        write_output(path, b"a model that never lands")
    assert path.read_bytes() == b"the earlier model"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.fdm"]


def test_an_output_that_is_a_pipe_is_written_to_not_replaced(tmp_path):
    pipe = tmp_path / "frames"
    os.mkfifo(pipe)
    got = []
    reader = threading.Thread(target=lambda: got.append(pipe.read_bytes()))
    reader.start()
    write_output(pipe, b"a frame")
    reader.join(timeout=10)
    assert got == [b"a frame"] and stat.S_ISFIFO(pipe.stat().st_mode)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["frames"]


def _unmatchable_clouds(tmp_path) -> list[str]:
    paths = [tmp_path / "k0.npy", tmp_path / "k1.npy"]
    for path, pts in zip(paths, unmatchable_clouds()):
        np.save(path, pts)
    return [str(p) for p in paths]


def test_every_correspondence_choice_of_the_api_is_on_the_command_line(tmp_path):
    clouds = _unmatchable_clouds(tmp_path)
    model = str(tmp_path / "m.fdm")
    fast = ["--steps", "20", "--budget-s", "30"]
    told = _run("train", *clouds, "-o", model, *fast)  # estimated, untrustworthy: trained without
    assert "pair 0→1: 0 none matches (estimated matches unreliable" in told.stderr
    refused = _run("train", *clouds, "-o", model, *fast, "--unreliable-matches", "refuse",
                   check=False)
    assert refused.returncode == 2
    assert "could not estimate reliable correspondences" in refused.stderr
    chosen = _run("train", *clouds, "-o", model, *fast, "--no-corr")
    assert "pair 0→1: 0 none matches" in chosen.stderr and "unreliable" not in chosen.stderr
    checks = artifact.loads(Path(model).read_bytes()).config.coverage_checks
    assert len(checks) > 0                       # coverage matches are on by default ...
    _run("train", *clouds, "-o", model, *fast, "--no-corr", "--no-coverage")
    assert artifact.loads(Path(model).read_bytes()).config.coverage_checks == ()  # ... and off
