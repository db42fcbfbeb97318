"""The cotangent Laplacian and lumped mass of a triangle mesh as captures give them, and its
connected pieces.

One construction for the two places that need it (the spectral matcher and landing's
biharmonic spread): degenerate triangles dropped, the intrinsic-Delaunay ("robust")
Laplacian, which tolerates non-manifold and badly shaped faces, and vertices no face uses
given a tiny mass so that solves and eigenproblems stay definite.
"""

from __future__ import annotations

import numpy as np
import robust_laplacian
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from .keyframes import InvalidInput


def usable_faces(faces: np.ndarray) -> np.ndarray:
    """The faces whose three corners are distinct vertices."""
    f = np.ascontiguousarray(faces, np.int64)
    return f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]


def face_components(n_vertices: int, faces: np.ndarray) -> np.ndarray:
    """Each vertex's connected piece, joined by the faces' edges (a vertex no face uses is a
    piece of its own)."""
    f = np.asarray(faces, np.int64)
    edges = sp.coo_matrix((np.ones(f.size), (f.ravel(), np.roll(f, 1, axis=1).ravel())),
                          shape=(n_vertices, n_vertices))
    return connected_components(edges, directed=False)[1]


def laplacian_and_mass(verts: np.ndarray, faces: np.ndarray,
                       name: str = "mesh") -> tuple[sp.csr_matrix, np.ndarray]:
    """(L, m): the positive semi-definite cotangent Laplacian and the lumped vertex masses."""
    v = np.ascontiguousarray(verts, np.float64)
    f = usable_faces(faces)
    if len(f) == 0:
        raise InvalidInput(f"{name}: every face is degenerate")
    lap, m = robust_laplacian.mesh_laplacian(v, f)
    mass = np.asarray(m.diagonal(), np.float64)
    isolated = mass <= 0
    if isolated.any():
        mass = mass.copy()
        mass[isolated] = 1e-8 * mass[~isolated].mean()
        lap = lap + sp.diags(isolated * 1e-8 * float(lap.diagonal().mean()))
    return sp.csr_matrix(lap), mass
