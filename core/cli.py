"""Command line: train a sequence offline and query frames from the saved model.

    fourdeform train KEYFRAME_FILE... -o MODEL [--times T...] [--corr FILE]... [--same-order]
                     [--no-corr] [--unreliable-matches train_without|refuse] [--no-coverage]
                     [--corr-fraction F] [--budget-s S] [--preset draft|default|high]
                     [--weight NAME=VALUE]...
    fourdeform frame MODEL --t T [--kind mesh|points|advected] [--resolution R]
                     [--points FILE [--keyframe K]] -o OUT_FILE
    fourdeform frames MODEL [--t0 T0] [--t1 T1] --fps F [--kind K] -o 'OUT_{i:04d}.ply'
    fourdeform animate MODEL [--t0 T0] [--t1 T1] [--fps F] [--kind K] -o OUT.glb
    fourdeform score MODEL TRUTH_FILE... --times T... [--kind K] [--same-order] [--json]

``serve`` is added by the service layer (``app.cli``), so core never imports upward.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Callable

import numpy as np

from .config import MESH_COMPONENTS
from .keyframes import (InvalidInput, PairCorrespondence, Sequence, same_order_correspondence,
                        subsample_correspondence)

if TYPE_CHECKING:
    from .model import ShapeModel


def read_correspondence_file(path: Path) -> PairCorrespondence:
    if path.suffix.lower() == ".npy":
        arr = np.load(path, allow_pickle=False)
    elif path.suffix.lower() == ".csv":
        arr = np.loadtxt(path, delimiter=",", ndmin=2)
    else:
        raise InvalidInput(f"{path}: correspondences must be .npy or .csv")
    return PairCorrespondence.from_array(arr)


def read_correspondence_files(paths: list[str], n_pairs: int) -> list[PairCorrespondence]:
    """``--corr`` files, one per consecutive pair."""
    if len(paths) != n_pairs:
        raise InvalidInput(f"--corr must be given once per consecutive pair ({n_pairs})")
    return [read_correspondence_file(Path(p)) for p in paths]


def parse_weights(items: list[str] | None) -> dict[str, float]:
    """``--weight NAME=VALUE`` options (regularisers of V, ``config.REGULARISERS``), checked."""
    from .config import check_regularisers

    weights: dict[str, float] = {}
    for item in items or []:
        name, sep, value = item.partition("=")
        try:
            weights[name.strip()] = float(value)
        except ValueError:
            sep = ""
        if not sep:
            raise InvalidInput(f"--weight {item!r}: expected NAME=VALUE, e.g. distortion=0.02")
    check_regularisers(weights)  # before a remote upload, not only when training starts
    return weights


def write_output(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` whole or not at all: a Ctrl-C or a full disk mid-write
    leaves the file that was there (or none), never a truncated model or mesh. A path that
    is there but not a regular file (``/dev/stdout``, a named pipe) is written to as it is."""
    if path.exists() and not path.is_file():
        path.write_bytes(data)
        return
    partial = path.with_name(f".{path.name}.partial")
    try:
        partial.write_bytes(data)
        os.replace(partial, path)
    finally:
        partial.unlink(missing_ok=True)


def _progress_printer(every_s: float = 5.0):
    last = [0.0]

    def show(p) -> None:
        if p.elapsed_s - last[0] >= every_s or p.fraction >= 1.0:
            last[0] = p.elapsed_s
            eta = "" if p.eta_s is None else f", eta {p.eta_s:.0f}s"
            print(f"  {p.phase:8s} step {p.step:5d}  {100 * p.fraction:5.1f}%  "
                  f"loss {p.losses.get('total', float('nan')):.4g}{eta}", file=sys.stderr)
    return show


