"""Keyframes, sequences and their validation; the joint normalisation of a sequence.

A keyframe is a mesh (vertices + triangles) or a point cloud (vertices only), each with
optional per-vertex normals. A sequence is K ≥ 2 keyframes at strictly increasing times with
optional correspondences for each consecutive pair. Everything a caller can get wrong is
refused here with an ``InvalidInput`` that says what is wrong.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .config import NORMALISED_HALF_EXTENT

MAX_VERTICES = 2_000_000
MAX_KEYFRAMES = 64


class InvalidInput(ValueError):
    """Input that cannot be trained on; the message is meant for the caller."""


@dataclass
class Keyframe:
    vertices: np.ndarray                 # (n, 3) float64
    faces: np.ndarray | None = None      # (m, 3) int64, or None for a point cloud
    normals: np.ndarray | None = None    # (n, 3) per-vertex normals, optional

    @property
    def is_mesh(self) -> bool:
        return self.faces is not None and len(self.faces) > 0

    def validated(self, name: str = "keyframe") -> "Keyframe":
        """Return a clean copy (float64 vertices, int64 faces), or raise InvalidInput."""
        v = np.asarray(self.vertices)
        if v.ndim != 2 or v.shape[1] != 3:
            raise InvalidInput(f"{name}: vertices must be an (n, 3) array, got shape {v.shape}")
        if not np.issubdtype(v.dtype, np.number):
            raise InvalidInput(f"{name}: vertices must be numbers")
        v = v.astype(np.float64)
        if len(v) < 4:
            raise InvalidInput(f"{name}: needs at least 4 points, got {len(v)}")
        if len(v) > MAX_VERTICES:
            raise InvalidInput(f"{name}: {len(v)} points exceed the limit of {MAX_VERTICES}")
        if not np.isfinite(v).all():
            raise InvalidInput(f"{name}: vertices contain NaN or infinite values")
        extent = v.max(0) - v.min(0)
        if float(extent.max()) <= 0.0:
            raise InvalidInput(f"{name}: all points coincide")
        if float(np.abs(v).max()) > 1e7:
            raise InvalidInput(f"{name}: coordinates exceed 1e7 in magnitude")
        faces = None
        if self.faces is not None and len(self.faces) > 0:
            f = np.asarray(self.faces)
            if f.ndim != 2 or f.shape[1] != 3 or not np.issubdtype(f.dtype, np.integer):
                raise InvalidInput(f"{name}: faces must be an (m, 3) integer array")
            f = f.astype(np.int64)
            if f.min() < 0 or f.max() >= len(v):
                raise InvalidInput(f"{name}: faces index vertices outside 0..{len(v) - 1}")
            areas = triangle_areas(v, f)
            if float(areas.sum()) <= 0.0:
                raise InvalidInput(f"{name}: every face has zero area")
            faces = f
        normals = None
        if self.normals is not None:
            n = np.asarray(self.normals, dtype=np.float64)
            if n.shape != v.shape:
                raise InvalidInput(f"{name}: normals must match vertices, shape {v.shape}")
            if not np.isfinite(n).all():
                raise InvalidInput(f"{name}: normals contain NaN or infinite values")
            normals = n
        return Keyframe(v, faces, normals)


@dataclass
class PairCorrespondence:
    """Matches between keyframe k (``source``) and k+1 (``target``), with a confidence each.

    No matches at all (``PairCorrespondence.none()``) is a deliberate choice: the pair is then
    trained without the matching term, V driven by φ alone through the level-set coupling.
    """

    source: np.ndarray                   # (M,) int64 indices into keyframe k
    target: np.ndarray                   # (M,) int64 indices into keyframe k+1
    confidence: np.ndarray | None = None # (M,) in (0, 1]

    def __len__(self) -> int:
        return len(self.source)

    @staticmethod
    def none() -> "PairCorrespondence":
        """No matches; given for a pair, it is trained without them (see the class docstring)."""
        return PairCorrespondence(np.zeros(0, np.int64), np.zeros(0, np.int64))

    def validated(self, n_source: int, n_target: int, name: str) -> "PairCorrespondence":
        src = np.asarray(self.source)
        tgt = np.asarray(self.target)
        if src.ndim != 1 or src.shape != tgt.shape:
            raise InvalidInput(f"{name}: source and target indices must be 1-D of equal length")
        if not (np.issubdtype(src.dtype, np.integer) and np.issubdtype(tgt.dtype, np.integer)):
            raise InvalidInput(f"{name}: indices must be integers")
        if len(src) == 0:
            return PairCorrespondence.none()
        if src.min() < 0 or src.max() >= n_source:
            raise InvalidInput(f"{name}: source index outside 0..{n_source - 1}")
        if tgt.min() < 0 or tgt.max() >= n_target:
            raise InvalidInput(f"{name}: target index outside 0..{n_target - 1}")
        conf = None
        if self.confidence is not None:
            conf = np.asarray(self.confidence, dtype=np.float64)
            if conf.shape != src.shape or not np.isfinite(conf).all() or (conf < 0).any():
                raise InvalidInput(f"{name}: confidences must be finite, ≥ 0, one per match")
        return PairCorrespondence(src.astype(np.int64), tgt.astype(np.int64), conf)

    @staticmethod
    def from_array(pairs: np.ndarray) -> "PairCorrespondence":
        """From an (M, 2) array of (index in k, index in k+1)."""
        a = np.asarray(pairs)
        if a.ndim != 2 or a.shape[1] != 2:
            raise InvalidInput(f"correspondences must be an (M, 2) array, got shape {a.shape}")
        if not np.issubdtype(a.dtype, np.integer):
            if not np.isfinite(a).all() or not np.all(a == np.round(a)):
                raise InvalidInput("correspondences must be integer indices")
            a = a.astype(np.int64)
        return PairCorrespondence(a[:, 0], a[:, 1])


@dataclass
class Sequence:
    keyframes: list[Keyframe]
    times: np.ndarray | None = None                      # (K,) strictly increasing
    correspondences: list[PairCorrespondence | None] = field(default_factory=list)

    def validated(self) -> "Sequence":
        k = len(self.keyframes)
        if k < 2:
            raise InvalidInput(f"a sequence needs at least 2 keyframes, got {k}")
        if k > MAX_KEYFRAMES:
            raise InvalidInput(f"{k} keyframes exceed the limit of {MAX_KEYFRAMES}")
        frames = [kf.validated(f"keyframe {i}") for i, kf in enumerate(self.keyframes)]
        times = default_times(k) if self.times is None else np.asarray(self.times, np.float64)
        if times.shape != (k,):
            raise InvalidInput(f"expected {k} keyframe times, got {times.size}")
        if not np.isfinite(times).all():
            raise InvalidInput("keyframe times must be finite")
        if (np.diff(times) <= 0).any():
            raise InvalidInput("keyframe times must be strictly increasing")
        corr = list(self.correspondences) + [None] * (k - 1 - len(self.correspondences))
        if len(corr) != k - 1:
            raise InvalidInput(f"expected at most {k - 1} correspondence sets, got {len(corr)}")
        checked = [
            None if c is None else c.validated(len(frames[i].vertices),
                                               len(frames[i + 1].vertices),
                                               f"correspondences {i}->{i + 1}")
            for i, c in enumerate(corr)
        ]
        return Sequence(frames, times, checked)


def default_times(k: int) -> np.ndarray:
    """Evenly spaced keyframe times on [0, 1]."""
    return np.linspace(0.0, 1.0, k)


def same_order_correspondence(a: Keyframe, b: Keyframe) -> PairCorrespondence:
    """Dense matches for keyframes that share vertex order (registrations)."""
    if len(a.vertices) != len(b.vertices):
        raise InvalidInput(
            f"same vertex order needs equal vertex counts, got {len(a.vertices)} and "
            f"{len(b.vertices)}")
    idx = np.arange(len(a.vertices), dtype=np.int64)
    return PairCorrespondence(idx, idx.copy())


def share_faces(a: Keyframe, b: Keyframe) -> bool:
    """Whether two meshes have the same vertex count and the same triangles, vertex for vertex:
    what registrations of one template have (and the sign that their vertex order may be
    shared; nothing here can tell that the vertices also mean the same points)."""
    return (a.is_mesh and b.is_mesh and len(a.vertices) == len(b.vertices)
            and np.array_equal(a.faces, b.faces))


def subsample_correspondence(corr: PairCorrespondence, fraction: float,
                             rng: np.random.Generator) -> PairCorrespondence:
    """Keep a random ``fraction`` of the matches (at least one, unless there are none)."""
    if not 0.0 < fraction <= 1.0:
        raise InvalidInput(f"correspondence fraction must be in (0, 1], got {fraction}")
    if len(corr) == 0:
        return corr
    m = max(1, int(round(len(corr) * fraction)))
    keep = np.sort(rng.choice(len(corr), size=m, replace=False))
    conf = None if corr.confidence is None else corr.confidence[keep]
    return PairCorrespondence(corr.source[keep], corr.target[keep], conf)


@dataclass(frozen=True)
class Normalisation:
    """x_normalised = (x − centre) · scale, shared by every keyframe of a sequence."""

    centre: np.ndarray
    scale: float

    @staticmethod
    def fit(keyframes: list[Keyframe]) -> "Normalisation":
        pts = np.concatenate([kf.vertices for kf in keyframes])
        lo, hi = pts.min(0), pts.max(0)
        centre = 0.5 * (lo + hi)
        half = float(0.5 * (hi - lo).max())
        return Normalisation(centre, NORMALISED_HALF_EXTENT / half)

    def forward(self, x: np.ndarray) -> np.ndarray:
        return (np.asarray(x, np.float64) - self.centre) * self.scale

    def inverse(self, x: np.ndarray) -> np.ndarray:
        return np.asarray(x, np.float64) / self.scale + self.centre


def triangle_areas(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """The area of each triangle of faces ``f`` over vertices ``v``."""
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
