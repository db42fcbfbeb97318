"""End to end on bare point clouds: what a user who uploads two clouds and nothing else gets.

    python -m bench.clouds [--data ../shared/data/human-13k] [--keys 0,1] [--budget 120]
                           [--resolution 128] [--seed 0] [--correspondences estimated|none]
                           [--inputs pc|scan|mesh-pc|mesh-scan] [--weight NAME=VALUE]...

Two keyframes of ``a_motion`` given as their shipped bare clouds (``key_0k_pc.ply``:
independent surface samples, no faces, no matches), trained with the default configuration
and matches estimated as the service estimates them. Scored at the captured in-betweens:
the implicit mesh (``kind=mesh``) against the true mesh (CD ×10⁴, HD ×10²), beside linear
interpolation of the true meshes, which the user does not have (the bar issue 13 sets);
cloud 0 carried to each in-between (``kind=points``) against its points' true positions
there (each point's triangle and barycentric weights, ``key_0k_pc_gt.npz``, on the true mesh
at t), beside linear interpolation of the same points' true positions at the two keys; the
advected mesh (``kind=advected``, the default where the pair has matches: the nearest key's
surface from φ carried by V) as the implicit one; SAσ over the keys and the in-betweens; and
cloud 0 carried to the second key against its true positions there, with landing (what the
service serves) and by the flow alone (the same figure where the matches were estimated: those
against a cloud are not landed on), and the share of cloud 0's neighbouring points the flow
alone tears apart on the way (``metrics.torn_share``). Units are metres; the seconds include
the estimation.
``--inputs scan`` gives the keys as their single-view depth scans instead (``f_scans``, about
22% of the body seen, depth noise), scored the same way: the carried points against their
true positions are the figures that mean the same there; the meshes' distances to the whole
true body count the 78% no scan saw, so two scans also get a seen-part CD (``seen_chamfer``:
only the true triangles either scan saw, and only the parts of a mesh nearest them), for the
outputs and for linear interpolation alike. ``--inputs mesh-pc`` and ``mesh-scan`` give the
first key as its true mesh (a template fit) and the second as its cloud or scan: "cloud 0" is
then the template's vertices, and the advected mesh the template carried.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from core.advect import UnmatchedPairs
from core.cli import parse_weights
from core.config import TrainConfig
from core.frames import frame_at
from core.keyframes import Keyframe, PairCorrespondence, Sequence
from core.metrics import (mesh_chamfer_hausdorff, rmse, surface_area, surface_area_std,
                          surface_samples, torn_share)
from core.train import train

from .quality import flow_only, points_on_mesh


def run(data: Path, keys: tuple[int, int], budget: float, resolution: int, seed: int,
        matches: str = "estimated", inputs: str = "pc",
        weights: dict[str, float] | None = None) -> dict:
    a = data / "a_motion"
    faces = np.load(data / "faces.npy")
    verts = np.load(a / "verts_mocap.npy")
    times = np.load(a / "times_s.npy")
    key_frames = np.nonzero(np.load(a / "is_key.npy"))[0][list(keys)]
    template, _, target = inputs.rpartition("-")
    folder, suffix = (a, "pc") if target == "pc" else (data / "f_scans", "scan")
    clouds = [np.asarray(trimesh.load(folder / f"key_{k:02d}_{suffix}.ply",
                                      process=False).vertices) for k in keys]
    kfs = [Keyframe(c) for c in clouds]
    if template:  # key 0 as its true mesh: its vertices are the points carried
        clouds[0] = verts[key_frames[0]]
        kfs[0] = Keyframe(clouds[0], faces)
        gt0 = _vertices_on_faces(faces, len(clouds[0]))
    else:
        gt0 = dict(np.load(folder / f"key_{keys[0]:02d}_{suffix}_gt.npz"))
    # The true triangles the depth scan of either key saw (None unless both keys are scans).
    seen = None if target != "scan" or template else np.unique(np.concatenate([
        np.load(folder / f"key_{k:02d}_scan_gt.npz")["face_id"] for k in keys]))
    corr = [None] if matches == "estimated" else [PairCorrespondence.none()]
    cfg = TrainConfig(budget_s=budget, steps=100_000, seed=seed).with_regularisers(
        **(weights or {}))
    t0 = time.perf_counter()
    result = train(Sequence(kfs, times[key_frames], corr), cfg)
    seconds = time.perf_counter() - t0
    model = result.model
    f0, f1 = key_frames
    start, end = (points_on_mesh(verts[f], faces, gt0) for f in (f0, f1))
    rows = {k: [] for k in ("cd", "hd", "lin_cd", "lin_hd", "adv_cd", "adv_hd", "p", "lin_p",
                            "seen_cd", "lin_seen_cd", "adv_seen_cd")}
    areas = {k: [] for k in ("", "adv_", "lin_", "true_")}
    carried_ok = not model.unmatched_pairs
    for f in range(f0, f1 + 1):
        t, w = float(times[f]), (times[f] - times[f0]) / (times[f1] - times[f0])
        imp = frame_at(model, t, "mesh", resolution=resolution)
        shapes = {"": (imp.vertices, imp.faces),
                  "lin_": ((1 - w) * verts[f0] + w * verts[f1], faces)}
        if carried_ok:
            adv = frame_at(model, t, "advected", resolution=resolution)
            shapes["adv_"] = (adv.vertices, adv.faces)
        for name, (v, fc) in shapes.items():
            areas[name].append(surface_area(v, fc))
        areas["true_"].append(surface_area(verts[f], faces))
        if f in (f0, f1):  # the keys count for SAσ only
            continue
        for name, (v, fc) in shapes.items():
            cd, hd = mesh_chamfer_hausdorff(v, fc, verts[f], faces)
            rows[name + "cd"].append(cd)
            rows[name + "hd"].append(hd)
            if seen is not None:
                rows[name + "seen_cd"].append(seen_chamfer(v, fc, verts[f], faces, seen))
        truth = points_on_mesh(verts[f], faces, gt0)
        rows["lin_p"].append(rmse((1 - w) * start + w * end, truth))
        if carried_ok:
            rows["p"].append(rmse(frame_at(model, t, "points", source_keyframe=0).vertices,
                                  truth))
    try:
        at_end = rmse(frame_at(model, float(times[f1]), "points", source_keyframe=0).vertices,
                      end)
        by_flow = flow_only(model, lambda: frame_at(
            model, float(times[f1]), "points", source_keyframe=0)).vertices
        at_end_flow = rmse(by_flow, end)
        torn = torn_share(clouds[0], by_flow)
    except UnmatchedPairs:
        at_end = at_end_flow = torn = None
    m = result.matches[0]
    return {"keys": keys, "inputs": inputs, "points": len(clouds[0]), "seconds": seconds,
            "steps": result.steps, "origin": m.origin, "count": m.count, "reason": m.reason,
            "at_end_cm": None if at_end is None else 100 * at_end,
            "at_end_flow_cm": None if at_end_flow is None else 100 * at_end_flow,
            "torn": torn,
            **{k: float(np.mean(v)) if v else None for k, v in rows.items()},
            **{f"{k}sa": surface_area_std(v) if v else None for k, v in areas.items()}}


def seen_chamfer(v: np.ndarray, f: np.ndarray, true_v: np.ndarray, true_f: np.ndarray,
                 seen: np.ndarray, n: int = 20000, seed: int = 0) -> float:
    """Chamfer distance restricted to what was seen: the true surface of the ``seen`` triangles
    to the mesh (v, f), plus the mesh's points whose nearest true point lies on a seen triangle
    to the true surface. Where nothing was seen neither a mesh's guess nor its gap counts."""
    truth = trimesh.Trimesh(true_v, true_f, process=False)
    true_pts, true_face = trimesh.sample.sample_surface(truth, 2 * n, seed=seed + 1)
    on_seen = np.isin(true_face, seen)
    mesh_pts = surface_samples(v, f, n, seed)
    to_mesh = cKDTree(mesh_pts).query(true_pts[on_seen])[0]
    d, nearest = cKDTree(true_pts).query(mesh_pts)
    near_seen = on_seen[nearest]
    return float((to_mesh ** 2).mean() + (d[near_seen] ** 2).mean() if near_seen.any()
                 else np.inf)


