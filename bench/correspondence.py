"""Correspondence benchmark: the estimated matches against the dense ground truth.

    python -m bench.correspondence --data ../shared/data/human-5k [--cases a01,a04,b,c,d,e]
                                   (also a12, a23, a34: the sequence's other pairs)
                                   [--inputs mesh,pc,scan,mesh-pc,mesh-scan,pc-scan]
                                   [--points 400]
                                   [--matcher spectral|canonical]
                                   [--seed 0] [--data-seed N]

For every pair and input kind it runs the spectral matcher behind
``core.correspondence.estimate_pair`` (with its reliability gate) and prints a
markdown table: mean geodesic error / √area and the share of points within 5% of the
target's diameter, both for the dense map (every source point) and for the matches the
estimator kept (and their mean geodesic error in cm), plus the number kept (or "refused" when
too few pass its checks to be trusted; a whole shape against a part of one that the spectral
matcher refuses gets the anchors of ``core.correspondence.partial`` as its kept matches, the
dense column staying the spectral map's), the map's agreement with the learned embedding's own
map (pairs that are not two meshes; below ``SpectralOptions.min_agreement`` the pair is
refused), the map's area distortion (``functional_map.area_distortion``: 0 for a map that
keeps area), its tear share (``SpectralMatch.tear``: neighbouring points sent more than a
tenth of the diameter apart) and the seconds taken. Geodesics are heat-method distances
(potpourri3d) on the ground-truth target mesh; a point-cloud or scan point stands for the
mesh vertex its ground-truth triangle weights most. Mixed kinds ``X-Y`` match the source
keyframe as X against the target as Y: ``mesh-pc`` and ``mesh-scan`` a template fit against a
capture (what a pipeline that registered only some frames uploads), ``pc-scan`` a whole
cloud against a single depth view.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import potpourri3d as pp3d
import trimesh

from core.correspondence import estimate_pair
from core.correspondence.canonical import canonical_match
from core.keyframes import Keyframe

PAIRS = {  # name: (folder, source file, target file)
    "a01": ("a_motion", "key_00", "key_01"),
    "a04": ("a_motion", "key_00", "key_04"),
    # The other consecutive pairs of the sequence (not in the default --cases).
    "a12": ("a_motion", "key_01", "key_02"),
    "a23": ("a_motion", "key_02", "key_03"),
    "a34": ("a_motion", "key_03", "key_04"),
    "b": ("b_large_deform", "src", "tgt"),
    "c": ("c_non_isometric", "src", "tgt"),
    "d": ("d_partial", "src_full", "tgt_partial"),
    "e": ("e_topology", "src", "tgt"),
}


@dataclass
class Case:
    """A source and a target keyframe, and where each of their points truly lies.

    ``src_truth[i]`` is the vertex of the ground-truth target mesh that source point i
    corresponds to; ``tgt_vertex[j]`` is the vertex of that mesh that target point j is.
    """

    source: Keyframe
    target: Keyframe
    src_truth: np.ndarray
    tgt_vertex: np.ndarray
    gt_vertices: np.ndarray
    gt_faces: np.ndarray


def _mesh(path: Path) -> trimesh.Trimesh:
    return trimesh.load(path, process=False)


def _nearest_corner(faces: np.ndarray, face_id: np.ndarray, bary: np.ndarray) -> np.ndarray:
    return faces[face_id, np.argmax(bary, axis=1)]


def _sample(mesh: trimesh.Trimesh, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    pts, fid = trimesh.sample.sample_surface(mesh, n, seed=seed)
    bary = trimesh.triangles.points_to_barycentric(mesh.triangles[fid], pts)
    return np.asarray(pts), _nearest_corner(np.asarray(mesh.faces), fid, bary)


SCANS = {"a01": ("key_00", "key_01"), "a04": ("key_00", "key_04"), "a12": ("key_01", "key_02"),
         "a23": ("key_02", "key_03"), "a34": ("key_03", "key_04"), "e": ("e_src", "e_tgt")}
KINDS = ("mesh", "pc", "scan", "mesh-pc", "mesh-scan", "pc-scan")  # X-Y: X against Y


def load_case(data: Path, pair: str, kind: str, seed: int = 0) -> Case | None:
    """The pair as ``kind`` inputs, or None where the data has no such input for it."""
    if kind not in KINDS:
        raise ValueError(kind)
    folder, s_name, t_name = PAIRS[pair]
    base = data / folder
    src, tgt = _mesh(base / f"{s_name}.ply"), _mesh(base / f"{t_name}.ply")
    if pair == "d":  # evaluate on the full target; partial vertex k is full vertex idx[k]
        full = _mesh(base / "tgt_full.ply")
        idx = np.load(base / "tgt_partial_to_full.npy")
        gv, gf = np.asarray(full.vertices), np.asarray(full.faces)
        truth = np.full(len(src.vertices), -1)
        truth[idx] = idx                      # source vertices outside the cut have no truth
        tgt_vertex = idx
    else:
        gv, gf = np.asarray(tgt.vertices), np.asarray(tgt.faces)
        truth = np.arange(len(src.vertices))
        tgt_vertex = np.arange(len(tgt.vertices))
    src_kind, _, tgt_kind = kind.rpartition("-")
    sides = []
    for side, name, mesh in ((0, s_name, src), (1, t_name, tgt)):
        side_kind = (src_kind or tgt_kind) if side == 0 else tgt_kind
        loaded = _side(data, pair, side_kind, side, name, mesh, seed)
        if loaded is None:
            return None
        sides.append(loaded)
    (source, s_vid), (target, t_vid) = sides
    return Case(source, target, truth[s_vid], tgt_vertex[t_vid], gv, gf)


def _side(data: Path, pair: str, kind: str, side: int, name: str, mesh: trimesh.Trimesh,
          seed: int) -> tuple[Keyframe, np.ndarray] | None:
    """One keyframe as a ``kind`` input, and the mesh vertex each of its points stands for."""
    if kind == "mesh":
        return Keyframe(np.asarray(mesh.vertices), np.asarray(mesh.faces)), \
            np.arange(len(mesh.vertices))
    if kind == "pc":
        if PAIRS[pair][0] == "a_motion":  # the shipped independent samples
            base = data / "a_motion"
            g = np.load(base / f"{name}_pc_gt.npz")
            pts = np.asarray(trimesh.load(base / f"{name}_pc.ply").vertices)
            return Keyframe(pts), _nearest_corner(np.asarray(mesh.faces), g["face_id"], g["bary"])
        pts, vid = _sample(mesh, 10_000, seed + side)
        return Keyframe(pts), vid
    if pair not in SCANS:  # kind == "scan"
        return None
    scan = data / "f_scans" / SCANS[pair][side]
    return Keyframe(np.asarray(trimesh.load(f"{scan}_scan.ply").vertices)), \
        np.load(f"{scan}_scan_gt.npz")["vertex_id"]


def geodesic_errors(case: Case, src_idx: np.ndarray, tgt_idx: np.ndarray,
                    solver: pp3d.MeshHeatMethodDistanceSolver) -> np.ndarray:
    """Geodesic distance on the ground-truth mesh from the true to the matched location."""
    out = np.empty(len(src_idx))
    for n, (i, j) in enumerate(zip(src_idx, tgt_idx)):
        out[n] = solver.compute_distance(int(case.src_truth[i]))[case.tgt_vertex[j]]
    return out


def run_case(case: Case, n_points: int, seed: int, matcher: str = "spectral") -> dict:
    t0 = time.perf_counter()
    if matcher == "canonical":  # experimental, never refuses: scored as it comes
        dense = canonical_match(case.source, case.target, seed=seed)
        corr = dense.correspondence
    else:
        # The service's own path (``estimate_pair``), which also hands back the spectral map,
        # so that the dense map is scored even where the estimate is refused.
        estimate = estimate_pair(case.source, case.target, seed=seed)
        dense, corr = estimate.spectral, estimate.correspondence
    seconds = time.perf_counter() - t0
    mesh = trimesh.Trimesh(case.gt_vertices, case.gt_faces, process=False)
    solver = pp3d.MeshHeatMethodDistanceSolver(case.gt_vertices, case.gt_faces)
    sqrt_area = float(np.sqrt(mesh.area))
    diameter = float(np.linalg.norm(mesh.bounds[1] - mesh.bounds[0]))
    rng = np.random.default_rng(seed)

    def score(src_idx: np.ndarray, tgt_idx: np.ndarray) -> tuple[float, float, float]:
        valid = case.src_truth[src_idx] >= 0
        src_idx, tgt_idx = src_idx[valid], tgt_idx[valid]
        pick = rng.choice(len(src_idx), min(n_points, len(src_idx)), replace=False)
        err = geodesic_errors(case, src_idx[pick], tgt_idx[pick], solver)
        err = np.where(np.isfinite(err), err, diameter)  # another component: a miss
        return (float(err.mean() / sqrt_area), float(np.mean(err < 0.05 * diameter)),
                100 * float(err.mean()))

    d_err, d_ok, _ = score(dense.source_rows, dense.dense)
    if corr is None:
        k_err, k_ok, k_cm, kept = float("nan"), float("nan"), float("nan"), "refused"
    else:
        (k_err, k_ok, k_cm), kept = score(corr.source, corr.target), str(len(corr))
    agreement = getattr(dense, "agreement", None)
    distortion = getattr(dense, "area_distortion", None)
    tear = getattr(dense, "tear", None)  # the canonical matcher measures none
    return {"dense_err": d_err, "dense_ok": d_ok, "kept_err": k_err, "kept_ok": k_ok,
            "kept_cm": k_cm, "kept": kept, "n": len(case.source.vertices), "seconds": seconds,
            "agreement": "—" if agreement is None else f"{agreement:.2f}",
            "distortion": "—" if distortion is None else f"{distortion:.3f}",
            "tear": "—" if tear is None else f"{tear:.4f}"}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, default=Path("../shared/data/human-5k"))
    ap.add_argument("--cases", default="a01,a04,b,c,d,e",
                    help=f"pairs to run, from {', '.join(PAIRS)}")
    ap.add_argument("--inputs", default="mesh,pc,scan",
                    help=f"input kinds, from {', '.join(KINDS)}")
    ap.add_argument("--points", type=int, default=400, help="points scored per case")
    ap.add_argument("--seed", type=int, default=0, help="the matcher's seed (and, unless "
                    "--data-seed is given, the draw of b, c and e's 10k-point clouds)")
    ap.add_argument("--data-seed", type=int, default=None,
                    help="draw b, c and e's clouds with this seed instead, so that the "
                         "matcher's seed can change alone (a's clouds are the shipped ones)")
    ap.add_argument("--matcher", choices=("spectral", "canonical"), default="spectral",
                    help="canonical: the experimental learned embedding (core.correspondence."
                         "canonical), which has no refusal gate")
    args = ap.parse_args(argv)
    print(f"data: {args.data}, matcher: {args.matcher}\n")
    print("| pair | input | points | dense geo err/√A | dense ≤5% | kept | kept geo err/√A "
          "| kept ≤5% | kept mean err (cm) | agreement | area distortion | tear | seconds |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for kind in args.inputs.split(","):
        for pair in args.cases.split(","):
            data_seed = args.seed if args.data_seed is None else args.data_seed
            case = load_case(args.data, pair, kind, data_seed)
            if case is None:
                continue
            r = run_case(case, args.points, args.seed, args.matcher)
            print(f"| {pair} | {kind} | {r['n']} | {r['dense_err']:.4f} "
                  f"| {100 * r['dense_ok']:.1f}% "
                  f"| {r['kept']} | {r['kept_err']:.4f} | {100 * r['kept_ok']:.1f}% "
                  f"| {r['kept_cm']:.2f} | {r['agreement']} | {r['distortion']} | {r['tear']} "
                  f"| {r['seconds']:.1f} |", flush=True)


if __name__ == "__main__":
    main()
