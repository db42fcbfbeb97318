"""The training schedule: velocity warm-up, joint phase with the coupling ramped in, fine-tune.

Progress p ∈ [0, 1] drives everything (phase, coupling ramp, cosine learning rate). It is
``step / cfg.steps``, or the share of the wall-time budget spent when that is larger, so a
budgeted run always finishes its schedule on time and an unbudgeted one is deterministic.

- p < warm-up: V learns the matching with its regularisers while φ fits the keyframes alone
  (the paper's warm-up trains V only; the two problems are independent then, so we run both).
- joint: the φ–V terms (surface along the flow, level-set residual, stretching) ramp 0 → 1.
- fine-tune: φ alone, V and the latent codes frozen.
"""

from __future__ import annotations

import io
import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import torch
from torch import Tensor

from . import coverage, landing
from .advect import advect_normalised
from .config import TrainConfig
from .correspondence import PairMatches, match_summary, resolve_correspondences
from .correspondence.partial import is_partial_pair
from .keyframes import Keyframe, Normalisation, Sequence
from .landing import PairLanding
from .model import FourDeformNet, ShapeModel, Timeline
from .normals import oriented_normals
from .objective import (Batch, Rows, carry, carry_levels, draw_batch, flowing_rows,
                        step_losses, total_loss)
from .runtime import configure_torch
from .sampling import CarriedSurface, PairData, pair_data, surface_pool

CHECKPOINT_VERSION = 1


@dataclass
class Progress:
    phase: str
    step: int
    fraction: float
    elapsed_s: float
    eta_s: float | None
    losses: dict[str, float]
    matched: tuple[int, int] | None = None  # (pairs estimated, pairs to estimate) while matching


# Return True to ask for a cooperative cancel; it is honoured after the current step.
ProgressCallback = Callable[[Progress], bool | None]
CheckpointCallback = Callable[[bytes], None]


class TrainingCancelled(Exception):
    """Raised when the progress callback asked to stop."""


@dataclass
class TrainResult:
    model: ShapeModel
    steps: int
    elapsed_s: float
    history: list[Progress] = field(default_factory=list)
    matches: list[PairMatches] = field(default_factory=list)


@dataclass
class PreparedSequence:
    """A validated sequence in normalised space, with pools and matches per pair."""

    keyframes: list[Keyframe]          # caller coordinates
    normalisation: Normalisation
    timeline: Timeline
    pairs: list[PairData]
    box_lo: torch.Tensor
    box_hi: torch.Tensor
    matches: list[PairMatches]


def prepare(sequence: Sequence, cfg: TrainConfig,
            on_progress: ProgressCallback | None = None) -> PreparedSequence:
    """Validate, estimate missing matches and build the sampling pools.

    While matches are estimated ``on_progress`` hears a "matching" phase before each pair,
    and can cancel there as during training.
    """
    given = _with_normals(sequence.validated())
    t0 = time.perf_counter()

    def report(done: int, total: int) -> None:
        if on_progress is not None and on_progress(Progress(
                "matching", 0, 0.0, time.perf_counter() - t0, None, {}, (done, total))):
            raise TrainingCancelled(f"cancelled while matching pair {done + 1} of {total}")
    seq, reasons, methods = resolve_correspondences(
        given, seed=cfg.seed, on_pair=report,
        refuse_unreliable=cfg.unreliable_matches == "refuse")
    norm = Normalisation.fit(seq.keyframes)
    normed = [Keyframe(norm.forward(kf.vertices), kf.faces, kf.normals) for kf in seq.keyframes]
    rng = np.random.default_rng(cfg.seed)
    pools = [surface_pool(kf, cfg.pool_size, cfg.near_knn, rng) for kf in normed]
    # Measured on bare clouds (docs/method.md, *Matches drawn evenly*); on given matches,
    # spread as the client chose, it lost on one seed of two.
    estimated = [c is None for c in given.correspondences]
    # Whether a pair is a whole against a part matters only for estimated matches (their
    # anchors are not landed on), and costs a cloud pair a third of a second: asked only there.
    pairs = [pair_data(i, normed[i], normed[i + 1], pools[i], pools[i + 1], c,
                       estimated=estimated[i],
                       partial=estimated[i] and is_partial_pair(seq.keyframes[i],
                                                                seq.keyframes[i + 1]))
             for i, c in enumerate(seq.correspondences)]
    pts = np.concatenate([kf.vertices for kf in normed])
    lo = torch.tensor(pts.min(0) - cfg.box_margin, dtype=torch.float32)
    hi = torch.tensor(pts.max(0) + cfg.box_margin, dtype=torch.float32)
    return PreparedSequence(seq.keyframes, norm, Timeline(seq.times), pairs, lo, hi,
                            match_summary(given, seq, reasons, methods))


