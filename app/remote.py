"""The command line's ``--server URL`` mode: train, frame, frames and animate through a
running service (``client.Client``) instead of on this machine, and score a model it trained.
Same options, same files."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Callable

import httpx
import numpy as np

from client import Client, ProblemError
from core.cli import (frame_paths, parse_weights, print_score, read_correspondence_files,
                      write_output, write_series)
from core.io import read_keyframe_file, write_frame
from core.keyframes import InvalidInput


def add_server_options(parser: argparse.ArgumentParser, what: str) -> None:
    parser.add_argument("--server", metavar="URL",
                        help=f"{what} through the service at URL instead of on this machine")
    parser.add_argument("--api-key", default=os.environ.get("FOURDEFORM_API_KEY"),
                        help="the service's API key (default: $FOURDEFORM_API_KEY)")


def either(local: Callable[[argparse.Namespace], int],
           remote: Callable[[Client, argparse.Namespace], int]) -> Callable:
    """The local command, or its remote twin when ``--server`` is given."""
    def run(args: argparse.Namespace) -> int:
        if not args.server:
            return local(args)
        try:
            with Client(args.server, args.api_key) as api:
                return remote(api, args)
        except ProblemError as exc:
            print(f"error: {exc.detail} ({exc.status} {exc.title})", file=sys.stderr)
            return 2
        except httpx.HTTPError as exc:
            print(f"error: cannot reach {args.server}: {exc}", file=sys.stderr)
            return 2
    return run


def train(api: Client, args: argparse.Namespace) -> int:
    n_pairs = len(args.keyframes) - 1
    corr = None
    if args.corr:
        corr = [np.stack([c.source, c.target], axis=1)
                for c in read_correspondence_files(args.corr, n_pairs)]
    elif args.same_order:
        corr = "same_order"
    elif args.no_corr:
        corr = "none"
    options = {"preset": args.preset, "seed": args.seed,
               "unreliable_matches": args.unreliable_matches}
    options |= {k: v for k, v in (("budget_s", args.budget_s), ("steps", args.steps))
                if v is not None}
    if args.no_coverage:
        options["coverage_matches"] = False
    weights = parse_weights(args.weight)
    if weights:
        options["weights"] = weights
    seq = api.upload(args.keyframes, args.times, corr, args.corr_fraction, options)
    try:  # the line inside: a Ctrl-C just after it is still one while the job waits
        print(f"sequence {seq['id']} queued on {args.server}", file=sys.stderr)
        body = api.wait(seq["id"])
    except KeyboardInterrupt:
        print(f"interrupted: nothing was written; sequence {seq['id']} goes on training on "
              f"{args.server} (its frames: fourdeform frame {seq['id']} --server "
              f"{args.server} ...)", file=sys.stderr)
        return 130
    for m in body["matches"] or []:
        why = "" if m["reason"] is None else f" ({m['reason']})"
        print(f"  pair {m['pair']}→{m['pair'] + 1}: {m['count']} {m['origin']} matches{why}",
              file=sys.stderr)
        if m.get("note"):  # a server older than the note sends none
            print(f"    note: {m['note']}", file=sys.stderr)
    write_output(Path(args.output), api.model(seq["id"]))
    print(f"trained in {body['train_seconds']:.1f}s -> {args.output}", file=sys.stderr)
    print(seq["id"])
    return 0


def frame(api: Client, args: argparse.Namespace) -> int:
    fmt = Path(args.output).suffix.lower().lstrip(".")
    if args.points:
        mine = read_keyframe_file(args.points)
        moved = api.deform(args.model, mine.vertices, args.t, keyframe=args.keyframe)
        write_output(Path(args.output), write_frame(moved, mine.faces, fmt))
        return 0
    data = api.frame_bytes(args.model, args.t, fmt, kind=args.kind, resolution=args.resolution,
                           components=args.components)
    write_output(Path(args.output), data)
    return 0


def frames(api: Client, args: argparse.Namespace) -> int:
    from core.animation import frame_times
    from core.model import Timeline

    status = api.get(args.model)
    keys = Timeline(np.asarray(status["times"], np.float64))
    t0 = keys.start if args.t0 is None else args.t0
    t1 = keys.end if args.t1 is None else args.t1
    times = frame_times(t0, t1, args.fps, args.max_frames)
    lo, hi = status["extrapolation"]
    if times[0] < lo or times[-1] > hi:  # refused before any frame is written, not midway
        raise InvalidInput(f"frames from t={t0:g} to t={t1:g} leave the span the service "
                           f"serves, [{lo:g}, {hi:g}]")
    paths = frame_paths(args.output, times)
    k = keys.nearest_keyframe(t0) if args.source_keyframe is None \
        else args.source_keyframe  # as offline: one keyframe carried through every frame
    write_series(paths, times, lambda t, fmt: api.frame_bytes(
        args.model, t, fmt, kind=args.kind, resolution=args.resolution,
        components=args.components, source_keyframe=k))
    print(f"{len(times)} frames from t={t0:g} to t={t1:g} -> {paths[0]} … {paths[-1]}",
          file=sys.stderr)
    return 0


def animate(api: Client, args: argparse.Namespace) -> int:
    data = api.animation(args.model, args.t0, args.t1, args.fps, args.kind, args.resolution,
                         args.components)
    write_output(Path(args.output), data)
    print(f"animation -> {args.output}", file=sys.stderr)
    return 0


def score(api: Client, args: argparse.Namespace) -> int:
    """Scored here, on the model the service trained: the same figures as offline."""
    from core import artifact  # torch: only where a model is loaded

    return print_score(artifact.loads(api.model(args.model)), args)
