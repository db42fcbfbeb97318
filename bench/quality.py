"""Quality benchmark on the motion-capture human (``../shared/data/human-13k``).

    python -m bench.quality --data ../shared/data/human-13k
        [--scenarios pair,sequence,large,non_isometric,partial,topology,scans]
        [--budget 120 | --steps N] [--fraction 0.1] [--resolution 128]
        [--components supported|all|largest]
        [--correspondences truth|estimated|both|none] [--pictures bench/out]
        [--weight NAME=VALUE]...  (e.g. distortion=0.2, the weights before 2026-12-17)
        [--flow-level-ramp] [--distance-flow WEIGHT]
        [--config FIELD=VALUE]...  (any TrainConfig field, e.g. weights.matching=1000)

For each scenario it trains one model, with the ground-truth correspondences subsampled to
``--fraction`` or with estimated ones, and prints markdown tables: CD (×10⁴), HD (×10²),
SAσ (×10) and vertex RMSE (cm) at the captured in-betweens (pair, sequence) for our advected
mesh, our implicit mesh and the baselines measured in the same run (linear interpolation of
all corresponding vertices where the keyframes share a vertex order; the nearest keyframe);
then, for every scenario, where the source ends up: P-RMSE (cm) of source points carried to
the last keyframe against their true positions (with landing, ``core.landing``, and by the
flow alone; the in-between rows list both advected meshes too), CD/HD of the carried source
mesh against the last keyframe, and at how many in-betweens (every time scored, where there
are none) the implicit mesh is in pieces (a second one over 1% of its area: for the topology
pair the box is one), and in brackets at how many captured ones a piece lies a median of over
10 cm from the true body (``metrics.pieces_apart``: φ's zero set in empty space, not a limb
let go). ``scans`` is the paper's S/R setting: train on the meshes of keys
0→1, then carry the depth scan of key 0 (never trained on) with V and score it against its
true positions at key 1. Definitions in docs/metrics.md; units are metres. With
``--pictures`` a PNG per scenario shows frames side by side, coloured by error.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
import trimesh

from core.cli import parse_weights
from core.config import MESH_COMPONENTS, TrainConfig
from core.advect import advect_normalised
from core.frames import Frame, deform, frame_at
from core.keyframes import (InvalidInput, Keyframe, PairCorrespondence, Sequence,
                            subsample_correspondence)
from core.metrics import (extra_pieces, mesh_chamfer_hausdorff, pieces_apart, rmse,
                          surface_area, surface_area_std)
from core.train import train

ALL = "pair,sequence,large,non_isometric,partial,topology,scans"
PIECE_APART_M = 0.10   # a piece further than this from the true body is in empty space


@dataclass
class Scenario:
    name: str
    keyframes: list[np.ndarray]            # vertex arrays
    faces: list[np.ndarray]                # one per keyframe
    key_times: np.ndarray
    truth: list[PairCorrespondence]        # dense ground truth for each consecutive pair
    gt_times: np.ndarray = field(default_factory=lambda: np.zeros(0))
    gt_verts: list[np.ndarray] = field(default_factory=list)
    # S/R: points on keyframe 0 (not trained on) and their true positions at the last one.
    probe_points: np.ndarray | None = None
    probe_truth: np.ndarray | None = None

    @property
    def same_topology(self) -> bool:
        return all(len(v) == len(self.keyframes[0]) for v in self.keyframes) and \
            all(np.array_equal(f, self.faces[0]) for f in self.faces)


def _mesh(path: Path) -> trimesh.Trimesh:
    return trimesh.load(path, process=False)


def _identity(n: int) -> PairCorrespondence:
    idx = np.arange(n)
    return PairCorrespondence(idx, idx)


def _two(name: str, src: trimesh.Trimesh, tgt: trimesh.Trimesh,
         truth: PairCorrespondence | None = None) -> Scenario:
    return Scenario(name, [np.asarray(src.vertices), np.asarray(tgt.vertices)],
                    [np.asarray(src.faces), np.asarray(tgt.faces)], np.array([0.0, 1.0]),
                    [truth or _identity(len(src.vertices))])


def load(data: Path, name: str) -> Scenario:
    if name in ("pair", "sequence", "scans"):
        a = data / "a_motion"
        faces = np.load(data / "faces.npy")
        verts = np.load(a / "verts_mocap.npy")
        times = np.load(a / "times_s.npy")
        is_key = np.load(a / "is_key.npy")
        keys = np.nonzero(is_key)[0]
        if name != "sequence":
            keys = keys[:2]
        inner = [i for i in range(keys[0], keys[-1] + 1) if not is_key[i]]
        sc = Scenario(name, [verts[k] for k in keys], [faces] * len(keys), times[keys],
                      [_identity(verts.shape[1])] * (len(keys) - 1),
                      times[inner], [verts[i] for i in inner])
        if name == "scans":
            scan = data / "f_scans"
            g = np.load(scan / "key_00_scan_gt.npz")
            sc.probe_points = np.asarray(_mesh(scan / "key_00_scan.ply").vertices)
            sc.probe_truth = points_on_mesh(verts[keys[1]], faces, g)
            sc.gt_times, sc.gt_verts = np.zeros(0), []
        return sc
    if name == "large":
        b = data / "b_large_deform"
        return _two(name, _mesh(b / "src.ply"), _mesh(b / "tgt.ply"))
    if name == "non_isometric":
        c = data / "c_non_isometric"
        return _two(name, _mesh(c / "src.ply"), _mesh(c / "tgt.ply"))
    if name == "partial":
        d = data / "d_partial"
        idx = np.load(d / "tgt_partial_to_full.npy")
        return _two(name, _mesh(d / "src_full.ply"), _mesh(d / "tgt_partial.ply"),
                    PairCorrespondence(idx, np.arange(len(idx))))
    if name == "topology":
        e = data / "e_topology"
        return _two(name, _mesh(e / "src.ply"), _mesh(e / "tgt.ply"))
    raise SystemExit(f"unknown scenario {name!r} (choose from {ALL})")


def points_on_mesh(verts: np.ndarray, faces: np.ndarray, gt) -> np.ndarray:
    """Where points given by ``gt`` (``face_id``, ``bary``: each point's triangle and
    barycentric weights) lie on the mesh posed as ``verts``."""
    return np.einsum("nk,nkc->nc", gt["bary"], verts[faces[gt["face_id"]]])


def run(sc: Scenario, budget: float, fraction: float, resolution: int, seed: int,
        matches: str = "truth", pictures: Path | None = None,
        weights: dict[str, float] | None = None, steps: int | None = None,
        fields: list[str] | None = None, components: str = "supported") -> dict:
    """``matches``: "truth" (``fraction`` of the true ones), "estimated" or "none";
    ``steps`` per pair replaces the time budget; ``fields``: ``with_fields`` items;
    ``components``: the pieces the implicit mesh keeps (``core.components``)."""
    rng = np.random.default_rng(seed)
    kfs = [Keyframe(v, f) for v, f in zip(sc.keyframes, sc.faces)]
    corr = {"estimated": lambda: [None] * (len(kfs) - 1),
            "none": lambda: [PairCorrespondence.none()] * (len(kfs) - 1),
            "truth": lambda: [subsample_correspondence(t, fraction, rng) for t in sc.truth],
            }[matches]()
    name = sc.name + {"truth": "", "estimated": " (estimated corr.)",
                      "none": " (no corr.)"}[matches]
    n_pairs = len(kfs) - 1
    cfg = TrainConfig(budget_s=None if steps else budget * n_pairs,
                      steps=steps * n_pairs if steps else 100000,
                      seed=seed).with_regularisers(**(weights or {}))
    cfg = with_fields(cfg, fields or [])
    t0 = time.perf_counter()
    try:
        result = train(Sequence(kfs, sc.key_times, corr), cfg)
    except InvalidInput as exc:  # an estimate the matcher refused to trust
        return {"scenario": name, "refused": str(exc)}
    train_s = time.perf_counter() - t0
    return {"scenario": name, "train_s": train_s, "steps": result.steps,
            **score(sc, result.model, resolution, components, pictures, matches)}


def score(sc: Scenario, model, resolution: int = 128, components: str = "supported",
          pictures: Path | None = None, matches: str = "truth") -> dict:
    """A trained model's figures on ``sc`` (what ``run`` reports besides the training)."""
    rows: dict[str, dict[str, list[float]]] = {}

    def add(method: str, key: str, value: float) -> None:
        rows.setdefault(method, {}).setdefault(key, []).append(value)

    eval_times = list(sc.gt_times)
    split = []      # per in-between (every time scored when there are none): a piece off?
    apart = []      # per captured in-between: a piece away from the true body?
    area_times = sorted(set(eval_times) | set(sc.key_times.tolist())) if eval_times else \
        list(np.linspace(sc.key_times[0], sc.key_times[-1], 6))
    for t in area_times:
        p = int(np.clip(np.searchsorted(sc.key_times, t, side="right") - 1, 0,
                        len(sc.key_times) - 2))
        a = (t - sc.key_times[p]) / (sc.key_times[p + 1] - sc.key_times[p])
        near = p if a < 0.5 else p + 1
        imp = frame_at(model, t, "mesh", resolution=resolution, components=components)
        if t in eval_times or not eval_times:
            split.append(extra_pieces(imp.vertices, imp.faces) > 0)
        if t in eval_times:  # a mesh in one piece has none apart: split it once only then
            apart.append(split[-1] and pieces_apart(
                imp.vertices, imp.faces, sc.gt_verts[eval_times.index(t)], PIECE_APART_M) > 0)
        candidates = [("ours (implicit)", imp.vertices, imp.faces),
                      ("nearest keyframe", sc.keyframes[near], sc.faces[near])]
        if sc.same_topology:
            lerp = (1 - a) * sc.keyframes[p] + a * sc.keyframes[p + 1]
            candidates.insert(0, ("linear interpolation", lerp, sc.faces[0]))
        if not model.unmatched_pairs:  # the service carries no points through such a pair
            adv = frame_at(model, t, "advected")
            flow = flow_only(model, lambda: frame_at(model, t, "advected"))
            candidates[:0] = [("ours (advected)", adv.vertices, adv.faces),
                              ("ours (advected, flow only)", flow.vertices, flow.faces)]
        for method, v, f in candidates:
            add(method, "area", surface_area(v, f))
        if t in sc.key_times and eval_times:
            # The keyframes are the truth at their times: the methods' SAσ spans them too.
            k = int(np.flatnonzero(sc.key_times == t)[0])
            add("ground truth", "area", surface_area(sc.keyframes[k], sc.faces[k]))
        if t in eval_times:
            gt = sc.gt_verts[eval_times.index(t)]
            add("ground truth", "area", surface_area(gt, sc.faces[0]))
            for method, v, f in candidates:
                cd, hd = mesh_chamfer_hausdorff(v, f, gt, sc.faces[0])
                add(method, "cd", cd)
                add(method, "hd", hd)
                if method != "ours (implicit)":
                    add(method, "rmse", rmse(v, gt))
    end = _where_the_source_ends(sc, model)
    summary = {}
    for method, vals in rows.items():
        summary[method] = {
            "CD x1e4": 1e4 * float(np.mean(vals["cd"])) if "cd" in vals else None,
            "HD x1e2": 1e2 * float(np.mean(vals["hd"])) if "hd" in vals else None,
            "SAsigma x10": 10 * surface_area_std(vals["area"]),
            "RMSE cm": 100 * float(np.mean(vals["rmse"])) if "rmse" in vals else None,
        }
    out = {"methods": summary,
           "split_frames": f"{sum(split)} of {len(split)}"
                           + (f" ({sum(apart)})" if eval_times else ""), **end}
    if pictures is not None and not model.unmatched_pairs:
        from bench.pictures import scenario_picture
        out["picture"] = str(scenario_picture(sc, model, pictures / f"{sc.name}"
                                              f"{'' if matches == 'truth' else '-' + matches}.png"))
    return out


