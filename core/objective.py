"""One training step's objective: draw a batch, carry it through the flow, sum the losses.

Reads like the method section: corresponded and surface points of keyframe k are advected by V
across the pair (s: 0 → 1); the matching loss pulls the corresponded ones onto their partners;
φ must vanish on the keyframes and on everything the flow carries from them, its gradient
along a mesh keyframe's normals turned by the flow (that is what makes the in-between level
sets follow V); the level-set residual ties ∂sφ to V along the way; V is
kept smooth, volume-preserving, undistorted and unstretched on the surface.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from . import coverage
from . import losses as L
from .config import TrainConfig
from .model import FourDeformNet
from .sampling import PairData, box_samples, draw, draw_weighted, near_samples


@dataclass
class Rows:
    """A block of sample rows: positions and the pair each row belongs to."""

    x: Tensor
    pair: Tensor

    @staticmethod
    def cat(blocks: list["Rows"]) -> "Rows":
        return Rows(torch.cat([b.x for b in blocks]), torch.cat([b.pair for b in blocks]))


@dataclass
class Batch:
    match: Rows
    match_target: Tensor
    match_weight: Tensor
    src_surface: Rows
    src_normals: Tensor | None
    src_from_mesh: Tensor     # (n_surf,) bool: the source sample's normal is a face normal
    src_near: Rows
    tgt_surface: Rows
    tgt_normals: Tensor | None
    tgt_near: Rows
    box: Rows
    box_s: Tensor
    key_box: Rows             # box samples at a keyframe (s = 0 or 1) ...
    key_box_s: Tensor
    key_box_dist: Tensor      # ... with their unsigned distance to it
    flow_box: Rows            # box samples at times between the keyframes ...
    flow_box_s: Tensor
    flow_box_dist: Tensor     # ... with their distance to the pair's surface carried there
    level_s: list[float]      # the flow's time levels this step, 0 … 1 (``level_times``)


def draw_batch(pairs: list[PairData], cfg: TrainConfig, lo: Tensor, hi: Tensor,
               gen: torch.Generator) -> Batch:
    def tag(x: Tensor, p: PairData) -> Rows:
        return Rows(x, torch.full((len(x),), p.index, dtype=torch.long))

    # Batch sizes are per step: a step over several pairs shares them, so its cost does not
    # grow with the length of the sequence.
    share = 1.0 / len(pairs)
    n_match, n_surf, n_near, n_key_box = (max(16, int(round(n * share))) for n in (
        cfg.batch_matches, cfg.batch_surface, cfg.batch_near, cfg.batch_box_keyframe))
    # One list per Batch field, filled pair by pair and concatenated at the end.
    parts: dict[str, list] = {name: [] for name in (
        "match", "match_target", "match_weight", "src_surface", "src_normals",
        "src_from_mesh", "src_near", "tgt_surface", "tgt_normals", "tgt_near",
        "key_box", "key_box_s", "key_box_dist", "flow_box", "flow_box_s", "flow_box_dist")}
    for p in pairs:
        for pool, side in ((p.source, 0.0), (p.target, 1.0)):
            x = box_samples(lo, hi, n_key_box, gen)
            parts["key_box"].append(tag(x, p))
            parts["key_box_s"].append(torch.full((len(x),), side))
            parts["key_box_dist"].append(pool.distance(x))
        if p.carried is not None and cfg.weights.distance_flow > 0:
            strata = max(1, cfg.flow_steps - 1)
            for i in range(strata):  # one time in each stratum of (0, 1), drawn anew
                s = (i + float(torch.rand((), generator=gen))) / strata
                x = box_samples(lo, hi, n_key_box, gen)
                parts["flow_box"].append(tag(x, p))
                parts["flow_box_s"].append(torch.full((len(x),), s))
                parts["flow_box_dist"].append(p.carried.distance(x, s))
        i = draw_weighted(p.match_draw, len(p.match_source), n_match, gen)
        parts["match"].append(tag(p.match_source[i], p))
        parts["match_target"].append(p.match_target[i])
        parts["match_weight"].append(p.match_weight[i])
        if p.cover_source is not None and len(p.cover_source):
            i = draw(len(p.cover_source), max(1, n_match // 2), gen)
            parts["match"].append(tag(p.cover_source[i], p))
            parts["match_target"].append(p.cover_target[i])
            parts["match_weight"].append(torch.full((len(i),), coverage.WEIGHT))
        for pool, side in ((p.source, "src"), (p.target, "tgt")):
            j = draw(len(pool), n_surf, gen)
            parts[f"{side}_surface"].append(tag(pool.points[j], p))
            parts[f"{side}_normals"].append(None if pool.normals is None else pool.normals[j])
            if side == "src":
                parts["src_from_mesh"].append(torch.full((len(j),), pool.from_mesh))
            k = draw(len(pool), n_near, gen)
            parts[f"{side}_near"].append(tag(near_samples(pool, k, gen), p))
    box_pairs = torch.tensor([p.index for p in pairs])[draw(len(pairs), cfg.batch_box, gen)]
    box = Rows(box_samples(lo, hi, cfg.batch_box, gen), box_pairs)
    empty = {"flow_box": [Rows(torch.zeros(0, 3), torch.zeros(0, dtype=torch.long))],
             "flow_box_s": [torch.zeros(0)], "flow_box_dist": [torch.zeros(0)]}
    joined = {name: Rows.cat(v) if isinstance(v[0], Rows) else
              _cat_or_none(v) if name.endswith("normals") else torch.cat(v)
              for name, v in ((n, v or empty[n]) for n, v in parts.items())}
    return Batch(**joined, box=box, box_s=torch.rand(cfg.batch_box, generator=gen),
                 level_s=level_times(cfg, gen))


def level_times(cfg: TrainConfig, gen: torch.Generator | None = None) -> list[float]:
    """The flow's time levels for one step: 0, the inner j/n each moved by up to
    ± ``flow_level_jitter`` × half a step (drawn from ``gen``; without one, the fixed grid),
    and 1."""
    if not 0.0 <= cfg.flow_level_jitter <= 1.0:  # beyond 1 the levels could change order
        raise ValueError(f"flow_level_jitter must be in [0, 1], not {cfg.flow_level_jitter}")
    n = cfg.flow_steps
    inner = torch.arange(1, n, dtype=torch.float64)
    if gen is not None and cfg.flow_level_jitter > 0 and n > 1:
        inner = inner + cfg.flow_level_jitter * (torch.rand(n - 1, generator=gen,
                                                             dtype=torch.float64) - 0.5)
    return [0.0] + (inner / n).tolist() + [1.0]


def _cat_or_none(parts: list[Tensor | None]) -> Tensor | None:
    return None if any(p is None for p in parts) else torch.cat(parts)


@dataclass
class Flow:
    """Positions at each time level s_j = j/n and V's jet there (levels 0..n)."""

    levels: list[Tensor]
    s: list[float]
    v: list[Tensor]
    jac: list[Tensor]


