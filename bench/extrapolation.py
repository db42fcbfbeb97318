"""Extrapolation benchmark: the shape beyond the keyframes against the captured frames.

    python -m bench.extrapolation --data ../shared/data/human-13k [--keys 0,1]
        [--budget 120] [--fraction 0.1] [--reach 0.34] [--resolution 128] [--seed 0]
        [--weight NAME=VALUE]...

Trains on two keyframes of the motion clip (``a_motion``, 10% of the true matches by
default) and, at every captured frame within ``--reach`` key steps (the first third, by
default) beyond the last keyframe
(and before the first, where the clip has frames there), prints the Chamfer distance (×10⁴)
and vertex RMSE (cm) against that frame for our advected mesh and our implicit mesh, and for
two baselines measured in the same run: holding the end keyframe still, and constant-velocity
extrapolation of every corresponded vertex (all true correspondences, a generous baseline).
Keys 1,2 give frames on both sides; the default 0,1 only after.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from core.cli import parse_weights
from core.config import TrainConfig
from core.frames import frame_at
from core.keyframes import Keyframe, PairCorrespondence, Sequence, subsample_correspondence
from core.metrics import mesh_chamfer_hausdorff, rmse
from core.train import train


def frames_beyond(times: np.ndarray, t0: float, t1: float, reach: float) -> list[int]:
    """Indices of captured frames outside [t0, t1] within ``reach`` × (t1 − t0) of it."""
    step = t1 - t0
    return [i for i, t in enumerate(times)
            if (t1 < t <= t1 + reach * step + 1e-9) or (t0 - reach * step - 1e-9 <= t < t0)]


def baselines(x0: np.ndarray, x1: np.ndarray, t0: float, t1: float,
              t: float) -> dict[str, np.ndarray]:
    """The end keyframe held still, and each vertex carried on at its mean key-step velocity."""
    end, t_end = (x1, t1) if t > t1 else (x0, t0)
    velocity = (x1 - x0) / (t1 - t0)
    return {"hold the end keyframe": end, "constant velocity": end + velocity * (t - t_end)}


def run(data: Path, keys: tuple[int, int], budget: float, fraction: float, reach: float,
        resolution: int, seed: int, weights: dict[str, float] | None = None) -> list[dict]:
    a = data / "a_motion"
    faces = np.load(data / "faces.npy")
    verts = np.load(a / "verts_mocap.npy")
    times = np.load(a / "times_s.npy")
    key_rows = np.nonzero(np.load(a / "is_key.npy"))[0][list(keys)]
    x0, x1 = verts[key_rows[0]], verts[key_rows[1]]
    t0, t1 = float(times[key_rows[0]]), float(times[key_rows[1]])
    rng = np.random.default_rng(seed)
    idx = np.arange(len(x0))
    corr = subsample_correspondence(PairCorrespondence(idx, idx), fraction, rng)
    cfg = TrainConfig(budget_s=budget, steps=100000, seed=seed).with_regularisers(
        **(weights or {}))
    model = train(Sequence([Keyframe(x0, faces), Keyframe(x1, faces)], np.array([t0, t1]),
                           [corr]), cfg).model
    rows = []
    for i in frames_beyond(times, t0, t1, reach):
        t, truth = float(times[i]), verts[i]
        adv = frame_at(model, t, "advected")
        imp = frame_at(model, t, "mesh", resolution=resolution)
        candidates = {"ours (advected)": (adv.vertices, adv.faces),
                      "ours (implicit)": (imp.vertices, imp.faces),
                      **{k: (v, faces) for k, v in baselines(x0, x1, t0, t1, t).items()}}
        for method, (v, f) in candidates.items():
            cd, _ = mesh_chamfer_hausdorff(v, f, truth, faces)
            err = None if method == "ours (implicit)" else 100 * rmse(v, truth)
            rows.append({"t": t, "steps_beyond": (t - t1 if t > t1 else t0 - t) / (t1 - t0),
                         "method": method, "cd_x1e4": 1e4 * cd, "rmse_cm": err})
    return rows


def table(rows: list[dict]) -> str:
    out = ["| t (s) | key steps beyond | method | CD ×10⁴ | vertex RMSE (cm) | CD × hold |",
           "|---|---|---|---|---|---|"]
    for r in rows:
        hold = next(h["cd_x1e4"] for h in rows
                    if h["t"] == r["t"] and h["method"] == "hold the end keyframe")
        rmse_cm = "—" if r["rmse_cm"] is None else f"{r['rmse_cm']:.2f}"
        out.append(f"| {r['t']:.3f} | {r['steps_beyond']:.2f} | {r['method']} | "
                   f"{r['cd_x1e4']:.2f} | {rmse_cm} | {r['cd_x1e4'] / hold:.2f}× |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=Path("../shared/data/human-13k"))
    ap.add_argument("--keys", default="0,1", help="the two keyframes to train on")
    ap.add_argument("--budget", type=float, default=120.0)
    ap.add_argument("--fraction", type=float, default=0.1)
    ap.add_argument("--reach", type=float, default=0.34,
                    help="score frames up to this many key steps beyond the keyframes")
    ap.add_argument("--resolution", type=int, default=128)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--weight", action="append", metavar="NAME=VALUE",
                    help="re-weigh a regulariser of V, as `fourdeform train --weight`")
    args = ap.parse_args(argv)
    if not args.data.exists():
        raise SystemExit(f"data directory {args.data} not found (see ../shared/data/README.md)")
    k0, k1 = (int(k) for k in args.keys.split(","))
    rows = run(args.data, (k0, k1), args.budget, args.fraction, args.reach, args.resolution,
               args.seed, parse_weights(args.weight))
    print(table(rows))


if __name__ == "__main__":
    main()