def with_fields(cfg: TrainConfig, items: list[str]) -> TrainConfig:
    """``cfg`` with ``FIELD=VALUE`` items set: a top-level field or one of ``weights`` or
    ``network`` (``weights.matching=1000``), each value read as the type the field holds.

    For experiments on settings the service does not expose; a clear error on a name that is
    not a field.
    """
    for item in items:
        path, sep, text = item.partition("=")
        part, _, name = path.strip().rpartition(".")
        holder = getattr(cfg, part, None) if part else cfg
        if not sep or part not in ("", "weights", "network") or \
                not hasattr(holder, "__dataclass_fields__") or \
                name not in holder.__dataclass_fields__:
            raise SystemExit(f"--config {item!r}: expected FIELD=VALUE with FIELD a TrainConfig "
                             f"field, e.g. weights.matching=1000 or network.velocity_hidden=128")
        current = getattr(holder, name)
        kind = float if current is None else type(current)
        try:
            if kind not in (bool, int, float, str):
                raise ValueError(f"a {kind.__name__} is not set from the command line")
            value = _flag(text) if kind is bool else kind(text)
        except ValueError as exc:
            raise SystemExit(f"--config {item!r}: {exc}") from None
        holder = replace(holder, **{name: value})
        cfg = replace(cfg, **{part: holder}) if part else holder
    return cfg


