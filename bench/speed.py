"""Speed benchmark: training steps, frames, memory. Prints markdown tables.

    python -m bench.speed [--data ../shared/data/human-13k] [--train-s 30] [--repeats 5]

Every time comes with a ratio to a baseline measured in the same run, because shared
machines are noisy: a training step against one plain forward+backward of φ on the same rows,
``points`` against one forward of V on the same points, ``mesh`` against a dense evaluation of
φ on the same grid (the coarse-to-fine saving) plus marching cubes.
Without the data directory a synthetic 13k-vertex shape is used.
"""

from __future__ import annotations

import argparse
import platform
import resource
import time
from pathlib import Path

import numpy as np
import torch
import trimesh

from core.config import TrainConfig
from core.frames import frame_at
from core.keyframes import Keyframe, Sequence, same_order_correspondence, subsample_correspondence
from core.meshing import implicit_mesh_normalised
from core.objective import draw_batch, step_losses, total_loss
from core.runtime import configure_torch
from core.train import Trainer, phase_at, prepare


def keyframes(data: Path) -> list[Keyframe]:
    a = data / "a_motion"
    if a.exists():
        faces = np.load(data / "faces.npy")
        return [Keyframe(np.asarray(trimesh.load(a / f"key_0{i}.ply", process=False).vertices),
                         faces) for i in (0, 1)]
    m = trimesh.creation.icosphere(subdivisions=5, radius=0.5)  # 10k vertices
    m = trimesh.Trimesh(m.vertices * [1.0, 0.4, 1.8], m.faces)
    return [Keyframe(m.vertices, m.faces), Keyframe(m.vertices + [0.1, 0.0, 0.0], m.faces)]


def timed(fn, repeats: int) -> float:
    fn()
    best = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best.append(time.perf_counter() - t0)
    return float(np.median(best))


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=Path("../shared/data/human-13k"))
    ap.add_argument("--train-s", type=float, default=30.0)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    configure_torch()
    kfs = keyframes(args.data)
    rng = np.random.default_rng(0)
    corr = [subsample_correspondence(same_order_correspondence(*kfs), 0.1, rng)]
    cfg = TrainConfig(budget_s=args.train_s, steps=10**6)
    trainer = Trainer(prepare(Sequence(kfs, None, corr), cfg), cfg)
    net, data = trainer.net, trainer.data
    print(f"machine: {platform.processor() or platform.machine()}, "
          f"{torch.get_num_threads()} torch threads, torch {torch.__version__}; "
          f"{len(kfs[0].vertices)} vertices per keyframe\n")

    # --- training step, per phase, against a plain φ forward+backward on the same rows.
    rows = []
    for p, label in ((0.05, "warm-up"), (0.5, "joint"), (0.95, "fine-tune")):
        phase, coupling = phase_at(p, cfg)

        def step():
            batch = draw_batch(data.pairs, cfg, data.box_lo, data.box_hi, trainer.gen)
            terms = step_losses(net, batch, cfg, coupling, phase != "finetune")
            net.zero_grad(set_to_none=True)
            total_loss(terms, cfg, coupling).backward()
        rows.append((label, timed(step, args.repeats)))
    n_rows = cfg.batch_matches + 2 * (cfg.batch_surface + cfg.batch_near) + cfg.batch_box
    x = torch.randn(n_rows * (cfg.flow_steps + 1), 3) * 0.5
    code = net.pair_code(torch.zeros(len(x), dtype=torch.long)).detach()

    def plain():
        net.zero_grad(set_to_none=True)
        net.phi(x, torch.tensor(0.5), code).abs().mean().backward()
    base = timed(plain, args.repeats)
    print("| training step | seconds | × plain φ fwd+bwd on the same rows |")
    print("|---|---|---|")
    for label, t in rows:
        print(f"| {label} | {t:.3f} | {t / base:.1f} |")
    print(f"| (baseline: plain φ, {len(x)} rows) | {base:.4f} | 1.0 |\n")

    # --- a budgeted training run: steps reached and peak memory.
    t0 = time.perf_counter()
    result = trainer.run()
    wall = time.perf_counter() - t0
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"training: {result.steps} steps in {wall:.1f} s ({wall / result.steps * 1000:.0f} ms"
          f"/step), peak resident memory {peak_mb:.0f} MB\n")
    model = result.model

    # --- frames.
    verts = kfs[0].vertices
    xs = torch.as_tensor(model.normalisation.forward(verts), dtype=torch.float32)
    vcode = model.code(0, len(xs))
    with torch.inference_mode():
        v_once = timed(lambda: net.v(xs, torch.tensor(0.5), vcode), args.repeats)
    print("| frame | seconds | × baseline | baseline |")
    print("|---|---|---|---|")
    pts = timed(lambda: frame_at(model, 0.5, "points", source_keyframe=0), args.repeats)
    print(f"| points, {len(verts)} pts, t = 0.5 | {pts:.4f} | {pts / v_once:.1f} | one V forward "
          f"({v_once * 1000:.1f} ms) |")
    adv = timed(lambda: frame_at(model, 0.5, "advected", source_keyframe=0), args.repeats)
    print(f"| advected mesh, t = 0.5 | {adv:.4f} | {adv / v_once:.1f} | one V forward |")
    for res in (64, 128, 256):
        mesh_t = timed(lambda: implicit_mesh_normalised(model, 0.25, res), max(1, args.repeats // 2))
        _, _, stats = implicit_mesh_normalised(model, 0.25, res)
        dense_pts = stats.dense
        sample = torch.rand(min(dense_pts, 200_000), 3)
        pcode = model.code(0, len(sample))
        with torch.inference_mode():
            per = timed(lambda: net.phi(sample, torch.tensor(0.25), pcode), 2) / len(sample)
        dense_t = per * dense_pts
        print(f"| mesh {res}³, t = 0.25 ({stats.evaluated / dense_pts:.0%} of nodes evaluated) "
              f"| {mesh_t:.3f} | {mesh_t / dense_t:.2f} | dense φ on {stats.resolution} "
              f"({dense_t:.2f} s, est.) |")


if __name__ == "__main__":
    main()