def rollout(net: FourDeformNet, x0: Tensor, code: Tensor, cfg: TrainConfig,
            jet_at_end: bool, level_s: list[float] | None = None) -> Flow:
    """Integrate dx/ds = V(x, s, z) from s = 0 to 1 through the time levels ``level_s``
    (default: the fixed grid j/n), taking V's Jacobian at every level."""
    times = level_times(cfg) if level_s is None else level_s
    n = len(times) - 1
    x = x0
    flow = Flow([], [], [], [])
    for j, s in enumerate(times):
        flow.levels.append(x)
        flow.s.append(s)
        if j == n and not jet_at_end:
            break
        jet = net.v_jet(x, torch.tensor(s), code, laplacian=False)
        flow.v.append(jet.value)
        flow.jac.append(jet.grad)
        if j == n:
            break
        h = times[j + 1] - s
        if cfg.flow_integrator == "euler":
            x = x + h * jet.value
        else:
            mid = x + 0.5 * h * jet.value
            x = x + h * net.v(mid, torch.tensor(s + 0.5 * h), code)
    return flow


def flow_back(net: FourDeformNet, y1: Tensor, code: Tensor, cfg: TrainConfig) -> Tensor:
    """Integrate the same field backward, s = 1 → 0 (values only, for the matching term)."""
    return carry(net, y1, code, cfg, backward=True)


def carry(net: FourDeformNet, y: Tensor, code: Tensor, cfg: TrainConfig,
          backward: bool = False) -> Tensor:
    """Integrate V across the pair, s = 0 → 1 (or 1 → 0), as training does; values only."""
    return carry_levels(net, y, code, cfg, backward)[-1]


