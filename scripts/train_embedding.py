"""Train the point embedding on procedurally generated figures (no external data).

    python scripts/train_embedding.py [--minutes 25] [--seed 0] [--init W] [--out W]

Every batch is drawn fresh from ``core.correspondence.figures``: a random figure in a random
pose, turned up to ±25° about the up axis and tilted a little, scaled ±10%, and in turn whole, cut by a
plane, seen by one depth camera, or with a box beside it; Gaussian noise up to 0.6% of its
size. The loss is the L1 distance to the canonical positions. The script writes the weights
and their SHA-256 (``.sha256`` beside them), which ``core.correspondence.embedding`` checks
before loading. The shipped weights: ``--minutes 20 --yaw-spread 40 --seed 0``, then
``--minutes 35 --yaw-spread 50 --seed 1 --init`` those, then ``--minutes 50 --lr 1e-3
--yaw-spread 50 --seed 2 --init`` those (2 CPU cores, torch 2.13.0; 1,139 steps in the last
run). ``scripts/validate_embedding.py`` scores weights on held-out procedural figures.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from core.correspondence import figures  # noqa: E402
from core.correspondence.embedding import CHUNK, WEIGHTS, EmbeddingNet, sha256  # noqa: E402


YAW_SPREAD = 50.0  # degrees; the matcher tries 8 turns 45° apart


def training_sample(rng: np.random.Generator, yaw_spread: float = YAW_SPREAD,
                    with_view: bool = False) -> tuple:
    """One network-frame cloud of CHUNK points and its canonical positions (and, with
    ``with_view``, which view it is: "whole", "cut" or "depth")."""
    fig = figures.random_figure(rng)
    pose = figures.random_pose(rng, spread=rng.uniform(0.3, 1.0))
    view = rng.uniform()
    keep = 1.0 if view < 0.45 else 0.72 if view < 0.7 else 0.3
    s = figures.sample_surface(fig, pose, int(CHUNK / keep * rng.uniform(1.0, 2.5)), rng)
    full_extent = float(np.max(np.ptp(s.points, axis=0)))
    if rng.uniform() < 0.1:
        s = figures.add_object(s, rng, int(len(s.points) * rng.uniform(0.05, 0.2)))
    if view >= 0.7:
        s = figures.depth_view(s, rng)
    elif view >= 0.45:
        s = figures.plane_cut(s, rng)
    pick = rng.choice(len(s.points), CHUNK, replace=len(s.points) < CHUNK)
    p, c = s.points[pick], s.canonical[pick]
    yaw = np.deg2rad(rng.uniform(-0.5, 0.5) * yaw_spread)
    tilt = rng.normal(scale=np.deg2rad(8), size=2)
    r = (figures.rotation(2, yaw) @ figures.rotation(0, tilt[0]) @ figures.rotation(1, tilt[1]))
    p = p @ r.T
    p = (p - p.mean(0)) / (full_extent * rng.uniform(0.9, 1.1))
    p += rng.normal(scale=rng.uniform(0, 0.006), size=p.shape)
    out = (p.astype(np.float32), c.astype(np.float32))
    if with_view:
        return (*out, "depth" if view >= 0.7 else "cut" if view >= 0.45 else "whole")
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--minutes", type=float, default=25.0)
    ap.add_argument("--batch", type=int, default=6)
    ap.add_argument("--width", type=int, default=48)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--yaw-spread", type=float, default=YAW_SPREAD,
                    help="degrees of random turn about the up axis (the matcher tries 8 turns)")
    ap.add_argument("--out", type=Path, default=WEIGHTS)
    ap.add_argument("--lr", type=float, default=2e-3,
                    help="peak learning rate of the cosine schedule")
    ap.add_argument("--init", type=Path, default=None,
                    help="weights to start from (a longer schedule in several runs)")
    args = ap.parse_args(argv)
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    net = EmbeddingNet(width=args.width)
    if args.init is not None:
        state = torch.load(args.init, map_location="cpu", weights_only=True)
        if int(state.pop("_width")) != args.width:
            raise SystemExit(f"{args.init} has another width than --width {args.width}")
        net.load_state_dict(state)
    opt = torch.optim.Adam(net.parameters(), lr=args.lr)
    budget = 60.0 * args.minutes
    t0 = time.perf_counter()
    step, running = 0, None
    while (elapsed := time.perf_counter() - t0) < budget:
        for group in opt.param_groups:  # cosine decay over the time budget
            group["lr"] = args.lr * 0.5 * (1 + np.cos(np.pi * elapsed / budget)) + 1e-5
        batch = [training_sample(rng, args.yaw_spread) for _ in range(args.batch)]
        x = torch.as_tensor(np.stack([b[0] for b in batch]))
        y = torch.as_tensor(np.stack([b[1] for b in batch]))
        loss = (net(x) - y).abs().sum(-1).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        running = loss.item() if running is None else 0.98 * running + 0.02 * loss.item()
        step += 1
        if step % 50 == 0:
            print(f"step {step:5d}  {elapsed / 60:5.1f} min  loss {running:.4f}", flush=True)
    state = {k: v.detach().clone() for k, v in net.state_dict().items()}
    state["_width"] = torch.tensor(args.width)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    torch.save(state, args.out)
    digest = sha256(args.out)
    args.out.with_suffix(".sha256").write_text(f"{digest}  {args.out.name}\n")
    print(f"{step} steps; wrote {args.out} ({args.out.stat().st_size / 1e6:.2f} MB) sha256 {digest}")


if __name__ == "__main__":
    main()
