"""The two neural fields of 4Deform and the latent table that conditions them.

Both fields are small MLPs over ``[x (3), s (1), z (2·latent_dim)]`` where ``x`` is a position
in normalised space, ``s`` the pair-local time and ``z = z_k ⊕ z_{k+1}`` the pair code.

Every loss of the method needs exact input derivatives (∇φ, ∂sφ, ∇V, ΔV). On two CPU cores the
cheapest exact way is to carry them as forward tangents through the same pass as the value:
for a linear layer ``dz = W·da``; for an activation ``da = σ'(z)·dz`` and, for pure second
derivatives, ``d²a = σ''(z)·dz² + σ'(z)·d²z``. All channels share one batched matmul per layer,
and ``loss.backward()`` then yields exact parameter gradients through them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor, nn

__all__ = ["Activation", "Jet", "DerivativeMLP", "implicit_field", "velocity_field"]


class Activation:
    """A smooth activation with its first two derivatives, computed from one shared sigmoid."""

    def __init__(self, name: str, beta: float = 100.0) -> None:
        if name not in ("softplus", "silu"):
            raise ValueError(f"unknown activation {name!r}")
        self.name = name
        self.beta = beta

    def value(self, z: Tensor) -> Tensor:
        if self.name == "softplus":
            return nn.functional.softplus(z, beta=self.beta)
        return nn.functional.silu(z)

    def with_derivatives(self, z: Tensor, second: bool) -> tuple[Tensor, Tensor, Tensor | None]:
        """Return (σ(z), σ'(z), σ''(z) or None)."""
        if self.name == "softplus":
            bz = self.beta * z
            s = torch.sigmoid(bz)
            val = nn.functional.softplus(z, beta=self.beta)
            d2 = self.beta * s * (1.0 - s) if second else None
            return val, s, d2
        s = torch.sigmoid(z)
        val = z * s
        one_minus = 1.0 - s
        d1 = s * (1.0 + z * one_minus)
        d2 = s * one_minus * (2.0 + z * (1.0 - 2.0 * s)) if second else None
        return val, d1, d2


@dataclass
class Jet:
    """A field's value with exact derivatives with respect to the first ``n`` inputs.

    value: (N, out); grad: (N, out, n) with ``grad[:, i, j] = ∂out_i/∂in_j``;
    second: (N, out, n) pure second derivatives ``∂²out_i/∂in_j²`` or None.
    """

    value: Tensor
    grad: Tensor
    second: Tensor | None = None


class DerivativeMLP(nn.Module):
    """Plain MLP whose forward pass can also carry exact input derivatives."""

    def __init__(self, in_dim: int, hidden: int, layers: int, out_dim: int,
                 activation: Activation) -> None:
        super().__init__()
        dims = [in_dim] + [hidden] * layers + [out_dim]
        self.linears = nn.ModuleList(nn.Linear(a, b) for a, b in zip(dims[:-1], dims[1:]))
        self.activation = activation
        self.in_dim = in_dim
        self.out_dim = out_dim

    def forward(self, inputs: Tensor) -> Tensor:
        h = inputs
        for layer in self.linears[:-1]:
            h = self.activation.value(layer(h))
        return self.linears[-1](h)

    def value_and_input_grad(self, inputs: Tensor) -> tuple[Tensor, Tensor]:
        """A scalar field's value (N,) and its gradient with respect to every input (N, in).

        Reverse mode written out as plain operations, ``u ← (u ⊙ σ'(z)) W`` from the last
        layer down, instead of ``autograd.grad(..., create_graph=True)``: the result is the
        same, but a loss on it then needs only a first-order backward pass, which measured
        1.6× faster for φ's fit on 5,000 rows (0.034 against 0.055 s per step, 2 cores).
        """
        if self.out_dim != 1:
            raise ValueError("value_and_input_grad needs a scalar field")
        h = inputs
        slopes = []
        for layer in self.linears[:-1]:
            h, s1, _ = self.activation.with_derivatives(layer(h), second=False)
            slopes.append(s1)
        last = self.linears[-1]
        value = last(h).squeeze(-1)
        u = last.weight.expand(len(inputs), -1)
        for layer, s1 in zip(reversed(self.linears[:-1]), reversed(slopes)):
            u = (u * s1) @ layer.weight
        return value, u

    def jet(self, inputs: Tensor, n_diff: int, second: bool = False) -> Jet:
        """Value and derivatives with respect to ``inputs[:, :n_diff]``, one pass."""
        first = self.linears[0]
        w_diff = first.weight[:, :n_diff].t()  # (n, H): tangent of the first pre-activation
        z = first(inputs)
        val, s1, s2 = self.activation.with_derivatives(z, second)
        # Channels (C, N, H): value, n tangents, then (optionally) n pure second derivatives.
        d = s1.unsqueeze(0) * w_diff.unsqueeze(1)
        dd = s2.unsqueeze(0) * (w_diff * w_diff).unsqueeze(1) if second else None
        for layer in self.linears[1:-1]:
            w_t = layer.weight.t()
            z = layer(val)
            dz = d @ w_t
            val, s1, s2 = self.activation.with_derivatives(z, second)
            if second:
                ddz = dd @ w_t
                dd = s2.unsqueeze(0) * dz * dz + s1.unsqueeze(0) * ddz
            d = s1.unsqueeze(0) * dz
        last = self.linears[-1]
        w_t = last.weight.t()
        out = last(val)
        grad = (d @ w_t).permute(1, 2, 0)  # (N, out, n)
        sec = (dd @ w_t).permute(1, 2, 0) if second else None
        return Jet(out, grad, sec)


def implicit_field(latent_dim: int, hidden: int, layers: int, beta: float,
                   init_radius: float) -> DerivativeMLP:
    """φ(x, s, z): softplus MLP with geometric initialisation (a sphere of ``init_radius``).

    The columns of the first layer that read s and z start at zero, so every pair and time
    starts from the same sphere and learns its own offsets (SAL/IGR geometric init).
    """
    net = DerivativeMLP(3 + 1 + 2 * latent_dim, hidden, layers, 1, Activation("softplus", beta))
    with torch.no_grad():
        for layer in net.linears[:-1]:
            nn.init.normal_(layer.weight, 0.0, math.sqrt(2.0) / math.sqrt(layer.out_features))
            nn.init.zeros_(layer.bias)
        net.linears[0].weight[:, 3:].zero_()
        last = net.linears[-1]
        nn.init.normal_(last.weight, math.sqrt(math.pi) / math.sqrt(last.in_features), 1e-4)
        nn.init.constant_(last.bias, -init_radius)
    return net


def velocity_field(latent_dim: int, hidden: int, layers: int, out_scale: float,
                   position_scale: float = 1.0) -> DerivativeMLP:
    """V(x, s, z): SiLU MLP (smooth, so ΔV is a real smoothness term), near-zero at init.

    ``position_scale`` widens the first layer's weights on x: a plain MLP on coordinates of
    order 1 is biased towards fields smoother than articulated motion (limbs a few cm apart
    moving apart), and a wider first layer lets it represent them from the start.
    """
    net = DerivativeMLP(3 + 1 + 2 * latent_dim, hidden, layers, 3, Activation("silu"))
    with torch.no_grad():
        net.linears[0].weight[:, :3].mul_(position_scale)
        net.linears[-1].weight.mul_(out_scale)
        net.linears[-1].bias.zero_()
    return net
