"""A whole shape against a single depth view is matched on the part the view's camera sees.

A functional map between a whole body and one view of it has nothing to map the unseen back
onto, and its basis does not fit the view's (measured on the 13k-vertex body, a template mesh
against the depth scan of the next key: 48–54% of the kept matches right, where two scans of
one camera keep 78%). A depth view shows its camera: its outward normals all lean towards
it, while a closed surface's cancel (the mean normal of a closed surface is zero). So the
whole side is cut down to what a camera there would see (hidden point removal, Katz et al.
2007) and the two views are matched, as two scans of one camera are.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull, cKDTree

from ..keyframes import Keyframe

# Length of the mean unit normal: closed procedural figures 0.02–0.05 (also with an object
# beside them), plane cuts up to 0.22, procedural depth views 0.15–0.64, the benchmark's
# whole body 0.01 and its scans 0.73. A view is cut from the whole only on a clear case.
CLOSED = 0.1
VIEW = 0.3
CAMERA_DISTANCE = 2.0  # × the view's extent, along its mean normal


def openness(normals: np.ndarray) -> float:
    """How one-sided the surface is: 0 for a closed surface, near 1 for a flat patch."""
    return float(np.linalg.norm(np.mean(normals, axis=0)))


def camera_of(view: Keyframe) -> np.ndarray:
    """Where a camera that saw this view stood, near enough to see the same side."""
    p = np.asarray(view.vertices, np.float64)
    direction = np.mean(view.normals, axis=0)
    direction = direction / np.linalg.norm(direction)
    return p.mean(0) + direction * CAMERA_DISTANCE * float(np.linalg.norm(np.ptp(p, axis=0)))


def hidden_point_removal(points: np.ndarray, camera: np.ndarray) -> np.ndarray:
    """Which points a camera at ``camera`` sees (Katz et al. 2007): flipped about a large
    sphere around the camera, the visible points are those on the convex hull."""
    q = points - camera
    norm = np.linalg.norm(q, axis=1, keepdims=True)
    radius = norm.max() * 10 ** 2.5
    flipped = q + 2 * (radius - norm) * q / norm
    hull = ConvexHull(np.vstack([flipped, np.zeros(3)]))
    visible = np.zeros(len(q), bool)
    visible[hull.vertices[hull.vertices < len(q)]] = True
    return visible


def widened(points: np.ndarray, visible: np.ndarray, facing: np.ndarray) -> np.ndarray:
    """Hidden point removal alone keeps a sparse subset of a random sample's visible surface:
    add the points that face the camera within three sample spacings of a visible one."""
    d, _ = cKDTree(points[visible]).query(points)
    spacing = np.median(cKDTree(points).query(points, 2)[0][:, 1])
    return facing & (d < 3 * spacing) | visible


def seen_from(points: np.ndarray, normals: np.ndarray, camera: np.ndarray) -> np.ndarray:
    """Which points a camera at ``camera`` sees, widened (``widened``) on a random sample."""
    facing = np.einsum("ij,ij->i", normals, camera - points) > 0
    return widened(points, hidden_point_removal(points, camera), facing)


def surface_kind(normals: np.ndarray) -> str:
    """What a bare cloud is, by its oriented normals: ``"whole"`` (a closed surface),
    ``"view"`` (what one camera saw) or ``"cut"`` (neither clearly: a plane cut, a part)."""
    side = openness(normals)
    return "whole" if side < CLOSED else "view" if side > VIEW else "cut"


def as_seen(whole: Keyframe, view: Keyframe) -> tuple[Keyframe, np.ndarray]:
    """The part of ``whole`` that the camera of ``view`` would see, and its rows in whole."""
    p = np.asarray(whole.vertices, np.float64)
    rows = np.flatnonzero(seen_from(p, whole.normals, camera_of(view)))
    return Keyframe(p[rows], None, whole.normals[rows]), rows
