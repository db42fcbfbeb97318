"""End to end on bare clouds of procedural figures: ``bench.clouds`` on shapes we may tune on.

    python -m bench.figure_clouds [--figures 3] [--seed 0] [--budget 120] [--points 10000]
                                  [--motion 0.5] [--weight NAME=VALUE]...

``bench.clouds`` scores two bare clouds of the motion-capture body, which is test data: no
default may be chosen on it. This draws random figures instead (``core.correspondence.
figures``: capsules with random proportions, no body model, no benchmark), scaled to a
standing height of 1.7 m. Each is posed at random (key 0) and moved a share ``--motion`` of
the way towards another random pose by slerping every joint's rotation (key 1, 0.5 s later);
the in-betweens are the same slerp at 1/6 … 5/6. Both keys are given as bare clouds of
independent surface samples, no faces, no matches, and trained with the default
configuration and estimated matches, as a user's upload would be. Scored: cloud 0 carried to
each in-between (``kind=points``) and to key 1 against its points' true positions there (the
point of the posed figure with the same canonical position: the nearest of a dense sample's,
about 0.5 cm apart), beside linear interpolation of those true positions between the keys.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation, Slerp

from core.advect import UnmatchedPairs
from core.cli import parse_weights
from core.config import TrainConfig
from core.correspondence import figures
from core.frames import frame_at
from core.keyframes import Keyframe, Sequence
from core.metrics import rmse
from core.train import train

HEIGHT = 1.7            # metres: the figures are drawn at standing height 1
KEY_STEP = 0.5          # seconds between the two keys, as the captured pair's
IN_BETWEENS = np.arange(1, 6) / 6


def slerp_pose(a: dict, b: dict, w: float) -> dict:
    """Every joint's local rotation a share ``w`` of the way from pose ``a`` to pose ``b``."""
    out = {}
    for joint in a:
        rots = Rotation.from_matrix(np.stack([a[joint], b[joint]]))
        out[joint] = Slerp([0.0, 1.0], rots)([w]).as_matrix()[0]
    return out


def true_positions(fig: figures.Figure, pose: dict, canonical: np.ndarray,
                   rng: np.random.Generator) -> np.ndarray:
    """Where points with these canonical positions lie on the figure in ``pose`` (metres)."""
    dense = figures.sample_surface(fig, pose, 60_000, rng)
    return HEIGHT * dense.points[cKDTree(dense.canonical).query(canonical)[1]]


def run(seed: int, budget: float, n_points: int, motion: float,
        weights: dict[str, float] | None = None) -> dict:
    rng = np.random.default_rng(seed)
    fig = figures.random_figure(rng)
    pose0 = figures.random_pose(rng, 0.6)
    pose1 = slerp_pose(pose0, figures.random_pose(rng, 0.6), motion)
    cloud0 = figures.sample_surface(fig, pose0, n_points, rng)
    cloud1 = figures.sample_surface(fig, pose1, n_points, rng)
    start = HEIGHT * cloud0.points
    end = true_positions(fig, pose1, cloud0.canonical, rng)
    truths = [true_positions(fig, slerp_pose(pose0, pose1, w), cloud0.canonical, rng)
              for w in IN_BETWEENS]
    cfg = TrainConfig(budget_s=budget, steps=100_000, seed=seed).with_regularisers(
        **(weights or {}))
    t0 = time.perf_counter()
    result = train(Sequence([Keyframe(start), Keyframe(HEIGHT * cloud1.points)],
                            np.array([0.0, KEY_STEP]), [None]), cfg)
    seconds = time.perf_counter() - t0
    model, m = result.model, result.matches[0]
    out = {"seed": seed, "seconds": seconds, "steps": result.steps, "origin": m.origin,
           "count": m.count, "reason": m.reason, "moved": float(np.mean(np.linalg.norm(
               end - start, axis=1))), "lin": float(np.mean(
                   [rmse((1 - w) * start + w * end, t) for w, t in zip(IN_BETWEENS, truths)]))}
    try:
        carried = [frame_at(model, KEY_STEP * w, "points", source_keyframe=0).vertices
                   for w in IN_BETWEENS]
        out["p"] = float(np.mean([rmse(c, t) for c, t in zip(carried, truths)]))
        out["at_end"] = rmse(frame_at(model, KEY_STEP, "points", source_keyframe=0).vertices,
                             end)
    except UnmatchedPairs:  # the estimate was not trusted: no points are carried
        out["p"] = out["at_end"] = None
    return out


def table(results: list[dict]) -> str:
    cm = lambda x: "—" if x is None else f"{100 * x:.2f}"  # noqa: E731
    rows = ["| figure (seed) | matches | train (s) | cloud 0 moves (cm) | carried P-RMSE (cm) "
            "| linear (cm) | × linear | at key 1 (cm) |", "|---|---|---|---|---|---|---|---|"]
    for r in results:
        matches = f"{r['origin']} {r['count']:,}" + (f" ({r['reason']})" if r["reason"] else "")
        ratio = "—" if r["p"] is None else f"{r['p'] / r['lin']:.2f}×"
        rows.append(f"| {r['seed']} | {matches} | {r['seconds']:.0f} | {cm(r['moved'])} "
                    f"| {cm(r['p'])} | {cm(r['lin'])} | {ratio} | {cm(r['at_end'])} |")
    scored = [r for r in results if r["p"] is not None]
    if scored:
        rows.append(f"| mean of {len(scored)} | | | | | | "
                    f"{np.mean([r['p'] / r['lin'] for r in scored]):.2f}× "
                    f"| {cm(float(np.mean([r['at_end'] for r in scored])))} |")
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--figures", type=int, default=3, help="figures drawn, seeds seed … ")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--budget", type=float, default=TrainConfig().budget_s)
    ap.add_argument("--points", type=int, default=10_000, help="points per cloud")
    ap.add_argument("--motion", type=float, default=0.5,
                    help="how far key 1's pose goes towards another random pose (0 … 1)")
    ap.add_argument("--weight", action="append", metavar="NAME=VALUE",
                    help="re-weigh a regulariser of V, as `fourdeform train --weight`")
    args = ap.parse_args(argv)
    results = []
    for seed in range(args.seed, args.seed + args.figures):
        results.append(run(seed, args.budget, args.points, args.motion,
                           parse_weights(args.weight)))
        print(table(results[-1:]).splitlines()[2], flush=True)
    print("\n" + table(results))


if __name__ == "__main__":
    main()
