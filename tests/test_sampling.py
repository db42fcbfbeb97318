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
