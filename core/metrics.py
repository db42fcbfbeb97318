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


def rmse(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(((np.asarray(a) - np.asarray(b)) ** 2).sum(-1).mean()))
