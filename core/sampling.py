"""Training samples: surface pools per keyframe and per-step batches.

Pools are drawn once (area-uniform on meshes, the points themselves for clouds) so a step only
indexes tensors. Near-surface samples are pool points displaced by N(0, σ²) with σ the
distance to the ``near_knn``-th neighbour, as in IGR/SAL.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import trimesh
from scipy.spatial import cKDTree
from torch import Tensor

from .keyframes import Keyframe, PairCorrespondence


@dataclass
class SurfacePool:
    points: Tensor            # (P, 3) normalised
    normals: Tensor | None    # (P, 3) unit, or None when unknown
    sigma: Tensor             # (P,) near-sample spread
    tree: cKDTree             # over ``points``: unsigned distance to the keyframe
    from_mesh: bool = False   # normals from faces (exact), not estimated from a cloud

    def distance(self, x: Tensor) -> Tensor:
        d, _ = self.tree.query(x.numpy())
        return torch.as_tensor(d, dtype=torch.float32)

    def __len__(self) -> int:
        return len(self.points)


@dataclass
class CarriedSurface:
    """A pair's surface along the flow as V carries it so far: keyframe k's samples carried
    forward and those of keyframe k+1 that k does not reach carried back, all at s = j/n
    for j = 0 … n (``Trainer.update_carried``)."""

    levels: Tensor            # (n + 1, N, 3)

    def at(self, s: float) -> Tensor:
        """The samples at any s in [0, 1], each moved linearly between its two levels."""
        n = len(self.levels) - 1
        j = min(int(s * n), n - 1)
        w = s * n - j
        return (1.0 - w) * self.levels[j] + w * self.levels[j + 1]

    def distance(self, x: Tensor, s: float) -> Tensor:
        """Unsigned distance from each row of ``x`` to the samples at ``s``."""
        return torch.cdist(x, self.at(s)).min(dim=1).values


@dataclass
class PairData:
    """Everything one step needs for pair p = (k, k+1), in normalised coordinates."""

    index: int
    source: SurfacePool
    target: SurfacePool
    match_source: Tensor      # (M, 3) corresponded points on keyframe k
    match_target: Tensor      # (M, 3) their partners on keyframe k+1
    match_weight: Tensor      # (M,)
    match_draw: Tensor | None = None  # (M,) drawing probabilities; None: uniform
    # Estimated matches with a bare cloud get coverage matches during training where they
    # leave the target uncovered (``coverage.coverage_matches``); None until the first check.
    estimated: bool = False
    partial: bool = False     # a whole against a part of it (``partial.is_partial_pair``)
    cover_source: Tensor | None = None    # (C, 3)
    cover_target: Tensor | None = None    # (C, 3)
    # Its surface along the flow, refreshed during coupling (``Trainer.update_carried``): what
    # box samples between the keyframes are measured against. None before the first refresh.
    carried: CarriedSurface | None = None

    @property
    def estimated_with_cloud(self) -> bool:
        """Trained on estimated matches with a bare cloud (or scan) on either side: the pairs
        that get coverage matches and, by default, the acceleration term, and are not landed
        on (docs/method.md)."""
        return self.estimated and len(self.match_source) > 0 and \
            not (self.source.from_mesh and self.target.from_mesh)

    @property
    def landed_on(self) -> bool:
        """Whether the trained flow is corrected onto these matches (``core.landing``): not
        where they are estimated with a bare cloud, nor estimated anchors between a whole and
        a part (docs/method.md: some are wrong, and the flow, fitting all, is the better
        guess)."""
        return len(self.match_source) > 0 and not self.estimated_with_cloud and \
            not (self.estimated and self.partial)


def surface_pool(kf: Keyframe, size: int, knn: int, rng: np.random.Generator) -> SurfacePool:
    """Area-uniform samples with face normals for a mesh; the points for a cloud."""
    if kf.is_mesh:
        mesh = trimesh.Trimesh(kf.vertices, kf.faces, process=False)
        pts, face_idx = trimesh.sample.sample_surface(mesh, size, seed=int(rng.integers(2**31)))
        normals = np.asarray(mesh.face_normals)[face_idx]
        # Keep the vertices too: they carry the detail a random sample can miss.
        pts = np.concatenate([pts, kf.vertices])
        normals = np.concatenate([normals, np.asarray(mesh.vertex_normals)])
        normals *= _outward_sign(mesh)
    else:
        take = rng.permutation(len(kf.vertices))[:size]
        pts = kf.vertices[take]
        normals = None if kf.normals is None else kf.normals[take]
    sigma = local_sigma(pts, knn)
    to = lambda a: torch.as_tensor(np.ascontiguousarray(a), dtype=torch.float32)  # noqa: E731
    if normals is not None:
        normals = normals / np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    return SurfacePool(to(pts), None if normals is None else to(normals), to(sigma),
                       cKDTree(pts), from_mesh=kf.is_mesh)


def _outward_sign(mesh: trimesh.Trimesh) -> float:
    """-1 for a mesh wound inward: its face normals would fight φ's outward initialisation.

    A closed mesh says so by its signed volume; an open one (a cut, a scan) by whether its
    normals point away from its centroid on the whole, area-weighted.
    """
    if mesh.is_watertight:
        return -1.0 if mesh.volume < 0 else 1.0
    away = np.einsum("ij,ij->i", mesh.face_normals, mesh.triangles_center - mesh.centroid)
    return -1.0 if float(np.sum(away * mesh.area_faces)) < 0 else 1.0


def local_sigma(points: np.ndarray, knn: int) -> np.ndarray:
    k = int(min(knn, len(points) - 1))
    dist, _ = cKDTree(points).query(points, k=k + 1)
    sigma = dist[:, -1]
    # A floor keeps duplicated points from giving zero spread; a ceiling keeps sparse clouds
    # from smearing the band across the whole shape.
    return np.clip(sigma, 2e-3, 5e-2)


def pair_data(index: int, source_kf: Keyframe, target_kf: Keyframe, source: SurfacePool,
              target: SurfacePool, corr: PairCorrespondence,
              estimated: bool = False, partial: bool = False) -> PairData:
    """``estimated`` matches are drawn evenly over the surface (``_spread_evenly``: their
    density is the estimator's, not the client's choice) and, with a bare cloud, coverage
    matches."""
    to = lambda a: torch.as_tensor(np.ascontiguousarray(a), dtype=torch.float32)  # noqa: E731
    conf = np.ones(len(corr)) if corr.confidence is None else corr.confidence
    src = source_kf.vertices[corr.source]
    return PairData(index, source, target, to(src), to(target_kf.vertices[corr.target]),
                    to(conf), to(_spread_evenly(src)) if estimated and len(src) else None,
                    estimated=estimated, partial=partial)


def _spread_evenly(points: np.ndarray, cell_share: float = 0.03) -> np.ndarray:
    """Drawing probabilities that share the batch evenly among occupied cells of a grid whose
    step is 3% of the matches' extent: inverse to the number of matches in one's cell.

    So the matching term is a mean over the surface rather than over the matches. Estimated
    matches are dense where the shape barely moves and sparse on a swinging limb (where the
    consistency checks drop more), and uniform draws left V there with a few rows per step.
    A grid, not a radius search: linear in the number of matches, which may be millions.
    """
    step = cell_share * float(np.linalg.norm(np.ptp(points, axis=0))) or 1.0
    cells = np.floor((points - points.min(0)) / step).astype(np.int64)
    span = cells.max(0) + 1
    key = (cells[:, 0] * span[1] + cells[:, 1]) * span[2] + cells[:, 2]
    _, cell, count = np.unique(key, return_inverse=True, return_counts=True)
    w = 1.0 / count[cell]
    return w / w.sum()


def draw_weighted(p: Tensor | None, n_available: int, n: int, gen: torch.Generator) -> Tensor:
    """Like ``draw``, with probabilities ``p`` (None: uniform)."""
    if p is None or n_available == 0:
        return draw(n_available, n, gen)
    return torch.multinomial(p, n, replacement=True, generator=gen)


def draw(n_available: int, n: int, gen: torch.Generator) -> Tensor:
    """Indices of a batch (with replacement: cheap, and unbiased for every mean-type term).

    Nothing available gives no indices (a pair trained without matches has no match rows).
    """
    if n_available == 0:
        return torch.zeros(0, dtype=torch.long)
    return torch.randint(0, n_available, (n,), generator=gen)


def near_samples(pool: SurfacePool, idx: Tensor, gen: torch.Generator) -> Tensor:
    noise = torch.randn(len(idx), 3, generator=gen)
    return pool.points[idx] + noise * pool.sigma[idx].unsqueeze(-1)


def box_samples(lo: Tensor, hi: Tensor, n: int, gen: torch.Generator) -> Tensor:
    return lo + (hi - lo) * torch.rand(n, 3, generator=gen)