def _vertices_on_faces(faces: np.ndarray, n: int) -> dict:
    """Each vertex as a point on the mesh (a triangle it is a corner of, weight 1 there), in
    the form of the clouds' ground truth."""
    face_id, corner = np.zeros(n, np.int64), np.zeros(n, np.int64)
    for c in range(3):
        face_id[faces[:, c]], corner[faces[:, c]] = np.arange(len(faces)), c
    return {"face_id": face_id, "bary": np.eye(3)[corner]}


def table(results: list[dict]) -> str:
    fmt = lambda x, s=1.0, d=2: "—" if x is None else f"{s * x:.{d}f}"  # noqa: E731
    ratio = lambda a, b: "—" if a is None or b is None else f"{a / b:.2f}×"  # noqa: E731
    out = ["| keys | inputs | points | matches | train (s) | implicit CD ×10⁴ | advected CD ×10⁴ "
           "| linear CD ×10⁴ | implicit / advected × linear | implicit HD ×10² "
           "| advected HD ×10² | linear HD ×10² | SAσ ×10 implicit / advected / linear / true "
           "| cloud 0 carried P-RMSE (cm) | linear (cm) | × linear | at the second key (cm) "
           "| flow only, no landing (cm) | torn by the flow "
           "| seen-part CD ×10⁴ implicit / advected / linear (scans) |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        matches = f"{r['origin']} {r['count']:,}" + (f" ({r['reason']})" if r["reason"] else "")
        sa = " / ".join(fmt(r[k + "sa"], 10, 3) for k in ("", "adv_", "lin_", "true_"))
        out.append(
            f"| {r['keys'][0]}→{r['keys'][1]} | {r['inputs']} | {r['points']:,} | {matches} "
            f"| {r['seconds']:.0f} "
            f"| {fmt(r['cd'], 1e4)} | {fmt(r['adv_cd'], 1e4)} | {fmt(r['lin_cd'], 1e4)} "
            f"| {ratio(r['cd'], r['lin_cd'])} / {ratio(r['adv_cd'], r['lin_cd'])} "
            f"| {fmt(r['hd'], 1e2)} | {fmt(r['adv_hd'], 1e2)} | {fmt(r['lin_hd'], 1e2)} | {sa} "
            f"| {fmt(r['p'], 100)} | {fmt(r['lin_p'], 100)} | {ratio(r['p'], r['lin_p'])} "
            f"| {fmt(r['at_end_cm'])} | {fmt(r['at_end_flow_cm'])} "
            f"| {fmt(r['torn'], 100, 1)}{'' if r['torn'] is None else '%'} "
            f"| {' / '.join(fmt(r[k], 1e4) for k in ('seen_cd', 'adv_seen_cd', 'lin_seen_cd'))} |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=Path("../shared/data/human-13k"))
    ap.add_argument("--keys", default="0,1", help="two keyframes of a_motion, e.g. 0,4")
    ap.add_argument("--budget", type=float, default=TrainConfig().budget_s)
    ap.add_argument("--resolution", type=int, default=128)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--correspondences", choices=["estimated", "none"], default="estimated")
    ap.add_argument("--inputs", choices=["pc", "scan", "mesh-pc", "mesh-scan"], default="pc",
                    help="the keys' shipped bare clouds, or their single-view depth scans; "
                         "mesh-X: the first key as its true mesh (a template) against X")
    ap.add_argument("--weight", action="append", metavar="NAME=VALUE",
                    help="re-weigh a regulariser of V, as `fourdeform train --weight`")
    args = ap.parse_args(argv)
    if not (args.data / "a_motion").exists():
        raise SystemExit(f"data directory {args.data} not found (see ../shared/data/README.md)")
    keys = tuple(int(k) for k in args.keys.split(","))
    print(table([run(args.data, keys, args.budget, args.resolution, args.seed,
                     args.correspondences, args.inputs, parse_weights(args.weight))]))


if __name__ == "__main__":
    main()
