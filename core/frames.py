"""What a caller asks of a trained sequence: its shape at time t, in one of three kinds.

- ``points``: the points of a keyframe (the nearest one in time by default) carried to t;
- ``mesh``: the zero level set of φ at t (any topology; the pieces the carried keyframes
  support, ``core.components``);
- ``advected``: the nearest keyframe's surface, its own connectivity moved by V (constant
  topology: for animation and for high-resolution scans). A point-cloud keyframe's surface
  is φ's zero level set at its time (``keyframe_surface``).

The kinds that carry points raise ``UnmatchedPairs`` (see ``advect``) on a path through a
pair trained without matches.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

from .advect import advect
from .meshing import implicit_mesh
from .model import ShapeModel

KINDS = ("mesh", "points", "advected")
MAX_KEPT_SURFACES = 8  # cloud keyframe surfaces kept per model (keyframe × resolution)
_SURFACES_LOCK = threading.Lock()


def default_kind(model: ShapeModel) -> str:
    """What a caller who names no kind gets: the advected mesh where it exists, else φ's.

    Where every pair was trained with matches, the advected mesh is the more faithful
    output (README, measured at the captured in-betweens of a 13k-vertex mocap pair): for
    mesh keyframes Chamfer 0.75× and SAσ 1.12× linear interpolation's, against 0.62× and
    4.2–6.6× for the 128³ implicit mesh, and done sooner in training; for the pair's bare
    clouds, φ's keyframe surface carried by V has 0.50–0.59× the implicit mesh's Chamfer
    distance. A pair trained without matches carries no points, so it gets the implicit
    mesh.
    """
    return kind_for(bool(model.unmatched_pairs))


def kind_for(unmatched: bool) -> str:
    """``default_kind`` from what is known of a sequence without its model."""
    return "mesh" if unmatched else "advected"


def keyframe_surface(model: ShapeModel, k: int, resolution: int = 128,
                     components: str = "supported") -> tuple[np.ndarray, np.ndarray]:
    """Keyframe k as a surface (caller coordinates): its own mesh, or for a point cloud
    φ's zero level set at its time, extracted once per resolution and kept on the model.

    At a keyframe φ is fitted to that keyframe's own samples, so its zero set there is the
    best surface the cloud has (CD 6–14 ×10⁻⁴ at the keys of the 13k-vertex body's bare
    clouds, against 36–152 for φ between them); carried by V it keeps much of that fidelity.
    """
    kf = model.keyframes[k]
    if kf.is_mesh:
        return kf.vertices, kf.faces
    key = (k, resolution, components)
    # A served model is shared by the API's threads: the bookkeeping is locked, the
    # extraction is not (two threads may at worst both extract the same surface once).
    with _SURFACES_LOCK:
        surface = model.surfaces.pop(key, None)
        if surface is not None:
            model.surfaces[key] = surface  # most recently used last
    if surface is None:
        surface = implicit_mesh(model, float(model.timeline.times[k]), resolution, components)
        with _SURFACES_LOCK:
            model.surfaces[key] = surface
            while len(model.surfaces) > MAX_KEPT_SURFACES:  # must not grow unbounded
                model.surfaces.pop(next(iter(model.surfaces)))
    return surface


@dataclass
class Frame:
    t: float
    kind: str
    vertices: np.ndarray               # (n, 3) caller coordinates
    faces: np.ndarray | None           # (m, 3) or None for points
    extrapolated: bool
    source_keyframe: int | None = None


def frame_at(model: ShapeModel, t: float, kind: str | None = None, resolution: int = 128,
             components: str = "supported", source_keyframe: int | None = None,
             max_point_steps: int | None = None) -> Frame:
    """The shape at t (``default_kind`` when no kind is named); ``components``: which pieces
    of φ's zero set a mesh keeps (``core.components``); ``max_point_steps`` bounds the
    integration (``TooMuchWork``)."""
    kind = default_kind(model) if kind is None else kind
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {', '.join(KINDS)}")
    if not np.isfinite(t):
        raise ValueError("t must be finite")
    extrapolated = model.timeline.is_extrapolated(t)
    if kind == "mesh":
        verts, faces = implicit_mesh(model, t, resolution, components, max_point_steps)
        return Frame(t, kind, verts, faces, extrapolated)
    k = model.timeline.nearest_keyframe(t) if source_keyframe is None else source_keyframe
    if not 0 <= k < len(model.keyframes):
        raise ValueError(f"source keyframe must be in 0..{len(model.keyframes) - 1}")
    if kind == "advected":
        start, faces = keyframe_surface(model, k, resolution, components)
    else:
        start, faces = model.keyframes[k].vertices, None
    verts = advect(model, start, float(model.timeline.times[k]), t,
                   max_point_steps=max_point_steps)
    return Frame(t, kind, verts, faces, extrapolated, k)


def deform(model: ShapeModel, points: np.ndarray, keyframe: int, t: float) -> np.ndarray:
    """Carry caller points aligned with ``keyframe`` (e.g. an untrained scan) to time t."""
    if not 0 <= keyframe < len(model.keyframes):
        raise ValueError(f"keyframe must be in 0..{len(model.keyframes) - 1}")
    return advect(model, points, float(model.timeline.times[keyframe]), t)
