"""The loss terms of 4Deform (Sang et al., CVPR 2025), one function per equation.

Shapes: N points; ``jac`` is (N, 3, 3) with ``jac[:, i, j] = ∂V_i/∂x_j``; ``normals`` (N, 3).
Every function returns a scalar mean over the points (``weights`` rescale points where given).
Where we depart from the printed paper, the docstring says so; ``docs/method.md`` collects it.
"""

from __future__ import annotations

import torch
from torch import Tensor

_EPS = 1e-12


def _weighted_mean(values: Tensor, weights: Tensor | None) -> Tensor:
    if weights is None:
        return values.mean()
    return (values * weights).sum() / weights.sum().clamp_min(_EPS)


def unit(vectors: Tensor) -> Tensor:
    """Per-row unit vectors (the public code normalises over the whole batch; we do not)."""
    return vectors / vectors.norm(dim=-1, keepdim=True).clamp_min(1e-8)


def normal_strain_rate(jac: Tensor, normals: Tensor) -> Tensor:
    """R = −⟨∇V n, n⟩ per point (paper, modified level-set equation), n normalised per row."""
    n = unit(normals)
    return -torch.einsum("ni,nij,nj->n", n, jac, n)


def level_set_residual(phi: Tensor, grad_phi: Tensor, dphi_dt: Tensor, velocity: Tensor,
                       jac: Tensor, lam: float, rate: Tensor | None = None) -> Tensor:
    """Modified level-set equation (paper Eq. 5): mean_i (∂tφ + V·∇φ + λ φ R)², per point.

    With λ = 1, a signed distance function transported by V satisfies it to first order, so
    the term keeps φ a distance function instead of only moving its zero level set. The public
    code broadcasts an (N, 1) against an (N,) here and flips R's sign; this is the paper's form.
    ``rate``, per point, is the change of level its path is allowed per unit s (the ramp of
    ``TrainConfig.flow_level_ramp``; None: the paper's equation, no change).
    """
    r = normal_strain_rate(jac, grad_phi)
    residual = dphi_dt + (velocity * grad_phi).sum(-1) + lam * phi * r
    if rate is not None:
        residual = residual - rate
    return (residual * residual).mean()


def matching_loss(advected: Tensor, targets: Tensor, weights: Tensor | None = None) -> Tensor:
    """Matching (paper Eq. 9): mean ‖Φ_{0→1}(x_i) − y_i‖² over corresponded points.

    Squared, as in the authors' code; ``weights`` are the correspondence confidences.
    """
    return _weighted_mean(((advected - targets) ** 2).sum(-1), weights)


def smoothness_loss(velocity: Tensor, laplacian: Tensor, alpha: float) -> Tensor:
    """Smoothness (paper Eq. 6): mean ‖(−αΔ + I)V‖², with the exact Laplacian ΔV.

    Squared L2 (the paper writes the plain norm): a Sobolev-type energy with a well-behaved
    gradient at V = 0. The velocity net is smooth (SiLU), so ΔV is not identically zero.
    """
    return ((velocity - alpha * laplacian) ** 2).sum(-1).mean()


def continuity_loss(v_end: Tensor, v_start: Tensor) -> Tensor:
    """Velocity continuity at a keyframe shared by two pairs: mean ‖V_k(x, 1) − V_{k+1}(x, 0)‖²,
    both already in one time unit (see ``objective``). Not in the paper (see docs/method.md)."""
    return ((v_end - v_start) ** 2).sum(-1).mean()


def acceleration_loss(velocities: list[Tensor], step: float | list[float]) -> Tensor:
    """‖DV/Ds‖² along the flow: the change of each carried point's velocity between time
    levels ``step`` apart (one length, or one per interval). Not in the paper; it prefers
    paths of steady speed and direction where nothing in the data asks for a turn
    (docs/method.md, *Losses*)."""
    steps = step if isinstance(step, list) else [step] * (len(velocities) - 1)
    acc = [(b - a) / h for a, b, h in zip(velocities[:-1], velocities[1:], steps)]
    return torch.cat(acc).pow(2).sum(-1).mean()


