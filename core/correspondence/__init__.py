"""Correspondences between consecutive keyframes: given, same vertex order, or estimated.

``estimate_correspondence`` is what training calls for a pair that came without matches:
the spectral matcher (``spectral``) for meshes and point clouds, which handles articulation
and left/right symmetry; the rigid matcher (``rigid``) only when the spectral one cannot run
(too few points for a basis) or keeps too little.
"""

from __future__ import annotations

from ..keyframes import InvalidInput, Keyframe, PairCorrespondence, Sequence
from .rigid import rigid_correspondence
from .spectral import SpectralOptions, spectral_match

__all__ = ["estimate_correspondence", "resolve_correspondences", "rigid_correspondence",
           "spectral_match"]

MIN_SPECTRAL_POINTS = 200


def estimate_correspondence(source: Keyframe, target: Keyframe, seed: int = 0,
                            options: SpectralOptions = SpectralOptions()) -> PairCorrespondence:
    """Sparse matches (source index, target index, confidence) for one pair."""
    _check(source, "source")
    _check(target, "target")
    if min(len(source.vertices), len(target.vertices)) < MIN_SPECTRAL_POINTS:
        return rigid_correspondence(source, target, seed=seed)
    return spectral_match(source, target, seed=seed, options=options).correspondence


def resolve_correspondences(seq: Sequence, seed: int = 0) -> Sequence:
    """Fill every pair that came without correspondences with estimated ones."""
    corr = list(seq.correspondences)
    for i, c in enumerate(corr):
        if c is None:
            corr[i] = estimate_correspondence(seq.keyframes[i], seq.keyframes[i + 1], seed=seed)
    return Sequence(seq.keyframes, seq.times, corr)


def _check(kf: Keyframe, name: str) -> None:
    import numpy as np
    v = np.asarray(kf.vertices, np.float64)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) < 4:
        raise InvalidInput(f"{name}: needs at least 4 points with 3 coordinates to match")
    if not np.isfinite(v).all():
        raise InvalidInput(f"{name}: points contain NaN or infinite values")
