"""Rigid pre-alignment (flip-protected) and the rigid + mutual-nearest-neighbour matcher.

``rigid_alignment`` is trimmed ICP from the identity and the four proper PCA alignments:
only rotations with determinant +1 are ever tried, so a mirror image is never produced.
The spectral matcher uses it to tell left from right; ``rigid_correspondence`` is the
fallback for inputs too small for a spectral basis. Its matches are mutual nearest
neighbours, each with a confidence that falls with distance.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ..keyframes import InvalidInput, Keyframe, PairCorrespondence

MAX_POINTS = 4000


def rigid_alignment(a: np.ndarray, b: np.ndarray, seed: int = 0,
                    icp_iterations: int = 30) -> tuple[np.ndarray, np.ndarray]:
    """Proper rotation r and translation t with a @ r.T + t ≈ b (trimmed ICP, flip-protected)."""
    rng = np.random.default_rng(seed)
    a = a[_subsample(len(a), rng)]
    b = b[_subsample(len(b), rng)]
    tree_b = cKDTree(b)
    best = None
    # Residuals below this (RMS) are "fits perfectly": only a real gain may beat the identity.
    floor = 1e-3 * float(np.linalg.norm(a.max(0) - a.min(0)))
    for rot in _candidate_rotations(a, b):
        r, t, err = _icp(a, b, tree_b, rot, icp_iterations)
        # Keyframes of one capture share a frame: a turned candidate must be clearly better
        # than the identity to win (symmetric shapes fit equally well either way round).
        if best is None or np.sqrt(err) < 0.8 * np.sqrt(best[2]) - floor:
            best = (r, t, err)
    return best[0], best[1]


def rigid_correspondence(source: Keyframe, target: Keyframe, seed: int = 0) -> PairCorrespondence:
    """Sparse matches (source index, target index, confidence) after rigid alignment."""
    rng = np.random.default_rng(seed)
    si = _subsample(len(source.vertices), rng)
    ti = _subsample(len(target.vertices), rng)
    a, b = source.vertices[si], target.vertices[ti]
    r, t = rigid_alignment(a, b, seed=seed)
    moved = a @ r.T + t
    d_ab, j = cKDTree(b).query(moved)
    _, i_back = cKDTree(moved).query(b[j])
    mutual = i_back == np.arange(len(a))
    scale = np.median(d_ab) + 1e-12
    conf = np.exp(-(d_ab / (2.0 * scale)) ** 2)
    keep = mutual & (d_ab < 3.0 * scale)
    if keep.sum() < 4:
        raise InvalidInput("could not find reliable correspondences between the keyframes")
    return PairCorrespondence(si[keep], ti[j[keep]], conf[keep])


def _subsample(n: int, rng: np.random.Generator) -> np.ndarray:
    if n <= MAX_POINTS:
        return np.arange(n)
    return np.sort(rng.choice(n, MAX_POINTS, replace=False))


def _candidate_rotations(a: np.ndarray, b: np.ndarray) -> list[np.ndarray]:
    """Identity (keyframes of one capture share a frame) and the four proper PCA alignments.

    Only sign patterns with determinant +1 are tried, so a mirror image is never produced:
    that is the left/right-flip protection.
    """
    cands = [np.eye(3)]
    ua = _principal_axes(a)
    ub = _principal_axes(b)
    for signs in ((1, 1, 1), (1, -1, -1), (-1, 1, -1), (-1, -1, 1)):
        cands.append(ub @ np.diag(signs) @ ua.T)
    return cands


def _principal_axes(x: np.ndarray) -> np.ndarray:
    _, _, vt = np.linalg.svd(x - x.mean(0), full_matrices=False)
    u = vt.T
    if np.linalg.det(u) < 0:
        u[:, 2] *= -1
    return u


def _icp(a: np.ndarray, b: np.ndarray, tree_b: cKDTree, rot: np.ndarray,
         iterations: int) -> tuple[np.ndarray, np.ndarray, float]:
    t = b.mean(0) - a.mean(0) @ rot.T
    r = rot
    err = np.inf
    for _ in range(iterations):
        moved = a @ r.T + t
        d, j = tree_b.query(moved)
        inlier = d <= np.quantile(d, 0.9)  # trimmed: partial overlap and extra objects
        r, t = kabsch(a[inlier], b[j[inlier]])
        new_err = float(np.mean(d[inlier] ** 2))
        if abs(err - new_err) < 1e-10 * max(new_err, 1e-12):
            err = new_err
            break
        err = new_err
    return r, t, err


def kabsch(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Proper rotation r and translation t that best map points a onto b (least squares)."""
    ca, cb = a.mean(0), b.mean(0)
    h = (a - ca).T @ (b - cb)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T))
    r = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return r, cb - ca @ r.T