def _flag(text: str) -> bool:
    word = text.strip().lower()
    if word not in ("true", "false", "1", "0", "yes", "no"):
        raise ValueError(f"expected true or false, got {text!r}")
    return word in ("true", "1", "yes")


def flow_only(model, make):
    """What ``make()`` returns with landing off (the paper's output: the flow alone)."""
    kept, model.landing = model.landing, {}
    try:
        return make()
    finally:
        model.landing = kept


def _carried_anyway(model, sc: Scenario, t_end: float):
    """Keyframe 0 carried by V to ``t_end`` even through pairs trained without matches."""
    norm = model.normalisation
    x = torch.as_tensor(norm.forward(sc.keyframes[0]), dtype=torch.float32)
    moved = advect_normalised(model, x, float(sc.key_times[0]), t_end, land=False)
    return Frame(t_end, "advected", norm.inverse(moved.numpy().astype(np.float64)),
                 sc.faces[0], False, 0)


def _where_the_source_ends(sc: Scenario, model) -> dict:
    """P-RMSE of the carried source (or scan), with landing and by the flow alone, and
    CD/HD of the carried mesh at the end."""
    t_end = float(sc.key_times[-1])
    if model.unmatched_pairs:  # what V alone does there (the service refuses to serve it)
        moved = flow = _carried_anyway(model, sc, t_end)
    else:
        moved = frame_at(model, t_end, "advected", source_keyframe=0)
        flow = flow_only(model, lambda: frame_at(model, t_end, "advected", source_keyframe=0))
    last = sc.keyframes[-1]
    if len(sc.truth) == 1:
        truth = sc.truth[0]
        p_rmse, p_flow = (rmse(m.vertices[truth.source], last[truth.target])
                          for m in (moved, flow))
    else:  # a sequence: vertex order is shared by construction of the data
        p_rmse, p_flow = rmse(moved.vertices, last), rmse(flow.vertices, last)
    cd, hd = mesh_chamfer_hausdorff(moved.vertices, moved.faces, last, sc.faces[-1])
    out = {"p_rmse_cm": 100 * p_rmse, "p_rmse_flow_cm": 100 * p_flow,
           "end_cd_x1e4": 1e4 * cd, "end_hd_x1e2": 1e2 * hd}
    if sc.probe_points is not None and not model.unmatched_pairs:
        carried = deform(model, sc.probe_points, 0, t_end)
        out["scan_p_rmse_cm"] = 100 * rmse(carried, sc.probe_truth)
        out["scan_still_p_rmse_cm"] = 100 * rmse(sc.probe_points, sc.probe_truth)
    return out


