"""Oriented normals for a bare point cloud: PCA over each point's neighbours, signs made
consistent along a minimum spanning tree (after Hoppe et al. 1992), each piece outward.

The matcher needs them for its handedness tests, and training for the normal term of the SDF
fit: without it φ fits a cloud's zero set from distances alone, and on the body clouds its
implicit mesh came out 2.3× further from the true surface (``bench.clouds``, docs/method.md).

Two departures from Hoppe's tree of 1 − |nᵢ·nⱼ|, for limbs that pass close to each other.
An edge that leaves both ends' tangent planes crosses a gap (thigh to thigh, or through a
thin limb), where the surfaces face opposite ways, so the sign is flipped along it instead of
kept; and an edge half in, half out of the plane says nothing sure either way, so the tree
avoids it. Each piece the tree leaves apart is made outward on its own. Two open tubes
0.02–0.03 apart (1.6–2.4 sample spacings): the old tree turned one inside out (50% of the
normals wrong), this one gets under 1% wrong; procedural figures at 6,000 points: at most
3.4% → 0.6% of the well-estimated normals inward (``tests/test_normals.py``).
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
    """Consistent sign along a minimum spanning tree that prefers tangent, parallel edges."""
    rows = np.repeat(np.arange(len(v)), idx.shape[1] - 1)
    cols = idx[:, 1:].ravel()
    # Cheap edges are those whose relation is clear: neighbours along the surface with parallel
    # normals, or an edge plainly across a gap; an edge half out of the plane is ambiguous.
    w = 1.0 - np.abs(np.einsum("ij,ij->i", n[rows], n[cols])) + \
        _ambiguity(_out_of_plane(v, n, rows, cols)) + 1e-6
    g = sp.coo_matrix((w, (rows, cols)), shape=(len(v), len(v))).tocsr()
    tree = minimum_spanning_tree(g + g.T)
    tree = tree + tree.T
    out = n.copy()
    seen = np.zeros(len(v), bool)
    centre = v.mean(0)
    for root in range(len(v)):  # one breadth-first sweep per connected piece
        if seen[root]:
            continue
        order, pred = breadth_first_order(tree, root, directed=False)
        seen[order] = True
        child, parent = order[1:], pred[order[1:]]
        # An edge that leaves both tangent planes crosses a gap (between the thighs, or
        # through a thin limb): the surfaces on its two ends face opposite ways.
        across = _out_of_plane(v, n, child, parent) > ACROSS
        for i, p, opposite in zip(child, parent, across):
            if (out[i] @ out[p] < 0) != opposite:
                out[i] = -out[i]
        # Outward: on average away from the centre (each piece on its own, as nothing ties
        # the signs of two pieces together).
        if np.einsum("ij,ij->", out[order], v[order] - centre) < 0:
            out[order] = -out[order]
    return out


ACROSS = 0.5   # |n·d| of an edge at both ends beyond this: it leaves the surface


def _ambiguity(out_of_plane: np.ndarray) -> np.ndarray:
    """1 for an edge at the threshold between along and across, 0 at either extreme."""
    return np.where(out_of_plane < ACROSS, out_of_plane / ACROSS,
                    (1.0 - out_of_plane) / (1.0 - ACROSS))


def _out_of_plane(v: np.ndarray, n: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """min over the two ends of |n·d| for edges a→b (d the unit edge direction): near 0 for
    neighbours along the surface, near 1 for an edge that crosses from one sheet to another."""
    d = v[b] - v[a]
    d /= np.linalg.norm(d, axis=1, keepdims=True) + 1e-12
    return np.minimum(np.abs(np.einsum("ij,ij->i", n[a], d)),
                      np.abs(np.einsum("ij,ij->i", n[b], d)))
