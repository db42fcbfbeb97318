"""Correspondences between consecutive keyframes: given, same vertex order, or estimated."""

from __future__ import annotations

from ..keyframes import Sequence
from .rigid import estimate_correspondence

__all__ = ["estimate_correspondence", "resolve_correspondences"]


def resolve_correspondences(seq: Sequence, seed: int = 0) -> Sequence:
    """Fill every pair that came without correspondences with estimated ones."""
    corr = list(seq.correspondences)
    for i, c in enumerate(corr):
        if c is None:
            corr[i] = estimate_correspondence(seq.keyframes[i], seq.keyframes[i + 1], seed=seed)
    return Sequence(seq.keyframes, seq.times, corr)