def divergence(jac: Tensor) -> Tensor:
    """div V = tr ∇V per point."""
    return jac.diagonal(dim1=-2, dim2=-1).sum(-1)


def volume_loss(jac: Tensor) -> Tensor:
    """Volume preservation (paper Eq. 7): mean |div V|."""
    return divergence(jac).abs().mean()


def distortion_invariant(jac: Tensor) -> Tensor:
    """J2 = ½ tr(D²) − ⅙ (tr D)², D = ½(∇V + ∇Vᵀ): the second invariant of dev D, ≥ 0.

    The paper's printed formula has the coefficients swapped; this is the invariant it means
    (½‖dev D‖²_F), which vanishes for rigid motion and uniform scaling alike.
    """
    d = 0.5 * (jac + jac.transpose(-1, -2))
    tr = divergence(d)
    return 0.5 * (d * d).sum((-1, -2)) - tr * tr / 6.0


def distortion_loss(jac: Tensor) -> Tensor:
    """Distortion (paper Eq. 8): mean J2 of the rate-of-deformation tensor."""
    return distortion_invariant(jac).mean()


def tangential_stretching(jac: Tensor, normals: Tensor, step: float = 0.0) -> Tensor:
    """‖P(h∇Vᵀ∇V + ∇V + ∇Vᵀ)P‖_F per point, P = I − nnᵀ (paper Eq. 10).

    The paper writes ∇Vᵀ∇V + ∇V + ∇Vᵀ: the Green strain FᵀF − I of one Euler step F = I + ∇u.
    For a true velocity the step is a choice, so ``step`` = h weighs the quadratic part:
    h = 0 (default) is the continuous-time strain rate, exactly zero for any rigid motion;
    h = 1 is the printed formula.
    """
    n = unit(normals)
    eye = torch.eye(3, dtype=jac.dtype, device=jac.device)
    proj = eye - n.unsqueeze(-1) * n.unsqueeze(-2)
    strain = jac + jac.transpose(-1, -2)
    if step:
        strain = strain + step * jac.transpose(-1, -2) @ jac
    tangential = proj @ strain @ proj
    return ((tangential * tangential).sum((-1, -2)) + _EPS).sqrt()


def stretching_loss(jac: Tensor, normals: Tensor, step: float = 0.0) -> Tensor:
    """Tangential stretching (paper Eq. 10): mean ‖P(h∇Vᵀ∇V + ∇V + ∇Vᵀ)P‖_F on the surface."""
    return tangential_stretching(jac, normals, step).mean()


def surface_loss(phi: Tensor) -> Tensor:
    """On-surface SDF fit: mean |φ| at points known to lie on the surface."""
    return phi.abs().mean()


def normal_loss(grad_phi: Tensor, normals: Tensor) -> Tensor:
    """Normal alignment: mean (1 − cos(∇φ, n)), per-row normalised, where normals are known."""
    return (1.0 - (unit(grad_phi) * unit(normals)).sum(-1)).mean()


def eikonal_loss(grad_phi: Tensor) -> Tensor:
    """Eikonal: mean (‖∇φ‖ − 1)² so φ stays a distance function away from the data."""
    return ((grad_phi.norm(dim=-1) - 1.0) ** 2).mean()


def distance_loss(phi: Tensor, distance: Tensor, truncation: float) -> Tensor:
    """Truncated distance fit: mean (min(|φ|, τ) − min(d, τ))² on box samples at a keyframe,
    d the unsigned distance to the keyframe's samples.

    Not in the paper; it pins φ's magnitude away from the data, which the eikonal term alone
    leaves free, so no spurious sheets of φ = 0 survive at a CPU budget. Truncation keeps it
    neutral far away (only |φ| ≥ τ is asked) and tolerant of open or partial scans.
    """
    return ((phi.abs().clamp_max(truncation) - distance.clamp_max(truncation)) ** 2).mean()


def surface_area_loss(phi: Tensor, sharpness: float) -> Tensor:
    """Minimal surface area: mean exp(−a|φ|) on box samples; removes spurious sheets."""
    return torch.exp(-sharpness * phi.abs()).mean()