def carry_levels(net: FourDeformNet, y: Tensor, code: Tensor, cfg: TrainConfig,
                 backward: bool = False) -> list[Tensor]:
    """``carry``'s positions after each of its steps: at s = 1/n, 2/n, … 1 (backward:
    (n−1)/n, … 0)."""
    n = cfg.flow_steps
    h = (-1.0 if backward else 1.0) / n
    out = []
    for j in range(n):
        s = (1.0 if backward else 0.0) + j * h
        v = net.v(y, torch.tensor(s), code)
        if cfg.flow_integrator == "euler":
            y = y + h * v
        else:
            y = y + h * net.v(y + 0.5 * h * v, torch.tensor(s + 0.5 * h), code)
        out.append(y)
    return out


def flowing_rows(batch: Batch) -> Rows:
    """The rows the flow carries in a step: matches, then surface, then near-surface samples
    of each pair's keyframe k."""
    return Rows.cat([batch.match, batch.src_surface, batch.src_near])


def step_losses(net: FourDeformNet, batch: Batch, cfg: TrainConfig, coupling: float,
                train_velocity: bool, durations: Tensor | None = None,
                landed: Tensor | None = None) -> dict[str, Tensor]:
    """All loss terms of one step, unweighted. ``coupling`` > 0 adds the φ–V terms;
    ``durations`` (each pair's length in caller time) adds velocity continuity at the
    keyframes two pairs share. ``landed`` (V frozen only): each flowing row's landing
    residual R, so that φ is held to the paths as served, Φ(x, s) + s·R(x), moving at
    V + R."""
    out: dict[str, Tensor] = {}
    n_match, n_surf = len(batch.match.x), len(batch.src_surface.x)
    flowing = flowing_rows(batch)
    code = net.pair_code(flowing.pair)
    couple = coupling > 0.0

    with torch.set_grad_enabled(train_velocity and torch.is_grad_enabled()):
        flow = rollout(net, flowing.x, code, cfg, jet_at_end=couple, level_s=batch.level_s)
    if landed is not None:
        if train_velocity:  # R was measured on a frozen V: a moving V would outdate it
            raise ValueError("landed paths need a frozen velocity field")
        flow.levels = [x + s * landed for x, s in zip(flow.levels, flow.s)]
        flow.v = [v + landed for v in flow.v]
    if train_velocity:
        # The Laplacian costs twice the Jacobian: take it on the box samples and on a fixed
        # share of the flow's points (an unbiased subsample of the same integral).
        n_levels = cfg.flow_steps
        stride = max(1, cfg.smoothness_stride)
        lap_x = torch.cat([batch.box.x] + [x[::stride].detach() for x in flow.levels[:n_levels]])
        lap_s = torch.cat([batch.box_s] + [torch.full((len(x[::stride]),), s)
                                            for x, s in zip(flow.levels[:n_levels], flow.s)])
        lap_pair = torch.cat([batch.box.pair] + [flowing.pair[::stride]] * n_levels)
        lap_jet = net.v_jet(lap_x, lap_s.unsqueeze(-1), net.pair_code(lap_pair), laplacian=True)
        # Volume and distortion act where the shape moves (the flow's points): empty space
        # between limbs need not move rigidly. Smoothness above also covers the box.
        jac = torch.cat(flow.jac[:n_levels])
        if n_match:
            matching = L.matching_loss(flow.levels[-1][:n_match], batch.match_target,
                                       batch.match_weight)
            if cfg.symmetric_matching:  # targets carried back must land on their sources too
                back = flow_back(net, batch.match_target, code[:n_match], cfg)
                matching = 0.5 * (matching + L.matching_loss(back, batch.match.x,
                                                             batch.match_weight))
            out["matching"] = matching
        out["smoothness"] = L.smoothness_loss(lap_jet.value, lap_jet.second.sum(-1),
                                              cfg.smoothness_alpha)
        out["volume"] = L.volume_loss(jac)
        out["distortion"] = L.distortion_loss(jac)
        if (cfg.weights.acceleration or 0.0) > 0 and len(flow.v) > 1:
            out["acceleration"] = L.acceleration_loss(flow.v, _steps(flow))
        if durations is not None:
            continuity = _continuity(net, batch.tgt_surface, durations)
            if continuity is not None:
                out["continuity"] = continuity

    # φ on everything at s = 0 (level 0 of the flow holds keyframe k's samples), on keyframe
    # k+1's samples at s = 1, on box samples at random s and, when coupled, on every later level.
    blocks: dict[str, tuple[Rows, Tensor]] = {
        "flowing": (flowing, torch.zeros(len(flowing.x))),
        "tgt_surface": (batch.tgt_surface, torch.ones(len(batch.tgt_surface.x))),
        "tgt_near": (batch.tgt_near, torch.ones(len(batch.tgt_near.x))),
        "box": (batch.box, batch.box_s),
        "key_box": (batch.key_box, batch.key_box_s),
    }
    if couple and len(batch.flow_box.x):
        blocks["flow_box"] = (batch.flow_box, batch.flow_box_s)
    later = [f"level_{j}" for j in range(1, len(flow.levels))] if couple else []
    for name, x, s in zip(later, flow.levels[1:], flow.s[1:]):
        blocks[name] = (Rows(x, flowing.pair), torch.full((len(x),), s))
    phi, grad, dphi_ds = _phi_on_blocks(net, blocks)
    # The rows of a flow level (and of "flowing", its level 0): matches, then surface
    # samples, then near-surface samples.
    on = slice(0, n_match + n_surf)
    src = slice(n_match, n_match + n_surf)
    near = slice(n_match + n_surf, None)

    out["surface"] = L.surface_loss(torch.cat([phi["flowing"][src], phi["tgt_surface"]]))
    normal_terms = []
    if batch.src_normals is not None:
        normal_terms.append(L.normal_loss(grad["flowing"][src], batch.src_normals))
    if batch.tgt_normals is not None:
        normal_terms.append(L.normal_loss(grad["tgt_surface"], batch.tgt_normals))
    if normal_terms:
        out["normals"] = torch.stack(normal_terms).mean()
    out["surface_area"] = L.surface_area_loss(phi["box"], cfg.surface_area_sharpness)
    out["distance"] = L.distance_loss(phi["key_box"], batch.key_box_dist,
                                      cfg.distance_truncation)
    eik_grads = [grad["flowing"][near], grad["tgt_near"], grad["box"], grad["key_box"]]
    if "flow_box" in phi:
        # Between the keyframes only the eikonal and area terms reached empty space, and φ
        # kept zero sets there, blobs far from any surface (docs/method.md, *Networks*).
        out["distance_flow"] = L.distance_loss(phi["flow_box"], batch.flow_box_dist,
                                               cfg.distance_truncation)
        eik_grads.append(grad["flow_box"])

    if couple:
        levels = ["flowing"] + later
        if cfg.flow_level_ramp:
            # Where the flow misses keyframe k+1, its carried samples and the keyframe's own
            # cannot both be on φ's zero set at s = 1, and held to zero at every level they
            # pin the in-between surface to one that cannot end on the keyframe (a fast,
            # thin limb broke off: docs/method.md, *Losses*). Each sample is held instead to
            # s × its level where the flow ends (detached), as landing moves carried points
            # by s × their residual; zero at s = 1 still draws V onto keyframe k+1.
            end = phi[later[-1]].detach()
            held = [phi[k][on] - s * end[on] for k, s in zip(later[:-1], flow.s[1:-1])]
            out["surface_flow"] = L.surface_loss(torch.cat(held + [phi[later[-1]][on]]))
            rate = torch.cat([end - phi["flowing"].detach()] * len(levels))
        else:
            out["surface_flow"] = L.surface_loss(torch.cat([phi[k][on] for k in later]))
            rate = None
        out["level_set"] = L.level_set_residual(
            torch.cat([phi[k] for k in levels]), torch.cat([grad[k] for k in levels]),
            torch.cat([dphi_ds[k] for k in levels]), torch.cat(flow.v), torch.cat(flow.jac),
            cfg.level_set_lambda, rate)
        eik_grads += [grad[k][near] for k in later]
        # Only where the keyframe's normals come from its faces: a cloud's estimated normals,
        # carried by a flow built on estimated matches, pulled its points further off
        # (README, *Normals along the flow*).
        exact = torch.nonzero(batch.src_from_mesh).squeeze(-1)
        if batch.src_normals is not None and cfg.weights.normals_flow > 0 and len(exact):
            out["normals_flow"] = L.normal_loss(
                torch.cat([grad[k][src][exact] for k in later]),
                _carried_normals(flow, batch.src_normals[exact], exact + n_match))
        if train_velocity:
            jac_on = torch.cat([j[on] for j in flow.jac[:-1]])
            normals_on = torch.cat([grad[k][on] for k in levels[:-1]]).detach()
            out["stretching"] = L.stretching_loss(jac_on, normals_on, cfg.stretching_step)
    out["eikonal"] = L.eikonal_loss(torch.cat(eik_grads))
    return out


