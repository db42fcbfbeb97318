"""The benchmark scripts run end to end on a few steps, so they cannot rot (no figures checked)."""

from __future__ import annotations

import re

import numpy as np
import pytest
import trimesh

from bench import (clouds, correspondence, figure_clouds, landing, load, quality, speed,
                   turnaround)
from core.config import TrainConfig
from core.metrics import mesh_chamfer_hausdorff


def test_speed_benchmark_runs(capsys):
    speed.main(["--train-s", "2", "--repeats", "1", "--data", "/nonexistent"])
    out = capsys.readouterr().out
    assert "training step" in out and "mesh" in out and "cold" in out
    assert re.search(r"\| deform a [\d,]+-vertex scan", out) and "(extrapolated)" in out
    assert "training curve skipped" in out


def test_speed_benchmark_draws_its_training_curve(shared_data, capsys):
    speed.curve(shared_data / "human-5k", [1.0], default_s=2.0, resolution=32)
    out = capsys.readouterr().out
    rows = {line.split("|")[1].strip(): [c.strip() for c in line.strip("|").split("|")]
            for line in out.splitlines() if re.match(r"\| \d", line)}
    assert set(rows) == {"1", "2"}            # one row per budget, the reference included
    # The 1-s run's ratios to the reference are measured numbers, finite and positive.
    import math
    ratios = [float(rows["1"][i]) for i in (4, 6)]
    assert all(math.isfinite(r) and r > 0 for r in ratios), rows["1"]
    assert "seconds to reach the default quality, advected mesh" in out


def test_load_benchmark_serves_every_frame_while_a_job_trains(capsys):
    # A budget with room to spare: with the other test worker training beside it (make test),
    # a 30-s job was once no longer training 6 s after the load (its status was not shown).
    load.main(["--requests", "20", "--concurrency", "2", "--train-s", "60", "--max-s", "60"])
    out = capsys.readouterr().out
    rows = [line for line in out.splitlines() if line.startswith("| ") and "failed" not in line]
    assert len(rows) == 6, out
    for row in rows:
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert int(cells[1]) > 0 and int(cells[2]) == 0, row  # done > 0, failed == 0
    assert re.search(r"status training as the load ended", out), out


def test_turnaround_benchmark_times_each_batch_of_jobs(capsys):
    turnaround.main(["--jobs", "1", "--budget-s", "1", "--pause-s", "1"])
    rows = [line for line in capsys.readouterr().out.splitlines()
            if line.startswith("| after") or line.startswith("| back")]
    assert len(rows) == 2
    for row in rows:
        wait, total, attempt, ratio = (float(c) for c in row.strip("|").split("|")[1:])
        assert 0 <= wait < total and 0 < attempt < total and ratio > 1, row


def test_correspondence_benchmark_runs(shared_data, capsys):
    correspondence.main(["--data", str(shared_data / "human-5k"), "--cases", "a01",
                         "--inputs", "mesh", "--points", "20", "--seed", "1", "--data-seed", "0"])
    assert "| a01 | mesh |" in capsys.readouterr().out


def test_correspondence_benchmark_loads_mixed_pairs_with_their_truth(shared_data):
    case = correspondence.load_case(shared_data / "human-5k", "a01", "mesh-scan")
    assert case.source.is_mesh and not case.target.is_mesh
    assert len(case.src_truth) == len(case.source.vertices)
    assert len(case.tgt_vertex) == len(case.target.vertices)
    assert correspondence.load_case(shared_data / "human-5k", "d", "mesh-scan") is None


def test_quality_benchmark_runs_and_draws_its_picture(shared_data, capsys, tmp_path):
    quality.main(["--data", str(shared_data / "human-5k"), "--scenarios", "pair",
                  "--budget", "2", "--resolution", "32", "--pictures", str(tmp_path)])
    assert "ours (advected)" in capsys.readouterr().out
    assert (tmp_path / "pair.png").stat().st_size > 10_000


def test_landing_benchmark_scores_the_three_outputs(shared_data, capsys):
    landing.main(["--data", str(shared_data / "human-5k"), "--scenarios", "pair",
                  "--budget", "2"])
    rows = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| pair")]
    assert [r.split("|")[2].strip() for r in rows] == [
        "flow alone", "landing, matches as anchors", "landing along the mesh (default)"]


def test_extrapolation_baselines_and_the_frames_they_are_scored_at():
    import numpy as np
    from bench.extrapolation import baselines, frames_beyond
    times = np.arange(13) / 6.0                      # keys at 0.5 and 1.5, frames every 1/6
    assert frames_beyond(times, 0.5, 1.5, 0.34) == [1, 2, 10, 11]
    x0, x1 = np.zeros((2, 3)), np.array([[1.0, 0, 0], [0, 2.0, 0]])
    after = baselines(x0, x1, 0.5, 1.5, 1.75)
    assert np.allclose(after["hold the end keyframe"], x1)
    assert np.allclose(after["constant velocity"], x1 * 1.25)
    before = baselines(x0, x1, 0.5, 1.5, 0.25)
    assert np.allclose(before["hold the end keyframe"], x0)
    assert np.allclose(before["constant velocity"], -0.25 * x1)


def test_extrapolation_benchmark_runs(shared_data, capsys):
    from bench import extrapolation
    extrapolation.main(["--data", str(shared_data / "human-5k"), "--budget", "2",
                        "--resolution", "24"])
    out = capsys.readouterr().out
    rows = [line for line in out.splitlines() if re.match(r"\| \d", line)]
    assert len(rows) == 8                            # 2 frames after key 1 × 4 methods
    assert sum("1.00×" in row for row in rows) >= 2  # hold is its own reference


