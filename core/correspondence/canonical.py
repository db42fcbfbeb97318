"""Matches through the learned canonical positions (``embedding``), for bare clouds, partial
shapes and scans, where no spectral basis is faithful enough. Experimental: measured in
``bench.correspondence --matcher canonical``, not on the service's default path (see
docs/method.md for why).

The network was trained facing one way (±25°), so the pair is tried at ``yaws`` turns about
the up axis, *both keyframes at the same turn* (one capture, one frame), and the turn whose
map is most self-consistent wins. At it, each keyframe is embedded (the mean of a few random
chunkings) and each source point's nearest target point in canonical space is its match. A
match is kept only where the target point's own nearest source point lies within
``cycle_tolerance`` of the diameter of where it started, and the two canonical positions
agree to within ``embedding_tolerance`` (of the reference figure's height); confidence falls
with both.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..keyframes import Keyframe, PairCorrespondence
from .embedding import embed


@dataclass(frozen=True)
class CanonicalOptions:
    yaws: int = 8                     # turns about the up axis tried, evenly spaced
    passes: int = 2                   # random chunkings averaged per keyframe, at the best turn
    cycle_tolerance: float = 0.02     # × source diameter
    embedding_tolerance: float = 0.02  # × reference height
    max_points: int = 10_000          # larger keyframes are matched on a random subset


@dataclass
class CanonicalMatch:
    correspondence: PairCorrespondence  # the kept matches, with confidences
    dense: np.ndarray                   # target index for every source point in source_rows
    source_rows: np.ndarray
    yaw: float                          # the turn about the up axis that won


def up_axis(points: np.ndarray) -> str:
    """The axis of the largest extent: a standing or walking figure's height."""
    return "xyz"[int(np.argmax(np.ptp(points, axis=0)))]


def canonical_match(source: Keyframe, target: Keyframe, seed: int = 0, up: str | None = None,
                    options: CanonicalOptions = CanonicalOptions()) -> CanonicalMatch:
    rng = np.random.default_rng(seed)
    s_rows = _rows(len(source.vertices), options.max_points, rng)
    t_rows = _rows(len(target.vertices), options.max_points, rng)
    src = np.asarray(source.vertices, np.float64)[s_rows]
    tgt = np.asarray(target.vertices, np.float64)[t_rows]
    up = up or up_axis(src)
    # One scale for both: a partial target keeps the size of the full source.
    scale = float(max(np.ptp(src, axis=0).max(), np.ptp(tgt, axis=0).max()))
    diameter = float(np.linalg.norm(np.ptp(src, axis=0)))

    def at(yaw: float, passes: int):
        e_src = np.mean([embed(src, up, scale, yaw, seed=seed + k) for k in range(passes)], 0)
        e_tgt = np.mean([embed(tgt, up, scale, yaw, seed=seed + 100 + k)
                         for k in range(passes)], 0)
        d, j = cKDTree(e_tgt).query(e_src)
        _, back = cKDTree(e_src).query(e_tgt[j])
        cycle = np.linalg.norm(src[back] - src, axis=1) / diameter
        keep = (cycle < options.cycle_tolerance) & (d < options.embedding_tolerance)
        return d, j, cycle, keep

    turns = 2 * np.pi * np.arange(options.yaws) / options.yaws
    yaw = max(turns, key=lambda y: at(y, 1)[3].mean())
    d, j, cycle, keep = at(yaw, options.passes)
    conf = (np.exp(-(cycle / options.cycle_tolerance) ** 2)
            * np.exp(-(d / options.embedding_tolerance) ** 2))
    corr = PairCorrespondence(s_rows[keep], t_rows[j[keep]], conf[keep])
    return CanonicalMatch(corr, t_rows[j], s_rows, float(yaw))


def _rows(n: int, limit: int, rng: np.random.Generator) -> np.ndarray:
    return np.arange(n) if n <= limit else np.sort(rng.choice(n, limit, replace=False))