def _with_normals(seq: Sequence) -> Sequence:
    """Bare clouds given without normals get oriented estimates (``core.normals``), for the
    matcher and for the SDF fit's normal term."""
    kfs = [kf if kf.is_mesh or kf.normals is not None else
           Keyframe(kf.vertices, None, oriented_normals(kf.vertices)) for kf in seq.keyframes]
    return Sequence(kfs, seq.times, seq.correspondences)


def phase_at(p: float, cfg: TrainConfig) -> tuple[str, float]:
    """(phase name, coupling weight) at progress p."""
    if p < cfg.warmup_fraction:
        return "warmup", 0.0
    if p >= 1.0 - cfg.finetune_fraction:
        return "finetune", 1.0
    return "joint", min(1.0, (p - cfg.warmup_fraction) / max(cfg.ramp_fraction, 1e-9))


def lr_factor(p: float, cfg: TrainConfig) -> float:
    """Cosine decay from 1 to ``final_lr_fraction`` over the schedule."""
    f = cfg.final_lr_fraction
    return f + (1.0 - f) * 0.5 * (1.0 + math.cos(math.pi * min(p, 1.0)))


class Trainer:
    """Runs the schedule on a prepared sequence; can checkpoint and resume."""

    def __init__(self, prepared: PreparedSequence, cfg: TrainConfig) -> None:
        self.data = prepared
        self.cfg = cfg = cfg.with_default_acceleration(
            any(p.estimated_with_cloud for p in prepared.pairs))
        torch.manual_seed(cfg.seed)
        self.net = FourDeformNet(len(prepared.keyframes), cfg)
        self.opt_phi = torch.optim.Adam(self.net.implicit.parameters(),
                                        lr=cfg.implicit_learning_rate)
        self.opt_v = torch.optim.Adam(
            list(self.net.velocity.parameters()) + [self.net.latents], lr=cfg.learning_rate)
        self.gen = torch.Generator().manual_seed(cfg.seed)
        self.pair_rng = np.random.default_rng(cfg.seed)
        self.step = 0
        self.elapsed = 0.0
        self.coverage_done = 0   # how many of cfg.coverage_checks have been done
        self.landing: dict[int, PairLanding] | None = None   # once V is frozen
        tl = prepared.timeline
        self.durations = torch.tensor([tl.duration(p) for p in range(tl.n_pairs)],
                                      dtype=torch.float32)

    def progress(self) -> float:
        p = self.step / self.cfg.steps
        if self.cfg.budget_s:
            p = max(p, self.elapsed / self.cfg.budget_s)
        return min(p, 1.0)

    def _pairs_for_step(self) -> list[PairData]:
        pairs = self.data.pairs
        if len(pairs) <= self.cfg.max_pairs_per_step:
            return pairs
        pick = self.pair_rng.choice(len(pairs), self.cfg.max_pairs_per_step, replace=False)
        return [pairs[i] for i in sorted(pick)]

    def train_step(self) -> Progress:
        p = self.progress()
        phase, coupling = phase_at(p, self.cfg)
        factor = lr_factor(p, self.cfg)
        for opt, base in ((self.opt_phi, self.cfg.implicit_learning_rate),
                          (self.opt_v, self.cfg.learning_rate)):
            for group in opt.param_groups:
                group["lr"] = base * factor
        train_velocity = phase != "finetune"
        checks = self.cfg.coverage_checks
        if train_velocity and self.coverage_done < len(checks) and \
                p >= checks[self.coverage_done]:
            self.update_coverage()
            while self.coverage_done < len(checks) and p >= checks[self.coverage_done]:
                self.coverage_done += 1
        if coupling > 0 and train_velocity and self.step % self.cfg.carried_refresh == 0 \
                and self.cfg.weights.distance_flow > 0:
            self.update_carried()
        batch = draw_batch(self._pairs_for_step(), self.cfg, self.data.box_lo,
                           self.data.box_hi, self.gen)
        terms = step_losses(self.net, batch, self.cfg, coupling, train_velocity,
                            self.durations, self.landed_paths(batch, train_velocity))
        loss = total_loss(terms, self.cfg, coupling)
        self.opt_phi.zero_grad(set_to_none=True)
        self.opt_v.zero_grad(set_to_none=True)
        loss.backward()
        if _finite_grads(self.net):  # skip a step that produced NaN, as the authors do
            self.opt_phi.step()
            if train_velocity:
                self.opt_v.step()
        self.step += 1
        values = {k: float(v.detach()) for k, v in terms.items()}
        values["total"] = float(loss.detach())
        return Progress(phase, self.step, p, self.elapsed, None, values)

    @torch.no_grad()
    def update_coverage(self) -> None:
        """Coverage matches for each pair with estimated matches and a bare cloud among its
        keyframes, through V as trained so far (``coverage.coverage_matches``). Two meshes
        get none: their estimated matches are dense and mostly right, and the extra rows
        made the mesh pair worse (docs/method.md, *Coverage matches*). Nor does a pair
        trained without matches: its flow has nothing to carry the source near the target
        yet (not measured)."""
        for pair in self.data.pairs:
            if not pair.estimated_with_cloud or len(pair.match_source) < 3:
                continue
            src = pair.source.points[self._cover_rows(pair.index, len(pair.source), 0)]
            tgt = pair.target.points[self._cover_rows(pair.index, len(pair.target), 1)]
            code = self.net.pair_code(torch.full((len(src),), pair.index, dtype=torch.long))
            moved = carry(self.net, src, code, self.cfg).numpy()
            tgt_np = tgt.numpy()
            diameter = float(np.linalg.norm(np.ptp(tgt_np, axis=0)))
            s_idx, t_idx = coverage.coverage_matches(moved, tgt_np, pair.match_target.numpy(),
                                                     diameter)
            pair.cover_source, pair.cover_target = src[s_idx], tgt[t_idx]

    @torch.no_grad()
    def update_carried(self) -> None:
        """Each pair's surface along the flow through V as trained so far: keyframe k
        carried forward, as the surface-along-the-flow term holds φ to, and the parts of
        keyframe k+1 it does not reach (further than twice the distance truncation from
        where it ends: what a partial source lacks) carried back. Not all of k+1 carried
        back: where the flow misses k+1, the two would ask φ for two surfaces in between."""
        for pair in self.data.pairs:
            paths = []
            for side, pool in enumerate((pair.source, pair.target)):
                rows = self._cover_rows(pair.index, len(pool), side, self.cfg.carried_points)
                x = pool.points[rows]
                code = self.net.pair_code(torch.full((len(x),), pair.index, dtype=torch.long))
                path = [x] + carry_levels(self.net, x, code, self.cfg, backward=side == 1)
                paths.append(torch.stack(path if side == 0 else path[::-1]))
            forward, back = paths
            unreached = torch.cdist(back[-1], forward[-1]).min(dim=1).values > \
                2.0 * self.cfg.distance_truncation
            pair.carried = CarriedSurface(torch.cat([forward, back[:, unreached]], dim=1))

    def _cover_rows(self, pair: int, n: int, side: int,
                    size: int = coverage.POINTS) -> np.ndarray:
        """The pool rows a pair's coverage checks (or its carried surface) use, the same at
        every check."""
        rng = np.random.default_rng([self.cfg.seed, pair, side])
        return np.sort(rng.choice(n, min(n, size), replace=False))

    def run(self, on_progress: ProgressCallback | None = None,
            on_checkpoint: CheckpointCallback | None = None,
            progress_every: int = 10) -> TrainResult:
        configure_torch(self.cfg.threads)
        history: list[Progress] = []
        last_ckpt = self.elapsed
        self.net.train()
        while self.progress() < 1.0:
            t0 = time.perf_counter()
            prog = self.train_step()
            self.elapsed += time.perf_counter() - t0
            frac = self.progress()
            prog.fraction = frac
            prog.elapsed_s = self.elapsed
            prog.eta_s = self.elapsed * (1.0 - frac) / frac if frac > 0 else None
            if self.step % progress_every == 0 or frac >= 1.0:
                history.append(prog)
                if on_progress is not None and on_progress(prog):
                    if on_checkpoint is not None:
                        on_checkpoint(self.checkpoint())
                    raise TrainingCancelled(f"cancelled at step {self.step}")
            if on_checkpoint is not None and self.elapsed - last_ckpt >= self.cfg.checkpoint_every_s:
                on_checkpoint(self.checkpoint())
                last_ckpt = self.elapsed
        return TrainResult(self.model(), self.step, self.elapsed, history, self.data.matches)

    def landed_paths(self, batch: Batch, train_velocity: bool) -> Tensor | None:
        """The landing residual of each row the flow carries in ``batch``, where the step holds
        φ to the landed paths (the fine-tune, with ``landed_finetune``); else None."""
        if train_velocity or not self.cfg.landed_finetune:
            return None
        return landed_offsets(flowing_rows(batch), self._frozen_landing())

    def _bare_model(self) -> ShapeModel:
        d = self.data
        unmatched = [m.pair for m in d.matches if m.count == 0]
        return ShapeModel(self.net, d.timeline, d.normalisation, d.keyframes, self.cfg,
                          unmatched_pairs=unmatched)

    def _frozen_landing(self) -> dict[int, PairLanding]:
        """Landing measured once V is frozen (the fine-tune phase): what the model will
        serve, so it is measured once and kept for ``model``."""
        if self.landing is None:
            self.landing = fit_landing(self._bare_model(), self.data.pairs)
        return self.landing

    def model(self) -> ShapeModel:
        model = self._bare_model()
        # V and the latent codes do not change after ``_frozen_landing`` measured it.
        model.landing = self.landing if self.landing is not None else \
            fit_landing(model, self.data.pairs)
        return model

    def checkpoint(self) -> bytes:
        buf = io.BytesIO()
        torch.save({
            "version": CHECKPOINT_VERSION,
            "net": self.net.state_dict(),
            "opt_phi": self.opt_phi.state_dict(),
            "opt_v": self.opt_v.state_dict(),
            "gen": self.gen.get_state(),
            "pair_rng": self.pair_rng.bit_generator.state,
            "step": self.step,
            "elapsed": self.elapsed,
            "coverage_done": self.coverage_done,
            "cover": [(p.cover_source, p.cover_target) for p in self.data.pairs],
            "carried": [None if p.carried is None else p.carried.levels
                        for p in self.data.pairs],
        }, buf)
        return buf.getvalue()

    def restore(self, blob: bytes) -> None:
        state = torch.load(io.BytesIO(blob), weights_only=True)
        if state.get("version") != CHECKPOINT_VERSION:
            raise ValueError("checkpoint was written by an incompatible version")
        self.net.load_state_dict(state["net"])
        self.opt_phi.load_state_dict(state["opt_phi"])
        self.opt_v.load_state_dict(state["opt_v"])
        self.gen.set_state(state["gen"])
        self.pair_rng.bit_generator.state = state["pair_rng"]
        self.step = int(state["step"])
        self.elapsed = float(state["elapsed"])
        # Absent from checkpoints written before coverage matches: none made yet.
        self.coverage_done = int(state.get("coverage_done", 0))
        self.landing = None  # measured on the V of before: measured again when needed
        for pair, (src, tgt) in zip(self.data.pairs, state.get("cover", [])):
            pair.cover_source, pair.cover_target = src, tgt
        for pair, levels in zip(self.data.pairs, state.get("carried", [])):
            pair.carried = None if levels is None else CarriedSurface(levels)


