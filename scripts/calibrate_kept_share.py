"""Where to set the spectral matcher's kept-share gate for two meshes, on procedural pairs.

    python scripts/calibrate_kept_share.py [--pairs 24] [--seed 5] [--spacing 0.01]
                                           [--kinds whole,other figure,cut]
                                           [--zoomout-step 5]

Two meshes are gated by one test only: the share of points whose matches pass the
consistency checks (``SpectralOptions.min_kept_share``); pairs with a cloud also have the
embedding's agreement (``calibrate_agreement.py``). Each pair here is one random figure
(``core.correspondence.figures``: no benchmark, no body model) in two random poses, meshed by
marching cubes of its capsules (``figures.surface_mesh``), turned about the up axis together,
and put in turn as two meshes of one figure, of two *different* figures (non-isometric), or a
whole mesh against one cut by a plane (a partial shape). ``spectral_match`` matches it as the
service does with the gate off; canonical positions (of the nearest of a dense surface sample)
say which kept matches are right (within 5% of the reference figure's diameter). Printed:
every pair's kept share and how right its kept matches are, then, per candidate threshold,
how many pairs it lets through and how right their matches are, alone and with the cap on
the map's area distortion that two meshes also get (``SpectralOptions.max_area_distortion``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from core.correspondence import figures  # noqa: E402
from core.correspondence.spectral import SpectralOptions, spectral_match  # noqa: E402
from core.keyframes import Keyframe  # noqa: E402

KINDS = ("whole", "other figure", "cut")
DIAMETER = float(np.linalg.norm(np.ptp(figures.REST, axis=0)))
THRESHOLDS = (0.0, 0.03, 0.05, 0.06, 0.07, 0.08, 0.1, 0.12, 0.15)


def posed_mesh(fig: figures.Figure, pose: dict, spacing: float, rng: np.random.Generator
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vertices, faces and each vertex's canonical position."""
    verts, faces = figures.surface_mesh(fig, pose, spacing)
    dense = figures.sample_surface(fig, pose, 60_000, rng)
    return verts, faces, dense.canonical[cKDTree(dense.points).query(verts)[1]]


def cut_by_plane(verts: np.ndarray, faces: np.ndarray, canonical: np.ndarray,
                 rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The faces on one side of a random plane (55–90% of the vertices), as
    ``figures.plane_cut`` cuts a sample; unreferenced vertices dropped."""
    faces = faces[figures.plane_side(verts, rng)[faces].all(1)]
    used = np.unique(faces)
    remap = np.full(len(verts), -1)
    remap[used] = np.arange(len(used))
    return verts[used], remap[faces], canonical[used]


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=24)
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--spacing", type=float, default=0.01,
                    help="marching-cubes grid spacing, in standing heights")
    ap.add_argument("--zoomout-step", type=int, default=SpectralOptions().zoomout_step,
                    help="eigenfunctions added per ZoomOut step (SpectralOptions.zoomout_step)")
    ap.add_argument("--kinds", default=",".join(KINDS),
                    help=f"pair kinds cycled through, from {', '.join(KINDS)}")
    args = ap.parse_args(argv)
    kinds = args.kinds.split(",")
    if unknown := set(kinds) - set(KINDS):
        ap.error(f"unknown kinds: {', '.join(sorted(unknown))}")
    rng = np.random.default_rng(args.seed)
    # The gate off, so every map is seen.
    options = SpectralOptions(min_kept_share=0.0, zoomout_step=args.zoomout_step)
    rows = []
    print("| pair | kind | vertices | kept share | kept right | dense right | handedness "
          "| area distortion | tear |")
    print("|---|---|---|---|---|---|---|---|---|")
    for i in range(args.pairs):
        kind = kinds[i % len(kinds)]
        fig = figures.random_figure(rng)
        other = figures.random_figure(rng) if kind == "other figure" else fig
        a = posed_mesh(fig, figures.random_pose(rng, rng.uniform(0.3, 1.0)), args.spacing, rng)
        b = posed_mesh(other, figures.random_pose(rng, rng.uniform(0.3, 1.0)), args.spacing,
                       rng)
        if kind == "cut":
            b = cut_by_plane(*b, rng)
        turn = figures.rotation(2, rng.uniform(0, 2 * np.pi))
        m = spectral_match(Keyframe(a[0] @ turn.T, a[1]), Keyframe(b[0] @ turn.T, b[1]),
                           seed=i, options=options)
        c = m.correspondence
        right = np.linalg.norm(a[2][c.source] - b[2][c.target], axis=1) < 0.05 * DIAMETER
        dense = np.linalg.norm(a[2][m.source_rows] - b[2][m.dense], axis=1) < 0.05 * DIAMETER
        share = len(c) / len(m.source_rows)
        rows.append((share, float(right.mean()) if len(c) else 0.0, len(c), m.area_distortion))
        print(f"| {i} | {kind} | {len(a[0])} / {len(b[0])} | {share:.3f} | {rows[-1][1]:.1%} "
              f"| {dense.mean():.1%} | {m.handedness:.3f} | {m.area_distortion:.3f} "
              f"| {m.tear:.4f} |", flush=True)
    cap = SpectralOptions().max_area_distortion
    print(f"\n| min kept share | distortion ≤ {cap} too | pairs through "
          f"| their kept matches right (pooled) | worst pair |")
    print("|---|---|---|---|---|")
    for t in THRESHOLDS:
        for capped in (False, True):
            through = [r for r in rows if r[0] >= t and (not capped or r[3] <= cap)]
            pooled = sum(r[1] * r[2] for r in through) / max(1, sum(r[2] for r in through))
            worst = min((r[1] for r in through), default=float("nan"))
            print(f"| {t:.2f} | {'yes' if capped else 'no'} | {len(through)} of {len(rows)} "
                  f"| {pooled:.1%} | {worst:.1%} |")


if __name__ == "__main__":
    main()