def _carried_normals(flow: Flow, normals: Tensor, rows: slice | Tensor) -> Tensor:
    """Keyframe normals carried along the flow to every later level, stacked like them.

    A surface moved by V turns its normals by the inverse transpose of the deformation
    gradient: dn/ds = A n with A = −∇Vᵀ, then renormalised. Each step is the implicit
    midpoint (Cayley) step n ← (I − hA/2)⁻¹(I + hA/2) n with A from the mean Jacobian of
    its two ends, exact in length for the rotating part, where an explicit step would tilt
    normals towards the plane of rotation at every step. Detached: they supervise φ's
    orientation at the in-between levels.
    """
    n, out = normals.detach(), []
    eye = torch.eye(3)
    for j, h in enumerate(_steps(flow)):
        a = -0.5 * (flow.jac[j][rows] + flow.jac[j + 1][rows]).detach().transpose(1, 2)
        rhs = n + 0.5 * h * (a @ n.unsqueeze(-1)).squeeze(-1)
        n = L.unit(torch.linalg.solve(eye - 0.5 * h * a, rhs))
        out.append(n)
    return torch.cat(out)


def _steps(flow: Flow) -> list[float]:
    """The lengths of the flow's time steps, level to level."""
    return [b - a for a, b in zip(flow.s[:-1], flow.s[1:])]


