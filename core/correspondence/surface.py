"""A surface to match on: unit-area vertices, outward normals and a Laplace–Beltrami basis.

Meshes use the intrinsic-Delaunay ("robust") cotangent Laplacian, which tolerates the
non-manifold and badly shaped triangles real captures have. Bare point clouds get a tangent
Delaunay Laplacian over a k-NN graph from which edges that leave the tangent plane are
removed first: those are the edges that glue an arm to the torso across a thin gap, and they
ruin a spectral basis (a plain k-NN Laplacian reaches only 35–71% correct matches on the body
benchmark because of them).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import robust_laplacian
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.sparse.linalg import eigsh
from scipy.spatial import cKDTree

from ..keyframes import InvalidInput, Keyframe
from ..mesh_operators import laplacian_and_mass
from ..normals import oriented_normals

NEIGHBOURS = 12          # local neighbourhoods: normals, orientation tests
LAPLACIAN_NEIGHBOURS = 30  # the point-cloud Laplacian's tangent triangulation
# |cos| between an edge and the normal above which the edge is not on the surface (~37°).
OFF_TANGENT_COS = 0.8
# Pieces of the pruned graph smaller than this share of the points are glued back.
ISLAND_SHARE = 0.02


@dataclass
class Surface:
    """One keyframe prepared for matching; coordinates scaled to unit surface area."""

    points: np.ndarray        # (n, 3) scaled to unit area, centred
    normals: np.ndarray       # (n, 3) unit, outward where that can be told
    mass: np.ndarray          # (n,) lumped area per point, sums to 1
    evals: np.ndarray         # (k,) ascending, first ≈ 0
    evecs: np.ndarray         # (n, k) M-orthonormal
    neighbours: np.ndarray    # (n, NEIGHBOURS) index of nearby points (for local checks)
    diameter: float           # in unit-area coordinates (bounding-box diagonal)


def build_surface(kf: Keyframe, n_eigen: int, name: str) -> Surface:
    """Normalise, estimate normals and compute the first ``n_eigen`` Laplacian eigenpairs."""
    v = np.array(kf.vertices, np.float64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise InvalidInput(f"{name}: points must be an (n, 3) array, got shape {v.shape}")
    if len(v) < max(n_eigen + 2, 20):
        raise InvalidInput(f"{name}: {len(v)} points are too few to estimate correspondences "
                           f"(need at least {max(n_eigen + 2, 20)})")
    if not np.isfinite(v).all():
        raise InvalidInput(f"{name}: points contain NaN or infinite values")
    if kf.is_mesh:
        lap, mass = laplacian_and_mass(v, kf.faces, name)
        normals = mesh_normals(v, kf.faces)
    else:
        normals = point_normals(v, kf.normals)
        lap, mass = point_cloud_operators(v, normals)
    area = float(mass.sum())
    if not area > 0:
        raise InvalidInput(f"{name}: the surface has no area")
    pts = (v - (mass[:, None] * v).sum(0) / area) / np.sqrt(area)
    mass = mass / area
    n_comp, _ = connected_components(lap, directed=False)
    if n_comp > 1:
        # Each component adds a zero eigenvalue; say so only when it leaves no useful basis.
        if n_comp > n_eigen // 4:
            raise InvalidInput(f"{name}: the surface falls into {n_comp} disconnected pieces; "
                               f"too fragmented to match")
    evals, evecs = _eigen(lap, mass, n_eigen)
    evals = evals * area  # eigenvalues of the unit-area surface
    nbrs = cKDTree(pts).query(pts, NEIGHBOURS + 1)[1][:, 1:]
    diameter = float(np.linalg.norm(pts.max(0) - pts.min(0)))
    return Surface(pts, normals, mass, evals, evecs, nbrs, diameter)


def _eigen(lap: sp.csr_matrix, mass: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    m = sp.diags(mass)
    # Shift-invert just below zero: the smallest eigenpairs converge in a few iterations.
    # A fixed start vector: ARPACK's default is random, and a resumed job must see the same
    # basis (hence the same correspondences) as its first attempt.
    v0 = np.random.default_rng(0).standard_normal(lap.shape[0])
    evals, evecs = eigsh(lap, k=k, M=m, sigma=-1e-8 * float(lap.diagonal().mean()),
                         which="LM", v0=v0)
    order = np.argsort(evals)
    return np.maximum(evals[order], 0.0), evecs[:, order]


def mesh_normals(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])  # area-weighted
    n = np.zeros_like(v)
    for c in range(3):
        np.add.at(n, f[:, c], fn)
    # Winding may be inward throughout; a negative enclosed volume says so.
    if np.einsum("ij,ij->", v[f[:, 0]], fn) < 0:
        n = -n
    # A vertex no face uses has no normal; any unit vector keeps the local tests finite.
    n[np.linalg.norm(n, axis=1) == 0] = (0.0, 0.0, 1.0)
    return _unit(n)


def point_normals(v: np.ndarray, given: np.ndarray | None) -> np.ndarray:
    """A cloud's given normals made unit, or oriented estimates where none are given."""
    return _unit(np.asarray(given, np.float64)) if given is not None else \
        oriented_normals(v, NEIGHBOURS)


def cloud_laplacian(v: np.ndarray) -> tuple[sp.spmatrix, sp.spmatrix]:
    """robust-laplacian's tangent-Delaunay point-cloud Laplacian and its lumped mass matrix,
    over ``LAPLACIAN_NEIGHBOURS`` neighbours."""
    return robust_laplacian.point_cloud_laplacian(np.ascontiguousarray(v),
                                                  n_neighbors=LAPLACIAN_NEIGHBOURS)


def point_cloud_operators(v: np.ndarray,
                          normals: np.ndarray) -> tuple[sp.csr_matrix, np.ndarray]:
    """A cloud's Laplacian over its tangent edges only, and each point's lumped area."""
    lap, m = cloud_laplacian(v)
    lap = sp.coo_matrix(lap)
    off = lap.row != lap.col
    r, c, w = lap.row[off], lap.col[off], lap.data[off]
    e = _unit(v[c] - v[r])
    tangent = (np.abs(np.einsum("ij,ij->i", e, normals[r])) < OFF_TANGENT_COS) & \
              (np.abs(np.einsum("ij,ij->i", e, normals[c])) < OFF_TANGENT_COS)
    n = len(v)
    # Pruning can cut off a few points (a fingertip, a sparse rim); those keep their edges.
    pruned = sp.coo_matrix((w[tangent], (r[tangent], c[tangent])), shape=(n, n)).tocsr()
    _, labels = connected_components(pruned, directed=False)
    sizes = np.bincount(labels)
    small = sizes[labels] < ISLAND_SHARE * n
    restore = tangent | small[r] | small[c]
    w_off = sp.coo_matrix((w[restore], (r[restore], c[restore])), shape=(n, n)).tocsr()
    diag = -np.asarray(w_off.sum(1)).ravel()
    return sp.csr_matrix(w_off + sp.diags(diag)), np.asarray(m.diagonal(), np.float64)


def _unit(x: np.ndarray) -> np.ndarray:
    return x / np.maximum(np.linalg.norm(x, axis=-1, keepdims=True), 1e-12)
