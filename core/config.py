"""One typed, documented configuration for the networks, the losses and the schedule.

All lengths are in the normalised space of a sequence (the joint bounding box of all keyframes
centred at the origin, its largest half-extent scaled to ``NORMALISED_HALF_EXTENT``); all times
are pair-local (s ∈ [0, 1] between keyframes k and k+1).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

NORMALISED_HALF_EXTENT = 0.8

# The regularisers of V (the paper's four and our acceleration term), the weights a caller
# may change. Which balance of rigidity against following the matches suits a motion is a
# trade-off the benchmarks measure (README, *Limits*), so it is a setting and not only a
# constant of ours.
REGULARISERS = ("smoothness", "volume", "distortion", "stretching", "acceleration")
MAX_REGULARISER_WEIGHT = 1e4
# The default weight of acceleration where a pair with a bare cloud has estimated matches:
# measured to help there and to cost area steadiness on meshes (docs/method.md, *A steadier
# path*). A whole sequence gets it when one of its pairs is such a pair.
CLOUD_ACCELERATION = 10.0
# Which pieces of φ's zero set an implicit mesh keeps (``core.components``), here so that the
# command line can offer them without importing torch.
MESH_COMPONENTS = ("supported", "all", "largest")


@dataclass(frozen=True)
class NetworkConfig:
    latent_dim: int = 16            # per keyframe; a pair is conditioned on 2·latent_dim
    latent_init_std: float = 0.1
    time_scale: float = 4.0         # s is fed to both nets as time_scale·s
    implicit_hidden: int = 96
    implicit_layers: int = 4
    implicit_beta: float = 100.0    # softplus sharpness of φ
    implicit_init_radius: float = 0.5
    velocity_hidden: int = 64
    velocity_layers: int = 3
    velocity_out_scale: float = 0.01  # last layer scaled so V starts close to 0
    velocity_position_scale: float = 10.0 # first-layer weight gain on x (see fields.py)


@dataclass(frozen=True)
class LossWeights:
    """Weights of the total loss. The coupling terms (surface_flow, level_set, stretching,
    normals_flow) tie φ to V and are ramped in during the joint phase
    (``objective.COUPLED_TERMS``)."""

    matching: float = 200.0          # ‖Φ(x_k) − y_{k+1}‖² on corresponded points
    smoothness: float = 0.5          # ‖(−αΔ + I)V‖²
    volume: float = 0.1              # |div V|
    # A tenth of the rigidity first used (0.2, 0.05): stiffer, the flow swung limbs about
    # their joints where captured ones bend (docs/method.md, Schedule; README, Quality).
    distortion: float = 0.02         # J2 of D = ½(∇V + ∇Vᵀ)
    stretching: float = 0.005        # ‖P(h∇Vᵀ∇V + ∇V + ∇Vᵀ)P‖_F
    # ‖DV/Ds‖² of the carried points along the flow. None: CLOUD_ACCELERATION where a pair with
    # a bare point cloud has estimated matches, else 0 (docs/method.md, *A steadier path*).
    acceleration: float | None = None
    continuity: float = 10.0         # ‖V_k(x, 1) − V_{k+1}(x, 0)‖² at shared keyframes
    level_set: float = 20.0          # (∂sφ + V·∇φ + λφR)²
    surface: float = 100.0           # |φ| on keyframe samples
    surface_flow: float = 100.0      # |φ| on source samples carried by the flow
    normals: float = 10.0            # 1 − cos(∇φ, n) where normals are known
    normals_flow: float = 10.0       # the same on the flow's levels, normals carried by ∇V
    eikonal: float = 10.0            # (‖∇φ‖ − 1)² on near-surface and box samples
    surface_area: float = 1.0        # exp(−a|φ|) on box samples (minimal area)
    distance: float = 100.0          # truncated unsigned distance on box samples at keyframes
    # The same between the keyframes, to the surface the flow carries there (``core.train``).
    # A setting, off: it did not take the sequence's implicit mesh out of pieces
    # (docs/method.md, *Losses*); 100, as the keyframes' term, turns it on.
    distance_flow: float = 0.0


@dataclass(frozen=True)
class TrainConfig:
    network: NetworkConfig = field(default_factory=NetworkConfig)
    weights: LossWeights = field(default_factory=LossWeights)
    smoothness_alpha: float = 0.01   # α in (−αΔ + I)V
    level_set_lambda: float = 1.0    # λ of the modified level-set term; 1 keeps φ an SDF
    stretching_step: float = 0.0     # h of the quadratic term; 0 is the continuous-time rate
    surface_area_sharpness: float = 100.0
    flow_steps: int = 4              # integration steps across one pair during training
    flow_integrator: str = "midpoint"
    # Each step moves the flow's inner time levels j/n by up to ± this share of half a step,
    # drawn anew, so that φ is held to the carried surface at every time, not at n fixed ones
    # (0: the fixed grid).
    flow_level_jitter: float = 0.0
    # Hold each carried sample at level s to s × φ where the flow ends (detached; zero at
    # s = 1) instead of to zero, and let the level-set term allow that constant rate: no foot
    # breaks off a single pair's implicit mesh, but a sequence loses (docs/method.md,
    # *Losses*), so a setting. False: every carried level held to zero, the paper's form.
    flow_level_ramp: bool = False
    # In the fine-tune phase (V frozen), hold φ to the carried samples as landing serves them,
    # Φ(x, s) + s·R(x), instead of to the flow alone, which misses keyframe k+1 by the
    # residual R: the implicit mesh then follows the paths the advected mesh takes. Closer
    # on every set measured, the pair's area a little less steady (docs/method.md,
    # *Schedule*). False: the flow alone, the paper's form.
    landed_finetune: bool = True
    symmetric_matching: bool = True  # also match targets carried back to s = 0
    # Progress points at which pairs with estimated matches and a bare cloud get coverage
    # matches for what those leave uncovered, through the flow so far (``core.coverage``).
    coverage_checks: tuple[float, ...] = (0.15, 0.3, 0.45, 0.6, 0.75)
    steps: int = 3000                # upper bound on optimiser steps
    budget_s: float | None = 120.0   # wall-time budget; progress is time-based when set
    warmup_fraction: float = 0.15    # velocity warm-up (φ fits keyframes alone meanwhile)
    ramp_fraction: float = 0.25      # then the coupling weight ramps 0 → 1 over this fraction
    finetune_fraction: float = 0.1   # last fraction: φ only, V and latents frozen
    learning_rate: float = 1e-2      # velocity net and latent codes
    implicit_learning_rate: float = 2e-3
    final_lr_fraction: float = 0.1   # cosine decay of the learning rate down to this fraction
    batch_matches: int = 384         # per pair and step
    batch_surface: int = 256         # surface samples per keyframe side
    batch_near: int = 128            # near-surface samples per keyframe side
    batch_box: int = 512             # uniform box samples per step
    batch_box_keyframe: int = 128    # box samples per keyframe side with known distance
    distance_truncation: float = 0.1
    carried_points: int = 2048       # per keyframe side: the surface carried along the flow
    carried_refresh: int = 25        # steps between carrying it again, through V as it is
    smoothness_stride: int = 4       # ΔV on every n-th flow point (and all box samples)
    max_pairs_per_step: int = 4      # long sequences draw this many pairs per step
    pool_size: int = 20000           # surface samples drawn once per keyframe
    near_knn: int = 50               # σ of near samples = distance to this neighbour
    box_margin: float = 0.1
    checkpoint_every_s: float = 15.0
    seed: int = 0
    # A pair whose estimated matches cannot be trusted: "train_without" them, or "refuse".
    unreliable_matches: str = "train_without"
    threads: int | None = None       # torch intra-op threads; None keeps torch's choice

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any], strict: bool = True) -> "TrainConfig":
        """Rebuild a config. Strict refuses unknown keys, so typos never pass silently; not
        strict drops them (a stored model whose config had an option this build no longer
        has: the network weights decide whether it still loads)."""
        data = dict(data)
        net = dict(data.pop("network", {}) or {})
        wts = dict(data.pop("weights", {}) or {})
        for kind, part in ((cls, data), (NetworkConfig, net), (LossWeights, wts)):
            unknown = _unknown_keys(kind, part)
            if unknown and strict:
                raise ValueError(f"unknown {kind.__name__} option(s): {', '.join(unknown)}")
            for key in unknown:
                del part[key]
        if "coverage_checks" in data:  # a list once it went through JSON
            data["coverage_checks"] = tuple(float(p) for p in data["coverage_checks"])
        return cls(network=NetworkConfig(**net), weights=LossWeights(**wts), **data)

    def with_overrides(self, **changes: Any) -> "TrainConfig":
        return replace(self, **changes)

    def with_default_acceleration(self, estimated_cloud_pair: bool) -> "TrainConfig":
        """The same config with the acceleration weight decided, if the caller left it open:
        ``CLOUD_ACCELERATION`` when a pair with a bare point cloud among its keyframes has
        estimated matches (where it was measured to help), else 0."""
        if self.weights.acceleration is not None:
            return self
        weight = CLOUD_ACCELERATION if estimated_cloud_pair else 0.0
        return replace(self, weights=replace(self.weights, acceleration=weight))

    def with_regularisers(self, **weights: float) -> "TrainConfig":
        """The same config with some of ``REGULARISERS`` re-weighted."""
        check_regularisers(weights)
        return replace(self, weights=replace(self.weights, **weights))


def check_regularisers(weights: dict[str, float]) -> None:
    """Refuse names outside ``REGULARISERS`` and weights outside [0, MAX_REGULARISER_WEIGHT]."""
    unknown = sorted(set(weights) - set(REGULARISERS))
    if unknown:
        raise ValueError(f"unknown regulariser(s) {', '.join(unknown)}; "
                         f"choose from {', '.join(REGULARISERS)}")
    for name, value in weights.items():
        if not (math.isfinite(value) and 0.0 <= value <= MAX_REGULARISER_WEIGHT):
            raise ValueError(f"weight of {name} must be between 0 and "
                             f"{MAX_REGULARISER_WEIGHT:g}, got {value!r}")


def _unknown_keys(kind: type, data: dict[str, Any]) -> list[str]:
    known = {f.name for f in fields(kind)}
    return sorted(set(data) - known)


PRESETS: dict[str, dict[str, Any]] = {
    # Quick look: a few tens of seconds; meshes are rougher.
    "draft": {"budget_s": 30.0, "steps": 1500},
    "default": {},
    # Longer schedule for final results.
    "high": {"budget_s": 600.0, "steps": 20000},
}


def preset(name: str, **overrides: Any) -> TrainConfig:
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose one of {', '.join(PRESETS)}")
    return TrainConfig().with_overrides(**{**PRESETS[name], **overrides})
