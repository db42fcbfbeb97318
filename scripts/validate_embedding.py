"""Score point-embedding weights on held-out procedural figures (no benchmark data).

    python scripts/validate_embedding.py [--weights W ...] [--samples 150] [--seed 7000]

Draws ``--samples`` clouds exactly as ``train_embedding.py`` does, from seeds the training
never uses (it draws every batch from one generator seeded with small integers; these are
``--seed`` + i, each its own generator), and prints per view (whole, plane cut, depth camera)
the median distance between predicted and true canonical positions (in reference-figure
heights) and the share within 0.05 and 0.025, body points only. Several ``--weights`` are
scored on the same clouds, so their rows compare directly.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from core.correspondence.embedding import WEIGHTS, load_network  # noqa: E402
from core.correspondence.figures import OBJECT_EMBEDDING  # noqa: E402
from train_embedding import training_sample  # noqa: E402


def held_out(samples: int, seed: int) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """(view, points, canonical positions) for ``samples`` clouds."""
    out = []
    for i in range(samples):
        rng = np.random.default_rng(seed + i)
        points, canonical, view = training_sample(rng, with_view=True)
        out.append((view, points, canonical))
    return out


def score(path: Path, clouds: list[tuple[str, np.ndarray, np.ndarray]]) -> dict[str, tuple]:
    load_network.cache_clear()
    net = load_network(path)
    rows: dict[str, list[tuple[float, float, float]]] = {}
    with torch.no_grad():
        for view, points, canonical in clouds:
            pred = net(torch.as_tensor(points)[None])[0].numpy()
            body = np.linalg.norm(canonical - OBJECT_EMBEDDING, axis=1) > 1e-6
            err = np.linalg.norm(pred - canonical, axis=1)[body]
            rows.setdefault(view, []).append(
                (float(np.median(err)), float(np.mean(err < 0.05)), float(np.mean(err < 0.025))))
    return {view: (len(v), *np.mean(v, axis=0)) for view, v in rows.items()}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--weights", type=Path, nargs="+", default=[WEIGHTS])
    ap.add_argument("--samples", type=int, default=150)
    ap.add_argument("--seed", type=int, default=7000)
    args = ap.parse_args(argv)
    clouds = held_out(args.samples, args.seed)
    print("| weights | view | clouds | median error | share < 0.05 | share < 0.025 |")
    print("|---|---|---|---|---|---|")
    for path in args.weights:
        for view, (n, med, ok, fine) in sorted(score(path, clouds).items()):
            print(f"| {path} | {view} | {n} | {med:.4f} | {100 * ok:.1f}% | {100 * fine:.1f}% |")


if __name__ == "__main__":
    main()
