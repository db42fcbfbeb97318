"""Landing: carried points reach the matches the flow was trained on, against a known flow."""

import numpy as np
import torch

from core import artifact
from core.advect import advect
from core.config import TrainConfig
from core.keyframes import Keyframe, Normalisation
from core.landing import PairLanding, fit_pair
from core.model import FourDeformNet, ShapeModel, Timeline
from core.sampling import PairData
from core.train import fit_landing

SHIFT = np.array([0.2, -0.1, 0.05])


def _still_model_of_a_shifted_cloud(n: int = 600) -> ShapeModel:
    """V ≡ 0, but keyframe 1 is keyframe 0 moved by SHIFT: the flow misses every target."""
    net = FourDeformNet(2, TrainConfig())
    with torch.no_grad():
        net.velocity.linears[-1].weight.zero_()
        net.velocity.linears[-1].bias.zero_()
    pts = np.random.default_rng(0).normal(size=(n, 3)) * 0.2
    kfs = [Keyframe(pts), Keyframe(pts + SHIFT)]
    return ShapeModel(net, Timeline(np.array([0.0, 2.0])), Normalisation(np.zeros(3), 1.0),
                      kfs, TrainConfig())


def _matches(model: ShapeModel, rows: np.ndarray) -> list[PairData]:
    t = lambda a: torch.as_tensor(a, dtype=torch.float32)  # noqa: E731
    src, tgt = model.keyframes[0].vertices[rows], model.keyframes[1].vertices[rows]
    return [PairData(0, None, None, t(src), t(tgt), t(np.ones(len(rows))))]


def test_matched_points_land_on_their_targets_and_move_halfway_at_mid_pair():
    model = _still_model_of_a_shifted_cloud()
    src = model.keyframes[0].vertices
    assert np.allclose(advect(model, src, 0.0, 2.0), src, atol=1e-6)   # the flow alone
    model.landing = fit_landing(model, _matches(model, np.arange(len(src))))
    np.testing.assert_allclose(model.landing[0].forward, np.tile(SHIFT, (len(src), 1)),
                               atol=1e-6)
    landed = advect(model, src, 0.0, 2.0)
    assert np.abs(landed - (src + SHIFT)).max() < 1e-5          # every point is an anchor
    half = advect(model, src, 0.0, 1.0)
    assert np.abs(half - (src + 0.5 * SHIFT)).max() < 1e-5
    back = advect(model, src + SHIFT, 2.0, 0.0)                          # and backward
    assert np.abs(back - src).max() < 1e-5
    # Beyond the last keyframe, points leaving it are the flow's alone (V ≡ 0: they stay).
    assert np.allclose(advect(model, src + SHIFT, 2.0, 2.5), src + SHIFT, atol=1e-6)


def test_sparse_matches_carry_their_neighbours_and_fade_far_from_every_anchor():
    model = _still_model_of_a_shifted_cloud()
    src = model.keyframes[0].vertices
    anchors = np.arange(0, len(src), 10)                                  # 10% of the points
    model.landing = fit_landing(model, _matches(model, anchors))
    others = np.setdiff1d(np.arange(len(src)), anchors)
    near = advect(model, src[others], 0.0, 2.0)
    err = np.linalg.norm(near - (src[others] + SHIFT), axis=1)
    assert np.median(err) < 0.2 * np.linalg.norm(SHIFT)
    far = np.array([[5.0, 5.0, 5.0]])
    assert np.allclose(advect(model, far, 0.0, 2.0), far, atol=1e-6)


def test_an_estimated_anchor_far_off_the_typical_residual_is_not_obeyed():
    rng = np.random.default_rng(1)
    src = rng.normal(size=(200, 3))
    carried = src + 0.01
    tgt = carried.copy()
    tgt[7] += 3.0                                       # a wrong match the flow ignored
    pl = fit_pair(src, tgt, carried, tgt, estimated=True)
    assert len(pl.forward_at) == 199
    assert np.abs(pl.field(src[7:8], forward=True)).max() < 0.1
    # A given match is the caller's truth: obeyed, however far the flow missed it.
    given = fit_pair(src, tgt, carried, tgt)
    assert len(given.forward_at) == 200
    np.testing.assert_allclose(given.field(src[7:8], forward=True), [[3.0, 3.0, 3.0]],
                               atol=1e-6)


def test_landing_survives_the_artifact_and_old_models_load_without_it():
    model = _still_model_of_a_shifted_cloud(200)
    src = model.keyframes[0].vertices
    model.landing = fit_landing(model, _matches(model, np.arange(len(src))))
    back = artifact.loads(artifact.dumps(model))
    assert set(back.landing) == {0}
    np.testing.assert_allclose(advect(back, src, 0.0, 2.0), advect(model, src, 0.0, 2.0),
                               atol=1e-5)
    model.landing = {}
    assert artifact.loads(artifact.dumps(model)).landing == {}
    assert isinstance(back.landing[0], PairLanding)
