"""Moving points through the learned velocity field, forward or backward, to any time.

dx/ds = V(x, s, z_p) is integrated piece by piece: the path from ``t_from`` to ``t_to`` is cut
at keyframe times, and each piece uses its own pair code and pair-local time. The step size is
a property of the integration (``steps_per_pair``), not of training. Beyond the first or last
keyframe, ``extrapolation="hold"`` keeps the boundary field V(·, s∈{0,1}) (steady motion; the
default, because the net never saw s outside [0, 1]) and ``"network"`` feeds s outside [0, 1]
to the net as the paper's Fig. 5 does.

A piece that leaves a keyframe into its pair ends corrected toward the pair's matches
(``core.landing``): the flow's residual at the matches is blended in along the pair, so
matched points reach their targets at the next keyframe.

Points are carried only through pairs trained with matches: where a pair had none, V follows
φ's level sets but nothing ties it to where surface points go (``bench.quality
--correspondences none``: carried points 32.6 cm off their targets on the 5k-vertex body,
against 3.4 cm with 10% of the true matches), so
``advect`` raises ``UnmatchedPairs`` rather than return points that look right and are not.
"""

from __future__ import annotations

import math
from typing import Iterable, Iterator

import numpy as np
import torch
from torch import Tensor

from . import landing
from .model import ShapeModel, Timeline

CHUNK = 65536
INTEGRATORS = ("euler", "midpoint", "rk4")
EXTRAPOLATION_MODES = ("hold", "network")


def segments(timeline: Timeline, t_from: float, t_to: float) -> Iterator[tuple[int, float, float]]:
    """Yield (pair, s_start, s_end) pieces of the path from t_from to t_to."""
    t = float(t_from)
    last = timeline.n_pairs - 1
    while t != t_to:
        forward = t_to > t
        p, s = timeline.locate(t)
        if not forward and s <= 0.0 and p > 0:
            p, s = p - 1, 1.0
        if forward:
            end = t_to if p == last else min(t_to, float(timeline.times[p + 1]))
        else:
            end = t_to if p == 0 else max(t_to, float(timeline.times[p]))
        yield p, s, (end - timeline.times[p]) / timeline.duration(p)
        t = end


class TooMuchWork(ValueError):
    """Carrying these points that far would cost more integration than allowed."""

    def __init__(self, points: int, steps: int, limit: int) -> None:
        self.points, self.steps, self.limit = points, steps, limit
        super().__init__(
            f"carrying {points:,} points over {steps:,} integration steps "
            f"({points * steps:,} point-steps) exceeds the limit of {limit:,}; ask for fewer "
            f"points or times, or for times nearer the keyframes")


def _steps(s0: float, s1: float, steps_per_pair: int) -> int:
    # Steps scale with the distance in pair units: a short end pair makes extrapolation dear.
    return max(1, math.ceil(abs(s1 - s0) * steps_per_pair))


def integration_steps(timeline: Timeline, t_from: float, t_to: float,
                      steps_per_pair: int = 6) -> int:
    """How many integration steps carrying points from t_from to t_to takes."""
    return sum(_steps(s0, s1, steps_per_pair) for _, s0, s1 in segments(timeline, t_from, t_to))


def check_work(timeline: Timeline, t_from: float, times: Iterable[float], points: int,
               max_point_steps: int, steps_per_pair: int = 6) -> None:
    """Raise ``TooMuchWork`` if carrying ``points`` points from t_from to every one of
    ``times`` would cost more than ``max_point_steps`` point-steps in all."""
    steps = sum(integration_steps(timeline, t_from, float(t), steps_per_pair) for t in times)
    if steps * points > max_point_steps:
        raise TooMuchWork(points, steps, max_point_steps)


