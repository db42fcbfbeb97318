"""A whole mesh against a part of one (a cut, a missing limb): geodesically consistent anchors.

A functional map of a whole shape does not fit a part of it, and no descriptor of the part
near its cut is like the whole's, so the spectral matcher refuses such pairs. What survives
the cut is distance: two poses of one body are nearly isometric, so two points of the part a
geodesic distance d apart are d apart on the whole too, wherever the path between them stays
on the part (measured on the partial pair d: the true matches of its inner points keep their
distances to within 0.3% of the diameter at the median). So:

1. Points of the part far from its boundary each get a few candidate images on the whole:
   the points whose geodesic discs (radii up to that distance to the boundary) grow in area
   most alike. Such a disc is the same on the part as on the whole, which no spectral
   descriptor is: a cut changes a shape's eigenfunctions everywhere (with wave kernel
   signatures, 5–46% of the queries had a right candidate among 8, with disc areas 82–100%,
   on a bumpy blob, a procedural figure and the partial pair d).
2. The largest set of candidates that keep their pairwise distances is found by spectral
   matching (Leordeanu and Hebert 2005): the leading eigenvector of the assignments'
   affinity matrix, read greedily one to one, then pruned of anchors that disagree with the
   others.
3. Each anchor's image is then moved, within a small disc, to where its distances to the
   other anchors agree best, and every inner point whose candidates' discs hold an image
   that agrees with the anchors joins them; both alternate a few times.
4. Distances cannot tell a shape from its mirror image: each of two disjoint anchor sets
   (the second found with the first's assignments taken out) is tested for handedness with
   outward normals (``orientation``), and the larger set that keeps it wins.

The anchors are the matches: sparse, and each with how well its distances agree as its
confidence. Distances are shortest paths along a mesh's edges, or along a bare cloud's
tangent graph (the edges of its point-cloud Laplacian that stay in the tangent plane), so a
whole mesh or cloud can be matched against a cut mesh or cloud. A cloud's rim is found from
the gaps between its points' neighbours (``cloud_boundary``). Where a cloud's limbs touch
(two thighs, an arm at the side), its graph joins them and the distances no longer agree:
such pairs are refused (the body's partial pair d as clouds, docs/method.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra
from scipy.special import expit as _expit
from scipy.spatial import cKDTree

from ..keyframes import Keyframe, PairCorrespondence, triangle_areas
from ..metrics import surface_area
from .orientation import tangent_det_sign, tangent_frame
from .spectral import matching_input
from .surface import cloud_laplacian, mesh_normals, point_cloud_operators, point_normals

# Two shapes whose areas differ less than this are two whole shapes, not a part and a whole.
MAX_AREA_RATIO = 0.95
# A cloud's rim (``cloud_boundary``): the widest angular gap between a point's neighbours in
# its tangent plane, and how many of its closest neighbours must be flagged too.
BOUNDARY_NEIGHBOURS = 40
BOUNDARY_GAP = 0.5 * np.pi
BOUNDARY_CLOSE = 8
BOUNDARY_RUN = 2
# A cloud is open with at least this many rim points per √(its points).
RIM_SHARE = 0.5
# A disc's rim fades over this share of a point spacing (``_disc_areas``).
DISC_FADE = 0.5
# A second map with at least this share of the first's anchors makes the pair ambiguous.
AMBIGUOUS = 0.5
# Points a cloud's area is estimated from.
AREA_SAMPLE = 3_000


@dataclass(frozen=True)
class PartialOptions:
    working_size: int = 6_000     # larger meshes are decimated to about this many vertices
    queries: int = 300            # inner points of the part that look for an image
    inner: float = 0.15           # × diameter: how far from the part's boundary they lie
    candidates: int = 8           # images per query, by descriptor
    pool: int = 2500              # whole vertices the candidates are drawn from
    radii: int = 7                # geodesic discs per point, whose areas describe it
    smallest_disc: float = 0.06   # × diameter: the smallest disc's radius
    sigma: float = 0.02           # × diameter: distance disagreement the affinity tolerates
    pair_range: tuple[float, float] = (0.08, 0.5)  # × diameter: distances compared
    prune: float = 0.02           # × diameter: anchors disagreeing more are dropped
    accept: float = 0.01          # × diameter: a query joins below this disagreement
    disc: float = 0.06            # × diameter: how far an image may move when refined
    rounds: int = 5
    min_anchors: int = 20         # fewer: no trustworthy anchor set (the pair is refused)


@dataclass
class PartialMatch:
    correspondence: PairCorrespondence  # source → target, in the keyframes' own indices
    handedness: float                   # share of anchors whose neighbourhood keeps it
    residual: float                     # median distance disagreement, × diameter
    area_ratio: float                   # the part's area over the whole's

    @property
    def reliable(self) -> bool:
        return len(self.correspondence) > 0


@dataclass
class _Side:
    """One shape on the pair's common scale: its graph, point areas and normals."""

    rows: np.ndarray      # input point of each working point
    points: np.ndarray
    normals: np.ndarray
    graph: sp.csr_matrix  # edges weighted by their length
    boundary: np.ndarray  # on an edge of one face only, or on a cloud's rim
    mass: np.ndarray      # the area round each point (a third of its faces', or lumped)
    # Distances from a vertex to every other, kept once computed: refining and growing ask
    # again for the anchors that did not move (most of them; 15 of 34 s went to repeats).
    known: dict[int, np.ndarray] = field(default_factory=dict)


