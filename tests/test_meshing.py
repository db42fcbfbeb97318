"""Coarse-to-fine marching cubes against an analytic field."""

import numpy as np
import torch

from core.config import TrainConfig
from core.keyframes import Keyframe, Normalisation
from core.meshing import implicit_mesh_normalised, largest_component
from core.model import FourDeformNet, ShapeModel, Timeline
from core.metrics import surface_area


class _TwoSpheres(torch.nn.Module):
    """φ = distance to two spheres (a topology the mesher must keep whole)."""

    def forward(self, inputs):
        x = inputs[:, :3]
        a = (x - torch.tensor([-0.3, 0.0, 0.0])).norm(dim=1) - 0.2
        b = (x - torch.tensor([0.35, 0.0, 0.0])).norm(dim=1) - 0.1
        return torch.minimum(a, b).unsqueeze(-1)


def _model():
    net = FourDeformNet(2, TrainConfig())
    net.implicit = _TwoSpheres()
    with torch.no_grad():  # a still velocity field
        net.velocity.linears[-1].weight.zero_()
        net.velocity.linears[-1].bias.zero_()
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
    v1, f1 = largest_component(verts, faces)
    assert abs(surface_area(v1, f1) - 4 * np.pi * 0.04) < 0.02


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
