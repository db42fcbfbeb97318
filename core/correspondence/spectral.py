"""Unsupervised spectral shape matching: WKS → functional map → ZoomOut, orientation-checked.

1. Wave kernel signatures on both unit-area surfaces; each source point's nearest target
   descriptor gives a first, noisy point map (once on descriptors alone, once with rigidly
   aligned positions as a weak tie-break between a point and its mirror partner).
2. That map becomes small functional maps (a few sizes), each made orthogonal, and each also
   composed with the source's intrinsic left/right symmetry: intrinsic descriptors cannot tell
   a body from its mirror image, so both handednesses are tried.
3. Every candidate is refined by ZoomOut on a subset; the one that best keeps the surfaces'
   handedness (outward normals, see ``orientation``) is refined on all points.
4. Every match gets a confidence; matches that fail the cycle test (source → target → source
   lands far away), the descriptor test or the local orientation test are dropped. When
   fewer than ``min_kept_share`` survive, ``require_reliable`` refuses the pair with a message;
   it also refuses two meshes whose map is far from keeping area (``max_area_distortion``).

A pair that is not two meshes (bare clouds, scans, a template mesh against a scan) also gets
the learned canonical positions (``canonical``) as descriptors beside the WKS: a cloud's
neighbour graph glues limbs that touch, so its basis alone cannot tell them apart (8–12% of
points right on the body clouds), while the embedding places every point on one reference
figure whatever the pose. The functional map then regularises the embedding's noisy
nearest-neighbour map into a smooth one. Such a pair is also refused when its map and the
embedding's own map disagree on most points (``min_agreement``): the embedding was then
wrong about the pair (a turn or a shape it does not know), and the map built on it too.
A mesh against a cloud is matched as two clouds (``mixed``), and a whole surface against a
single depth view on the part of it the view's camera would see (``views``). Two clouds are
also matched with the target's embedded legs on each other's side, since the embedding can
put them there (``_legs_either_way`` for two depth views, ``_legs_checked`` for two wholes).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from ..keyframes import InvalidInput, Keyframe, PairCorrespondence
from ..normals import oriented_normals
from .canonical import pair_frames
from .descriptors import wave_kernel_signature
from .functional_map import (area_distortion, map_to_functional, nearest_orthogonal,
                             nearest_rows, zoomout)
from .mixed import as_cloud, on_vertices
from .orientation import coarse_orientation, local_orientation
from .rigid import kabsch, rigid_alignment
from .surface import NEIGHBOURS, Surface, build_surface
from .views import as_seen, surface_kind


@dataclass(frozen=True)
class SpectralOptions:
    n_eigen: int = 100              # basis size for descriptors and the final ZoomOut
    k_starts: tuple[int, ...] = (16, 24)  # sizes of the starting functional maps
    k_screen: int = 40              # ZoomOut size while candidates are compared
    # Eigenfunctions added per ZoomOut step. 10 kept more right matches on the body's meshes
    # (c at 13k no longer refused) but not on procedural meshes, whose gate it let maps 4–6%
    # right through (docs/benchmarks.md, 2026-12-22), so it is a setting.
    zoomout_step: int = 5
    screen_points: int = 1500       # source points used while candidates are compared
    extrinsic_weight: float = 0.1   # weight of aligned positions beside the descriptors
    sizes: tuple[int, ...] = (6000, 4000)  # working sizes: inputs decimated / subsampled
    tear_margin: float = 0.6        # a later size must tear less than this × the best so far
    odd_threshold: float = 0.03     # descriptor energy below this marks an eigenfunction odd
    cycle_tolerance: float = 0.03   # × diameter: source→target→source may land this far
    descriptor_quantile: float = 0.95  # matches above this descriptor distance are dropped
    min_kept_share: float = 0.1     # fewer kept matches than this share: refuse to guess
    # Two meshes: a map whose functional map strays further than this from orthogonal is
    # refused (scripts/calibrate_kept_share.py: procedural pairs only).
    max_area_distortion: float = 0.82
    # Pairs that are not two meshes: the learned embedding's weight beside the WKS (0: off),
    # and the share of points on which both maps must agree (within agreement_radius × the
    # target's diameter) for the pair to be trusted.
    embedding_weight: float = 1.0
    min_agreement: float = 0.55    # scripts/calibrate_agreement.py: procedural pairs only
    agreement_radius: float = 0.05
    # A mesh against a cloud: independent draws of the mesh's surface samples (``_mixed``).
    mesh_draws: int = 2
    # Pairs that are not two meshes are matched again with normals beside the spectral rows
    # of the final ZoomOut, at this weight against rows of unit RMS (0: once only).
    normal_weight: float = 0.3
    # Two depth views (and a whole's seen part against a view) are also matched with the
    # target's embedded legs on each other's side, and the trusted map that moves the points
    # less is kept (``_legs_either_way``).
    trade_view_legs: bool = True
    # So are two whole clouds (``views.surface_kind``), the traded map kept only where it
    # tears less (``_legs_checked``); a second map.
    trade_whole_legs: bool = True


@dataclass
class SpectralMatch:
    correspondence: PairCorrespondence  # the kept matches, with confidences
    dense: np.ndarray             # target index for every source point in ``source_rows``
    source_rows: np.ndarray       # the source points matched (all, or a subset of a cloud)
    handedness: float             # share of coarse neighbourhoods whose orientation is kept
    # Share of points mapped where the embedding alone maps them; None without an embedding.
    agreement: float | None = None
    # How far the map's own small functional map is from orthogonal (0: it keeps area).
    area_distortion: float = 0.0
    # Share of neighbouring input points the dense map sends far apart (``_tear``).
    tear: float = 0.0
    # Both keyframes are meshes: the only pairs the area-distortion gate was calibrated on.
    two_meshes: bool = False


def spectral_match(source: Keyframe, target: Keyframe, seed: int = 0,
                   options: SpectralOptions = SpectralOptions()) -> SpectralMatch:
    """The dense map and the kept matches of a pair, in the keyframes' own indices.

    A mesh against a cloud is matched as two clouds (``mixed``), a whole cloud against a
    single depth view of it on the part the view's camera would see (``views``), and two
    clouds also with the target's legs traded (``_legs_either_way`` for two depth views, so
    also for a whole's seen part against a view; ``_legs_checked`` for two whole ones; a cut
    cloud is not traded).
    """
    # A bare cloud's normals are estimated here on all its points, as training estimates them
    # for the SDF fit (``train.prepare``), not on each working size's subsample: callers then
    # get one map for one input, whichever of them estimated the normals.
    source, target = _with_normals(source), _with_normals(target)
    if source.is_mesh != target.is_mesh:
        return _mixed(source, target, seed, options)
    # What each bare cloud is (``views.surface_kind``): it routes the pair below.
    kinds = None if source.is_mesh else (surface_kind(source.normals),
                                         surface_kind(target.normals))
    whole = {("whole", "view"): 0, ("view", "whole"): 1}.get(kinds)  # the whole one, if any
    if whole is not None:
        seen, rows = as_seen(*((source, target) if whole == 0 else (target, source)))
        # Too little seen for a basis of its own: matched whole, as before the cut existed.
        if len(rows) >= 2 * (options.n_eigen + 2):
            # What the camera saw of the whole against the view: two views, whose legs the
            # embedding may put on each other's sides as it does a scan pair's.
            match_views = _legs_either_way if options.trade_view_legs else _match_pair
            if whole == 0:
                return _on_rows(match_views(seen, target, seed, options), rows,
                                np.arange(len(target.vertices)))
            return _on_rows(match_views(source, seen, seed, options),
                            np.arange(len(source.vertices)), rows)
    if kinds == ("view", "view") and options.trade_view_legs:
        match = _legs_either_way(source, target, seed, options)
    elif kinds == ("whole", "whole") and options.trade_whole_legs:
        match = _legs_checked(source, target, seed, options)
    else:
        match = _match_pair(source, target, seed, options)
    match.two_meshes = source.is_mesh and target.is_mesh
    return match


# The reference figure's frame (``figures``): x towards its left, z up, its hips at half its
# height. Below this height a traded embedding puts each leg where the other one is.
LEG_HEIGHT = 0.45


def _legs_traded(canonical: np.ndarray) -> np.ndarray:
    traded = canonical.copy()
    legs = traded[:, 2] < LEG_HEIGHT
    traded[legs, 0] *= -1.0
    return traded


def _legs_either_way(source: Keyframe, target: Keyframe, seed: int,
                     options: SpectralOptions) -> SpectralMatch:
    """Of the map with the target's legs as embedded and the one with them traded, the one
    the gate trusts that moves the points less (the first when the gate trusts neither).

    Seen from one side, a pair of legs does not say which is which: on the 13k-vertex body's
    depth scans of keys 0 and 1, where one leg swings a metre ahead of the other, the
    embedding put key 1's lower legs on the wrong sides (2% of their points right, key 0's
    100%) and every kept match below the thighs paired one leg with the other; traded, 95.5%
    of the kept matches are right instead of 76.2%. The map's own measures preferred the
    wrong one (agreement, area distortion and tear); the mean displacement of the dense map
    chose right, since two captures a moment apart move less than a swap of limbs would
    (docs/benchmarks.md, *What limits the depth-scan pair*). What a view's camera saw of a
    whole is a view too: the template against the scan of that pair kept 70.0 / 74.5% right
    (seeds 0 / 1) as embedded, 93.2 / 96.0% chosen so (docs/benchmarks.md, *A whole against a
    view*).
    """
    maps = list(_maps(source, target, seed, options, (False, True)))
    return _moving_less(maps, source, target, options)


def _legs_checked(source: Keyframe, target: Keyframe, seed: int,
                  options: SpectralOptions) -> SpectralMatch:
    """The map with the target's legs as embedded, unless the gate trusts it and the map with
    them traded, and the traded one tears less.

    A whole body is not safe from the embedding's side of the legs either: on the 13k-vertex
    body's clouds of keys 1 and 2 it put key 2's lower legs on each other's side, and the map,
    which follows the embedding, paired nearly every kept match below the knees with the other
    leg (77.5% of the kept matches right; traded, 98.7%). A leg swapped below the knee tears
    the surface there, where a right map keeps neighbours together: on the body's whole-cloud
    pairs with seeds 0 and 1 (a 1→2 also with seed 2) and on 24 procedural pairs, wherever the
    gate trusted both maps the one that tore less was the right one, or both were right. Area
    distortion, which chooses between the embedding's frames, preferred the wrong map on b
    (seed 0) and on a 1→2 with seed 1; the mean displacement, which chooses for two views, on
    three of the body's seven trusted pairs (docs/benchmarks.md, *The legs of two whole
    clouds*).
    """
    maps = iter(_maps(source, target, seed, options, (False, True)))
    as_is = next(maps)
    if not reliable(as_is, options):
        return as_is  # refused whatever the traded map gives: not mapped
    traded = next(maps)
    return traded if reliable(traded, options) and traded.tear < as_is.tear else as_is


def _moving_less(maps: list[SpectralMatch], source: Keyframe, target: Keyframe,
                 options: SpectralOptions) -> SpectralMatch:
    """The map the gate trusts whose dense map moves the source's points least on average
    (the first on a tie); the first map when the gate trusts none."""
    trusted = [m for m in maps if reliable(m, options)]
    if not trusted:
        return maps[0]
    src = np.asarray(source.vertices, np.float64)
    tgt = np.asarray(target.vertices, np.float64)
    return min(trusted, key=lambda m: float(np.mean(np.linalg.norm(
        src[m.source_rows] - tgt[m.dense], axis=1))))


def _match_pair(source: Keyframe, target: Keyframe, seed: int,
                options: SpectralOptions) -> SpectralMatch:
    """Match at each working size in ``options.sizes`` and keep the map that tears least (for
    a pair with a cloud, in each candidate frame of the embedding, ``canonical.pair_frames``,
    keeping the frame whose maps keep area better).

    A map that swaps two limbs can be consistent in every local test (a leg onto a leg keeps
    handedness and passes the cycle test) but it tears the surface where the limbs join: close
    source points land far apart. Which working size avoids such a swap varies from pair to
    pair (seen on the 13k-vertex body with an earlier first map: 99% right when matched at
    4,000 points, 79% at 6,000, tear shares 0.0013 and 0.0027), so each size is tried, and a
    later one replaces the first only if it tears clearly less.

    A pair with a cloud is then matched again, every candidate with normals beside the
    spectral rows of its final ZoomOut (``SpectralOptions.normal_weight``), and that map is
    the one returned; the first mapping, which only gives the turn of those normals, is made
    at the smallest working size alone (0.56–0.88× the time, the kept matches as precise
    within a reseed's spread: docs/benchmarks.md).
    """
    return next(iter(_maps(source, target, seed, options, (False,))))


def _maps(source: Keyframe, target: Keyframe, seed: int, options: SpectralOptions,
          trades: tuple[bool, ...]) -> Iterator[SpectralMatch]:
    """``_match_pair``'s map once per entry of ``trades``: with the target's embedded legs as
    they are (False) or traded (True, ``_legs_traded``), the bases, rigid alignments and
    embeddings shared; each map is made only when it is asked for."""
    n = max(len(source.vertices), len(target.vertices))
    sizes = list(dict.fromkeys(min(size, n) for size in options.sizes))
    # Tears are counted on the input points, the same for every working size.
    src_pts = np.asarray(source.vertices, np.float64)
    tgt_pts = np.asarray(target.vertices, np.float64)
    neighbours = cKDTree(src_pts).query(src_pts, 9)[1][:, 1:]
    diameter = float(np.linalg.norm(tgt_pts.max(0) - tgt_pts.min(0)))
    # What does not depend on the embedding (inputs, bases, WKS, rigid alignment) is built
    # once per working size and shared by the candidate frames.
    prepared = {size: _prepare(source, target, seed, options, size) for size in sizes}
    embeddings: list = [None]
    if options.embedding_weight > 0 and not (source.is_mesh and target.is_mesh):
        # Embedded once per candidate frame on all input points; each working size takes its
        # rows. Of the frames' maps, the one nearer to keeping area wins (its functional map
        # nearer to orthogonal, Ovsjanikov et al. 2012): two poses of one body are nearly
        # isometric, and a frame that turns one keyframe wrongly maps its front to the
        # other's back, which is not. Agreement with the embedding cannot choose: a wrong
        # frame's map follows its wrong embedding (measured: 0.76 against 0.67 on the 13k
        # clouds of b, seed 1, the wrong map 0.2% right).
        embeddings = [(f.embed(src_pts, seed), f.embed(tgt_pts, seed + 100, target=True))
                      for f in pair_frames(src_pts, tgt_pts, seed)]
    for trade in trades:
        yield _mapped(prepared, options, sizes, src_pts, tgt_pts, neighbours, diameter,
                      [(e_src, _legs_traded(e_tgt)) for e_src, e_tgt in embeddings]
                      if trade and embeddings[0] is not None else embeddings)


def _mapped(prepared: dict[int, _Prepared], options: SpectralOptions, sizes: list[int],
            src_pts: np.ndarray, tgt_pts: np.ndarray, neighbours: np.ndarray, diameter: float,
            embeddings: list) -> SpectralMatch:
    """``_match_pair``'s map from its prepared working sizes and candidate frames."""
    # The start of a map (descriptors, screened first maps, handedness) does not depend on
    # the normals the second mapping adds, so both mappings share it.
    starts: dict[tuple[int, int], _Start] = {}

    def best_map(turn: np.ndarray | None, sizes: list[int]) -> SpectralMatch:
        chosen = []
        for frame, embedded in enumerate(embeddings):
            best, distortion = None, []
            for size in sizes:
                if (frame, size) not in starts:
                    starts[frame, size] = _start(prepared[size], options, embedded)
                match = _finish(prepared[size], options, starts[frame, size], turn)
                distortion.append(match.area_distortion)
                tear = _tear(match, src_pts, tgt_pts, neighbours, diameter)
                # Tear shares of sound maps differ by noise (±40% measured); a swap doubles it.
                if best is None or tear < options.tear_margin * best[1]:
                    best = (match, tear)
            best[0].tear = best[1]
            # Frames are compared size for size (a basis of fewer points fits a map less well).
            chosen.append((float(np.mean(distortion)), best[0]))
        return min(chosen, key=lambda c: c[0])[1]

    if embeddings[0] is None or options.normal_weight <= 0:
        return best_map(None, sizes)
    first = best_map(None, [min(sizes)])
    if len(first.correspondence) < 4:
        return best_map(None, sizes)
    # A limb is nearly a cylinder: a map may turn it about its axis, its front onto the
    # other's back, and every local test still passes (the legs of the 13k clouds of a 0→1:
    # 97% of their wrong points on the right leg, 12 cm off, sideways). Normals tell front
    # from back once turned into the target's frame by the rotation the first map's own
    # matches imply; the rigid alignment's rotation can be the wrong one (b's, turned 180°,
    # sent its map wrong with the gate trusting it: docs/method.md).
    c = first.correspondence
    turn, _ = kabsch(src_pts[c.source], tgt_pts[c.target])
    return best_map(turn, sizes)


def _mixed(source: Keyframe, target: Keyframe, seed: int,
           options: SpectralOptions) -> SpectralMatch:
    """A mesh against a cloud, matched as two clouds (``mixed.as_cloud``) for each of
    ``options.mesh_draws`` draws of the mesh's samples: a later draw replaces the first only
    if it tears clearly less (the rule that chooses between working sizes, ``_match_pair``),
    and the pair is trusted only if the gate trusts every draw (otherwise the first draw it
    refuses is returned, and refused). Letting the trusted draw win instead let a wrong map
    through that one draw had refused (5k, template against e's cloud, 46.7% right).

    One draw's map depends on where its samples fell: on the 13k-vertex body, template → cloud
    a 0→1, 84.5% of the kept matches within 5% of the diameter with seed 0 and 97.7 / 97.0%
    with seeds 1 / 2, whose maps agree on 99.9% of the vertices both keep (a draw's tear
    shares 0.0040 against 0.0020 / 0.0008); on b one draw in three maps 8% right (tear 0.0048
    against 0.0023 / 0.0017) while the other two agree on every common vertex. Each draw
    costs a whole match.
    """
    best = None
    for draw in range(max(1, options.mesh_draws)):
        s = seed + 2 * draw
        (s_cloud, s_rows), (t_cloud, t_rows) = as_cloud(source, s), as_cloud(target, s + 1)
        match = _on_rows(spectral_match(s_cloud, t_cloud, s, options), s_rows, t_rows)
        if not reliable(match, options):
            return match  # the pair is refused whatever later draws give: not drawn
        if best is None or match.tear < options.tear_margin * best.tear:
            best = match
    return best


def _on_rows(match: SpectralMatch, s_rows: np.ndarray, t_rows: np.ndarray) -> SpectralMatch:
    """A map between stand-ins (a mesh's samples, a cut-down view) put on the keyframes' own
    points: ``s_rows[i]`` is the source point that stand-in i is, ``t_rows`` the same."""
    match.correspondence, match.dense, match.source_rows = on_vertices(
        match.correspondence, match.dense, match.source_rows, s_rows, t_rows)
    return match


def _with_normals(kf: Keyframe) -> Keyframe:
    if kf.is_mesh or kf.normals is not None:
        return kf
    return Keyframe(kf.vertices, None, oriented_normals(kf.vertices, NEIGHBOURS))


class UnreliableMatches(InvalidInput):
    """The estimated matches of a pair cannot be trusted: too few passed the checks, (two
    meshes) the map is far from keeping area, or (a pair with a cloud) the map strays from
    the learned embedding's."""

    def __init__(self, kept: int, total: int, agreement: float | None = None,
                 distortion: float | None = None) -> None:
        self.kept, self.total = kept, total
        self.agreement, self.distortion = agreement, distortion
        super().__init__(
            f"could not estimate reliable correspondences: {self.why}; give some matches "
            f"for this pair, \"same_order\" if the keyframes share a vertex order, or "
            f"\"none\" to train without matches (then only implicit meshes follow the shapes)")

    @property
    def why(self) -> str:
        if self.distortion is not None:
            return (f"the map is far from keeping area (distortion {self.distortion:.2f}), as "
                    f"between two different shapes rather than two poses of one")
        if self.agreement is not None:
            return (f"the map and the learned embedding agree on only {self.agreement:.0%} of "
                    f"the points")
        return f"only {self.kept} of {self.total} matches passed the consistency checks"


def require_reliable(match: SpectralMatch, options: SpectralOptions = SpectralOptions()) -> None:
    """Refuse a match whose kept share is below ``options.min_kept_share``.

    Measured: below that share the kept matches are mostly wrong (bare point clouds, partial
    scans), and wrong matches drag the velocity field; better to say so. Two meshes are also
    refused where the map is far from keeping area (``options.max_area_distortion``): on
    procedural pairs the kept share let maps of two different figures through with 3.9% and
    18.1% of their matches right, at distortions of 0.85 and 0.88, while every right map
    (74% or more) stayed at 0.80 or below.
    """
    kept, total = len(match.correspondence), len(match.source_rows)
    if kept < max(4, options.min_kept_share * total):
        raise UnreliableMatches(kept, total)
    if match.two_meshes and match.area_distortion > options.max_area_distortion:
        raise UnreliableMatches(kept, total, distortion=match.area_distortion)
    if match.agreement is not None and match.agreement < options.min_agreement:
        raise UnreliableMatches(kept, total, match.agreement)


def reliable(match: SpectralMatch, options: SpectralOptions = SpectralOptions()) -> bool:
    """Whether ``require_reliable`` lets the match through."""
    try:
        require_reliable(match, options)
    except UnreliableMatches:
        return False
    return True


@dataclass
class _Prepared:
    """A pair at one working size, before any embedding: rows, bases, WKS, rigid alignment."""

    s_rows: np.ndarray
    t_rows: np.ndarray
    src: Surface
    tgt: Surface
    wks_src: np.ndarray
    wks_tgt: np.ndarray
    moved: np.ndarray        # the source's points rigidly aligned to the target
    screen: np.ndarray       # source rows on which the candidate maps are compared


def _prepare(source: Keyframe, target: Keyframe, seed: int, options: SpectralOptions,
             size: int) -> _Prepared:
    rng = np.random.default_rng(seed)
    src_kf, s_rows = matching_input(source, size, rng)
    tgt_kf, t_rows = matching_input(target, size, rng)
    src = build_surface(src_kf, options.n_eigen, "source")
    tgt = build_surface(tgt_kf, options.n_eigen, "target")
    r, t = rigid_alignment(src.points, tgt.points, seed=seed)
    screen = np.sort(rng.choice(len(src.points), min(options.screen_points, len(src.points)),
                                replace=False))
    return _Prepared(s_rows, t_rows, src, tgt, wave_kernel_signature(src.evals, src.evecs),
                     wave_kernel_signature(tgt.evals, tgt.evecs), src.points @ r.T + t, screen)


@dataclass
class _Start:
    """Where a map at one working size starts: the descriptors it compares, the embedding's
    rows, and the functional map of the best-oriented screened candidate."""

    d_src: np.ndarray
    d_tgt: np.ndarray
    e_src: np.ndarray | None
    e_tgt: np.ndarray | None
    handedness: float
    c0: np.ndarray


def _start(prep: _Prepared, options: SpectralOptions,
           embedded: tuple[np.ndarray, np.ndarray] | None) -> _Start:
    """The start of the map at one working size; ``embedded``: both keyframes' canonical
    positions, per input point (pairs that are not two meshes)."""
    src, tgt, screen = prep.src, prep.tgt, prep.screen
    wks_src, wks_tgt = prep.wks_src, prep.wks_tgt
    d_src, d_tgt, e_src, e_tgt = wks_src, wks_tgt, None, None
    if embedded is not None:
        e_src, e_tgt = embedded[0][prep.s_rows], embedded[1][prep.t_rows]
        d_src = _with_embedding(wks_src, e_src, options.embedding_weight)
        d_tgt = _with_embedding(wks_tgt, e_tgt, options.embedding_weight)
    first_maps = [_descriptor_map(src, tgt, d_src, d_tgt, prep.moved, w)
                  for w in (0.0, options.extrinsic_weight)]

    # The symmetry test needs symmetric descriptors: the WKS alone, not the embedding.
    flip = _odd_signs(src, wks_src, max(options.k_starts), options.odd_threshold)
    best = None
    candidates = [(p0, k, sign) for p0 in first_maps for k in options.k_starts
                  for sign in (False, True)]
    for p0, k, flipped in candidates:
        c0 = nearest_orthogonal(map_to_functional(src, tgt, p0, k))
        if flipped:
            c0 = flip[:k, None] * c0
        _, p_screen = zoomout(src, tgt, c0, options.k_screen, options.zoomout_step,
                               src_rows=screen)
        score = coarse_orientation(src, tgt, p_screen, screen)
        if best is None or score > best[0]:
            best = (score, c0)
    return _Start(d_src, d_tgt, e_src, e_tgt, *best)


def _finish(prep: _Prepared, options: SpectralOptions, start: _Start,
            turn: np.ndarray | None) -> SpectralMatch:
    """The map from its start; ``turn``: a rotation of the source into the target's frame,
    under which the final ZoomOut (and the cycle test's reverse one) also compares normals."""
    s_rows, t_rows, src, tgt = prep.s_rows, prep.t_rows, prep.src, prep.tgt
    d_src, d_tgt, e_src, e_tgt = start.d_src, start.d_tgt, start.e_src, start.e_tgt
    handedness, c0 = start.handedness, start.c0
    w = options.normal_weight
    normals = None if turn is None else (w * src.normals @ turn.T, w * tgt.normals)
    c, p = zoomout(src, tgt, c0, options.n_eigen, options.zoomout_step, extra=normals)
    # The reverse map, for the cycle test, starts from the transpose (C is near-orthogonal).
    # It compares the same normals in the source's frame, or the points the normals mended
    # would fail it.
    back = None if turn is None else (w * tgt.normals @ turn, w * src.normals)
    _, q = zoomout(tgt, src, c[:24, :24].T.copy(), options.n_eigen, options.zoomout_step,
                   extra=back)

    cycle = np.linalg.norm(src.points - src.points[q[p]], axis=1) / src.diameter
    desc = np.linalg.norm(d_src - d_tgt[p], axis=1)
    oriented = local_orientation(src, tgt, p) > 0
    keep = oriented & (cycle < options.cycle_tolerance) & \
        (desc <= np.quantile(desc, options.descriptor_quantile))
    agreement = None
    if e_src is not None:
        alone = cKDTree(e_tgt).query(e_src)[1]
        apart = np.linalg.norm(tgt.points[p] - tgt.points[alone], axis=1) / tgt.diameter
        agreement = float(np.mean(apart < options.agreement_radius))
    distortion = area_distortion(src, tgt, p)
    if keep.sum() < 4:
        return SpectralMatch(PairCorrespondence.none(), t_rows[p], s_rows, handedness, agreement,
                             distortion)
    conf = np.exp(-((cycle / options.cycle_tolerance) ** 2)) * \
        np.exp(-((desc / (np.median(desc) + 1e-12)) ** 2) / 8.0)
    # Decimation can put two matched points on one input vertex: keep the surer match.
    order = np.argsort(-conf[keep])
    src_idx, tgt_idx, conf = s_rows[keep][order], t_rows[p[keep]][order], conf[keep][order]
    _, first = np.unique(src_idx, return_index=True)
    corr = PairCorrespondence(src_idx[first], tgt_idx[first], conf[first])
    return SpectralMatch(corr, t_rows[p], s_rows, handedness, agreement, distortion)


def _with_embedding(wks: np.ndarray, canonical: np.ndarray, weight: float) -> np.ndarray:
    """WKS scaled to unit RMS beside canonical positions divided by 0.3, about their own RMS
    size (in the reference figure's heights), so that at weight 1 both weigh alike."""
    wks = wks / np.sqrt(np.mean(np.sum(wks ** 2, axis=1)))
    return np.hstack([wks, weight * canonical / 0.3])


def _tear(match: SpectralMatch, src_pts: np.ndarray, tgt_pts: np.ndarray,
          neighbours: np.ndarray, diameter: float, gap: float = 0.1) -> float:
    """Share of neighbouring input points whose images land more than ``gap`` diameters apart."""
    if len(match.correspondence) == 0:
        return np.inf
    rows = match.source_rows
    nearest = cKDTree(src_pts[rows]).query(src_pts)[1]  # each input point's working point
    image = tgt_pts[match.dense[nearest]]
    jump = np.linalg.norm(image[neighbours] - image[:, None, :], axis=2)
    return float(np.mean(jump > gap * diameter))


def _descriptor_map(src: Surface, tgt: Surface, d_src: np.ndarray, d_tgt: np.ndarray,
                    moved: np.ndarray, weight: float) -> np.ndarray:
    """Nearest neighbours in descriptor space, with rigidly aligned positions as a tie-break.

    ``moved`` are the source points after the flip-protected rigid alignment; with a
    ``weight`` they join the descriptors as a tie-break between a point and its mirror
    partner, which intrinsic descriptors cannot tell apart. (Keeping only mutual neighbours
    was tried: 96.8% instead of 99.8% right on pair a, so every point votes.)
    """
    def features(desc: np.ndarray, pos: np.ndarray) -> np.ndarray:
        desc = desc / np.sqrt(np.mean(np.sum(desc**2, axis=1)))
        return np.hstack([desc, weight * pos / tgt.diameter])

    return nearest_rows(features(d_src, moved), features(d_tgt, tgt.points))


def _odd_signs(src: Surface, desc: np.ndarray, k: int, threshold: float) -> np.ndarray:
    """−1 for eigenfunctions odd under the shape's left/right symmetry, +1 otherwise.

    Descriptors are symmetric functions, so their projection on an odd eigenfunction
    vanishes; a near-zero projection is how odd eigenfunctions are recognised.
    """
    proj = np.linalg.norm(src.evecs[:, :k].T @ (src.mass[:, None] * desc), axis=1)
    return np.where(proj < threshold * proj.max(), -1.0, 1.0)


def matching_input(kf: Keyframe, limit: int,
                    rng: np.random.Generator) -> tuple[Keyframe, np.ndarray]:
    """The keyframe to match on and, per point of it, the index of the input point it is.

    Large meshes are decimated (quadric error metric) and large clouds subsampled to about
    ``limit`` points: the matcher then sees inputs of similar density whatever their
    resolution (measured on the 13k-vertex body, pair a: 76% right on all vertices, 99.9%
    once decimated to 6,000), and it is 2–3× faster.
    """
    n = len(kf.vertices)
    if n <= limit:
        return kf, np.arange(n)
    if not kf.is_mesh:
        rows = np.sort(rng.choice(n, limit, replace=False))
        normals = None if kf.normals is None else kf.normals[rows]
        return Keyframe(kf.vertices[rows], None, normals), rows
    mesh = trimesh.Trimesh(kf.vertices, kf.faces, process=False)
    faces = min(2 * limit, len(kf.faces) - 1)  # a closed mesh has about twice as many faces
    coarse = mesh.simplify_quadric_decimation(face_count=faces)
    rows = cKDTree(kf.vertices).query(coarse.vertices)[1]
    return Keyframe(np.asarray(coarse.vertices), np.asarray(coarse.faces)), rows