def is_partial_pair(source: Keyframe, target: Keyframe) -> bool:
    """The smaller shape clearly so (``MAX_AREA_RATIO``) and open (a mesh with a boundary
    edge, a cloud with a rim): the pairs ``partial_match`` is for. Meshes, clouds or one of
    each."""
    areas = [_area(kf) for kf in (source, target)]
    smaller = (source, target)[int(np.argmin(areas))]
    if not min(areas) < MAX_AREA_RATIO * max(areas):
        return False
    if smaller.is_mesh:
        return _has_boundary(np.asarray(smaller.faces))
    rim = cloud_boundary(smaller.vertices, point_normals(smaller.vertices, smaller.normals))
    # A cut's rim is a line of points (about √n of them); a closed cloud's stray flags are few.
    return len(rim) >= RIM_SHARE * np.sqrt(len(smaller.vertices))


def partial_match(source: Keyframe, target: Keyframe,
                  options: PartialOptions = PartialOptions()) -> PartialMatch:
    """Anchors between two shapes one of which is a part of the other (the smaller in area).

    Refused (no matches) when no set of ``options.min_anchors`` anchors keeps its distances
    and the surfaces' handedness."""
    rng = np.random.default_rng(0)
    kfs = [matching_input(kf, options.working_size, rng) for kf in (source, target)]
    sides = [_side(kf, rows) for kf, rows in kfs]
    areas = [float(side.mass.sum()) for side in sides]
    part_is_source = areas[0] < areas[1]
    sides = [_scaled(side, np.sqrt(max(areas))) for side in sides]
    part, whole = (sides[0], sides[1]) if part_is_source else (sides[1], sides[0])
    ratio = min(areas) / max(areas)
    diameter = float(np.linalg.norm(np.ptp(whole.points, axis=0)))

    anchors = _anchors(part, whole, diameter, options)
    if anchors is None:
        return PartialMatch(PairCorrespondence.none(), 0.0, float("nan"), ratio)
    on_part, on_whole, residual, handed = anchors
    sure = np.isfinite(residual)  # an anchor with too few others in range is not refined
    if sure.sum() < options.min_anchors:
        return PartialMatch(PairCorrespondence.none(), handed, float("nan"), ratio)
    on_part, on_whole, residual = on_part[sure], on_whole[sure], residual[sure]
    conf = np.exp(-((residual / (options.accept * diameter)) ** 2))
    p_rows, w_rows = part.rows[on_part], whole.rows[on_whole]
    src, tgt = (p_rows, w_rows) if part_is_source else (w_rows, p_rows)
    _, first = np.unique(src, return_index=True)  # decimation can merge two anchors
    corr = PairCorrespondence(src[first], tgt[first], conf[first])
    return PartialMatch(corr, handed, float(np.median(residual) / diameter), ratio)


def _area(kf: Keyframe) -> float:
    """A mesh's area, or a cloud's estimated from a subsample's lumped point areas (the
    total does not depend on how many points share it)."""
    if kf.is_mesh:
        return surface_area(kf.vertices, kf.faces)
    v = np.asarray(kf.vertices, np.float64)
    if len(v) > AREA_SAMPLE:
        v = v[np.random.default_rng(0).choice(len(v), AREA_SAMPLE, replace=False)]
    return float(cloud_laplacian(v)[1].diagonal().sum())


