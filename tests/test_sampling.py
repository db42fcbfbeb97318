"""Training samples: normals point outward whichever way the keyframe's faces are wound."""

import numpy as np
import pytest
import trimesh

from core.keyframes import Keyframe
from core.sampling import surface_pool


@pytest.mark.parametrize("closed", [True, False])
@pytest.mark.parametrize("inward", [False, True])
def test_pool_normals_point_outward_even_for_an_inward_wound_mesh(closed, inward):
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=0.3)
    if not closed:  # a cut shape, as a partial scan: the faces above a plane only
        mesh = trimesh.Trimesh(mesh.vertices, mesh.faces[mesh.triangles_center[:, 2] > -0.1])
        mesh.remove_unreferenced_vertices()
    faces = mesh.faces[:, ::-1] if inward else mesh.faces
    pool = surface_pool(Keyframe(mesh.vertices, faces), 2000, 10, np.random.default_rng(0))
    pts, normals = pool.points.numpy(), pool.normals.numpy()
    radial = np.einsum("ij,ij->i", normals, pts / np.linalg.norm(pts, axis=1, keepdims=True))
    assert np.mean(radial > 0.9) > 0.99


def test_a_bare_cloud_is_trained_with_outward_normals_estimated_for_it():
    from core.config import TrainConfig
    from core.keyframes import Sequence, same_order_correspondence
    from core.train import prepare

    rng = np.random.default_rng(0)
    pts = rng.normal(size=(3000, 3))
    pts = 0.3 * pts / np.linalg.norm(pts, axis=1, keepdims=True) * [1.0, 0.6, 1.5]  # ellipsoid
    a, b = Keyframe(pts), Keyframe(pts + [0.05, 0.0, 0.0])
    seq = Sequence([a, b], None, [same_order_correspondence(a, b)])
    pool = prepare(seq, TrainConfig(steps=1)).pairs[0].source
    assert pool.normals is not None
    p, n = pool.points.numpy(), pool.normals.numpy()
    # Outward: the normal of an ellipsoid point lies along the gradient of its equation.
    grad = p / np.array([1.0, 0.6, 1.5]) ** 2
    grad /= np.linalg.norm(grad, axis=1, keepdims=True)
    assert np.mean(np.einsum("ij,ij->i", n, grad) > 0.9) > 0.98


def test_matches_are_drawn_evenly_over_the_surface_not_by_where_they_cluster():
    """900 matches on one small patch and 100 spread over the rest: uniform draws would give
    the patch 90% of every batch; the density-inverse draw gives each region its room."""
    import torch

    from core.keyframes import PairCorrespondence
    from core.sampling import draw_weighted, pair_data

    rng = np.random.default_rng(0)
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.5)
    v = np.asarray(sphere.vertices)
    patch = np.argsort(-v[:, 2])[:5]                  # the five vertices nearest the pole
    rest = rng.choice(np.flatnonzero(v[:, 2] < 0.0), 100, replace=False)
    src = np.concatenate([np.repeat(patch, 180), rest])
    kf = Keyframe(v, np.asarray(sphere.faces))
    pool = surface_pool(kf, 500, 8, rng)
    assert pair_data(0, kf, kf, pool, pool, PairCorrespondence(src, src)).match_draw is None
    pair = pair_data(0, kf, kf, pool, pool, PairCorrespondence(src, src), estimated=True)
    assert pair.match_draw is not None and float(pair.match_draw.sum()) == pytest.approx(1.0)
    drawn = draw_weighted(pair.match_draw, len(src), 20_000, torch.Generator().manual_seed(0))
    on_patch = float((drawn < 900).float().mean())
    assert on_patch < 0.15, on_patch  # uniform: 0.90
    # Every match can still be drawn, and a pair without matches draws none.
    assert float(pair.match_draw.min()) > 0
    empty = pair_data(0, kf, kf, pool, pool, PairCorrespondence.none(), estimated=True)
    assert empty.match_draw is None
    assert len(draw_weighted(empty.match_draw, 0, 16, torch.Generator())) == 0
