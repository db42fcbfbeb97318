"""One trained 4D shape: both fields, the latent table, the timeline and the normalisation.

Time: keyframe k sits at caller time ``times[k]``. Pair p spans [times[p], times[p+1]] and
uses the pair-local time s = (t − times[p]) / (times[p+1] − times[p]) ∈ [0, 1], so V is a
velocity in normalised units per pair-local time. Before the first keyframe s < 0 on the first
pair; after the last, s > 1 on the last pair (extrapolation).
"""

from __future__ import annotations

from typing import Iterable

import numpy as np
import torch
from torch import Tensor, nn

from .config import TrainConfig
from .fields import Jet, implicit_field, velocity_field
from .keyframes import Keyframe, Normalisation


class Timeline:
    def __init__(self, times: np.ndarray) -> None:
        self.times = np.asarray(times, dtype=np.float64)
        if self.times.ndim != 1 or len(self.times) < 2 or (np.diff(self.times) <= 0).any():
            raise ValueError("times must be strictly increasing with at least two entries")

    @property
    def n_pairs(self) -> int:
        return len(self.times) - 1

    @property
    def start(self) -> float:
        return float(self.times[0])

    @property
    def end(self) -> float:
        return float(self.times[-1])

    def duration(self, pair: int) -> float:
        return float(self.times[pair + 1] - self.times[pair])

    def locate(self, t: float) -> tuple[int, float]:
        """(pair, local s) for caller time t; outside the keyframes s leaves [0, 1]."""
        p = int(np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, self.n_pairs - 1))
        return p, (t - self.times[p]) / self.duration(p)

    def nearest_keyframe(self, t: float) -> int:
        return int(np.argmin(np.abs(self.times - t)))

    def is_extrapolated(self, t: float) -> bool:
        return t < self.start or t > self.end


class FourDeformNet(nn.Module):
    """φ(x, s, z), V(x, s, z) and the per-keyframe latent codes z_k."""

    def __init__(self, n_keyframes: int, config: TrainConfig) -> None:
        super().__init__()
        nc = config.network
        self.latent_dim = nc.latent_dim
        self.implicit = implicit_field(nc.latent_dim, nc.implicit_hidden, nc.implicit_layers,
                                       nc.implicit_beta, nc.implicit_init_radius)
        self.velocity = velocity_field(nc.latent_dim, nc.velocity_hidden, nc.velocity_layers,
                                       nc.velocity_out_scale, nc.velocity_position_scale)
        self.latents = nn.Parameter(torch.randn(n_keyframes, nc.latent_dim) * nc.latent_init_std)
        # Time enters scaled: φ's time weights start at zero, and a larger input lets them
        # learn a surface that sweeps across space within one pair in few steps.
        self.time_scale = float(nc.time_scale)

    def pair_code(self, pairs: Tensor) -> Tensor:
        """(N,) pair indices → (N, 2·latent_dim) codes z_p ⊕ z_{p+1}."""
        # index_select, not indexing: indexing's backward (index_put_ with accumulate) sums
        # the many rows of one pair in thread order, so two runs with one seed drifted apart.
        return torch.cat([self.latents.index_select(0, pairs),
                          self.latents.index_select(0, pairs + 1)], dim=-1)

    def _inputs(self, x: Tensor, s: Tensor, code: Tensor) -> Tensor:
        s = torch.as_tensor(s, dtype=x.dtype).reshape(-1, 1).expand(len(x), 1)
        return torch.cat([x, self.time_scale * s, code], dim=-1)

    def phi(self, x: Tensor, s: Tensor, code: Tensor) -> Tensor:
        return self.implicit(self._inputs(x, s, code)).squeeze(-1)

    def phi_with_grad(self, x: Tensor, s: Tensor, code: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """φ, ∇xφ (N, 3) and ∂sφ (N,), differentiable with respect to the parameters.

        One reverse sweep gives all four derivatives of a scalar field, cheaper here than
        four forward tangents; it is written out as plain operations
        (``DerivativeMLP.value_and_input_grad``) so that training needs no double backward.
        """
        phi, grad = self.implicit.value_and_input_grad(self._inputs(x, s, code))
        return phi, grad[:, :3], grad[:, 3] * self.time_scale

    def v(self, x: Tensor, s: Tensor, code: Tensor) -> Tensor:
        return self.velocity(self._inputs(x, s, code))

    def v_jet(self, x: Tensor, s: Tensor, code: Tensor, laplacian: bool = True) -> Jet:
        """V with its spatial Jacobian (N, 3, 3) and pure second derivatives (N, 3, 3)."""
        return self.velocity.jet(self._inputs(x, s, code), n_diff=3, second=laplacian)


class ShapeModel:
    """A trained sequence as inference sees it: net + timeline + normalisation + keyframes."""

    def __init__(self, net: FourDeformNet, timeline: Timeline, normalisation: Normalisation,
                 keyframes: list[Keyframe], config: TrainConfig,
                 unmatched_pairs: Iterable[int] = ()) -> None:
        self.net = net.eval()
        self.timeline = timeline
        self.normalisation = normalisation
        self.keyframes = keyframes  # in caller coordinates
        self.config = config
        # Pairs trained without matches: V there follows φ only, so carried points drift.
        self.unmatched_pairs = frozenset(int(p) for p in unmatched_pairs)
        # Per matched pair, the residual fields that make carried points land (``landing``).
        self.landing: dict = {}
        # Surfaces of point-cloud keyframes, taken from φ when first asked for
        # (``frames.keyframe_surface``); deterministic, so never stored.
        self.surfaces: dict = {}

    def code(self, pair: int, n: int) -> Tensor:
        with torch.no_grad():
            return self.net.pair_code(torch.full((n,), pair, dtype=torch.long))
