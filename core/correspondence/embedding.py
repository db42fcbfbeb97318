"""A learned per-point embedding for bare point clouds, partial shapes and depth scans.

A small dynamic-graph network (EdgeConv, Wang et al. 2019) maps each point of a cloud to its
*canonical position*: where it would sit on one fixed reference figure in its rest pose. It is
trained only on procedurally generated articulated figures (``figures``, by
``scripts/train_embedding.py``; nothing from any benchmark or body model), posed, cut, seen
from one camera, noised, with boxes beside them. Two keyframes then correspond where their
canonical positions agree, whatever the articulation between them: that is what the
spectral pipeline cannot give on clouds, whose neighbour graphs glue limbs together.

Inputs are put in the frame the network was trained in: the up axis to +z, centred on the
centroid, divided by the pair's largest extent. The network sees ``CHUNK`` points at a time;
a larger cloud is cut into random chunks of that size that each cover the whole shape.
"""

from __future__ import annotations

import hashlib
from functools import lru_cache
from pathlib import Path

import numpy as np
import torch
from torch import Tensor, nn

WEIGHTS = Path(__file__).with_name("weights") / "body_embedding.pt"
CHUNK = 1536
NEIGHBOURS = 16
AXES = {"x": 0, "y": 1, "z": 2}


class EdgeConv(nn.Module):
    """max over the k neighbours j of MLP([x_i, x_j − x_i])."""

    def __init__(self, c_in: int, c_out: int) -> None:
        super().__init__()
        self.mlp = nn.Sequential(nn.Linear(2 * c_in, c_out), nn.LayerNorm(c_out), nn.GELU())

    def forward(self, x: Tensor, idx: Tensor) -> Tensor:
        linear, norm, act = self.mlp
        b, n, c = x.shape
        w_own, w_nb = linear.weight[:, :c], linear.weight[:, c:]
        # W [x_i, x_j − x_i] + b = (W_own − W_nb) x_i + b + W_nb x_j: two products per point
        # instead of one per edge, k times fewer (the edge products were a quarter of a pass).
        own = nn.functional.linear(x, w_own - w_nb, linear.bias)
        nb = x @ w_nb.T
        o = nb.shape[-1]
        nb = torch.gather(nb, 1, idx.reshape(b, -1, 1).expand(-1, -1, o)).reshape(b, n, -1, o)
        return act(norm(own.unsqueeze(2) + nb)).amax(dim=2)


def knn(x: Tensor, k: int) -> Tensor:
    return torch.cdist(x, x).topk(k, dim=-1, largest=False).indices


class EmbeddingNet(nn.Module):
    """(B, N, 3) normalised points → (B, N, 3) canonical positions."""

    def __init__(self, width: int = 64, k: int = NEIGHBOURS) -> None:
        super().__init__()
        self.k = k
        self.convs = nn.ModuleList([EdgeConv(3, width), EdgeConv(width, width),
                                    EdgeConv(width, 2 * width)])
        self.glob = nn.Sequential(nn.Linear(4 * width, 8 * width), nn.GELU())
        self.head = nn.Sequential(nn.Linear(12 * width, 4 * width), nn.GELU(),
                                  nn.Linear(4 * width, 2 * width), nn.GELU(),
                                  nn.Linear(2 * width, 3))

    def forward(self, x: Tensor) -> Tensor:
        feats, h = [], x
        idx = knn(x, self.k)                     # the first layer on the points themselves
        for i, conv in enumerate(self.convs):
            if i:
                idx = knn(h, self.k)             # then on what the network has learned
            h = conv(h, idx)
            feats.append(h)
        local = torch.cat(feats, dim=-1)
        g = self.glob(local).amax(dim=1, keepdim=True).expand(-1, x.shape[1], -1)
        return self.head(torch.cat([local, g], dim=-1))


def to_network_frame(points: np.ndarray, up: str, scale: float, yaw: float = 0.0) -> np.ndarray:
    """Up axis to +z (a proper rotation), turned by ``yaw`` about it, centred, divided by
    ``scale``."""
    ax = AXES[up]
    order = [(ax + 1) % 3, (ax + 2) % 3, ax]  # cyclic: determinant +1
    p = np.asarray(points, dtype=np.float64)[:, order]
    c, s = np.cos(yaw), np.sin(yaw)
    p = p @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]).T
    return (p - p.mean(0)) / scale


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@lru_cache(maxsize=1)
def load_network(path: Path = WEIGHTS) -> EmbeddingNet:
    """The shipped network; its checksum must match the one recorded beside it."""
    expected = path.with_suffix(".sha256").read_text().split()[0]
    if sha256(path) != expected:
        raise RuntimeError(f"{path} does not match its recorded checksum")
    state = torch.load(path, map_location="cpu", weights_only=True)
    net = EmbeddingNet(width=int(state.pop("_width")))
    net.load_state_dict(state)
    return net.eval()


def embed(points: np.ndarray, up: str, scale: float, yaw: float = 0.0, seed: int = 0,
          net: EmbeddingNet | None = None) -> np.ndarray:
    """Canonical position (n, 3) of every point (n, 3), in the reference figure's units."""
    net = net or load_network()
    x = to_network_frame(points, up, scale, yaw)
    n = len(x)
    order = np.random.default_rng(seed).permutation(n)
    chunks = max(1, int(np.ceil(n / CHUNK)))
    out = np.empty((n, 3))
    with torch.no_grad():
        for rows in np.array_split(order, chunks):
            # A short last chunk is topped up with other points so every chunk has the density
            # the network was trained at.
            fill = rows if len(rows) >= CHUNK or n <= CHUNK else \
                np.concatenate([rows, order[~np.isin(order, rows)][:CHUNK - len(rows)]])
            pred = net(torch.as_tensor(x[fill], dtype=torch.float32)[None])[0].numpy()
            out[rows] = pred[:len(rows)]
    return out
