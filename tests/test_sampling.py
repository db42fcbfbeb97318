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