def train(sequence: Sequence, cfg: TrainConfig | None = None,
          on_progress: ProgressCallback | None = None,
          on_checkpoint: CheckpointCallback | None = None,
          resume_from: bytes | None = None) -> TrainResult:
    """Train one model for a whole sequence; resume from a checkpoint when one is given."""
    cfg = cfg or TrainConfig()
    trainer = Trainer(prepare(sequence, cfg, on_progress), cfg)
    if resume_from is not None:
        trainer.restore(resume_from)
    return trainer.run(on_progress, on_checkpoint)


def fit_landing(model: ShapeModel, pairs: list[PairData]) -> dict[int, PairLanding]:
    """Where the trained flow leaves each pair's matches: the residuals ``landing`` needs
    (a pair whose matches the service estimated gets ``fit_pair``'s outlier filter)."""
    out = {}
    times = model.timeline.times
    spreads: dict[int, landing.SurfaceSpread | None] = {}

    def spread(k: int) -> landing.SurfaceSpread | None:
        if k not in spreads:
            spreads[k] = landing.SurfaceSpread.of(_normalised_mesh(model, k))
        return spreads[k]
    for pair in pairs:
        rows = landing.subsample(len(pair.match_source), seed=pair.index)
        # Estimated matches against a bare cloud or scan are not landed on (``landed_on``):
        # a match's target is then a noisy sample, some are wrong, and the flow, which fits
        # them all at once, is the better guess. Measured the same hour (13k, a 0→1, 120 s,
        # seed 1): two clouds carried 1.21× linear interpolation's error with landing and
        # 1.19× without, 5.70 against 5.54 cm at key 1; a template mesh against a cloud
        # 1.69× against 1.42×, 14.4 against 10.0 cm. Between two meshes they are vertex to
        # vertex and nearly all right, and landing helps (the pair's source 2.68 cm off at
        # key 1, the flow 5.06). A whole's estimated anchors on a part of it are not landed
        # on either: a few are 5-10% of the diameter off (13k partial pair d, 120 s, a first
        # version of the anchors: the source ended 7.00 cm from its truth with landing,
        # 4.67 cm by the flow).
        if len(rows) == 0 or not pair.landed_on:
            continue
        src, tgt = pair.match_source[rows], pair.match_target[rows]
        t0, t1 = float(times[pair.index]), float(times[pair.index + 1])
        carried = advect_normalised(model, src, t0, t1, land=False)
        returned = advect_normalised(model, tgt, t1, t0, land=False)
        out[pair.index] = landing.fit_pair(src.numpy().astype(np.float64),
                                           tgt.numpy().astype(np.float64),
                                           carried.numpy().astype(np.float64),
                                           returned.numpy().astype(np.float64),
                                           estimated=pair.estimated,
                                           source_mesh=spread(pair.index),
                                           target_mesh=spread(pair.index + 1))
    return out


def landed_offsets(rows: Rows, fields: dict[int, PairLanding]) -> Tensor:
    """Each row's landing residual R (forward, from keyframe k), zero on a pair without."""
    out = np.zeros((len(rows.x), 3))
    pairs = rows.pair.numpy()
    for pair, fit in fields.items():
        on = pairs == pair
        if on.any():
            out[on] = fit.field(rows.x[on].numpy().astype(np.float64), forward=True)
    return torch.from_numpy(out).to(rows.x.dtype)


def _normalised_mesh(model: ShapeModel, k: int) -> landing.Mesh | None:
    kf = model.keyframes[k]
    return (model.normalisation.forward(kf.vertices), kf.faces) if kf.is_mesh else None


def _finite_grads(net: torch.nn.Module) -> bool:
    return all(p.grad is None or bool(torch.isfinite(p.grad).all()) for p in net.parameters())
