"""How the matcher does on a whole figure against a part of it, on procedural pairs.

    python scripts/calibrate_partial.py [--pairs 10] [--seed 7] [--inputs mesh,cloud]
                                        [--spacing 0.01]

Each pair is a random figure (``core.correspondence.figures``: no benchmark, no body model) in
two random poses, the second cut by a random plane (55–90% kept), turned about the up axis
together; every other pair takes the second pose from another random figure (a non-isometric
pair: a map that sends each part to the same part of the other figure is right). As meshes
(marching cubes of the capsules, ``figures.surface_mesh``) or as bare clouds (6,000 points,
the part cut from 8,000). Matched as the service does (``estimate_pair``): the spectral map if
the gate trusts it, else, for a whole against a part, the partial anchors
(``partial.partial_match``). Canonical
positions say which kept matches are right (within 5% of the reference figure's diameter).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from calibrate_kept_share import DIAMETER, cut_by_plane, posed_mesh  # noqa: E402

from core.correspondence import ANCHORS, SPECTRAL, estimate_pair, figures  # noqa: E402
from core.keyframes import Keyframe  # noqa: E402

INPUTS = ("mesh", "cloud")


def _pair(kind: str, other: bool, spacing: float, rng: np.random.Generator
          ) -> tuple[Keyframe, Keyframe, np.ndarray, np.ndarray]:
    """Whole and part as keyframes (turned together), and their points' canonical positions."""
    fig = figures.random_figure(rng)
    fig_b = figures.random_figure(rng) if other else fig
    poses = [figures.random_pose(rng, rng.uniform(0.3, 1.0)) for _ in range(2)]
    turn = figures.rotation(2, rng.uniform(0, 2 * np.pi))
    if kind == "mesh":
        v0, f0, c0 = posed_mesh(fig, poses[0], spacing, rng)
        v1, f1, c1 = cut_by_plane(*posed_mesh(fig_b, poses[1], spacing, rng), rng)
        return Keyframe(v0 @ turn.T, f0), Keyframe(v1 @ turn.T, f1), c0, c1
    whole = figures.sample_surface(fig, poses[0], 6000, rng)
    part = figures.plane_cut(figures.sample_surface(fig_b, poses[1], 8000, rng), rng)
    return (Keyframe(whole.points @ turn.T), Keyframe(part.points @ turn.T),
            whole.canonical, part.canonical)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=10, help="pairs per input kind")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--inputs", default=",".join(INPUTS))
    ap.add_argument("--spacing", type=float, default=0.01,
                    help="marching-cubes grid spacing, in standing heights")
    args = ap.parse_args(argv)
    kinds = args.inputs.split(",")
    if unknown := set(kinds) - set(INPUTS):
        ap.error(f"unknown inputs: {', '.join(sorted(unknown))}")
    print("| pair | input | figures | points | kept by | kept | right | anchors' handedness "
          "| anchors' residual | seconds |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    tally: dict[tuple[str, bool], list[str]] = {}
    for kind in kinds:
        rng = np.random.default_rng(args.seed)
        for i in range(args.pairs):
            other = i % 2 == 1
            source, target, c_src, c_tgt = _pair(kind, other, args.spacing, rng)
            t0 = time.perf_counter()
            estimate = estimate_pair(source, target, seed=i)
            corr, anchors = estimate.correspondence, estimate.anchors
            handed = residual = float("nan")
            if anchors is not None:
                handed, residual = anchors.handedness, anchors.residual
            by = {SPECTRAL: "spectral map", ANCHORS: "anchors"}.get(estimate.method) or (
                "refused" if anchors is None else "refused (anchors too)")
            seconds = time.perf_counter() - t0
            right = float("nan") if corr is None else float(np.mean(
                np.linalg.norm(c_src[corr.source] - c_tgt[corr.target], axis=1)
                < 0.05 * DIAMETER))
            kept = 0 if corr is None else len(corr)
            verdict = "refused" if corr is None else ("right" if right >= 0.7 else "wrong")
            tally.setdefault((kind, other), []).append(verdict)
            print(f"| {i} | {kind} | {'two' if other else 'one'} "
                  f"| {len(source.vertices)} / {len(target.vertices)} | {by} | {kept} "
                  f"| {right:.1%} | {handed:.2f} | {residual:.4f} | {seconds:.1f} |", flush=True)
    print("\n| input | figures | refused | let through, 70% right or more | let through wrong |")
    print("|---|---|---|---|---|")
    for (kind, other), verdicts in tally.items():
        print(f"| {kind} | {'two' if other else 'one'} | {verdicts.count('refused')} "
              f"| {verdicts.count('right')} | {verdicts.count('wrong')} |")


if __name__ == "__main__":
    main()