def cmd_train(args: argparse.Namespace) -> int:
    from . import artifact
    from .config import preset
    from .io import read_keyframe_file
    from .train import train

    keyframes = [read_keyframe_file(p) for p in args.keyframes]
    n_pairs = len(keyframes) - 1
    corr: list[PairCorrespondence | None] = [None] * n_pairs
    if args.corr:
        corr = read_correspondence_files(args.corr, n_pairs)
    elif args.same_order:
        corr = [same_order_correspondence(a, b) for a, b in zip(keyframes[:-1], keyframes[1:])]
    elif args.no_corr:
        corr = [PairCorrespondence.none() for _ in range(n_pairs)]
    if args.corr_fraction is not None:
        rng = np.random.default_rng(args.seed)
        corr = [None if c is None else subsample_correspondence(c, args.corr_fraction, rng)
                for c in corr]
    overrides = {"seed": args.seed, "unreliable_matches": args.unreliable_matches}
    if args.budget_s is not None:
        overrides["budget_s"] = args.budget_s
    if args.steps is not None:
        overrides["steps"] = args.steps
    if args.no_coverage:
        overrides["coverage_checks"] = ()
    cfg = preset(args.preset, **overrides).with_regularisers(**parse_weights(args.weight))
    seq = Sequence(keyframes, None if args.times is None else np.asarray(args.times), corr)
    t0 = time.perf_counter()
    result = train(seq, cfg, on_progress=_progress_printer())
    write_output(Path(args.output), artifact.dumps(result.model))
    for m in result.matches:
        conf = "" if m.mean_confidence is None else f", mean confidence {m.mean_confidence:.2f}"
        why = "" if m.reason is None else f" ({m.reason})"
        by = "" if m.method is None else f" by {m.method}"
        print(f"  pair {m.pair}→{m.pair + 1}: {m.count} {m.origin} matches{by}{conf}{why}",
              file=sys.stderr)
        if m.note is not None:
            print(f"    note: {m.note}", file=sys.stderr)
    print(f"trained {result.steps} steps in {time.perf_counter() - t0:.1f}s -> {args.output}",
          file=sys.stderr)
    return 0


def cmd_frame(args: argparse.Namespace) -> int:
    from . import artifact
    from .frames import deform, frame_at
    from .io import read_keyframe_file, write_frame

    model = artifact.loads(Path(args.model).read_bytes())
    fmt = Path(args.output).suffix.lower().lstrip(".")
    if args.points:
        kf = read_keyframe_file(args.points)
        verts = deform(model, kf.vertices, args.keyframe, args.t)
        faces = kf.faces
    else:
        frame = frame_at(model, args.t, args.kind, resolution=args.resolution,
                         components=args.components)
        verts, faces = frame.vertices, frame.faces
        if args.kind is None:
            print(f"kind: {frame.kind}", file=sys.stderr)
        if frame.extrapolated:
            print(f"note: t={args.t} lies outside the keyframes "
                  f"[{model.timeline.start}, {model.timeline.end}] (extrapolated)",
                  file=sys.stderr)
    write_output(Path(args.output), write_frame(verts, faces, fmt))
    return 0


def series_progress(n: int, every_s: float = 5.0):
    """A callable that, told frame i of ``n`` is written, prints a line at most every
    ``every_s`` seconds (a long series of implicit meshes is minutes of silence otherwise)."""
    start = last = time.perf_counter()

    def written(i: int) -> None:
        nonlocal last
        now = time.perf_counter()
        if now - last >= every_s and i + 1 < n:
            last = now
            print(f"  frame {i + 1:5d} of {n}  {now - start:.0f}s", file=sys.stderr)
    return written


def write_series(paths: list[Path], times: np.ndarray,
                 render: Callable[[float, str], bytes]) -> None:
    """Each frame's bytes (``render(t, format)``) written to its path as it is made."""
    written = series_progress(len(times))
    for i, (path, t) in enumerate(zip(paths, times)):
        data = render(float(t), path.suffix.lower().lstrip("."))
        path.parent.mkdir(parents=True, exist_ok=True)
        write_output(path, data)
        written(i)


def frame_paths(pattern: str, times: np.ndarray) -> list[Path]:
    """One output path per frame time, from ``pattern``'s fields ``{i}`` (the frame's number)
    and ``{t}`` (its time), checked before any frame is made."""
    from .io import WRITE_FORMATS

    example = "e.g. walk_{i:04d}.ply"
    try:
        paths = [Path(pattern.format(i=i, t=float(t))) for i, t in enumerate(times)]
    except (KeyError, IndexError, ValueError):
        raise InvalidInput(f"-o {pattern!r}: its fields are {{i}} (the frame's number) and "
                           f"{{t}} (its time), {example}") from None
    if len(set(paths)) < len(paths):
        raise InvalidInput(f"-o {pattern!r} names one file for several frames: put {{i}} in "
                           f"it, {example}")
    formats = {p.suffix.lower().lstrip(".") for p in paths}
    if not formats <= set(WRITE_FORMATS):
        raise InvalidInput(f"-o {pattern!r}: frames are written as "
                           f"{', '.join(WRITE_FORMATS)}")
    return paths


