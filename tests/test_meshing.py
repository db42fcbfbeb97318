"""Coarse-to-fine marching cubes against an analytic field, and the pieces a mesh keeps."""

import numpy as np
import torch

from core.config import TrainConfig
from core.keyframes import Keyframe, Normalisation
from core.components import keep_components, supported
from core.meshing import implicit_mesh, implicit_mesh_normalised
from core.model import FourDeformNet, ShapeModel, Timeline
from core.metrics import surface_area


class _TwoSpheres(torch.nn.Module):
    """φ = distance to two spheres (a topology the mesher must keep whole)."""

    def forward(self, inputs):
        x = inputs[:, :3]
        a = (x - torch.tensor([-0.3, 0.0, 0.0])).norm(dim=1) - 0.2
        b = (x - torch.tensor([0.35, 0.0, 0.0])).norm(dim=1) - 0.1
        return torch.minimum(a, b).unsqueeze(-1)


def _on_sphere(centre, radius, n=400):
    d = np.random.default_rng(1).normal(size=(n, 3))
    return np.asarray(centre) + radius * d / np.linalg.norm(d, axis=1, keepdims=True)


def _model(pts=None):
    net = FourDeformNet(2, TrainConfig())
    net.implicit = _TwoSpheres()
    with torch.no_grad():  # a still velocity field
        net.velocity.linears[-1].weight.zero_()
        net.velocity.linears[-1].bias.zero_()
    if pts is None:
        pts = np.random.default_rng(0).uniform(-0.5, 0.5, (500, 3))
    kf = Keyframe(pts)
    return ShapeModel(net, Timeline(np.array([0.0, 1.0])), Normalisation(np.zeros(3), 1.0),
                      [kf, kf], TrainConfig())


def test_coarse_to_fine_mesh_is_exact_and_cheap():
    verts, faces, stats = implicit_mesh_normalised(_model(), 0.5, resolution=96)
    area = surface_area(verts, faces)
    import trimesh as _trimesh
    assert abs(area - _trimesh.Trimesh(verts, faces, process=False).area) < 1e-9
    assert abs(area - 4 * np.pi * (0.2 ** 2 + 0.1 ** 2)) < 0.02
    assert stats.evaluated < 0.5 * stats.dense
    # outward normals: positive volume
    import trimesh
    mesh = trimesh.Trimesh(verts, faces)
    assert mesh.volume > 0
    assert len(mesh.split(only_watertight=False)) == 2
    v1, f1 = keep_components(_model(), 0.5, verts, faces, "largest")
    assert abs(surface_area(v1, f1) - 4 * np.pi * 0.04) < 0.02


def test_a_mesh_keeps_the_pieces_the_carried_keyframes_lie_on():
    big, small = 4 * np.pi * 0.2 ** 2, 4 * np.pi * 0.1 ** 2
    # The mesh's box is the keyframe's: a point on either side holds both spheres in it.
    ends = np.array([[-0.6, 0, 0], [0.6, 0, 0]])
    only_big = _model(np.r_[_on_sphere([-0.3, 0, 0], 0.2), ends])
    both = _model(np.r_[_on_sphere([-0.3, 0, 0], 0.2), _on_sphere([0.35, 0, 0], 0.1)])
    for t in (0.5, 1.0):  # between the keyframes (carried points) and at one (its own)
        v, f = implicit_mesh(only_big, t, resolution=64)
        assert abs(surface_area(v, f) - big) < 0.02, t           # the small one: no support
        v, f = implicit_mesh(both, t, resolution=64)
        assert abs(surface_area(v, f) - big - small) < 0.02, t
    v, f = implicit_mesh(only_big, 0.5, resolution=64, components="all")
    assert abs(surface_area(v, f) - big - small) < 0.02
    # The largest piece is kept even where nothing supports it; a pair trained without
    # matches carries no points, so between its keyframes every piece stays.
    only_small = _model(np.r_[_on_sphere([0.35, 0, 0], 0.1), ends])
    v, f = implicit_mesh(only_small, 0.5, resolution=64)
    assert abs(surface_area(v, f) - big - small) < 0.02
    only_big.unmatched_pairs = {0}
    v, f = implicit_mesh(only_big, 0.5, resolution=64)
    assert abs(surface_area(v, f) - big - small) < 0.02
    v, f = implicit_mesh(only_big, 0.0, resolution=64)
    assert abs(surface_area(v, f) - big) < 0.02


def test_support_is_judged_by_the_median_over_a_piece():
    # Three unit squares 10 apart, two triangles each; support: the first's corners, the
    # second's centre, one corner of the third.
    square = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    verts = np.r_[square, square + [10, 0, 0], square + [20, 0, 0]]
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    faces = np.r_[faces, faces + 4, faces + 8]
    support = np.r_[square, [[10.5, 0.5, 0]], [[20, 0, 0]]]
    # The limit is 4% of the support's 20-long diagonal, 0.8: the second square's corners
    # lie 0.71 from its centre, the third's a median of 1.0 from the one corner supported.
    v, f = supported(verts, faces, support, reach=0.04)
    assert len(v) == 8 and len(f) == 4
    assert v[:, 0].max() == 11 and np.array_equal(f, faces[:4])  # the third one dropped


def test_the_mesh_box_keeps_a_thin_extremity_the_even_sample_misses():
    from core.meshing import box_rows
    rng = np.random.default_rng(0)
    body = rng.normal(size=(10_000, 3)) * 0.1
    body[4_322] = [2.0, 0.0, 0.0]           # a fingertip: one vertex, between sampled rows
    even = np.linspace(0, len(body) - 1, 2000).astype(np.int64)
    assert 4_322 not in even
    rows = box_rows(body)
    assert 4_322 in rows
    assert np.allclose(body[rows].max(0), body.max(0)) and np.allclose(body[rows].min(0), body.min(0))
    flat = np.c_[rng.uniform(size=(50, 2)), np.zeros(50)]   # degenerate for Qhull
    assert np.array_equal(box_rows(flat), np.arange(50))
