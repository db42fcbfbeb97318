"""Where to set the spectral matcher's embedding-agreement gate, measured on procedural pairs.

    python scripts/calibrate_agreement.py [--pairs 24] [--seed 7] [--points 6000] [--turned 0]
                                          [--kinds whole,cut,depth,other figure]

Each pair is one random figure (``core.correspondence.figures``: no benchmark, no body model)
in two random poses, turned about the up axis together (one capture) and put in turn as two
whole clouds, a whole cloud and a plane-cut one, two depth views from one camera, or
two whole clouds of *different* figures (non-isometric), with a box beside the target in
some (``--kinds`` also offers ``view``: a whole cloud against one depth view of the other
pose); ``--turned D`` also turns the second pose by up to ±D degrees (a subject that turned
between keyframes). ``spectral_match`` matches it as the service does; the figures'
canonical positions say which kept matches are right (within 5% of the reference figure's
diameter). Printed: every pair's agreement (``SpectralMatch.agreement``) and kept share with
the share of kept matches that are right, then, per candidate threshold, how many pairs it
lets through and how right their matches are. Seeds differ from the embedding's training
seeds (0 and 1). The shipped ``SpectralOptions.min_agreement`` (0.55) is the lowest threshold
whose worst let-through pair was at least 75% right with ``--pairs 32 --seed 11`` and one
turn for both keyframes (docs/method.md has the table, and the run since a turn for each).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from core.correspondence import figures  # noqa: E402
from core.correspondence.spectral import SpectralOptions, spectral_match  # noqa: E402
from core.keyframes import Keyframe  # noqa: E402

KINDS = ("whole", "cut", "depth", "other figure")  # the default cycle, replayed by seed
EXTRA_KINDS = ("view",)
DIAMETER = float(np.linalg.norm(np.ptp(figures.REST, axis=0)))


def pair(rng: np.random.Generator, kind: str, n: int, turned: float = 0.0):
    fig = figures.random_figure(rng)
    other = figures.random_figure(rng) if kind == "other figure" else fig
    a = figures.sample_surface(fig, figures.random_pose(rng, rng.uniform(0.3, 1.0)), n, rng)
    b = figures.sample_surface(other, figures.random_pose(rng, rng.uniform(0.3, 1.0)), n, rng)
    if turned:  # drawn only then, so that --turned 0 replays the calibration's pairs
        r = figures.rotation(2, np.deg2rad(rng.uniform(-turned, turned)))
        b = replace(b, points=b.points @ r.T, normals=b.normals @ r.T)
    if kind == "cut":
        b = figures.plane_cut(b, rng)
    elif kind == "view":  # a whole template against what one camera saw of the other pose
        b = figures.depth_view(b, rng)
    elif kind == "depth":  # one camera, as in a capture: the same view of both poses
        camera = int(rng.integers(2**31))
        a = figures.depth_view(a, np.random.default_rng(camera))
        b = figures.depth_view(b, np.random.default_rng(camera))
    if rng.uniform() < 0.25:
        b = figures.add_object(b, rng, int(0.1 * len(b.points)))
    turn = figures.rotation(2, rng.uniform(0, 2 * np.pi))
    return a, b, turn


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=24)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--points", type=int, default=6000)
    ap.add_argument("--turned", type=float, default=0.0,
                    help="turn the second pose by up to ± this many degrees")
    ap.add_argument("--kinds", default=",".join(KINDS),
                    help=f"pair kinds cycled through, from {', '.join(KINDS + EXTRA_KINDS)}")
    args = ap.parse_args(argv)
    kinds = args.kinds.split(",")
    if unknown := set(kinds) - set(KINDS + EXTRA_KINDS):
        ap.error(f"unknown kinds: {', '.join(sorted(unknown))}")
    rng = np.random.default_rng(args.seed)
    # The gate off, so every pair's map is seen.
    options = SpectralOptions(min_agreement=0.0)
    rows = []
    print("| pair | kind | agreement | area distortion | tear | kept share | kept right |")
    print("|---|---|---|---|---|---|---|")
    for i in range(args.pairs):
        kind = kinds[i % len(kinds)]
        a, b, turn = pair(rng, kind, args.points, args.turned)
        m = spectral_match(Keyframe(a.points @ turn.T), Keyframe(b.points @ turn.T),
                           seed=i, options=options)
        c = m.correspondence
        right = np.linalg.norm(a.canonical[c.source] - b.canonical[c.target], axis=1) \
            < 0.05 * DIAMETER
        share = len(c) / len(m.source_rows)
        rows.append((m.agreement, share, float(right.mean()) if len(c) else 0.0, len(c)))
        print(f"| {i} | {kind} | {m.agreement:.3f} | {m.area_distortion:.3f} | {m.tear:.4f} "
              f"| {share:.3f} | {rows[-1][2]:.1%} |", flush=True)
    print("\n| min agreement | pairs through | their kept matches right (pooled) | worst pair |")
    print("|---|---|---|---|")
    for t in (0.0, 0.4, 0.5, 0.55, 0.6, 0.65, 0.7):
        through = [r for r in rows if r[0] >= t and r[1] >= options.min_kept_share]
        pooled = sum(r[2] * r[3] for r in through) / max(1, sum(r[3] for r in through))
        worst = min((r[2] for r in through), default=float("nan"))
        print(f"| {t:.2f} | {len(through)} of {len(rows)} | {pooled:.1%} | {worst:.1%} |")


if __name__ == "__main__":
    main()