def _anchors(part: _Side, whole: _Side, diameter: float, options: PartialOptions
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float] | None:
    """Anchor rows on the part and the whole, their disagreement and their handedness."""
    rng = np.random.default_rng(0)
    boundary = _boundary_distance(part)
    inner = np.nonzero(boundary > options.inner * diameter)[0]
    if len(inner) < options.min_anchors:
        return None
    queries = np.sort(rng.choice(inner, min(options.queries, len(inner)), replace=False))
    # Candidates among an even share of the whole, so that at any resolution a query's few
    # candidates are a few places, not one place's neighbouring vertices.
    pool = np.sort(rng.choice(len(whole.points), min(options.pool, len(whole.points)),
                              replace=False))
    # Discs no wider than the queries' distance to the boundary: each lies whole on the part.
    radii = diameter * np.linspace(options.smallest_disc, 0.93 * options.inner,
                                   options.radii)
    d_part, d_whole = _disc_areas(part, queries, radii), _disc_areas(whole, pool, radii)
    candidates = pool[cKDTree(d_whole).query(d_part, options.candidates)[1]]
    g_part = _geodesic(part, queries)          # (queries, part)
    cand_rows = np.unique(candidates)
    g_cand = _geodesic(whole, cand_rows)       # (candidates, whole)
    at = np.searchsorted(cand_rows, candidates)  # candidate → its g_cand row

    found = []
    taken = np.zeros(candidates.size, bool)
    for _ in range(3):  # a map, its mirror image, and any other map as consistent
        seed = _consistent_set(g_part[:, queries], g_cand, candidates, at, taken, diameter,
                               options)
        if seed is None:
            break
        taken[seed] = True
        q_idx, w_idx = np.divmod(seed, options.candidates)
        on_part = queries[q_idx]
        on_whole = candidates[q_idx, w_idx]
        grown = _grow(part, whole, queries, g_part, candidates, at, g_cand, on_part, on_whole,
                      diameter, options)
        if grown is None:
            continue
        # Out with every assignment this map makes, so that the next set is another map and
        # not this one again from neighbouring candidates.
        taken |= _of_map(grown[0], grown[1], queries, g_part, candidates, at, g_cand,
                         options.disc * diameter)
        found.append((*grown, _handedness(part, whole, grown[0], grown[1])))
    handed = sorted((f for f in found if f[3] >= 0.5), key=lambda f: -len(f[0]))
    # Two different maps that both keep distances and handedness: a symmetry of the shape
    # (a half turn of a front/back symmetric figure) that nothing here can resolve.
    if not handed or (len(handed) > 1 and len(handed[1][0]) >= AMBIGUOUS * len(handed[0][0])):
        return None
    return handed[0]


def _of_map(on_part: np.ndarray, on_whole: np.ndarray, queries: np.ndarray,
            g_part: np.ndarray, candidates: np.ndarray, at: np.ndarray, g_cand: np.ndarray,
            slack: float) -> np.ndarray:
    """Flat mask over ``candidates``: the assignments a map (its anchors) already makes. A
    query's image lies about as far from the image of its nearest anchor as the query lies
    from that anchor."""
    to_anchor = g_part[:, on_part]                      # (queries, anchors)
    nearest = np.argmin(to_anchor, axis=1)
    reach = to_anchor[np.arange(len(queries)), nearest] + slack
    image = on_whole[nearest]
    return (g_cand[at, image[:, None]] < reach[:, None]).ravel()


def _consistent_set(g_part: np.ndarray, g_cand: np.ndarray, candidates: np.ndarray,
                    at: np.ndarray, taken: np.ndarray, diameter: float,
                    options: PartialOptions) -> np.ndarray | None:
    """Assignments (flat indices into ``candidates``) that keep their pairwise distances."""
    n_q, k = candidates.shape
    a_q = np.repeat(np.arange(n_q), k)
    a_w = candidates.ravel()
    d1 = g_part[a_q][:, a_q]
    d2 = g_cand[at.ravel()][:, a_w]
    lo, hi = options.pair_range
    affinity = np.exp(-((d1 - d2) ** 2) / (2 * (options.sigma * diameter) ** 2))
    # Short distances agree trivially (they would make a compact cluster win), long ones on
    # the part may detour round the cut: neither says anything.
    affinity[(d1 < lo * diameter) | (d1 > hi * diameter)] = 0.0
    affinity[a_q[:, None] == a_q[None]] = 0.0
    affinity[a_w[:, None] == a_w[None]] = 0.0
    affinity[taken] = 0.0
    affinity[:, taken] = 0.0
    x = np.full(len(affinity), 1.0 / np.sqrt(len(affinity)))
    for _ in range(50):
        x = affinity @ x
        norm = np.linalg.norm(x)
        if norm == 0:
            return None
        x /= norm
    chosen: list[int] = []
    used_q, used_w = set(), set()
    for a in np.argsort(-x):
        if x[a] < 0.05 * x.max():
            break
        if a_q[a] in used_q or a_w[a] in used_w:
            continue
        # One that agrees with the set far less than its first member does is not of it.
        if chosen and affinity[a, chosen].mean() < 0.3 * affinity[chosen[0], chosen].mean():
            continue
        chosen.append(int(a))
        used_q.add(a_q[a])
        used_w.add(a_w[a])
    chosen_arr = np.array(chosen)
    # Anchors whose distances to the others disagree (at the median) are not of the set.
    for _ in range(5):
        if len(chosen_arr) < options.min_anchors:
            return None
        gap = np.abs(d1[np.ix_(chosen_arr, chosen_arr)] - d2[np.ix_(chosen_arr, chosen_arr)])
        keep = np.median(gap, axis=1) < options.prune * diameter
        if keep.all():
            return chosen_arr
        chosen_arr = chosen_arr[keep]
    return chosen_arr if len(chosen_arr) >= options.min_anchors else None


