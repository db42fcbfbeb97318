"""A one-minute demo: a bending bar as three keyframes, trained on this machine, frames out.

    python -m bench.demo --out demo-out [--budget 30]

Writes ``frame_<t>.ply`` (implicit mesh) and ``advected_<t>.ply`` for t from 0 to 1.25 (the
last two beyond the final keyframe, extrapolated) and prints how long each step took.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import trimesh

from core import artifact
from core.config import preset
from core.frames import frame_at
from core.io import write_frame
from core.keyframes import Keyframe, Sequence, same_order_correspondence


def bent_bar(angle_deg: float) -> trimesh.Trimesh:
    """A bar along x bent about the z axis: the right half turns by ``angle_deg``."""
    bar = trimesh.creation.box(extents=(1.2, 0.2, 0.2)).subdivide().subdivide().subdivide()
    v = np.asarray(bar.vertices).copy()
    a = np.radians(angle_deg) * np.clip(v[:, 0] / 0.6, 0.0, 1.0)
    x, y = v[:, 0].copy(), v[:, 1].copy()
    v[:, 0] = np.where(x > 0, x * np.cos(a) - y * np.sin(a), x)
    v[:, 1] = np.where(x > 0, x * np.sin(a) + y * np.cos(a), y)
    return trimesh.Trimesh(v, bar.faces, process=False)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("demo-out"))
    ap.add_argument("--budget", type=float, default=30.0)
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    meshes = [bent_bar(a) for a in (0.0, 30.0, 60.0)]
    kfs = [Keyframe(m.vertices, m.faces) for m in meshes]
    corr = [same_order_correspondence(a, b) for a, b in zip(kfs[:-1], kfs[1:])]
    t0 = time.perf_counter()
    from core.train import train
    result = train(Sequence(kfs, None, corr), preset("draft", budget_s=args.budget))
    print(f"trained {result.steps} steps in {time.perf_counter() - t0:.1f}s")
    (args.out / "model.fdm").write_bytes(artifact.dumps(result.model))
    for t in np.linspace(0.0, 1.25, 6):
        t1 = time.perf_counter()
        mesh = frame_at(result.model, float(t), "mesh", resolution=96)
        adv = frame_at(result.model, float(t), "advected")
        (args.out / f"frame_{t:.2f}.ply").write_bytes(write_frame(mesh.vertices, mesh.faces, "ply"))
        (args.out / f"advected_{t:.2f}.ply").write_bytes(write_frame(adv.vertices, adv.faces, "ply"))
        note = " (extrapolated)" if mesh.extrapolated else ""
        print(f"t={t:.2f}{note}: {len(mesh.faces)} faces, {time.perf_counter() - t1:.2f}s")
    print(f"frames written to {args.out}/")


if __name__ == "__main__":
    main()
