"""What a caller asks of a trained sequence: its shape at time t, in one of three kinds.

- ``points``: the points of a keyframe (the nearest one in time by default) carried to t;
- ``mesh``: the zero level set of φ at t (any topology; every component unless asked);
- ``advected``: the nearest keyframe's mesh, its own connectivity moved by V (constant
  topology: for animation and for high-resolution scans).

The kinds that carry points raise ``UnmatchedPairs`` (see ``advect``) on a path through a
pair trained without matches.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .advect import advect
from .meshing import implicit_mesh
from .model import ShapeModel

KINDS = ("mesh", "points", "advected")


def default_kind(model: ShapeModel) -> str:
    """What a caller who names no kind gets: the advected mesh where it exists, else φ's.

    Where the keyframes are meshes and every pair was trained with matches, the advected
    mesh is the more faithful output (measured on a 13k-vertex mocap pair at the captured
    in-betweens: Chamfer 0.75× and SAσ 1.12× linear interpolation's, against 0.62× and
    4.2–6.6× for the 128³ implicit mesh; README) and it is done sooner in training. Point
    clouds have no faces to advect, and a pair trained without matches carries no points,
    so those get the implicit mesh.
    """
    return kind_for(all(kf.is_mesh for kf in model.keyframes), bool(model.unmatched_pairs))


def kind_for(meshes: bool, unmatched: bool) -> str:
    """``default_kind`` from what is known of a sequence without its model."""
    return "advected" if meshes and not unmatched else "mesh"


@dataclass
class Frame:
    t: float
    kind: str
    vertices: np.ndarray               # (n, 3) caller coordinates
    faces: np.ndarray | None           # (m, 3) or None for points
    extrapolated: bool
    source_keyframe: int | None = None


def frame_at(model: ShapeModel, t: float, kind: str | None = None, resolution: int = 128,
             largest_only: bool = False, source_keyframe: int | None = None,
             max_point_steps: int | None = None) -> Frame:
    """The shape at t (``default_kind`` when no kind is named); ``max_point_steps`` bounds
    the integration (``TooMuchWork``)."""
    kind = default_kind(model) if kind is None else kind
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {', '.join(KINDS)}")
    if not np.isfinite(t):
        raise ValueError("t must be finite")
    extrapolated = model.timeline.is_extrapolated(t)
    if kind == "mesh":
        verts, faces = implicit_mesh(model, t, resolution, largest_only, max_point_steps)
        return Frame(t, kind, verts, faces, extrapolated)
    k = model.timeline.nearest_keyframe(t) if source_keyframe is None else source_keyframe
    if not 0 <= k < len(model.keyframes):
        raise ValueError(f"source keyframe must be in 0..{len(model.keyframes) - 1}")
    kf = model.keyframes[k]
    verts = advect(model, kf.vertices, float(model.timeline.times[k]), t,
                   max_point_steps=max_point_steps)
    faces = kf.faces if kind == "advected" else None
    return Frame(t, kind, verts, faces, extrapolated, k)


def deform(model: ShapeModel, points: np.ndarray, keyframe: int, t: float) -> np.ndarray:
    """Carry caller points aligned with ``keyframe`` (e.g. an untrained scan) to time t."""
    if not 0 <= keyframe < len(model.keyframes):
        raise ValueError(f"keyframe must be in 0..{len(model.keyframes) - 1}")
    return advect(model, points, float(model.timeline.times[keyframe]), t)