def table(results: list[dict]) -> str:
    out = ["| scenario | method | CD ×10⁴ | HD ×10² | SAσ ×10 | vertex RMSE (cm) |",
           "|---|---|---|---|---|---|"]
    fmt = lambda x: "—" if x is None else f"{x:.3f}"  # noqa: E731
    for r in results:
        if "refused" in r:
            out.append(f"| {r['scenario']} | refused | {r['refused']} | | | |")
            continue
        for method, m in r["methods"].items():
            out.append(f"| {r['scenario']} | {method} | {fmt(m['CD x1e4'])} | "
                       f"{fmt(m['HD x1e2'])} | {fmt(m['SAsigma x10'])} | {fmt(m['RMSE cm'])} |")
    out.append("")
    out.append("| scenario | train (s) | steps | source carried to the end: P-RMSE (cm) "
               "| flow only | CD ×10⁴ | HD ×10² | scan carried (S/R): P-RMSE (cm), not moved "
               "| implicit mesh in pieces (a piece away from the body) |")
    out.append("|---|---|---|---|---|---|---|---|---|")
    for r in results:
        if "refused" in r:
            continue
        scan = (f"{r['scan_p_rmse_cm']:.2f}, {r['scan_still_p_rmse_cm']:.2f}"
                if "scan_p_rmse_cm" in r else "—")
        out.append(f"| {r['scenario']} | {r['train_s']:.1f} | {r['steps']} | "
                   f"{r['p_rmse_cm']:.2f} | {r['p_rmse_flow_cm']:.2f} | "
                   f"{r['end_cd_x1e4']:.2f} | {r['end_hd_x1e2']:.2f} "
                   f"| {scan} | {r['split_frames']} |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=Path("../shared/data/human-13k"))
    ap.add_argument("--scenarios", default="pair,sequence,large")
    ap.add_argument("--budget", type=float, default=120.0,
                    help="training seconds per pair of keyframes (a sequence of K keyframes "
                         "gets K-1 times this)")
    ap.add_argument("--steps", type=int,
                    help="optimiser steps per pair instead of --budget: comparisons on a "
                         "shared machine, whose speed varies, then see the same training")
    ap.add_argument("--fraction", type=float, default=0.1)
    ap.add_argument("--correspondences", choices=["truth", "estimated", "both", "none"],
                    default="truth",
                    help="train on --fraction of the true matches, on estimated ones, both, or "
                         "without matches (then the source is carried by V alone, which the "
                         "service would refuse to serve)")
    ap.add_argument("--resolution", type=int, default=128)
    ap.add_argument("--components", choices=MESH_COMPONENTS, default="supported",
                    help="the pieces of φ's zero set the implicit mesh keeps, as served "
                         "(default) or all of them")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--pictures", type=Path, help="write a PNG per scenario into this folder")
    ap.add_argument("--json", type=Path, help="also write the raw results here")
    ap.add_argument("--weight", action="append", metavar="NAME=VALUE",
                    help="re-weigh a regulariser of V, as `fourdeform train --weight`")
    ap.add_argument("--flow-level-ramp", action="store_true",
                    help="train with TrainConfig.flow_level_ramp (docs/method.md, *Losses*)")
    ap.add_argument("--distance-flow", type=float, metavar="WEIGHT",
                    help="weight of the distance term between the keyframes, a setting "
                         "off by default (100: as the keyframes' own; docs/method.md, *Losses*)")
    ap.add_argument("--config", action="append", metavar="FIELD=VALUE",
                    help="set any TrainConfig field for an experiment, e.g. weights.matching=1000"
                         " or network.velocity_hidden=128 (docs/benchmarks.md, *What keeps the "
                         "flow off its targets*)")
    args = ap.parse_args(argv)
    weights = parse_weights(args.weight)
    # The two named settings are shorthands for their fields.
    fields = (args.config or []) + (["flow_level_ramp=true"] if args.flow_level_ramp else []) \
        + ([f"weights.distance_flow={args.distance_flow}"] if args.distance_flow is not None
           else [])
    with_fields(TrainConfig(), fields)  # a wrong name fails before any training
    if not args.data.exists():
        raise SystemExit(f"data directory {args.data} not found (see ../shared/data/README.md)")
    results = []
    modes = {"both": ["truth", "estimated"]}.get(args.correspondences, [args.correspondences])
    for name in args.scenarios.split(","):
        for matches in modes:
            r = run(load(args.data, name), args.budget, args.fraction, args.resolution,
                    args.seed, matches, args.pictures, weights, args.steps, fields,
                    args.components)
            results.append(r)
            print(table([r]), flush=True)
    print("\n" + table(results))
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