def cmd_frames(args: argparse.Namespace) -> int:
    from . import artifact
    from .animation import frame_times
    from .frames import default_kind, frame_at
    from .io import write_frame

    model = artifact.loads(Path(args.model).read_bytes())
    t0 = model.timeline.start if args.t0 is None else args.t0
    t1 = model.timeline.end if args.t1 is None else args.t1
    times = frame_times(t0, t1, args.fps, args.max_frames)
    paths = frame_paths(args.output, times)
    # One keyframe carried through the whole series, so that carried frames share its
    # vertex order, as an animation's morph targets do.
    k = model.timeline.nearest_keyframe(t0) if args.source_keyframe is None \
        else args.source_keyframe
    kind = default_kind(model) if args.kind is None else args.kind

    def render(t: float, fmt: str) -> bytes:
        frame = frame_at(model, t, kind, resolution=args.resolution,
                         components=args.components, source_keyframe=k)
        return write_frame(frame.vertices, frame.faces, fmt)

    write_series(paths, times, render)
    print(f"{len(times)} frames ({kind}) from t={t0:g} to t={t1:g} -> {paths[0]} … "
          f"{paths[-1]}", file=sys.stderr)
    return 0


def _components_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--components", choices=MESH_COMPONENTS, default="supported",
                        help="implicit meshes: the pieces of φ's zero set that the keyframes "
                             "carried to t lie on (default), all, or the largest only")
    parser.add_argument("--largest-only", dest="components", action="store_const",
                        const="largest", help="the same as --components largest")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="fourdeform", description="4Deform shape interpolation")
    sub = ap.add_subparsers(dest="command", required=True)

    t = sub.add_parser("train", help="train a model from keyframe files")
    t.add_argument("keyframes", nargs="+", help="keyframe files in order (any trimesh format)")
    t.add_argument("-o", "--output", required=True, help="model file to write")
    t.add_argument("--times", type=float, nargs="+", help="keyframe times (default 0..1)")
    t.add_argument("--corr", action="append",
                   help="(M, 2) .npy/.csv index pairs, once per consecutive pair")
    how = t.add_mutually_exclusive_group()
    how.add_argument("--same-order", action="store_true", help="keyframes share vertex order")
    how.add_argument("--no-corr", action="store_true",
                     help="train without matches (implicit meshes only follow the shapes)")
    t.add_argument("--unreliable-matches", default="train_without",
                   choices=["train_without", "refuse"],
                   help="a pair whose estimated matches cannot be trusted: train it without "
                        "matches (default) or stop with an error")
    t.add_argument("--no-coverage", action="store_true",
                   help="no coverage matches: a pair with a bare cloud and estimated matches "
                        "trains on those matches alone")
    t.add_argument("--corr-fraction", type=float, help="keep this random fraction of matches")
    t.add_argument("--budget-s", type=float, help="wall-time budget in seconds")
    t.add_argument("--steps", type=int, help="maximum optimiser steps")
    t.add_argument("--preset", default="default", help="draft, default or high")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--weight", action="append", metavar="NAME=VALUE",
                   help="re-weigh a regulariser of the velocity field (smoothness, volume, "
                        "distortion, stretching, acceleration), e.g. distortion=0.02; "
                        "repeatable")
    t.set_defaults(func=cmd_train)

    f = sub.add_parser("frame", help="write the shape at time t")
    f.add_argument("model")
    f.add_argument("--t", type=float, required=True)
    f.add_argument("--kind", choices=["mesh", "points", "advected"],
                   help="default: advected where every pair was trained with matches "
                        "(a cloud keyframe's surface is taken from φ), else the implicit mesh")
    f.add_argument("--resolution", type=int, default=128)
    _components_options(f)
    f.add_argument("--points", help="advect your own points/mesh aligned with --keyframe")
    f.add_argument("--keyframe", type=int, default=0)
    f.add_argument("-o", "--output", required=True, help="output file (.ply .obj .glb .npy .json)")
    f.set_defaults(func=cmd_frame)

    fs = sub.add_parser("frames", help="write the shape at every frame from t0 to t1, one "
                                       "file each (e.g. a 1 fps capture at 30 fps)")
    fs.add_argument("model")
    fs.add_argument("--t0", type=float, help="first frame time (default: the first keyframe)")
    fs.add_argument("--t1", type=float, help="last frame time (default: the last keyframe)")
    fs.add_argument("--fps", type=float, required=True)
    fs.add_argument("--kind", choices=["mesh", "points", "advected"], help="as for frame")
    fs.add_argument("--source-keyframe", type=int,
                    help="the keyframe carried through every frame (default: nearest to t0)")
    fs.add_argument("--resolution", type=int, default=128, help="implicit meshes only")
    _components_options(fs)
    fs.add_argument("--max-frames", type=int, default=1000)
    fs.add_argument("-o", "--output", required=True,
                    help="file name pattern with {i} (the frame's number) and optionally {t} "
                         "(its time), e.g. 'out/walk_{i:04d}.ply' (.ply .obj .glb .npy .json)")
    fs.set_defaults(func=cmd_frames)

    a = sub.add_parser("animate", help="write the motion from t0 to t1 as one animated glTF")
    a.add_argument("model")
    a.add_argument("--t0", type=float, help="first frame time (default: the first keyframe)")
    a.add_argument("--t1", type=float, help="last frame time (default: the last keyframe)")
    a.add_argument("--fps", type=float, default=30.0)
    a.add_argument("--kind", choices=["mesh", "points", "advected"],
                   help="as for frame; carried kinds become morph targets")
    a.add_argument("--source-keyframe", type=int, help="the keyframe carried (default: "
                                                       "nearest to t0)")
    a.add_argument("--resolution", type=int, default=96, help="implicit meshes only")
    _components_options(a)
    a.add_argument("--max-frames", type=int, default=1000)
    a.add_argument("-o", "--output", required=True, help="output .glb")
    a.set_defaults(func=cmd_animate)

    s = sub.add_parser("score", help="score the model against ground-truth shapes at given "
                                     "times (CD, HD, SAσ, vertex RMSE), beside baselines")
    s.add_argument("model")
    s.add_argument("truth", nargs="+", help="ground-truth shape files, one per time")
    s.add_argument("--times", type=float, nargs="+", required=True,
                   help="the time of each truth file, in the keyframes' time units")
    s.add_argument("--kind", choices=["mesh", "points", "advected"], help="as for frame")
    s.add_argument("--resolution", type=int, default=128, help="implicit meshes only")
    s.add_argument("--same-order", action="store_true",
                   help="keyframes and truths share one vertex order: adds vertex RMSE and "
                        "linear interpolation as a baseline")
    s.add_argument("--samples", type=int, default=20000,
                   help="surface samples per shape for CD and HD")
    s.add_argument("--json", action="store_true", help="every figure as JSON, per time too")
    s.set_defaults(func=cmd_score)

    return ap


