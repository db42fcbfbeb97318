"""Which connected pieces of φ's zero level set are the shape at time t.

Between the keyframes φ can have zero sets in empty space: only the eikonal and surface-area
terms reach there, and nothing asks |φ| to be large (docs/method.md, *Networks*). The
level-set equation says what the surface at t is: the keyframes' surfaces carried there by
V. So by default (``supported``) a piece of the mesh is kept only where points of the
pair's two keyframes, carried to t, lie on it; a piece a median of more than ``REACH`` of
their extent away from every carried point is dropped, the largest piece never. A limb
that φ lets go of its body lies on the carried surface and is kept: it is the model's
shape, not an artefact of meshing. ``all`` keeps every piece, ``largest`` only the largest
(what the authors' code does, which drops the object of a topology change).
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial import cKDTree

from .advect import advect_normalised
from .config import MESH_COMPONENTS as COMPONENTS
from .keyframes import triangle_areas
from .mesh_operators import face_components
from .model import ShapeModel

SUPPORT_POINTS = 4000  # per keyframe: enough to cover a body, cheap to carry (≈10 ms)
# A round share, not fitted: about 9 cm for a standing 1.7 m body. On the benchmark body's
# sequence (2026-12-25) the pieces of its mesh lay a median of 0.4–1.4 cm from the carried
# points and those in empty space 18–32 cm, a wide margin on either side.
REACH = 0.05


def keep_components(model: ShapeModel, t: float, verts: np.ndarray, faces: np.ndarray,
                    components: str = "supported") -> tuple[np.ndarray, np.ndarray]:
    """The pieces of a normalised mesh at caller time t (within the keyframes) asked for."""
    if components not in COMPONENTS:
        raise ValueError(f"components must be one of {', '.join(COMPONENTS)}")
    if components == "all" or not len(faces):
        return verts, faces
    labels, areas = _pieces(verts, faces)
    if len(areas) == 1:
        return verts, faces
    largest = int(np.argmax(areas))
    if components == "largest":
        return _subset(verts, faces, labels == largest)
    support = support_points(model, t)
    if support is None:
        return verts, faces
    return supported(verts, faces, support, labels, largest)


def supported(verts: np.ndarray, faces: np.ndarray, support: np.ndarray,
              labels: np.ndarray | None = None, largest: int | None = None,
              reach: float = REACH) -> tuple[np.ndarray, np.ndarray]:
    """The mesh without its pieces (the largest excepted) whose vertices lie a median of
    more than ``reach`` × the support's bounding-box diagonal from every support point."""
    if labels is None or largest is None:
        labels, areas = _pieces(verts, faces)
        largest = int(np.argmax(areas))
    others = labels != largest
    if not others.any():
        return verts, faces
    limit = reach * float(np.linalg.norm(support.max(0) - support.min(0)))
    dist = np.zeros(len(verts))
    dist[others] = cKDTree(support).query(verts[others])[0]
    order = np.argsort(labels, kind="stable")
    bounds = np.flatnonzero(np.diff(labels[order])) + 1
    far = [int(labels[group[0]]) for group in np.split(order, bounds)
           if labels[group[0]] != largest and np.median(dist[group]) > limit]
    if not far:
        return verts, faces
    return _subset(verts, faces, ~np.isin(labels, far))


def support_points(model: ShapeModel, t: float) -> np.ndarray | None:
    """Points of the keyframes either side of t carried to t (normalised), or None where the
    pair was trained without matches (its flow does not say where the surface went)."""
    tl = model.timeline
    pair, _ = tl.locate(t)
    ends = [k for k in (pair, pair + 1) if float(tl.times[k]) == t]
    if ends:  # at a keyframe, its own points are the surface
        return _sample(model, ends[0])
    if pair in model.unmatched_pairs:
        return None
    carried = [advect_normalised(model, torch.as_tensor(_sample(model, k), dtype=torch.float32),
                                 float(tl.times[k]), t).numpy() for k in (pair, pair + 1)]
    return np.concatenate(carried)


def _sample(model: ShapeModel, k: int) -> np.ndarray:
    verts = model.keyframes[k].vertices
    take = np.linspace(0, len(verts) - 1, min(len(verts), SUPPORT_POINTS)).astype(np.int64)
    return model.normalisation.forward(verts[take]).astype(np.float32)


def _pieces(verts: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each vertex's connected piece, and each piece's area."""
    labels = face_components(len(verts), faces)
    return labels, np.bincount(labels[faces[:, 0]], weights=triangle_areas(verts, faces),
                               minlength=labels.max() + 1)


def _subset(verts: np.ndarray, faces: np.ndarray, keep: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray]:
    """The vertices where ``keep`` holds and the faces among them, renumbered."""
    index = np.cumsum(keep) - 1
    kept_faces = faces[keep[faces[:, 0]]]
    return verts[keep], index[kept_faces].astype(np.int64)
