"""Speed benchmark: training steps, frames, memory, time to quality. Prints markdown tables.

    python -m bench.speed [--data ../shared/data/human-13k] [--train-s 30] [--repeats 5]
                          [--curve 15,30,60] [--reference-s 120] [--curve-resolution 64]

Every time comes with a ratio to a baseline measured in the same run, because shared
machines are noisy: a training step against one plain forward+backward of φ on the same rows,
``points`` against one forward of V on the same points, ``mesh`` against a dense evaluation of
φ on the same grid (the coarse-to-fine saving) plus marching cubes; ``deform`` of a 4×
subdivided keyframe (the big-scan use case) against ``points`` of the keyframe, with its peak
extra memory; a frame from a model just
read from its stored bytes (cold) against the same frame from a loaded model (warm).
Without the data directory a synthetic 13k-vertex shape is used.

``--curve`` trains pair S/S (keys 0→1 of ``a_motion``) once per budget and scores each model
at the captured in-betweens: for the advected and for the implicit mesh, the first budget
whose Chamfer distance is within 10% of the default configuration's (its 120-s budget,
trained in the same run) is the time it takes to reach the default quality. It needs the
data directory; ``--curve ""`` skips it.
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

from core import artifact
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
    ap.add_argument("--curve", default="15,30,60",
                    help="training budgets (s) to compare with the default configuration")
    ap.add_argument("--curve-resolution", type=int, default=64,
                    help="grid of the implicit meshes scored along the curve")
    ap.add_argument("--reference-s", type=float, default=TrainConfig().budget_s,
                    help="the budget the curve is compared with (the default configuration's)")
    args = ap.parse_args(argv)
    configure_torch()
    kfs = keyframes(args.data)
    rng = np.random.default_rng(0)
    corr = [subsample_correspondence(same_order_correspondence(*kfs), 0.1, rng)]
    cfg = TrainConfig(budget_s=args.train_s, steps=10**6)
    trainer = Trainer(prepare(Sequence(kfs, None, corr), cfg), cfg)
    cfg = trainer.cfg  # with the defaults the trainer decided from the keyframes
    net, data = trainer.net, trainer.data
    print(f"machine: {platform.processor() or platform.machine()}, "
          f"{torch.get_num_threads()} torch threads, torch {torch.__version__}; "
          f"{len(kfs[0].vertices)} vertices per keyframe\n")

    # --- training step, per phase, against a plain φ forward+backward on the same rows.
    # The timed steps update the weights; the trainer is put back afterwards, so the budgeted
    # run below starts from the same state as a real job.
    fresh = trainer.checkpoint()
    rows, step_breakdown = [], {}
    for p, label in ((0.05, "warm-up"), (0.5, "joint"), (0.95, "fine-tune")):
        phase, coupling = phase_at(p, cfg)
        seen: dict[str, list[float]] = {}

        def step():
            clock = [time.perf_counter()]

            def lap(name: str) -> None:
                clock.append(time.perf_counter())
                seen.setdefault(name, []).append(clock[-1] - clock[-2])
            batch = draw_batch(data.pairs, cfg, data.box_lo, data.box_hi, trainer.gen)
            lap("drawing the batch")
            train_velocity = phase != "finetune"
            terms = step_losses(net, batch, cfg, coupling, train_velocity,
                                landed=trainer.landed_paths(batch, train_velocity))
            loss = total_loss(terms, cfg, coupling)
            lap("loss terms (forward, with the fields' derivatives)")
            trainer.opt_phi.zero_grad(set_to_none=True)
            trainer.opt_v.zero_grad(set_to_none=True)
            loss.backward()
            lap("backward pass")
            trainer.opt_phi.step()
            if train_velocity:
                trainer.opt_v.step()
            lap("optimiser steps")
        rows.append((label, timed(step, args.repeats)))
        step_breakdown[label] = {name: float(np.median(t[1:])) for name, t in seen.items()}
    trainer.restore(fresh)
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
    print("| where a joint step spends its time | seconds | share |")
    print("|---|---|---|")
    joint = step_breakdown["joint"]
    for name, t in joint.items():
        print(f"| {name} | {t:.4f} | {t / sum(joint.values()):.0%} |")
    print()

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
    blob = artifact.dumps(model)
    for kind, label in (("points", f"points, {len(verts)} pts"), ("mesh", "mesh 128³")):
        def warm(kind: str = kind) -> object:
            return frame_at(model, 0.4, kind, resolution=128, source_keyframe=0)

        def cold(kind: str = kind) -> object:  # what a worker or API process does first
            return frame_at(artifact.loads(blob), 0.4, kind, resolution=128, source_keyframe=0)
        t_warm, t_cold = timed(warm, args.repeats), timed(cold, args.repeats)
        print(f"| {label}, cold: model read from its {len(blob) / 1e6:.1f} MB of bytes "
              f"| {t_cold:.4f} | {t_cold / t_warm:.2f} | the same frame, model loaded "
              f"({t_warm:.4f} s) |")
    big_scan(model, kfs[0], args.repeats)
    print("\n(A frame the API has already rendered is served from its LRU cache without "
          "touching the model: `python -m bench.load` measures that over HTTP.)\n")

    budgets = [float(b) for b in args.curve.split(",") if b.strip()]
    if budgets:
        curve(args.data, budgets, args.reference_s, args.curve_resolution)


class PeakMemory:
    """Peak resident memory above the level at entry, sampled every few milliseconds
    (``ru_maxrss`` is the process's all-time peak, useless after training)."""

    def __enter__(self) -> "PeakMemory":
        import threading
        self.base = self.peak = _rss()
        self._stop = threading.Event()

        def sample() -> None:
            while not self._stop.wait(0.002):
                self.peak = max(self.peak, _rss())
        self._thread = threading.Thread(target=sample, daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()
        self.peak = max(self.peak, _rss())

    @property
    def mb(self) -> float:
        return (self.peak - self.base) / 1e6


def _rss() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize()


def big_scan(model, keyframe: Keyframe, repeats: int) -> None:
    """The seed use case: a high-resolution scan moved by the model of its rough template.

    The scan is keyframe 0 subdivided (each triangle into four, about 4× the vertices), so
    it lies on the keyframe; each time is a ratio to ``points`` of the keyframe itself."""
    from core.frames import deform
    scan = trimesh.Trimesh(keyframe.vertices, keyframe.faces, process=False).subdivide()
    pts = np.asarray(scan.vertices)
    print(f"\n| deform a {len(pts):,}-vertex scan | seconds | × points of the "
          f"{len(keyframe.vertices):,}-vertex keyframe | peak extra memory (MB) |")
    print("|---|---|---|---|")
    for t in (0.25, 0.5, 1.0, 1.25):
        own = timed(lambda: frame_at(model, t, "points", source_keyframe=0), repeats)
        with PeakMemory() as mem:
            took = timed(lambda: deform(model, pts, 0, t), repeats)
        note = " (extrapolated)" if t > model.timeline.end else ""
        print(f"| t = {t}{note} | {took:.3f} | {took / own:.2f} | {mem.mb:.0f} |")


def curve(data: Path, budgets: list[float], default_s: float, resolution: int) -> None:
    """Chamfer distance at the captured in-betweens against the training budget."""
    from bench.quality import load, run  # the same scenario and scoring as the quality table

    if not (data / "a_motion").exists():
        print(f"(training curve skipped: {data}/a_motion not found)")
        return
    results = {}
    for budget in sorted(set(budgets) | {default_s}):
        r = run(load(data, "pair"), budget, 0.1, resolution, seed=0)
        results[budget] = (r["methods"]["ours (advected)"]["CD x1e4"],
                           r["methods"]["ours (implicit)"]["CD x1e4"], r["steps"])
    ref_adv, ref_imp, _ = results[default_s]
    print("| training budget (s) | × default budget | steps | CD ×10⁴ advected | × default "
          f"| CD ×10⁴ implicit {resolution}³ | × default |")
    print("|---|---|---|---|---|---|---|")
    for budget, (adv, imp, steps) in results.items():
        print(f"| {budget:.0f} | {budget / default_s:.2f} | {steps} | {adv:.2f} "
              f"| {adv / ref_adv:.2f} | {imp:.2f} | {imp / ref_imp:.2f} |")
    print()
    for column, label in ((0, "advected mesh"), (1, "implicit mesh")):
        reached = min(b for b, cds in results.items()
                      if cds[column] <= 1.1 * results[default_s][column])
        print(f"seconds to reach the default quality, {label} (CD within 10% of the "
              f"{default_s:.0f}-s run): {reached:.0f}")


if __name__ == "__main__":
    main()
