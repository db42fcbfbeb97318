"""Oriented normals of bare clouds: outward everywhere, also across thin gaps and on pieces."""

from __future__ import annotations

import numpy as np
import pytest

from core.correspondence import figures
from core.normals import oriented_normals


def _open_tubes(gap: float, n: int = 8000, r: float = 0.1, seed: int = 0):
    """Two parallel open tubes ``gap`` apart (spacing of the samples ≈ 0.0125), with their
    outward normals."""
    rng = np.random.default_rng(seed)
    pts, normals = [], []
    for cx in (-(r + gap / 2), r + gap / 2):
        th, z = rng.uniform(0, 2 * np.pi, n // 2), rng.uniform(0, 1, n // 2)
        normals.append(np.stack([np.cos(th), np.sin(th), 0 * th], 1))
        pts.append(np.stack([cx + r * np.cos(th), r * np.sin(th), z], 1))
    return np.concatenate(pts), np.concatenate(normals)


@pytest.mark.parametrize("gap", [0.02, 0.03, 0.3])
def test_two_limbs_side_by_side_both_point_outward(gap):
    # Within the neighbourhood radius the spanning tree crosses the gap; an edge along both
    # normals there joins surfaces that face opposite ways (the old rule turned the second
    # tube inside out). Beyond it the tubes are two pieces, each made outward on its own.
    pts, truth = _open_tubes(gap)
    wrong = np.einsum("ij,ij->i", oriented_normals(pts), truth) < 0
    assert wrong.mean() < 0.01


def test_procedural_figures_get_outward_normals():
    rng = np.random.default_rng(3)
    for _ in range(5):
        fig = figures.random_figure(rng)
        s = figures.sample_surface(fig, figures.random_pose(rng, rng.uniform(0.3, 1.0)),
                                   6000, rng)
        agree = np.einsum("ij,ij->i", oriented_normals(s.points), s.normals)
        well_estimated = np.abs(agree) > 0.5   # a normal off by more than 60° has no sign
        # The spanning tree of 1 − |nᵢ·nⱼ| alone left up to 3.4% of these inward.
        assert np.mean(agree[well_estimated] < 0) < 0.01
