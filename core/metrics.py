"""The paper's evaluation metrics, with our exact choices (docs/metrics.md restates them).

- CD: mean squared nearest-neighbour distance a→b plus b→a, on ``n`` area-uniform samples of
  each surface (points are used as they are when a shape has no faces);
- HD: the larger of the two one-sided maximum nearest-neighbour distances, same samples;
- SAσ: √(Σ_t (A_t − Ā)² / N) over N+1 meshes (the paper's N denominator);
- vertex RMSE / P-RMSE: √(mean_i ‖x_i − y_i‖²) for points in correspondence.
Units are those of the inputs (metres for the bundled data); tables state any ×10^k scaling.
"""

from __future__ import annotations

import numpy as np
import trimesh
from scipy.spatial import cKDTree


def surface_samples(vertices: np.ndarray, faces: np.ndarray | None, n: int,
                    seed: int = 0) -> np.ndarray:
    if faces is None or len(faces) == 0:
        v = np.asarray(vertices)
        if len(v) <= n:
            return v
        return v[np.random.default_rng(seed).choice(len(v), n, replace=False)]
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    pts, _ = trimesh.sample.sample_surface(mesh, n, seed=seed)
    return np.asarray(pts)


def _one_sided(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    d, _ = cKDTree(b).query(a)
    return d


def chamfer_hausdorff(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """(CD, HD) between two point samples."""
    dab = _one_sided(a, b)
    dba = _one_sided(b, a)
    return float((dab ** 2).mean() + (dba ** 2).mean()), float(max(dab.max(), dba.max()))


def mesh_chamfer_hausdorff(va: np.ndarray, fa: np.ndarray | None, vb: np.ndarray,
                           fb: np.ndarray | None, n: int = 20000,
                           seed: int = 0) -> tuple[float, float]:
    if len(va) == 0 or len(vb) == 0:
        return float("inf"), float("inf")
    return chamfer_hausdorff(surface_samples(va, fa, n, seed), surface_samples(vb, fb, n, seed + 1))


def surface_area(vertices: np.ndarray, faces: np.ndarray) -> float:
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces)
    if len(f) == 0:
        return 0.0
    return float(0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]),
                                      axis=1).sum())


def surface_area_std(areas: list[float] | np.ndarray) -> float:
    """SAσ over N+1 meshes with the paper's N denominator."""
    a = np.asarray(areas, np.float64)
    if len(a) < 2:
        return 0.0
    return float(np.sqrt(((a - a.mean()) ** 2).sum() / (len(a) - 1)))


def extra_pieces(vertices: np.ndarray, faces: np.ndarray, share: float = 0.01) -> int:
    """Connected pieces of a mesh besides its largest, counting those over ``share`` of its
    area (a foot broken off a leg counts; marching cubes' specks do not)."""
    return len(_extra_parts(vertices, faces, share))


def pieces_apart(vertices: np.ndarray, faces: np.ndarray, reference: np.ndarray,
                 distance: float, share: float = 0.01) -> int:
    """Of ``extra_pieces``, those whose vertices lie a median of over ``distance`` from the
    ``reference`` points (the true surface): zero sets of φ in empty space, not a limb
    let go of its body."""
    extra = _extra_parts(vertices, faces, share)
    if not extra:
        return 0
    tree = cKDTree(np.asarray(reference, np.float64))
    return sum(float(np.median(tree.query(p.vertices)[0])) > distance for p in extra)


def _extra_parts(vertices: np.ndarray, faces: np.ndarray, share: float) -> list[trimesh.Trimesh]:
    """The connected pieces over ``share`` of the mesh's area, its largest left out."""
    parts = trimesh.Trimesh(vertices, faces, process=False).split(only_watertight=False)
    total = sum(p.area for p in parts)
    return sorted((p for p in parts if p.area > share * total), key=lambda p: p.area)[:-1]


def rmse(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(((np.asarray(a) - np.asarray(b)) ** 2).sum(-1).mean()))


def torn_share(before: np.ndarray, after: np.ndarray, neighbours: int = 8,
               factor: float = 1.5) -> float:
    """Share of nearest-neighbour pairs of ``before`` whose distance after a map changed by
    more than ``factor`` (either way) relative to the median change, so a rigid motion or a
    uniform scaling scores 0.

    A body's motion is close to isometric on its surface, so a flow that follows right
    matches moves neighbours together and one that follows a limb matched to the wrong place
    stretches or crushes the surface around it; but a flow that cannot yet follow a hard
    motion stretches it too, so this is a measurement and not a gate (docs/method.md,
    *Telling them apart by what the flow does with them*).
    """
    before, after = np.asarray(before, np.float64), np.asarray(after, np.float64)
    if len(before) != len(after):
        raise ValueError("before and after must hold the same points")
    if len(before) <= neighbours:
        return 0.0
    _, idx = cKDTree(before).query(before, neighbours + 1)
    d0 = np.linalg.norm(before[idx[:, 1:]] - before[:, None], axis=2)
    d1 = np.linalg.norm(after[idx[:, 1:]] - after[:, None], axis=2)
    change = np.log(np.maximum(d1, 1e-12) / np.maximum(d0, 1e-12))
    return float(np.mean(np.abs(change - np.median(change)) > np.log(factor)))
