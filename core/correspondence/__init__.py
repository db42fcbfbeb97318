"""Correspondences between consecutive keyframes: given, same vertex order, or estimated.

``estimate_pair`` is what training calls for a pair that came without matches
(``estimate_correspondence``: its matches alone). The spectral matcher (``spectral``) serves
meshes and point clouds, handling articulation and left/right symmetry; the rigid matcher
(``rigid``) only pairs too small for a basis. A pair the spectral matcher refuses, one of
them a part of the other (``partial.is_partial_pair``; meshes, clouds or one of each), is
matched again by geodesically consistent anchors (``partial``). Which of the three found a
pair's matches is its ``method``, in ``PairMatches`` and the API's ``matches``. An estimate
that keeps too few matches is never replaced by a guess: ``resolve_correspondences`` trains
that pair without matches and says why (the default), or refuses the sequence
(``UnreliableMatches``) when the caller asked for that.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..keyframes import Keyframe, PairCorrespondence, Sequence, share_faces
from .partial import PartialMatch, is_partial_pair, partial_match
from .rigid import rigid_correspondence
from .spectral import (SpectralMatch, SpectralOptions, UnreliableMatches, require_reliable,
                       spectral_match)

__all__ = ["ANCHORS", "RIGID", "SPECTRAL", "PairEstimate", "PairMatches", "UnreliableMatches",
           "SAME_FACES", "estimate_correspondence", "estimate_pair", "match_summary",
           "resolve_correspondences", "rigid_correspondence", "spectral_match"]

MIN_SPECTRAL_POINTS = 200
# How a pair's estimated matches were found (``PairEstimate.method``).
SPECTRAL, ANCHORS, RIGID = "spectral map", "partial anchors", "rigid"


@dataclass
class PairEstimate:
    """What estimation found for one pair, and on which path.

    ``correspondence`` is what training uses, None when the pair is refused (``refusal``
    says why). ``spectral`` is the spectral map even when refused, and ``anchors`` the
    partial anchors where they were tried (a whole against a part, its spectral map
    refused), so that benchmarks and calibrations score each path as the service takes it.
    """

    correspondence: PairCorrespondence | None
    method: str | None                  # SPECTRAL, ANCHORS or RIGID; None when refused
    spectral: SpectralMatch | None = None   # None for pairs too small for a basis
    anchors: PartialMatch | None = None
    refusal: UnreliableMatches | None = None


def estimate_pair(source: Keyframe, target: Keyframe, seed: int = 0,
                  options: SpectralOptions = SpectralOptions()) -> PairEstimate:
    """The matches of one pair and the path that found them (``estimate_correspondence``)."""
    source, target = source.validated("source"), target.validated("target")
    if min(len(source.vertices), len(target.vertices)) < MIN_SPECTRAL_POINTS:
        return PairEstimate(rigid_correspondence(source, target, seed=seed), RIGID)
    match = spectral_match(source, target, seed=seed, options=options)
    try:
        require_reliable(match, options)
    except UnreliableMatches as refusal:
        # A whole against a part of it: the part's functional map cannot fit the whole's,
        # but distances along the surface survive the cut.
        if not is_partial_pair(source, target):
            return PairEstimate(None, None, match, refusal=refusal)
        part = partial_match(source, target)
        if not part.reliable:
            return PairEstimate(None, None, match, part, refusal)
        return PairEstimate(part.correspondence, ANCHORS, match, part)
    return PairEstimate(match.correspondence, SPECTRAL, match)


def estimate_correspondence(source: Keyframe, target: Keyframe, seed: int = 0,
                            options: SpectralOptions = SpectralOptions()) -> PairCorrespondence:
    """Sparse matches (source index, target index, confidence) for one pair; raises
    ``UnreliableMatches`` when they cannot be trusted."""
    estimate = estimate_pair(source, target, seed, options)
    if estimate.refusal is not None:
        raise estimate.refusal
    return estimate.correspondence


def resolve_correspondences(seq: Sequence, seed: int = 0,
                            on_pair: Callable[[int, int], None] | None = None,
                            refuse_unreliable: bool = False
                            ) -> tuple[Sequence, dict[int, str], dict[int, str]]:
    """Fill every pair that came without correspondences with estimated ones.

    Returns the filled sequence, the reasons of the pairs left without matches and, per pair
    that has estimated ones, the method that found them (``PairEstimate.method``). A pair
    whose estimate is unreliable is trained without matches (φ interpolates, V follows
    through the level-set coupling); with ``refuse_unreliable`` it raises
    ``UnreliableMatches`` instead. ``on_pair(i, n)`` is called before pair i of the n to
    estimate (a caller's heartbeat: one estimate takes seconds).
    """
    corr = list(seq.correspondences)
    reasons: dict[int, str] = {}
    methods: dict[int, str] = {}
    todo = [i for i, c in enumerate(corr) if c is None]
    for done, i in enumerate(todo):
        if on_pair is not None:
            on_pair(done, len(todo))
        estimate = estimate_pair(seq.keyframes[i], seq.keyframes[i + 1], seed=seed)
        if estimate.refusal is None:
            corr[i], methods[i] = estimate.correspondence, estimate.method
            continue
        if refuse_unreliable:
            raise estimate.refusal
        corr[i] = PairCorrespondence.none()
        reasons[i] = (f"estimated matches unreliable ({estimate.refusal.why}): trained "
                      f"without matches, so implicit meshes follow the shapes and carried "
                      f"points do not")
    return Sequence(seq.keyframes, seq.times, corr), reasons, methods


@dataclass(frozen=True)
class PairMatches:
    """What one pair was trained with: where its matches came from and how many there were."""

    pair: int
    origin: str                     # "given", "estimated" or "none"
    count: int
    mean_confidence: float | None   # None when the matches carry no confidences
    reason: str | None = None       # why a pair asked to be estimated has none
    method: str | None = None       # how estimated matches were found (``PairEstimate``)
    note: str | None = None         # advice for next time (``SAME_FACES``)

    def to_dict(self) -> dict:
        return {"pair": self.pair, "origin": self.origin, "count": self.count,
                "mean_confidence": self.mean_confidence, "reason": self.reason,
                "method": self.method, "note": self.note}


# Two meshes left to estimation that share their triangles are most likely registrations of
# one template, whose vertex order is their exact correspondence. Only the caller knows that
# the vertices also mean the same points, so it is said, not assumed.
SAME_FACES = ("the two keyframes have the same triangles, vertex for vertex: if they are "
              "registrations of one template (vertex i the same point of the shape in both), "
              "\"same_order\" (--same-order on the command line) gives exact matches and "
              "skips this estimate")


def match_summary(given: Sequence, resolved: Sequence,
                  reasons: dict[int, str] | None = None,
                  methods: dict[int, str] | None = None) -> list[PairMatches]:
    """One ``PairMatches`` per pair; ``given`` is the sequence before estimation filled it,
    ``reasons`` and ``methods`` what ``resolve_correspondences`` said of the pairs it left
    without matches and of those it estimated."""
    reasons, methods = reasons or {}, methods or {}
    out = []
    for i, (before, after) in enumerate(zip(given.correspondences, resolved.correspondences)):
        n = len(after)
        if i in reasons:
            origin = "none"
        else:
            origin = "estimated" if before is None else ("given" if n else "none")
        conf = None if after.confidence is None or n == 0 else \
            round(float(np.mean(after.confidence)), 4)
        note = SAME_FACES if before is None and share_faces(*given.keyframes[i:i + 2]) else None
        out.append(PairMatches(i, origin, n, conf, reasons.get(i),
                               methods.get(i) if origin == "estimated" else None, note))
    return out