def cmd_score(args: argparse.Namespace) -> int:
    from . import artifact

    return print_score(artifact.loads(Path(args.model).read_bytes()), args)


def print_score(model: "ShapeModel", args: argparse.Namespace) -> int:
    """``score``'s table (or JSON) for a loaded model, trained here or by a service."""
    from .io import read_keyframe_file
    from .scoring import score

    truths = [read_keyframe_file(p) for p in args.truth]
    result = score(model, truths, args.times, args.kind, args.resolution, args.same_order,
                   args.samples)
    print(result.as_json() if args.json else result.as_table())
    return 0


def cmd_animate(args: argparse.Namespace) -> int:
    from . import artifact
    from .animation import animate, frame_times

    model = artifact.loads(Path(args.model).read_bytes())
    t0 = model.timeline.start if args.t0 is None else args.t0
    t1 = model.timeline.end if args.t1 is None else args.t1
    times = frame_times(t0, t1, args.fps, args.max_frames)
    anim = animate(model, times, args.kind, args.source_keyframe, args.resolution,
                   components=args.components)
    write_output(Path(args.output), anim.glb)
    print(f"{len(times)} frames ({anim.kind}) from t={t0:g} to t={t1:g} -> {args.output}",
          file=sys.stderr)
    return 0


def main(argv: list[str] | None = None,
         parser: argparse.ArgumentParser | None = None) -> int:
    args = (parser or build_parser()).parse_args(argv)
    try:
        return args.func(args)
    except (InvalidInput, ValueError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        # A line instead of a traceback, and the shell's code for a Ctrl-C (128 + SIGINT).
        print("interrupted: nothing was written", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