def test_quality_benchmark_measures_training_without_matches(shared_data, capsys):
    quality.main(["--data", str(shared_data / "human-5k"), "--scenarios", "pair",
                  "--budget", "2", "--resolution", "24", "--correspondences", "none"])
    out = capsys.readouterr().out
    assert "| pair (no corr.) | ours (implicit) |" in out
    assert "ours (advected)" not in out       # the service serves no carried points there
    row = next(line for line in out.splitlines()
               if line.startswith("| pair (no corr.) |") and "steps" not in line
               and line.count("|") == 10)
    assert float(row.split("|")[4]) > 0       # the source carried by V alone: a distance
    # At how many of the 5 in-betweens the implicit mesh is in pieces (away from the body)
    assert re.fullmatch(r"\d of 5 \(\d\)", row.split("|")[-2].strip())


def test_cloud_benchmark_scores_both_meshes_and_the_carried_cloud(shared_data, capsys):
    clouds.main(["--data", str(shared_data / "human-13k"), "--budget", "3",
                 "--resolution", "32"])
    out = capsys.readouterr().out
    row = next(line for line in out.splitlines() if line.startswith("| 0→1 |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[1] == "pc"
    assert float(cells[5]) > 0 and float(cells[7]) > 0   # implicit and linear CD, measured
    assert cells[3].startswith(("estimated", "none"))
    if cells[3].startswith("estimated"):                  # a matched pair is advected too
        assert float(cells[6]) > 0 and all(float(x) > 0 for x in cells[12].split(" / "))
        assert 0.0 <= float(cells[18].rstrip("%")) <= 100.0    # the flow's torn share


def test_the_seen_part_chamfer_counts_only_what_a_scan_saw():
    sphere = trimesh.creation.icosphere(subdivisions=3)
    v, f = np.asarray(sphere.vertices), np.asarray(sphere.faces)
    upper = np.nonzero(v[f].mean(1)[:, 2] > 0)[0]   # the triangles a camera above saw
    whole = clouds.seen_chamfer(v, f, v, f, upper)
    half = clouds.seen_chamfer(v, f[upper], v, f, upper)
    # A mesh of the seen half alone is as close as the whole sphere there; the plain CD is not.
    assert half < 2 * whole and mesh_chamfer_hausdorff(v, f[upper], v, f)[0] > 10 * half
    # A bulge where nothing was seen costs nothing; the same bulge where it was does.
    below, above = v.copy(), v.copy()
    below[v[:, 2] < -0.5] *= 1.3
    above[v[:, 2] > 0.5] *= 1.3
    assert clouds.seen_chamfer(below, f, v, f, upper) < 2 * whole
    assert clouds.seen_chamfer(above, f, v, f, upper) > 10 * whole


def test_a_template_s_vertices_are_scored_as_points_on_its_own_mesh():
    from bench.quality import points_on_mesh
    mesh = trimesh.creation.icosphere(subdivisions=2)
    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    moved = v * [1.0, 2.0, 0.5]
    gt = clouds._vertices_on_faces(f, len(v))
    np.testing.assert_allclose(points_on_mesh(moved, f, gt), moved)


def test_figure_clouds_know_where_every_point_goes_and_the_benchmark_runs(capsys):
    from core.correspondence import figures
    rng = np.random.default_rng(4)
    fig, a, b = figures.random_figure(rng), figures.random_pose(rng), figures.random_pose(rng)
    for w, pose in ((0.0, a), (1.0, b)):
        got = figure_clouds.slerp_pose(a, b, w)
        assert all(np.allclose(got[j], pose[j], atol=1e-9) for j in pose)
    # At the pose a cloud was drawn in, its points' true positions are the points themselves,
    # to the spacing of the dense sample they are looked up in.
    cloud = figures.sample_surface(fig, a, 2000, rng)
    found = figure_clouds.true_positions(fig, a, cloud.canonical, rng)
    gap = np.linalg.norm(found - figure_clouds.HEIGHT * cloud.points, axis=1)
    assert np.quantile(gap, 0.95) < 0.015
    figure_clouds.main(["--figures", "1", "--budget", "3", "--points", "2000"])
    row = next(line for line in capsys.readouterr().out.splitlines()
               if line.startswith("| 0 |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert float(cells[3]) > 0 and float(cells[5]) > 0       # it moved; linear is measured


def test_quality_benchmark_sets_any_config_field_and_refuses_a_wrong_one():
    cfg = quality.with_fields(TrainConfig(), ["weights.matching=1000", "flow_steps=6",
                                              "network.velocity_hidden=128",
                                              "weights.acceleration=3", "flow_level_ramp=true"])
    assert (cfg.weights.matching, cfg.flow_steps, cfg.network.velocity_hidden) == (1000.0, 6, 128)
    assert cfg.weights.acceleration == 3.0 and cfg.flow_level_ramp is True
    assert cfg.weights.smoothness == TrainConfig().weights.smoothness  # the rest as they were
    for bad in ["weights.nothing=1", "matching=1000", "flow_steps=four", "coverage_checks=1",
                "weights.matching", "flow_level_ramp=maybe"]:
        with pytest.raises(SystemExit, match="--config"):
            quality.with_fields(TrainConfig(), [bad])
