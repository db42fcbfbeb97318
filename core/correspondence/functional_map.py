"""Functional maps: from and to point maps, made orthogonal, refined with ZoomOut.

Conventions: a point map sends each source point i to a target point P(i). Its functional map
C (k_s × k_t) pulls target functions back to the source in the two eigenbases,
Φ_s C ≈ Π Φ_t, so row i of Φ_s C is close to row P(i) of Φ_t.
"""

from __future__ import annotations

import numpy as np

from .surface import Surface

# Rows of queries compared at once in ``nearest_rows``: 256 × 6,000 target rows in single
# precision is 6 MB, which stays in cache (1,024 rows took 1.6–2.5× as long at 6,000 points).
_BLOCK = 256


def point_map(src: Surface, tgt: Surface, c: np.ndarray, src_rows: np.ndarray | None = None,
              extra: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Nearest neighbour of each row of Φ_s C among the rows of Φ_t (target indices).

    ``extra``: features of every source and every target point, compared beside the
    spectral rows once those are scaled to unit RMS."""
    ks, kt = c.shape
    emb_s = src.evecs[:, :ks] @ c if src_rows is None else src.evecs[src_rows, :ks] @ c
    emb_t = tgt.evecs[:, :kt]
    if extra is not None:
        scale = np.sqrt(np.mean(np.sum(emb_t ** 2, axis=1)))
        e_src = extra[0] if src_rows is None else extra[0][src_rows]
        emb_s, emb_t = np.hstack([emb_s / scale, e_src]), np.hstack([emb_t / scale, extra[1]])
    return nearest_rows(emb_s, emb_t)


def nearest_rows(queries: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Index of the nearest row of ``points`` for every row of ``queries`` (Euclidean).

    Spectral embeddings and descriptors have 16–100 dimensions, where a k-d tree visits
    nearly every leaf: it took 80% of a matcher run (13.1 of 16.6 s, 5k-vertex pair b). The
    expansion ‖q‖² − 2 q·p + ‖p‖² turns the search into matrix products instead.
    """
    # Single precision halves the time again (10.6 → 6.9 s on pair b). Centred first, so that
    # its digits go to the differences between rows, not to an offset they share (the constant
    # eigenfunction is one): uncentred, pair a fell from 99.8% to 97.0% of the dense map within
    # 5%; centred, it is back at 99.8% (3,514 matches kept against 3,519 in double precision).
    # The nearest row maximises q·p − ‖p‖²/2 (‖q‖² is the same along a row); a column of ones
    # beside the queries and a row of −‖p‖²/2 below the points put that in the one product,
    # with no pass of its own over the block (0.5–0.6× the time at 6,000 points).
    centre = points.mean(axis=0)
    points_t = np.ascontiguousarray((points - centre).T, np.float32)
    points_t = np.vstack([points_t, -0.5 * np.einsum("ij,ij->j", points_t, points_t)[None]])
    out = np.empty(len(queries), np.int64)
    block = np.ones((_BLOCK, points_t.shape[0]), np.float32)
    for start in range(0, len(queries), _BLOCK):
        q = queries[start:start + _BLOCK]
        block[:len(q), :-1] = q - centre
        out[start:start + len(q)] = np.argmax(block[:len(q)] @ points_t, axis=1)
    return out


def map_to_functional(src: Surface, tgt: Surface, p: np.ndarray, k: int,
                      src_rows: np.ndarray | None = None) -> np.ndarray:
    """The k × k functional map of a point map.

    On all source points this is the mass-weighted projection Φ_sᵀ M_s Π Φ_t; on a subset
    (``p`` then gives the targets of ``src_rows``) it is the weighted least-squares fit.
    """
    if src_rows is None:
        return src.evecs[:, :k].T @ (src.mass[:, None] * tgt.evecs[p, :k])
    w = np.sqrt(src.mass[src_rows])[:, None]
    a, b = w * src.evecs[src_rows, :k], w * tgt.evecs[p, :k]
    if len(src_rows) < 4 * k:
        return np.linalg.lstsq(a, b, rcond=None)[0]
    # The normal equations: on many more rows than columns of an orthonormal basis AᵀA is
    # close to a multiple of the identity, so squaring its condition costs no digits; they
    # give lstsq's fit to 1e-15 in a third of its time (in a profile of a template pair, the
    # screening's fits took 0.1 s instead of 2.0).
    return np.linalg.solve(a.T @ a, a.T @ b)


def area_distortion(src: Surface, tgt: Surface, p: np.ndarray, k: int = 30) -> float:
    """‖CᵀC − I‖_F / √k for the k × k functional map of point map ``p``: 0 for a map that
    keeps area (an orthogonal C, Ovsjanikov et al. 2012), about 1 for an unrelated one."""
    c = map_to_functional(src, tgt, p, k)
    return float(np.linalg.norm(c.T @ c - np.eye(k)) / np.sqrt(k))


def nearest_orthogonal(c: np.ndarray) -> np.ndarray:
    """Polar factor U Vᵀ of C.

    A map fitted to a partly flipped point map has its left/right-odd block shrunk towards
    zero, not reversed; restoring unit singular values restores that block at full strength,
    which is what lets ZoomOut settle on one consistent map.
    """
    u, _, vt = np.linalg.svd(c)
    return u @ vt


def zoomout(src: Surface, tgt: Surface, c: np.ndarray, k_final: int, step: int = 5,
            src_rows: np.ndarray | None = None,
            extra: tuple[np.ndarray, np.ndarray] | None = None
            ) -> tuple[np.ndarray, np.ndarray]:
    """Spectral upsampling (Melzi et al. 2019): alternate point map and larger functional map.

    Returns the last functional map and the point map of ``src_rows`` (all points by default);
    ``extra`` features join every point map's search (``point_map``).
    """
    k = c.shape[0]
    p = point_map(src, tgt, c, src_rows, extra)
    while k < k_final:
        k = min(k + step, k_final)
        c = map_to_functional(src, tgt, p, k, src_rows)
        p = point_map(src, tgt, c, src_rows, extra)
    return c, p
