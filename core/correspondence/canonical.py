"""Matches through the learned canonical positions (``embedding``), for bare clouds, partial
shapes and scans, where no spectral basis is faithful enough on its own.

The network was trained facing one way (±25°), so each keyframe is embedded at ``yaws``
turns about the up axis, and the turns whose map is most self-consistent win
(``pair_frames``): one turn for both keyframes (one capture, a subject that faces one way),
and separately the best pairing of a turn for each (a subject that turned between them). The
embedding's own score cannot tell these two apart reliably, so the spectral matcher maps the
pair in both and keeps the frame whose maps keep area better (``spectral_match``). Each
keyframe is embedded (the mean of a few random chunkings).

The spectral matcher uses these embeddings as descriptors beside its wave kernel signatures
(``spectral``: how the service matches bare clouds). ``canonical_match`` matches on them
alone, at the single-turn frame: each source point to its nearest target point in canonical
space (``bench.correspondence --matcher canonical``: a measured comparison, not a path of
the service). A match is kept only where the target point's own nearest source point lies
within ``cycle_tolerance`` of the diameter of where it started, and the two canonical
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
    """How the keyframes of a pair are put before the network: up axis and scale for both,
    a turn about the up axis for each."""

    up: str
    scale: float
    yaw: float           # the source's turn
    target_yaw: float    # the target's

    def embed(self, points: np.ndarray, seed: int, passes: int = 2,
              target: bool = False) -> np.ndarray:
        """Canonical positions (n, 3) of the source's (or ``target``'s) points, the mean of
        ``passes`` random chunkings."""
        yaw = self.target_yaw if target else self.yaw
        return np.mean([embed(points, self.up, self.scale, yaw, seed=seed + k)
                        for k in range(passes)], axis=0)


@dataclass
class CanonicalMatch:
    correspondence: PairCorrespondence  # the kept matches, with confidences
    dense: np.ndarray                   # target index for every source point in source_rows
    source_rows: np.ndarray
    yaw: float                          # the source's turn about the up axis that won
    target_yaw: float                   # the target's


def up_axis(points: np.ndarray) -> str:
    """The axis of the largest extent: a standing or walking figure's height."""
    return "xyz"[int(np.argmax(np.ptp(points, axis=0)))]


def pair_frames(source: np.ndarray, target: np.ndarray, seed: int = 0, up: str | None = None,
                options: CanonicalOptions = CanonicalOptions()) -> list[PairFrame]:
    """Candidate frames of a pair, by the share of matches their embedding map keeps: the
    best with one turn for both keyframes, then, where it differs, the best pairing of a turn
    for each.

    Turns are compared on ``options.screen_points`` of each keyframe (two of the network's
    chunks): which turns win is a coarse question. Each keyframe is embedded once per turn
    and every pairing of the two keyframes' turns is scored on those embeddings, so trying
    the target's turns independently costs nearest-neighbour queries, not network passes.
    Measured on the 13k-vertex body clouds: the separate turns are what a subject that turned
    73° needs (a 0→4), but on the large deformation b a wrong pairing of separate turns
    scores higher than the right single turn (62% against 52% kept), so neither is taken on
    this score alone."""
    rng = np.random.default_rng(seed)
    source, target = np.asarray(source, np.float64), np.asarray(target, np.float64)
    up = up or up_axis(source)
    # One scale for both: a partial target keeps the size of the full source.
    scale = float(max(np.ptp(source, axis=0).max(), np.ptp(target, axis=0).max()))
    src = source[_rows(len(source), options.screen_points, rng)]
    tgt = target[_rows(len(target), options.screen_points, rng)]
    turns = [float(y) for y in 2 * np.pi * np.arange(options.yaws) / options.yaws]
    one = [PairFrame(up, scale, y, y) for y in turns]
    e_src = [f.embed(src, seed, 1) for f in one]
    e_tgt = [f.embed(tgt, seed + 100, 1, target=True) for f in one]
    scores = {(i, j): _checks(e_src[i], e_tgt[j], src, options)[3].mean()
              for i in range(len(turns)) for j in range(len(turns))}
    same = max(range(len(turns)), key=lambda i: scores[i, i])
    i, j = max(scores, key=scores.get)
    frames = [PairFrame(up, scale, turns[same], turns[same])]
    return frames if i == j == same else frames + [PairFrame(up, scale, turns[i], turns[j])]


def canonical_match(source: Keyframe, target: Keyframe, seed: int = 0, up: str | None = None,
                    options: CanonicalOptions = CanonicalOptions()) -> CanonicalMatch:
    rng = np.random.default_rng(seed)
    s_rows = _rows(len(source.vertices), options.max_points, rng)
    t_rows = _rows(len(target.vertices), options.max_points, rng)
    src = np.asarray(source.vertices, np.float64)[s_rows]
    tgt = np.asarray(target.vertices, np.float64)[t_rows]
    frame = pair_frames(src, tgt, seed, up, options)[0]  # on the same subsets, not drawn again
    d, j, cycle, keep = _kept(frame, src, tgt, seed, options.passes, options)
    conf = (np.exp(-(cycle / options.cycle_tolerance) ** 2)
            * np.exp(-(d / options.embedding_tolerance) ** 2))
    corr = PairCorrespondence(s_rows[keep], t_rows[j[keep]], conf[keep])
    return CanonicalMatch(corr, t_rows[j], s_rows, frame.yaw, frame.target_yaw)


def _kept(frame: PairFrame, src: np.ndarray, tgt: np.ndarray, seed: int, passes: int,
          options: CanonicalOptions):
    """Nearest target in canonical space for every source point, and which pass the checks."""
    return _checks(frame.embed(src, seed, passes),
                   frame.embed(tgt, seed + 100, passes, target=True), src, options)


def _checks(e_src: np.ndarray, e_tgt: np.ndarray, src: np.ndarray, options: CanonicalOptions):
    d, j = cKDTree(e_tgt).query(e_src)
    _, back = cKDTree(e_src).query(e_tgt[j])
    diameter = float(np.linalg.norm(np.ptp(src, axis=0)))
    cycle = np.linalg.norm(src[back] - src, axis=1) / diameter
    keep = (cycle < options.cycle_tolerance) & (d < options.embedding_tolerance)
    return d, j, cycle, keep


def _rows(n: int, limit: int, rng: np.random.Generator) -> np.ndarray:
    return np.arange(n) if n <= limit else np.sort(rng.choice(n, limit, replace=False))
