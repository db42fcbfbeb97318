"""Local orientation of a point map: does it keep the surface's handedness at each point?

Intrinsic descriptors cannot tell a body from its left/right mirror image, so a spectral map
may come out flipped. With outward normals on both surfaces, a correct map sends a small
counter-clockwise loop around a point to a counter-clockwise loop around its image: the 2×2
tangent Jacobian fitted to the neighbours has a positive determinant.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .surface import Surface


def local_orientation(src: Surface, tgt: Surface, p: np.ndarray,
                      rows: np.ndarray | None = None) -> np.ndarray:
    """Sign of the tangent Jacobian's determinant at source points ``rows`` (all by default)."""
    rows = np.arange(len(src.points)) if rows is None else rows
    nb = src.neighbours[rows]                                    # (m, k)
    d_src = src.points[nb] - src.points[rows][:, None, :]        # (m, k, 3)
    d_tgt = tgt.points[p[nb]] - tgt.points[p[rows]][:, None, :]
    return tangent_det_sign(d_src, d_tgt, src.normals[rows], tgt.normals[p[rows]])


def tangent_det_sign(d_src: np.ndarray, d_tgt: np.ndarray, n_src: np.ndarray,
                      n_tgt: np.ndarray) -> np.ndarray:
    a = np.einsum("mkc,mcj->mkj", d_src, tangent_frame(n_src))  # (m, k, 2)
    b = np.einsum("mkc,mcj->mkj", d_tgt, tangent_frame(n_tgt))
    # Least-squares J with b ≈ a Jᵀ; det J = det(aᵀb) / det(aᵀa), and det(aᵀa) > 0.
    return np.sign(np.linalg.det(np.einsum("mki,mkj->mij", a, b)))


def tangent_frame(n: np.ndarray) -> np.ndarray:
    """(m, 3, 2) right-handed tangent basis (u, v) with u × v = n."""
    helper = np.where(np.abs(n[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    u = np.cross(n, helper)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(n, u)
    return np.stack([u, v], axis=2)


def coarse_orientation(src: Surface, tgt: Surface, p: np.ndarray, rows: np.ndarray,
                       neighbours: int = 8) -> float:
    """Share of source points ``rows`` (with targets ``p``) whose handedness the map keeps.

    Neighbourhoods are taken among ``rows`` themselves, a sparse sample, so each test spans
    a patch much larger than the map's vertex-level jitter.
    """
    nb = cKDTree(src.points[rows]).query(src.points[rows], neighbours + 1)[1][:, 1:]
    d_src = src.points[rows][nb] - src.points[rows][:, None, :]
    d_tgt = tgt.points[p][nb] - tgt.points[p][:, None, :]
    return float(np.mean(tangent_det_sign(d_src, d_tgt, src.normals[rows], tgt.normals[p]) > 0))
