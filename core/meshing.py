"""The zero level set of φ at time t as a triangle mesh, evaluated coarse-to-fine.

φ is evaluated on a coarse lattice (every ``coarse``-th node) first; only the coarse cells
that can contain the surface (a sign change, or |φ| within the cell's reach, φ being close to
a distance function) are refined at full resolution, everything else is trilinearly filled
from the coarse values (same signs, so marching cubes sees no surface there). The cost follows
the surface area rather than the volume.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from scipy import ndimage
from scipy.spatial import ConvexHull, QhullError
from skimage import measure

from .advect import advect_normalised, check_carried
from .components import keep_components
from .model import ShapeModel

CHUNK = 131072
MAX_RESOLUTION = 512


@dataclass
class MeshStats:
    resolution: tuple[int, int, int]
    evaluated: int      # φ evaluations, coarse and fine
    dense: int          # what a dense grid would have cost


@torch.inference_mode()
def _phi_on(model: ShapeModel, pts: np.ndarray, pair: int, s: float) -> np.ndarray:
    out = np.empty(len(pts), dtype=np.float32)
    net = model.net
    for lo in range(0, len(pts), CHUNK):
        x = torch.from_numpy(pts[lo:lo + CHUNK])
        out[lo:lo + CHUNK] = net.phi(x, torch.tensor(s), model.code(pair, len(x))).numpy()
    return out


def _motion_box(model: ShapeModel, t: float, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """Bounding box of the nearest keyframe carried to t by the flow, padded.

    Within a pair trained without matches the flow does not say where the surface went, so
    the box holds both of the pair's keyframes instead.
    """
    pair, _ = model.timeline.locate(t)
    if pair in model.unmatched_pairs:
        moved = model.normalisation.forward(np.concatenate(
            [model.keyframes[pair].vertices, model.keyframes[pair + 1].vertices]))
    else:
        k = model.timeline.nearest_keyframe(t)
        verts = model.keyframes[k].vertices
        x = torch.as_tensor(model.normalisation.forward(verts[box_rows(verts)]),
                            dtype=torch.float32)
        moved = advect_normalised(model, x, float(model.timeline.times[k]), t).numpy()
    lo, hi = moved.min(0), moved.max(0)
    pad = margin * float((hi - lo).max()) + 1e-3
    return lo - pad, hi + pad


def box_rows(verts: np.ndarray, sample: int = 2000) -> np.ndarray:
    """Rows that stand for a keyframe when its box is carried: an even sample and its hull.

    The sample alone can miss a thin extremity (a fingertip, the tip of a held tool) that
    then falls outside the box and is clipped; the convex hull's vertices are the points
    that can bound the box, so they are always kept.
    """
    take = np.linspace(0, len(verts) - 1, min(len(verts), sample)).astype(np.int64)
    try:
        hull = ConvexHull(verts).vertices
    except QhullError:  # flat or degenerate input: every point may be extreme
        hull = np.arange(len(verts)) if len(verts) <= 4 * sample else take
    return np.union1d(take, hull)


def implicit_mesh_normalised(model: ShapeModel, t: float, resolution: int = 128,
                             coarse: int = 4) -> tuple[np.ndarray, np.ndarray, MeshStats]:
    """Marching cubes of φ(·, t) in normalised space (t inside the keyframe range)."""
    if not 8 <= resolution <= MAX_RESOLUTION:
        raise ValueError(f"resolution must be in 8..{MAX_RESOLUTION}")
    pair, s = model.timeline.locate(t)
    lo, hi = _motion_box(model, t, margin=0.08)
    h = float((hi - lo).max()) / (resolution - 1)
    n_coarse = np.ceil((hi - lo) / (h * coarse)).astype(int) + 1
    dims = (n_coarse - 1) * coarse + 1
    axes = [lo[i] + h * np.arange(dims[i]) for i in range(3)]
    c_axes = [a[::coarse] for a in axes]
    cgrid = np.stack(np.meshgrid(*c_axes, indexing="ij"), -1).reshape(-1, 3).astype(np.float32)
    phi_c = _phi_on(model, cgrid, pair, s).reshape(tuple(n_coarse))

    # A coarse cell may hold surface if its corners change sign or come within its diagonal.
    corners = [phi_c[i:i + n_coarse[0] - 1, j:j + n_coarse[1] - 1, k:k + n_coarse[2] - 1]
               for i in (0, 1) for j in (0, 1) for k in (0, 1)]
    cmin = np.minimum.reduce(corners)
    cmax = np.maximum.reduce(corners)
    reach = 1.2 * np.sqrt(3.0) * coarse * h
    active = (cmin <= 0) & (cmax >= 0) | (np.minimum(np.abs(cmin), np.abs(cmax)) < reach)

    grid = torch.nn.functional.interpolate(
        torch.from_numpy(phi_c)[None, None], size=tuple(int(d) for d in dims),
        mode="trilinear", align_corners=True)[0, 0].numpy()
    fine = np.zeros(tuple(dims), dtype=bool)
    rep = active.repeat(coarse, 0).repeat(coarse, 1).repeat(coarse, 2)
    fine[:rep.shape[0], :rep.shape[1], :rep.shape[2]] = rep
    fine = ndimage.binary_dilation(fine, iterations=1)
    idx = np.nonzero(fine)
    pts = np.stack([axes[0][idx[0]], axes[1][idx[1]], axes[2][idx[2]]], -1).astype(np.float32)
    grid[idx] = _phi_on(model, pts, pair, s)
    stats = MeshStats(tuple(int(d) for d in dims), int(cgrid.shape[0] + len(pts)),
                      int(np.prod(dims)))
    if not (grid.min() < 0.0 < grid.max()):
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), stats
    verts, faces, _, _ = measure.marching_cubes(grid, 0.0, spacing=(h, h, h),
                                                gradient_direction="descent")  # outward normals for φ < 0 inside
    return verts + lo, faces.astype(np.int64), stats


def implicit_mesh(model: ShapeModel, t: float, resolution: int = 128,
                  components: str = "supported",
                  max_point_steps: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Mesh of the zero level set at caller time t, in caller coordinates; ``components``
    says which of its pieces to keep (``core.components``).

    Outside the keyframe range φ was never trained, so the mesh at the nearest end is
    extracted and carried on by the velocity field (method of characteristics on its vertices);
    that raises ``UnmatchedPairs`` when the end pair was trained without matches.
    """
    tl = model.timeline
    t_mesh = min(max(t, tl.start), tl.end)
    check_carried(model, t_mesh, t)
    verts, faces, _ = implicit_mesh_normalised(model, t_mesh, resolution)
    verts, faces = keep_components(model, t_mesh, verts, faces, components)
    if t != t_mesh and len(verts):
        verts = advect_normalised(model, torch.as_tensor(verts, dtype=torch.float32),
                                  t_mesh, t, max_point_steps=max_point_steps).numpy()
    return model.normalisation.inverse(verts), faces