def _continuity(net: FourDeformNet, at: Rows, durations: Tensor) -> Tensor | None:
    """``continuity_loss`` on keyframe k+1's samples of pairs k that have a next pair.

    Velocities are per unit of pair-local time s; a pair of duration d moves a point by
    V/d per unit of caller time, so both are brought to the mean duration of the two pairs.
    """
    inner = at.pair < len(durations) - 1
    if not bool(inner.any()):
        return None
    x, pair = at.x[inner], at.pair[inner]
    n = len(x)
    # One pass through V: pair k at s = 1 and pair k+1 at s = 0 on the same points.
    v = net.v(torch.cat([x, x]), torch.cat([torch.ones(n), torch.zeros(n)]),
              net.pair_code(torch.cat([pair, pair + 1])))
    d_end, d_start = durations[pair], durations[pair + 1]
    mean = 0.5 * (d_end + d_start)
    return L.continuity_loss(v[:n] * (mean / d_end).unsqueeze(-1),
                             v[n:] * (mean / d_start).unsqueeze(-1))


def _phi_on_blocks(net: FourDeformNet, blocks: dict[str, tuple[Rows, Tensor]]
                   ) -> tuple[dict[str, Tensor], dict[str, Tensor], dict[str, Tensor]]:
    """φ, ∇φ and ∂sφ on every named block of rows, in one pass through φ."""
    rows = Rows.cat([b for b, _ in blocks.values()])
    s_all = torch.cat([s for _, s in blocks.values()]).unsqueeze(-1)
    phi, grad, dphi_ds = net.phi_with_grad(rows.x, s_all, net.pair_code(rows.pair))
    sizes = [len(b.x) for b, _ in blocks.values()]
    return tuple(dict(zip(blocks, torch.split(t, sizes))) for t in (phi, grad, dphi_ds))


COUPLED_TERMS = ("surface_flow", "level_set", "stretching", "normals_flow", "distance_flow")


def total_loss(terms: dict[str, Tensor], cfg: TrainConfig, coupling: float) -> Tensor:
    w = cfg.weights
    total = torch.zeros(())
    for name, value in terms.items():
        weight = getattr(w, name)
        if name in COUPLED_TERMS:
            weight = weight * coupling
        total = total + weight * value
    return total
