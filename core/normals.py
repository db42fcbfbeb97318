"""Oriented normals for a bare point cloud: PCA over each point's neighbours, signs made
consistent along a minimum spanning tree (Hoppe et al. 1992), outward on the whole.

The matcher needs them for its handedness tests, and training for the normal term of the SDF
fit: without it φ fits a cloud's zero set from distances alone, and on the body clouds its
implicit mesh came out 2.3× further from the true surface (``bench.clouds``, docs/method.md).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import breadth_first_order, minimum_spanning_tree
from scipy.spatial import cKDTree


def oriented_normals(points: np.ndarray, neighbours: int = 12) -> np.ndarray:
    """(n, 3) unit normals of the points (n, 3), consistently signed, outward on the whole."""
    v = np.asarray(points, np.float64)
    _, idx = cKDTree(v).query(v, neighbours + 1)
    nb = v[idx] - v[idx].mean(1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", nb, nb)
    return _orient(v, np.linalg.eigh(cov)[1][:, :, 0], idx)


def _orient(v: np.ndarray, n: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Consistent sign along a minimum spanning tree of 1 − |nᵢ·nⱼ|."""
    rows = np.repeat(np.arange(len(v)), idx.shape[1] - 1)
    cols = idx[:, 1:].ravel()
    w = 1.0 - np.abs(np.einsum("ij,ij->i", n[rows], n[cols])) + 1e-6
    g = sp.coo_matrix((w, (rows, cols)), shape=(len(v), len(v))).tocsr()
    tree = minimum_spanning_tree(g + g.T)
    tree = tree + tree.T
    out = n.copy()
    seen = np.zeros(len(v), bool)
    for root in range(len(v)):  # one breadth-first sweep per connected piece
        if seen[root]:
            continue
        order, pred = breadth_first_order(tree, root, directed=False)
        seen[order] = True
        for i in order[1:]:
            if out[i] @ out[pred[i]] < 0:
                out[i] = -out[i]
    # Outward on the whole: normals should on average point away from the centroid.
    if np.einsum("ij,ij->", out, v - v.mean(0)) < 0:
        out = -out
    return out
