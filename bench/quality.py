"""Quality benchmark on the motion-capture human (``../shared/data/human-13k``).

    python -m bench.quality --data ../shared/data/human-13k [--scenarios pair,sequence,large]
                            [--budget 120] [--fraction 0.1] [--resolution 128]
                            [--correspondences truth|estimated|both]

For each scenario it trains one model with the ground-truth correspondences subsampled to
``--fraction`` and prints a markdown table of CD (×10⁴), HD (×10²), SAσ (×10) and vertex RMSE
(cm) for our advected mesh, our implicit mesh and the baselines measured in the same run:
linear interpolation of all corresponding vertices, and the nearest keyframe (no motion).
CD/HD/SAσ follow ``core.metrics``; units are metres.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from core.config import TrainConfig
from core.frames import frame_at
from core.keyframes import Keyframe, Sequence, same_order_correspondence, subsample_correspondence
from core.metrics import mesh_chamfer_hausdorff, rmse, surface_area, surface_area_std
from core.train import train


@dataclass
class Scenario:
    name: str
    keyframes: list[np.ndarray]            # vertex arrays
    faces: np.ndarray
    key_times: np.ndarray
    gt_times: np.ndarray = field(default_factory=lambda: np.zeros(0))
    gt_verts: list[np.ndarray] = field(default_factory=list)


def load(data: Path, name: str) -> Scenario:
    faces = np.load(data / "faces.npy")
    if name in ("pair", "sequence"):
        a = data / "a_motion"
        verts = np.load(a / "verts_mocap.npy")
        times = np.load(a / "times_s.npy")
        is_key = np.load(a / "is_key.npy")
        keys = np.nonzero(is_key)[0]
        if name == "pair":
            keys = keys[:2]
        lo, hi = keys[0], keys[-1]
        inner = [i for i in range(lo, hi + 1) if not is_key[i]]
        return Scenario(name, [verts[k] for k in keys], faces, times[keys], times[inner],
                        [verts[i] for i in inner])
    if name == "large":
        b = data / "b_large_deform"
        src = trimesh.load(b / "src.ply", process=False)
        tgt = trimesh.load(b / "tgt.ply", process=False)
        return Scenario(name, [np.asarray(src.vertices), np.asarray(tgt.vertices)], faces,
                        np.array([0.0, 1.0]))
    raise SystemExit(f"unknown scenario {name!r}")


def run(sc: Scenario, budget: float, fraction: float, resolution: int, seed: int,
        estimated: bool = False) -> dict:
    rng = np.random.default_rng(seed)
    kfs = [Keyframe(v, sc.faces) for v in sc.keyframes]
    if estimated:  # none given: the engine estimates them (core.correspondence)
        corr = [None] * (len(kfs) - 1)
    else:
        corr = [subsample_correspondence(same_order_correspondence(a, b), fraction, rng)
                for a, b in zip(kfs[:-1], kfs[1:])]
    cfg = TrainConfig(budget_s=budget * (len(kfs) - 1), steps=100000, seed=seed)
    t0 = time.perf_counter()
    result = train(Sequence(kfs, sc.key_times, corr), cfg)
    train_s = time.perf_counter() - t0
    model = result.model

    rows: dict[str, dict[str, list[float]]] = {}

    def add(method: str, key: str, value: float) -> None:
        rows.setdefault(method, {}).setdefault(key, []).append(value)

    # Evaluate at the captured in-betweens, plus the keyframes for SAσ.
    eval_times = list(sc.gt_times)
    area_times = sorted(set(eval_times) | set(sc.key_times.tolist())) if len(eval_times) else \
        list(np.linspace(sc.key_times[0], sc.key_times[-1], 6))
    frame_s: list[float] = []
    for t in area_times:
        p = int(np.clip(np.searchsorted(sc.key_times, t, side="right") - 1, 0, len(kfs) - 2))
        a = (t - sc.key_times[p]) / (sc.key_times[p + 1] - sc.key_times[p])
        lerp = (1 - a) * sc.keyframes[p] + a * sc.keyframes[p + 1]
        nearest = sc.keyframes[p] if a < 0.5 else sc.keyframes[p + 1]
        t1 = time.perf_counter()
        adv = frame_at(model, t, "advected")
        imp = frame_at(model, t, "mesh", resolution=resolution)
        frame_s.append(time.perf_counter() - t1)
        add("ours (advected)", "area", surface_area(adv.vertices, adv.faces))
        add("ours (implicit)", "area", surface_area(imp.vertices, imp.faces))
        add("linear interpolation", "area", surface_area(lerp, sc.faces))
        add("nearest keyframe", "area", surface_area(nearest, sc.faces))
        if t in eval_times:
            gt = sc.gt_verts[eval_times.index(t)]
            add("ground truth", "area", surface_area(gt, sc.faces))
            for method, v, f in (("ours (advected)", adv.vertices, adv.faces),
                                 ("ours (implicit)", imp.vertices, imp.faces),
                                 ("linear interpolation", lerp, sc.faces),
                                 ("nearest keyframe", nearest, sc.faces)):
                cd, hd = mesh_chamfer_hausdorff(v, f, gt, sc.faces)
                add(method, "cd", cd)
                add(method, "hd", hd)
                if method != "ours (implicit)":
                    add(method, "rmse", rmse(v, gt))
    # Target reached: every source vertex advected to the last keyframe.
    end = frame_at(model, float(sc.key_times[-1]), "advected", source_keyframe=0)
    reach = rmse(end.vertices, sc.keyframes[-1])
    summary = {}
    for method, vals in rows.items():
        summary[method] = {
            "CD x1e4": 1e4 * float(np.mean(vals["cd"])) if "cd" in vals else None,
            "HD x1e2": 1e2 * float(np.mean(vals["hd"])) if "hd" in vals else None,
            "SAsigma x10": 10 * surface_area_std(vals["area"]),
            "RMSE cm": 100 * float(np.mean(vals["rmse"])) if "rmse" in vals else None,
        }
    name = sc.name + (" (estimated corr.)" if estimated else "")
    return {"scenario": name, "train_s": train_s, "steps": result.steps,
            "target_rmse_cm": 100 * reach, "frame_s": float(np.mean(frame_s)),
            "methods": summary}


def table(results: list[dict]) -> str:
    out = ["| scenario | method | CD ×10⁴ | HD ×10² | SAσ ×10 | vertex RMSE (cm) |",
           "|---|---|---|---|---|---|"]
    fmt = lambda x: "—" if x is None else f"{x:.3f}"  # noqa: E731
    for r in results:
        for method, m in r["methods"].items():
            out.append(f"| {r['scenario']} | {method} | {fmt(m['CD x1e4'])} | "
                       f"{fmt(m['HD x1e2'])} | {fmt(m['SAsigma x10'])} | {fmt(m['RMSE cm'])} |")
    out.append("")
    out.append("| scenario | train (s) | steps | RMSE at last keyframe, all source vertices (cm) |")
    out.append("|---|---|---|---|")
    for r in results:
        out.append(f"| {r['scenario']} | {r['train_s']:.1f} | {r['steps']} | "
                   f"{r['target_rmse_cm']:.2f} |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=Path("../shared/data/human-13k"))
    ap.add_argument("--scenarios", default="pair,sequence,large")
    ap.add_argument("--budget", type=float, default=120.0,
                    help="training seconds per pair of keyframes (a sequence of K keyframes "
                         "gets K-1 times this)")
    ap.add_argument("--fraction", type=float, default=0.1)
    ap.add_argument("--correspondences", choices=["truth", "estimated", "both"], default="truth",
                    help="train on --fraction of the true matches, on estimated ones, or both")
    ap.add_argument("--resolution", type=int, default=128)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path, help="also write the raw results here")
    args = ap.parse_args(argv)
    if not args.data.exists():
        raise SystemExit(f"data directory {args.data} not found (see ../shared/data/README.md)")
    results = []
    modes = {"truth": [False], "estimated": [True], "both": [False, True]}[args.correspondences]
    for name in args.scenarios.split(","):
        for estimated in modes:
            r = run(load(args.data, name), args.budget, args.fraction, args.resolution,
                    args.seed, estimated)
            results.append(r)
            print(table([r]), flush=True)
    print("\n" + table(results))
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
