"""Landing: carried points that reach the matches they were trained on.

The matching loss is soft: after training, a pair's matched source points carried by V to
the next keyframe miss their targets by a residual (2.3–2.4 cm RMSE on the 13k-vertex mocap
pair at 120 s with 10% of the true matches, ``bench.quality``). Users who interpolate registrations want the keyframes back at the
keyframe times, so the flow's end point is corrected: for pair p the residuals

    r_i = target_i − Φ_p(source_i)        (forward, anchored at the source points)
    r'_i = source_i − Φ_p⁻¹(target_i)     (backward, anchored at the target points)

are measured once when training ends and spread to any point x, then blended in along the
pair: a point leaving keyframe k is moved by Φ(x, s) + s·R(x). Where the keyframe is a mesh,
the residuals are first spread over all its vertices by biharmonic interpolation along the
surface (``on_mesh``: smooth, exact at the matches, and blind to an arm that passes near the
torso); any point is then given the inverse-distance mean of the anchors near it (exact at
an anchor, fading to zero beyond a radius of the nearest match). This departs from the paper (its
output is the flow alone); ``ShapeModel.landing = {}`` turns it off, and the quality benchmark
reports both. Estimated anchors whose residual is far beyond the typical one (a wrong match
the flow rightly ignored) are dropped rather than obeyed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import torch
from scipy.sparse.linalg import splu
from scipy.spatial import cKDTree
from torch import Tensor

from .mesh_operators import face_components, laplacian_and_mass, usable_faces

MAX_ANCHORS = 20_000
MAX_MESH_VERTICES = 50_000   # above: the matches alone as anchors (40k vertices: 4 s, 0.2 GB)
NEIGHBOURS = 4
OUTLIER_FACTOR = 4.0   # × the median residual: an estimated match beyond it is not obeyed


@dataclass
class PairLanding:
    """Residual fields of one pair, in normalised coordinates."""

    forward_at: np.ndarray    # (m, 3) anchors on keyframe k
    forward: np.ndarray       # (m, 3) what Φ(anchor) lacks to reach its match on k+1
    backward_at: np.ndarray   # (m, 3) anchors on keyframe k+1
    backward: np.ndarray      # (m, 3) what Φ⁻¹(anchor) lacks to reach its match on k
    radius: float             # beyond this from the nearest anchor the correction fades

    def field(self, x: np.ndarray, forward: bool) -> np.ndarray:
        """The residual at points x (zero far from every anchor)."""
        at, res = (self.forward_at, self.forward) if forward else \
            (self.backward_at, self.backward)
        if len(at) == 0:
            return np.zeros_like(x)
        k = min(NEIGHBOURS, len(at))
        dist, idx = self._tree(forward).query(x, k)
        dist, idx = dist.reshape(len(x), k), idx.reshape(len(x), k)
        # Inverse-distance weights: exact at an anchor (a matched point lands on its target),
        # the nearest anchors' mean between them. Measured on the 13k-vertex mocap pair with
        # 10% of the true matches (carried-source RMSE at the next keyframe, flow alone 3.9
        # cm): inverse distance² over 4 / 8 / 16 anchors 1.58 / 1.61 / 1.72 cm; Gaussian
        # means of 16 over 1.5–5 spacings 1.7–1.9 cm, with the matched points left 0.5–1.5
        # cm off. Four neighbours are also the cheapest (a 13k-point frame: +12 ms).
        w = 1.0 / (dist ** 2 + 1e-12)
        mean = np.einsum("nk,nkc->nc", w, res[idx]) / w.sum(1, keepdims=True)
        # Full strength within a radius of an anchor, fading out beyond it.
        gap = np.maximum(dist[:, 0] - self.radius, 0.0)
        return mean * np.exp(-0.5 * (gap / self.radius) ** 2)[:, None]

    def _tree(self, forward: bool) -> cKDTree:
        # Built once per direction: a frame request is then a query, not a rebuild.
        cache = self.__dict__.setdefault("_trees", {})
        if forward not in cache:
            cache[forward] = cKDTree(self.forward_at if forward else self.backward_at)
        return cache[forward]

    def to_payload(self) -> dict:
        t = lambda a: torch.from_numpy(np.ascontiguousarray(a, np.float32))  # noqa: E731
        return {"forward_at": t(self.forward_at), "forward": t(self.forward),
                "backward_at": t(self.backward_at), "backward": t(self.backward),
                "radius": float(self.radius)}

    @staticmethod
    def from_payload(p: dict) -> "PairLanding":
        a = lambda k: p[k].numpy().astype(np.float64)  # noqa: E731
        return PairLanding(a("forward_at"), a("forward"), a("backward_at"), a("backward"),
                           float(p["radius"]))


Mesh = tuple[np.ndarray, np.ndarray]  # (vertices, faces), normalised coordinates


def fit_pair(source: np.ndarray, target: np.ndarray, carried: np.ndarray,
             returned: np.ndarray, estimated: bool = False,
             source_mesh: Mesh | SurfaceSpread | None = None,
             target_mesh: Mesh | SurfaceSpread | None = None) -> PairLanding:
    """Residuals of one pair from its matches (source[i] ↔ target[i], normalised) and where
    the flow takes them (``carried`` = Φ(source), ``returned`` = Φ⁻¹(target)). Keyframes
    given as meshes get the residuals spread over their vertices (``on_mesh``).

    Given matches are the caller's truth and all obeyed (the flow's largest misses are real
    ones: hands, feet). Estimated ones can be wrong, and one whose residual is far beyond
    the typical one is more likely a wrong match the flow rightly ignored than a miss.
    """
    fwd, bwd = target - carried, source - returned
    keep = _typical(fwd) & _typical(bwd) if estimated else np.ones(len(source), bool)
    # The fade radius follows the matches' spacing, not the vertices': a point off the
    # surface (a scan's) is corrected as far out as before.
    radius = 3.0 * _spacing(source[keep])
    f_at, f_res = on_mesh(source_mesh, source[keep], fwd[keep])
    b_at, b_res = on_mesh(target_mesh, target[keep], bwd[keep])
    return PairLanding(f_at, f_res, b_at, b_res, radius)


class SurfaceSpread:
    """A mesh's operators for biharmonic spreading, built once per keyframe (an inner keyframe
    of a sequence is the target of one pair and the source of the next)."""

    def __init__(self, verts: np.ndarray, faces: np.ndarray) -> None:
        self.verts = np.ascontiguousarray(verts, np.float64)
        faces = usable_faces(faces)
        lap, mass = laplacian_and_mass(self.verts, faces)
        inv_mass = sp.diags(1.0 / np.maximum(mass, 1e-12 * max(mass.max(), 1e-30)))
        self.bilaplacian = (lap.T @ inv_mass @ lap).tocsr()
        # A mesh in pieces (body + box) spreads within each piece.
        self.component = face_components(len(self.verts), faces)
        self.tree = cKDTree(self.verts)

    @classmethod
    def of(cls, mesh: Mesh | None) -> "SurfaceSpread | None":
        """The operators, or None where landing keeps the matches as they are: no mesh, one
        too large to solve cheaply, or one whose operator cannot be built."""
        if mesh is None or len(mesh[0]) > MAX_MESH_VERTICES:
            return None
        try:
            return cls(*mesh)
        except (RuntimeError, ValueError, np.linalg.LinAlgError):   # InvalidInput included
            return None


def on_mesh(mesh: Mesh | SurfaceSpread | None, at: np.ndarray, residual: np.ndarray,
            reach: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """Anchors and residuals spread over a mesh's vertices by biharmonic interpolation.

    The residual field r minimises ∫‖Δr‖² over the surface (cotangent Laplacian, lumped
    mass) with r fixed at the matched vertices: the smoothest field that is exact at every
    match, spread along the surface rather than through space. Measured on a 13k-vertex
    mocap pair with 10% of the true matches (120 s, ``bench.landing``): every vertex carried
    to the next keyframe 0.58 cm RMSE from its truth, against 1.45 cm with the matches alone
    as inverse-distance anchors (harmonic ∫‖∇r‖² interpolation, tried once: 0.91 cm). Only
    vertices within ``reach`` × the local spacing of the matches (their nearest match's
    distance to its fourth nearest) are returned: beyond that the field would be an
    extrapolation (the rest of a body matched to a partial shape), and the correction fades
    there as it always did. The spacing is local because matches drawn from a mesh's
    vertices are as uneven as they are: one radius for the whole mesh (3 × the median
    nearest-match distance) dropped much of the coarse torso and left the pair above at
    1.07 cm. Anchors that are not vertices of ``mesh``, a mesh too large to solve cheaply, or
    one whose operator cannot be solved keep the matches as they are: landing never fails a
    training that has ended.
    """
    spread_on = SurfaceSpread.of(mesh) if isinstance(mesh, tuple) else mesh
    if spread_on is None or len(at) == 0:
        return at, residual
    try:
        spread = _biharmonic(spread_on, at, residual, reach)
    except (RuntimeError, ValueError, np.linalg.LinAlgError):   # e.g. a singular block
        return at, residual
    # Biharmonic interpolation overshoots its data a little, never tenfold: that would be a
    # near-singular operator (a badly broken mesh), not a residual.
    bound = 10.0 * (np.abs(residual).max() + 1e-12)
    if spread is None or not np.isfinite(spread[1]).all() or np.abs(spread[1]).max() > bound:
        return at, residual
    return spread


def _biharmonic(op: SurfaceSpread, at: np.ndarray, residual: np.ndarray, reach: float
                ) -> tuple[np.ndarray, np.ndarray] | None:
    verts = op.verts
    dist, vid = op.tree.query(at)
    if dist.max() > 1e-5 * (np.ptp(verts, axis=0).max() + 1e-12):
        return None
    n, q, comp = len(verts), op.bilaplacian, op.component
    fixed = np.zeros(n, bool)
    fixed[vid] = True
    value = np.zeros((n, 3))
    value[vid] = residual   # a vertex matched twice keeps one of its residuals
    solved = np.isin(comp, np.unique(comp[vid]))   # components that hold a match
    free = solved & ~fixed
    if free.any():
        rows = q[free]
        value[free] = splu(rows[:, free].tocsc()).solve(-(rows[:, fixed] @ value[fixed]))
    anchors = np.unique(at, axis=0)
    if len(anchors) > 1:
        tree = cKDTree(anchors)
        own = tree.query(anchors, min(5, len(anchors)))[0][:, -1]
        dist, nearest = tree.query(verts)
        keep = solved & ((dist <= reach * own[nearest]) | fixed)
    else:
        keep = solved   # one match: nothing to measure a spacing by
    return verts[keep], value[keep]


def subsample(n: int, seed: int = 0) -> np.ndarray:
    """Rows of the matches used as anchors (all of them up to ``MAX_ANCHORS``)."""
    if n <= MAX_ANCHORS:
        return np.arange(n)
    return np.sort(np.random.default_rng(seed).choice(n, MAX_ANCHORS, replace=False))


def apply(landing: dict[int, PairLanding], pair: int, start: Tensor, end: Tensor,
          s0: float, s1: float) -> Tensor:
    """``end`` (the flow's image of ``start`` over s0 → s1) corrected toward the matches.

    Only a piece that leaves a keyframe into its pair is corrected, by the share of the pair
    it covers (held at 1 beyond the far keyframe); other pieces are the flow alone.
    """
    pl = landing.get(pair)
    if pl is None or s0 not in (0.0, 1.0) or s1 == s0:
        return end
    forward = s1 > s0
    if forward != (s0 == 0.0):        # leaving the pair: extrapolation past its keyframe
        return end
    w = min(abs(s1 - s0), 1.0)
    shift = pl.field(start.numpy().astype(np.float64), forward)
    return end + w * torch.from_numpy(shift.astype(np.float32))


def _typical(residual: np.ndarray) -> np.ndarray:
    size = np.linalg.norm(residual, axis=1)
    return size <= OUTLIER_FACTOR * (np.median(size) + 1e-9)


def _spacing(points: np.ndarray) -> float:
    if len(points) < 2:
        return 1.0
    d, _ = cKDTree(points).query(points, 2)
    return float(np.median(d[:, 1]) + 1e-6)