def _grow(part: _Side, whole: _Side, queries: np.ndarray, g_part: np.ndarray,
          candidates: np.ndarray, at: np.ndarray, g_cand: np.ndarray, on_part: np.ndarray,
          on_whole: np.ndarray, diameter: float, options: PartialOptions
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Refine the anchors' images and let inner points join, ``options.rounds`` times."""
    hi = options.pair_range[1]
    discs = [np.nonzero(np.min(g_cand[at[q]], axis=0) < options.disc * diameter)[0]
             for q in range(len(queries))]
    for _ in range(options.rounds):
        on_whole, _ = _refine(part, whole, on_part, on_whole, diameter, options)
        from_anchor = _geodesic(whole, on_whole)   # (anchors, whole)
        joined_p, joined_w = [], []
        for q, row in enumerate(queries):
            d = g_part[q][on_part]
            use = d < hi * diameter
            if use.sum() < 4:
                continue
            gap = np.median(np.abs(d[use, None] - from_anchor[np.ix_(use, discs[q])]), axis=0)
            if gap.min() < options.accept * diameter:
                joined_p.append(row)
                joined_w.append(discs[q][np.argmin(gap)])
        if len(joined_p) < options.min_anchors:
            return None
        on_part, on_whole = np.array(joined_p), np.array(joined_w)
    on_whole, residual = _refine(part, whole, on_part, on_whole, diameter, options)
    return on_part, on_whole, residual


def _refine(part: _Side, whole: _Side, on_part: np.ndarray, on_whole: np.ndarray,
            diameter: float, options: PartialOptions) -> tuple[np.ndarray, np.ndarray]:
    """Each anchor's image moved within its disc to where its distances to the other anchors
    agree best with the part's; returns the images and each one's median disagreement."""
    hi = options.pair_range[1] * diameter
    g_part = _geodesic(part, on_part)[:, on_part]
    residual = np.full(len(on_part), np.inf)
    for _ in range(4):
        from_anchor = _geodesic(whole, on_whole)
        moved = on_whole.copy()
        for i in range(len(on_part)):
            disc = np.nonzero(from_anchor[i] < options.disc * diameter)[0]
            others = np.nonzero((np.arange(len(on_part)) != i) & (g_part[i] < hi))[0]
            if len(others) < 4:
                continue
            gap = np.median(np.abs(g_part[i, others][:, None] -
                                   from_anchor[np.ix_(others, disc)]), axis=0)
            moved[i] = disc[np.argmin(gap)]
            residual[i] = gap.min()
        if np.array_equal(moved, on_whole):
            break
        on_whole = moved
    return on_whole, residual


def _handedness(part: _Side, whole: _Side, on_part: np.ndarray, on_whole: np.ndarray,
                neighbours: int = 6) -> float:
    """Share of anchors whose neighbouring anchors keep their orientation about the normal."""
    k = min(neighbours, len(on_part) - 1)
    nb = cKDTree(part.points[on_part]).query(part.points[on_part], k + 1)[1][:, 1:]
    d_part = part.points[on_part][nb] - part.points[on_part][:, None]
    d_whole = whole.points[on_whole][nb] - whole.points[on_whole][:, None]
    signs = tangent_det_sign(d_part, d_whole, part.normals[on_part], whole.normals[on_whole])
    return float(np.mean(signs > 0))


def _side(kf: Keyframe, rows: np.ndarray) -> _Side:
    """A mesh's edge graph, or a cloud's tangent graph (the edges of its point-cloud
    Laplacian that stay in the tangent plane; limbs in contact stay joined)."""
    v = np.asarray(kf.vertices, np.float64)
    if kf.is_mesh:
        f = np.asarray(kf.faces)
        edges, uses = _edges(f)
        normals = mesh_normals(v, f)
        mass = np.bincount(f.ravel(), np.repeat(triangle_areas(v, f) / 3.0, 3),
                           minlength=len(v))
        boundary = np.unique(edges[uses == 1])
    else:
        normals = point_normals(v, kf.normals)
        lap, mass = point_cloud_operators(v, normals)
        upper = sp.triu(lap, k=1).tocoo()
        edges = np.c_[upper.row, upper.col]
        boundary = cloud_boundary(v, normals)
    w = np.linalg.norm(v[edges[:, 0]] - v[edges[:, 1]], axis=1)
    n = len(v)
    graph = sp.coo_matrix((np.r_[w, w], (np.r_[edges[:, 0], edges[:, 1]],
                                         np.r_[edges[:, 1], edges[:, 0]])), (n, n)).tocsr()
    return _Side(rows, v, normals, graph, boundary, mass)


def _scaled(side: _Side, scale: float) -> _Side:
    return _Side(side.rows, side.points / scale, side.normals, side.graph / scale,
                 side.boundary, side.mass / scale ** 2)


def cloud_boundary(points: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Points of a cloud on the rim of a hole or a cut: seen from the tangent plane, their
    neighbours leave a gap wider than ``BOUNDARY_GAP``. Inside a surface such a gap is rare
    and lone; a rim is a line of them, so a point is kept only with ``BOUNDARY_RUN`` flagged
    points among its nearest neighbours."""
    v = np.asarray(points, np.float64)
    idx = cKDTree(v).query(v, BOUNDARY_NEIGHBOURS + 1)[1][:, 1:]
    n = normals / np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    frame = tangent_frame(n)                                  # (n, 3, 2)
    off = v[idx] - v[:, None]
    angle = np.sort(np.arctan2(np.einsum("nkj,nj->nk", off, frame[..., 1]),
                               np.einsum("nkj,nj->nk", off, frame[..., 0])), axis=1)
    gaps = np.diff(np.c_[angle, angle[:, :1] + 2 * np.pi], axis=1)
    flagged = gaps.max(1) > BOUNDARY_GAP
    run = flagged[idx[:, :BOUNDARY_CLOSE]].sum(1)
    return np.nonzero(flagged & (run >= BOUNDARY_RUN))[0]


def _disc_areas(side: _Side, rows: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """(len(rows), len(radii)): the area of the geodesic disc of each radius about each row,
    over a flat disc's (π r²). A disc that stays off the boundary is the same on a part as
    on the whole, and how its area grows tells a thin limb from a broad back. Points count
    in full well inside a disc and fade out over about half a point spacing at its rim, so
    that two samplings of one surface give the same areas (counted all-or-nothing, a
    cloud's discs differed enough that only 43% of a bumpy blob's queries had a right
    candidate, against 53% so)."""
    g = dijkstra(side.graph, indices=rows, limit=float(radii[-1]) * 1.2)
    row, col = np.nonzero(np.isfinite(g))  # the rest is beyond every disc
    dist, mass = g[row, col], side.mass[col]
    fade = DISC_FADE * np.sqrt(side.mass.mean())
    return np.stack([np.bincount(row, mass * _expit((r - dist) / fade), len(rows)) /
                     (np.pi * r * r) for r in radii], 1)


def _boundary_distance(side: _Side) -> np.ndarray:
    """Distance along the surface to the nearest boundary vertex (infinite on a closed mesh)."""
    if len(side.boundary) == 0:
        return np.full(len(side.points), np.inf)
    return dijkstra(side.graph, indices=side.boundary, min_only=True)


def _geodesic(side: _Side, rows: np.ndarray) -> np.ndarray:
    """(len(rows), n) distances along the surface from each of ``rows`` to every vertex."""
    rows = np.atleast_1d(rows)
    new = np.unique([r for r in rows.tolist() if r not in side.known])
    if len(new):
        side.known.update(zip(new.tolist(), dijkstra(side.graph, indices=new)))
    return np.stack([side.known[r] for r in rows.tolist()])


def _has_boundary(faces: np.ndarray) -> bool:
    return bool((_edges(faces)[1] == 1).any())


def _edges(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each edge once (sorted vertex pair) and how many faces use it (1: on the boundary)."""
    edges = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), 1)
    return np.unique(edges, axis=0, return_counts=True)
