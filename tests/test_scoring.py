"""Scoring a model against ground truth: the baselines against analytic answers, ours beside
them, and bad requests refused clearly."""

import json

import numpy as np
import pytest
import trimesh

from core.config import TrainConfig
from core.keyframes import InvalidInput, Keyframe, Sequence, same_order_correspondence
from core.metrics import surface_area
from core.scoring import LINEAR, NEAREST, TRUTH, score
from core.train import train

FAST = dict(steps=150, budget_s=None, pool_size=3000, batch_matches=256, batch_surface=128,
            batch_near=64, batch_box=256)
SHIFT = np.array([0.3, 0.0, 0.0])  # keyframe 1 is keyframe 0 moved this far in 10 s


@pytest.fixture(scope="module")
def sphere():
    m = trimesh.creation.icosphere(subdivisions=2, radius=0.3)
    a, b = Keyframe(m.vertices, m.faces), Keyframe(m.vertices + SHIFT, m.faces)
    seq = Sequence([a, b], times=np.array([0.0, 10.0]),
                   correspondences=[same_order_correspondence(a, b)])
    return m, train(seq, TrainConfig(**FAST)).model


def _at(m, t):
    """The truth at t: the sphere moving at constant velocity, also beyond the keyframes."""
    return Keyframe(m.vertices + SHIFT * t / 10.0, m.faces)


def test_the_baselines_score_what_they_are_and_ours_beats_standing_still(sphere):
    m, model = sphere
    times = [5.0, 12.5]
    result = score(model, [_at(m, t) for t in times], times, same_order=True, samples=4000)
    by = {s.method: s for s in result.methods}
    assert [s.method for s in result.methods] == ["ours (advected)", LINEAR, NEAREST, TRUTH]
    # The truth moves on a straight line at constant speed: linear interpolation, carried on
    # at the pair's velocity beyond it, is exact; the nearest keyframe is off by the motion.
    assert np.allclose(by[LINEAR].rmse, 0.0, atol=1e-9)
    assert np.allclose(by[NEAREST].rmse, [0.15, 0.075])
    assert by[TRUTH].summary()["area_std"] == pytest.approx(0.0, abs=1e-9)
    assert by[TRUTH].area == pytest.approx([surface_area(m.vertices, m.faces)] * 2)
    ours = by["ours (advected)"]
    assert len(ours.rmse) == len(ours.cd) == 2
    assert all(o < n for o, n in zip(ours.rmse, by[NEAREST].rmse))
    assert all(o < n for o, n in zip(ours.cd, by[NEAREST].cd))
    table = result.as_table().splitlines()
    assert table[0].endswith(f"CD × {LINEAR} |") and table[3].startswith(f"| {LINEAR} |")
    assert table[3].endswith("| 1.00× |")
    figures = json.loads(result.as_json())
    assert figures["kind"] == "advected" and figures["times"] == times
    assert figures["methods"][NEAREST]["per_time"]["rmse"] == pytest.approx([0.15, 0.075])


def test_an_implicit_mesh_has_no_vertex_rmse_and_without_an_order_no_linear_baseline(sphere):
    m, model = sphere
    result = score(model, [_at(m, 5.0)], [5.0], kind="mesh", resolution=40, samples=2000)
    assert [s.method for s in result.methods] == ["ours (mesh)", NEAREST, TRUTH]
    ours, nearest = result.methods[0], result.methods[1]
    assert ours.rmse == [] and nearest.rmse == []
    assert ours.cd[0] < nearest.cd[0]
    assert f"CD × {NEAREST}" in result.as_table()


def test_bad_scoring_requests_are_refused_clearly(sphere):
    m, model = sphere
    with pytest.raises(InvalidInput, match=r"2 shape\(s\), 1 time\(s\)"):
        score(model, [_at(m, 1.0), _at(m, 2.0)], [1.0])
    with pytest.raises(InvalidInput, match="different numbers of points"):
        score(model, [Keyframe(m.vertices[:-1])], [1.0], same_order=True)
    with pytest.raises(InvalidInput, match="times must be finite"):
        score(model, [_at(m, 1.0)], [float("nan")])
    with pytest.raises(InvalidInput, match="samples must be at least 1"):
        score(model, [_at(m, 1.0)], [1.0], samples=0)
