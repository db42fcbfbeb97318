"""How landing spreads the matches' residuals, scored on one trained model per scenario.

    python -m bench.landing --data ../shared/data/human-13k [--scenarios pair,large]
                            [--budget 120] [--fraction 0.1] [--seed 0]
                            [--correspondences truth|estimated]

Each scenario (a single pair of ``bench.quality``'s) is trained once with ``--fraction`` of
the true matches, or with matches the service estimates (``estimated``: training estimates
its own; the old spreading is scored on a second estimate by the same estimator and seed);
then the same model is scored three ways: the flow alone (the paper's
output), landing with the matches alone as inverse-distance anchors (``fit_pair`` without
meshes, the spreading before 2026-12-16), and landing spread along the mesh (the default,
``core.landing.on_mesh``). Columns: every source vertex carried to the last keyframe, RMSE
(cm) against its true position; SAσ (×10) of the source mesh carried over the key times and
the captured in-betweens (six even times when there are none); at the captured in-betweens,
vertex RMSE (cm) and Chamfer distance (×10⁴) of the carried source mesh.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from bench.quality import Scenario, load
from core.advect import advect_normalised
from core.config import TrainConfig
from core.correspondence import estimate_correspondence
from core.frames import frame_at
from core.keyframes import Keyframe, Sequence, subsample_correspondence
from core.landing import fit_pair
from core.metrics import mesh_chamfer_hausdorff, rmse, surface_area, surface_area_std
from core.train import train


def score(model, sc: Scenario) -> dict[str, float]:
    t_end = float(sc.key_times[-1])
    times = sorted(set(sc.gt_times.tolist()) | set(sc.key_times.tolist())) \
        if len(sc.gt_times) else np.linspace(sc.key_times[0], t_end, 6).tolist()
    # The source mesh carried to every time scored, each frame computed once.
    carried = {float(t): frame_at(model, float(t), "advected", source_keyframe=0).vertices
               for t in times}
    truth = sc.truth[0]
    out = {"key": 100 * rmse(carried[t_end][truth.source], sc.keyframes[-1][truth.target])}
    out["sa"] = 10 * surface_area_std([surface_area(v, sc.faces[0]) for v in carried.values()])
    if len(sc.gt_times):
        frames = [(carried[float(t)], g) for t, g in zip(sc.gt_times, sc.gt_verts)]
        out["rmse"] = 100 * float(np.mean([rmse(v, g) for v, g in frames]))
        out["cd"] = 1e4 * float(np.mean([mesh_chamfer_hausdorff(v, sc.faces[0], g,
                                                                sc.faces[0])[0]
                                         for v, g in frames]))
    return out


def run(sc: Scenario, budget: float, fraction: float, seed: int,
        matches: str = "truth") -> dict[str, dict]:
    kfs = [Keyframe(v, f) for v, f in zip(sc.keyframes, sc.faces)]
    if matches == "estimated":
        given = None
        corr = estimate_correspondence(kfs[0], kfs[1], seed=seed)  # as training does
    else:
        given = corr = subsample_correspondence(sc.truth[0], fraction,
                                                np.random.default_rng(seed))
    model = train(Sequence(kfs, sc.key_times, [given]),
                  TrainConfig(budget_s=budget, steps=100000, seed=seed)).model
    norm, (t0, t1) = model.normalisation, (float(sc.key_times[0]), float(sc.key_times[-1]))
    src = norm.forward(sc.keyframes[0])[corr.source]
    tgt = norm.forward(sc.keyframes[1])[corr.target]
    as_t = lambda a: torch.as_tensor(a, dtype=torch.float32)  # noqa: E731
    landed, model.landing = model.landing, {}
    moved = advect_normalised(model, as_t(src), t0, t1, land=False).numpy().astype(np.float64)
    back = advect_normalised(model, as_t(tgt), t1, t0, land=False).numpy().astype(np.float64)
    rows = {"flow alone": score(model, sc)}
    model.landing = {0: fit_pair(src, tgt, moved, back, estimated=matches == "estimated")}
    rows["landing, matches as anchors"] = score(model, sc)
    model.landing = landed
    rows["landing along the mesh (default)"] = score(model, sc)
    return rows


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=Path("../shared/data/human-13k"))
    ap.add_argument("--scenarios", default="pair,large")
    ap.add_argument("--budget", type=float, default=120.0)
    ap.add_argument("--fraction", type=float, default=0.1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--correspondences", choices=["truth", "estimated"], default="truth")
    args = ap.parse_args(argv)
    if not args.data.exists():
        raise SystemExit(f"data directory {args.data} not found (see ../shared/data/README.md)")
    print("| scenario | output | source at the last key, RMSE (cm) | SAσ ×10 "
          "| in-between vertex RMSE (cm) | in-between CD ×10⁴ |")
    print("|---|---|---|---|---|---|")
    fmt = lambda r, k, f: "—" if k not in r else format(r[k], f)  # noqa: E731
    for name in args.scenarios.split(","):
        sc = load(args.data, name)
        if len(sc.keyframes) != 2:
            raise SystemExit(f"{name}: bench.landing scores single pairs only")
        for output, r in run(sc, args.budget, args.fraction, args.seed,
                             args.correspondences).items():
            print(f"| {name} | {output} | {r['key']:.2f} | {r['sa']:.3f} "
                  f"| {fmt(r, 'rmse', '.2f')} | {fmt(r, 'cd', '.2f')} |", flush=True)


if __name__ == "__main__":
    main()