@torch.inference_mode()
def advect_normalised(model: ShapeModel, x: Tensor, t_from: float, t_to: float,
                      steps_per_pair: int = 6, method: str = "midpoint",
                      extrapolation: str = "hold", max_point_steps: int | None = None,
                      land: bool = True) -> Tensor:
    """Advect (N, 3) normalised points from caller time t_from to t_to.

    ``max_point_steps`` bounds points × integration steps: over it, ``TooMuchWork`` is raised
    before any work is done. With ``land`` a piece leaving a keyframe is corrected toward
    the pair's matches (``core.landing``; nothing happens for a model without landing).
    """
    if method not in INTEGRATORS:
        raise ValueError(f"integrator must be one of {INTEGRATORS}")
    if extrapolation not in EXTRAPOLATION_MODES:
        raise ValueError(f"extrapolation must be one of {EXTRAPOLATION_MODES}")
    if max_point_steps is not None:
        check_work(model.timeline, t_from, [t_to], len(x), max_point_steps, steps_per_pair)
    net = model.net
    x = x.clone()
    for pair, s0, s1 in segments(model.timeline, t_from, t_to):
        n = _steps(s0, s1, steps_per_pair)
        h = (s1 - s0) / n
        for lo in range(0, len(x), CHUNK):
            xc = x[lo:lo + CHUNK]
            code = model.code(pair, len(xc))

            def vel(pts: Tensor, s: float) -> Tensor:
                if extrapolation == "hold":
                    s = min(max(s, 0.0), 1.0)
                return net.v(pts, torch.tensor(s), code)

            start, s = xc, s0
            for _ in range(n):
                xc = _step(vel, xc, s, h, method)
                s += h
            if land:
                xc = landing.apply(model.landing, pair, start, xc, s0, s1)
            x[lo:lo + CHUNK] = xc
    return x


def _step(vel, x: Tensor, s: float, h: float, method: str) -> Tensor:
    if method == "euler":
        return x + h * vel(x, s)
    if method == "midpoint":
        return x + h * vel(x + 0.5 * h * vel(x, s), s + 0.5 * h)
    k1 = vel(x, s)
    k2 = vel(x + 0.5 * h * k1, s + 0.5 * h)
    k3 = vel(x + 0.5 * h * k2, s + 0.5 * h)
    k4 = vel(x + h * k3, s + h)
    return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


class UnmatchedPairs(ValueError):
    """Carrying points to t would cross pairs that were trained without matches."""

    def __init__(self, pairs: list[int]) -> None:
        self.pairs = pairs
        names = ", ".join(f"{p}→{p + 1}" for p in pairs)
        many = len(pairs) > 1
        super().__init__(f"{'pairs' if many else 'pair'} {names} {'were' if many else 'was'} "
                         f"trained without correspondences, so points cannot be carried "
                         f"through {'them' if many else 'it'}; ask for the implicit mesh "
                         f"(kind=mesh), or train again with matches for "
                         f"{'those pairs' if many else 'that pair'}")


def check_carried(model: ShapeModel, t_from: float, t_to: float) -> None:
    """Raise ``UnmatchedPairs`` if the path from t_from to t_to crosses an unmatched pair."""
    crossed = sorted({p for p, s0, s1 in segments(model.timeline, t_from, t_to) if s0 != s1}
                     & model.unmatched_pairs)
    if crossed:
        raise UnmatchedPairs(crossed)


def advect(model: ShapeModel, points: np.ndarray, t_from: float, t_to: float,
           steps_per_pair: int = 6, method: str = "midpoint",
           extrapolation: str = "hold", max_point_steps: int | None = None) -> np.ndarray:
    """Advect (N, 3) points in caller coordinates; returns caller coordinates (float64).

    Raises ``UnmatchedPairs`` when the path crosses a pair trained without matches.
    """
    check_carried(model, t_from, t_to)
    norm = model.normalisation
    x = torch.as_tensor(norm.forward(points), dtype=torch.float32)
    y = advect_normalised(model, x, t_from, t_to, steps_per_pair, method, extrapolation,
                          max_point_steps)
    return norm.inverse(y.numpy().astype(np.float64))
