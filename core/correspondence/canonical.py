"""Matches through the learned canonical positions (``embedding``), for bare clouds, partial
shapes and scans, where no spectral basis is faithful enough on its own.

The network was trained facing one way (±25°), so a pair is tried at ``yaws`` turns about
the up axis, *both keyframes at the same turn* (one capture, one frame), and the turn whose
map is most self-consistent wins (``pair_frame``). At it, each keyframe is embedded (the mean
of a few random chunkings). The spectral matcher uses these embeddings as descriptors beside
its wave kernel signatures (``spectral``: how the service matches bare clouds);
``canonical_match`` matches on them alone, each source point to its nearest target point in
canonical space (``bench.correspondence --matcher canonical``: a measured comparison, not a
path of the service). A match is kept only where the target point's own nearest source point
lies within ``cycle_tolerance`` of the diameter of where it started, and the two canonical
positions agree to within ``embedding_tolerance`` (of the reference figure's height);
confidence falls with both.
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
    screen_points: int = 3072         # points per keyframe while the turns are compared


@dataclass(frozen=True)
class PairFrame:
    """How both keyframes of a pair are put before the network: up axis, scale and turn."""

    up: str
    scale: float
    yaw: float

    def embed(self, points: np.ndarray, seed: int, passes: int = 2) -> np.ndarray:
        """Canonical positions (n, 3), the mean of ``passes`` random chunkings."""
        return np.mean([embed(points, self.up, self.scale, self.yaw, seed=seed + k)
                        for k in range(passes)], axis=0)


@dataclass
class CanonicalMatch:
    correspondence: PairCorrespondence  # the kept matches, with confidences
    dense: np.ndarray                   # target index for every source point in source_rows
    source_rows: np.ndarray
    yaw: float                          # the turn about the up axis that won


def up_axis(points: np.ndarray) -> str:
    """The axis of the largest extent: a standing or walking figure's height."""
    return "xyz"[int(np.argmax(np.ptp(points, axis=0)))]


def pair_frame(source: np.ndarray, target: np.ndarray, seed: int = 0, up: str | None = None,
               options: CanonicalOptions = CanonicalOptions()) -> PairFrame:
    """The frame of a pair: the turn whose embedding map keeps the most matches.

    Turns are compared on ``options.screen_points`` of each keyframe (two of the network's
    chunks): which turn wins is a coarse question, and every turn costs a pass over both."""
    rng = np.random.default_rng(seed)
    source, target = np.asarray(source, np.float64), np.asarray(target, np.float64)
    up = up or up_axis(source)
    # One scale for both: a partial target keeps the size of the full source.
    scale = float(max(np.ptp(source, axis=0).max(), np.ptp(target, axis=0).max()))
    src = source[_rows(len(source), options.screen_points, rng)]
    tgt = target[_rows(len(target), options.screen_points, rng)]
    turns = 2 * np.pi * np.arange(options.yaws) / options.yaws
    frames = [PairFrame(up, scale, float(y)) for y in turns]
    return max(frames, key=lambda f: _kept(f, src, tgt, seed, 1, options)[3].mean())


def canonical_match(source: Keyframe, target: Keyframe, seed: int = 0, up: str | None = None,
                    options: CanonicalOptions = CanonicalOptions()) -> CanonicalMatch:
    rng = np.random.default_rng(seed)
    s_rows = _rows(len(source.vertices), options.max_points, rng)
    t_rows = _rows(len(target.vertices), options.max_points, rng)
    src = np.asarray(source.vertices, np.float64)[s_rows]
    tgt = np.asarray(target.vertices, np.float64)[t_rows]
    frame = pair_frame(src, tgt, seed, up, options)  # on the same subsets, not drawn again
    d, j, cycle, keep = _kept(frame, src, tgt, seed, options.passes, options)
    conf = (np.exp(-(cycle / options.cycle_tolerance) ** 2)
            * np.exp(-(d / options.embedding_tolerance) ** 2))
    corr = PairCorrespondence(s_rows[keep], t_rows[j[keep]], conf[keep])
    return CanonicalMatch(corr, t_rows[j], s_rows, frame.yaw)


def _kept(frame: PairFrame, src: np.ndarray, tgt: np.ndarray, seed: int, passes: int,
          options: CanonicalOptions):
    """Nearest target in canonical space for every source point, and which pass the checks."""
    e_src = frame.embed(src, seed, passes)
    e_tgt = frame.embed(tgt, seed + 100, passes)
    d, j = cKDTree(e_tgt).query(e_src)
    _, back = cKDTree(e_src).query(e_tgt[j])
    diameter = float(np.linalg.norm(np.ptp(src, axis=0)))
    cycle = np.linalg.norm(src[back] - src, axis=1) / diameter
    keep = (cycle < options.cycle_tolerance) & (d < options.embedding_tolerance)
    return d, j, cycle, keep


def _rows(n: int, limit: int, rng: np.random.Generator) -> np.ndarray:
    return np.arange(n) if n <= limit else np.sort(rng.choice(n, limit, replace=False))
