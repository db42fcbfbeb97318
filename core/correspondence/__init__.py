"""Correspondences between consecutive keyframes: given, same vertex order, or estimated.

``estimate_correspondence`` is what training calls for a pair that came without matches:
the spectral matcher (``spectral``) for meshes and point clouds, which handles articulation
and left/right symmetry; the rigid matcher (``rigid``) only when the spectral one cannot run
(too few points for a basis). A pair the spectral matcher refuses, one of them a part of
the other (``partial.is_partial_pair``; meshes, clouds or one of each), is matched again by
geodesically consistent anchors (``partial``). An estimate that keeps too few matches is
never replaced by a guess: ``resolve_correspondences`` trains that pair without matches and
says why (the default), or refuses the sequence (``UnreliableMatches``) when the caller
asked for that.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..keyframes import Keyframe, PairCorrespondence, Sequence
from .partial import is_partial_pair, partial_match
from .rigid import rigid_correspondence
from .spectral import SpectralOptions, UnreliableMatches, require_reliable, spectral_match

__all__ = ["PairMatches", "UnreliableMatches", "estimate_correspondence", "match_summary",
           "resolve_correspondences", "rigid_correspondence", "spectral_match"]

MIN_SPECTRAL_POINTS = 200


def estimate_correspondence(source: Keyframe, target: Keyframe, seed: int = 0,
                            options: SpectralOptions = SpectralOptions()) -> PairCorrespondence:
    """Sparse matches (source index, target index, confidence) for one pair."""
    source, target = source.validated("source"), target.validated("target")
    if min(len(source.vertices), len(target.vertices)) < MIN_SPECTRAL_POINTS:
        return rigid_correspondence(source, target, seed=seed)
    match = spectral_match(source, target, seed=seed, options=options)
    try:
        require_reliable(match, options)
    except UnreliableMatches:
        # A whole against a part of it: the part's functional map cannot fit the whole's,
        # but distances along the surface survive the cut.
        if not is_partial_pair(source, target):
            raise
        part = partial_match(source, target)
        if not part.reliable:
            raise
        return part.correspondence
    return match.correspondence


def resolve_correspondences(seq: Sequence, seed: int = 0,
                            on_pair: Callable[[int, int], None] | None = None,
                            refuse_unreliable: bool = False) -> tuple[Sequence, dict[int, str]]:
    """Fill every pair that came without correspondences with estimated ones.

    A pair whose estimate is unreliable is trained without matches (φ interpolates, V follows
    through the level-set coupling), and the returned reasons say so per pair; with
    ``refuse_unreliable`` it raises ``UnreliableMatches`` instead. ``on_pair(i, n)`` is called
    before pair i of the n to estimate (a caller's heartbeat: one estimate takes seconds).
    """
    corr = list(seq.correspondences)
    reasons: dict[int, str] = {}
    todo = [i for i, c in enumerate(corr) if c is None]
    for done, i in enumerate(todo):
        if on_pair is not None:
            on_pair(done, len(todo))
        try:
            corr[i] = estimate_correspondence(seq.keyframes[i], seq.keyframes[i + 1], seed=seed)
        except UnreliableMatches as exc:
            if refuse_unreliable:
                raise
            corr[i] = PairCorrespondence.none()
            reasons[i] = (f"estimated matches unreliable ({exc.why}): trained without "
                          f"matches, so implicit meshes follow the shapes and carried points "
                          f"do not")
    return Sequence(seq.keyframes, seq.times, corr), reasons


@dataclass(frozen=True)
class PairMatches:
    """What one pair was trained with: where its matches came from and how many there were."""

    pair: int
    origin: str                     # "given", "estimated" or "none"
    count: int
    mean_confidence: float | None   # None when the matches carry no confidences
    reason: str | None = None       # why a pair asked to be estimated has none

    def to_dict(self) -> dict:
        return {"pair": self.pair, "origin": self.origin, "count": self.count,
                "mean_confidence": self.mean_confidence, "reason": self.reason}


def match_summary(given: Sequence, resolved: Sequence,
                  reasons: dict[int, str] | None = None) -> list[PairMatches]:
    """One ``PairMatches`` per pair; ``given`` is the sequence before estimation filled it,
    ``reasons`` what ``resolve_correspondences`` said of the pairs it left without matches."""
    reasons = reasons or {}
    out = []
    for i, (before, after) in enumerate(zip(given.correspondences, resolved.correspondences)):
        n = len(after)
        if i in reasons:
            origin = "none"
        else:
            origin = "estimated" if before is None else ("given" if n else "none")
        conf = None if after.confidence is None or n == 0 else \
            round(float(np.mean(after.confidence)), 4)
        out.append(PairMatches(i, origin, n, conf, reasons.get(i)))
    return out
