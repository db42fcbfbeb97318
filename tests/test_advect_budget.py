"""The integration a request may cost is bounded before any of it is done."""

import numpy as np
import pytest
import torch

from core.advect import TooMuchWork, advect, integration_steps
from core.config import TrainConfig
from core.frames import frame_at
from core.keyframes import Keyframe, Normalisation
from core.model import FourDeformNet, ShapeModel, Timeline


def _still_model(times: list[float]) -> ShapeModel:
    net = FourDeformNet(len(times), TrainConfig())
    with torch.no_grad():  # a still velocity field: what is carried stays put
        net.velocity.linears[-1].weight.zero_()
        net.velocity.linears[-1].bias.zero_()
    kf = Keyframe(np.random.default_rng(0).uniform(-0.5, 0.5, (300, 3)))
    return ShapeModel(net, Timeline(np.array(times)), Normalisation(np.zeros(3), 1.0),
                      [kf] * len(times), TrainConfig())


def test_steps_follow_the_end_pair_s_duration_so_a_short_last_pair_makes_extrapolation_dear():
    tl = Timeline(np.array([0.0, 9.99, 10.0]))
    assert integration_steps(tl, 0.0, 9.99) == 6           # one pair, 6 steps a pair
    assert 3000 <= integration_steps(tl, 10.0, 15.0) <= 3001  # 500 pair-durations beyond the end
    assert integration_steps(tl, 9.99, 9.99) == 0           # staying put costs nothing


def test_a_request_over_the_bound_is_refused_before_it_runs():
    model = _still_model([0.0, 9.99, 10.0])
    pts = model.keyframes[2].vertices
    with pytest.raises(TooMuchWork, match=r"300 points over 3,00\d integration steps"):
        advect(model, pts, 10.0, 15.0, max_point_steps=500_000)
    np.testing.assert_allclose(advect(model, pts, 10.0, 15.0, max_point_steps=1_000_000_000),
                               pts, atol=1e-6)
    with pytest.raises(TooMuchWork):
        frame_at(model, 15.0, "points", max_point_steps=100_000)
    assert len(frame_at(model, 10.2, "points", max_point_steps=100_000).vertices) == 300
