"""A trained model scored against ground-truth shapes at given times (``fourdeform score``).

The paper's metrics (``metrics``: CD, HD, SAσ, vertex RMSE) for what a caller is served at
each time, beside baselines scored the same way in the same run, so that a figure reads as a
ratio whatever the units or the machine:

- *nearest keyframe*: the keyframe nearest in time (the earlier of two as near), as stored;
  beyond the keyframes the end keyframe held still;
- *linear interpolation*, where the keyframes share a vertex order (``same_order``): each
  vertex on the straight line between its positions at the two keyframes around t, and
  beyond them carried on at the end pair's velocity (constant velocity, as
  ``bench.extrapolation``'s baseline), which needs every correspondence a model never gets.

Vertex RMSE needs truths in the keyframes' vertex order (``same_order``); it is scored for
the kinds that carry a keyframe's own vertices (``points``, and ``advected`` from a mesh
keyframe) and for linear interpolation. SAσ spans the scored times, over meshes only.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np

from .frames import frame_at
from .keyframes import InvalidInput, Keyframe
from .metrics import mesh_chamfer_hausdorff, rmse, surface_area, surface_area_std
from .model import ShapeModel

LINEAR = "linear interpolation"
NEAREST = "nearest keyframe"
TRUTH = "ground truth"


@dataclass
class MethodScore:
    """One method's figures at every scored time (a list left empty where it has none)."""

    method: str
    cd: list[float] = field(default_factory=list)
    hd: list[float] = field(default_factory=list)
    area: list[float] = field(default_factory=list)
    rmse: list[float] = field(default_factory=list)

    def summary(self) -> dict[str, float | None]:
        def mean(values: list[float]) -> float | None:
            return float(np.mean(values)) if values else None

        return {"cd": mean(self.cd), "hd": mean(self.hd), "rmse": mean(self.rmse),
                "area_std": surface_area_std(self.area) if len(self.area) > 1 else None}


@dataclass
class Score:
    times: list[float]
    kind: str                   # what "ours" was served as
    methods: list[MethodScore]  # ours first, then the baselines, then the truth's own areas

    def as_dict(self) -> dict:
        return {"times": self.times, "kind": self.kind,
                "methods": {m.method: {"per_time": {"cd": m.cd, "hd": m.hd, "area": m.area,
                                                    "rmse": m.rmse}, **m.summary()}
                            for m in self.methods}}

    def as_json(self) -> str:
        return json.dumps(self.as_dict(), indent=2)

    def as_table(self) -> str:
        """A markdown table: mean CD and HD over the times, SAσ, mean vertex RMSE, and CD as
        a ratio to the first baseline (linear interpolation where there is one)."""
        first = next(m for m in self.methods if m.method in (LINEAR, NEAREST))
        base = first.summary()["cd"]
        lines = [f"| method | CD | HD | SAσ | vertex RMSE | CD × {first.method} |",
                 "|---|---|---|---|---|---|"]
        for m in self.methods:
            s = m.summary()
            ratio = None if s["cd"] is None or not base else s["cd"] / base
            cells = [_fmt(s[k]) for k in ("cd", "hd", "area_std", "rmse")] + [
                "—" if ratio is None else f"{ratio:.2f}×" if ratio >= 0.01 else f"{ratio:.2g}×"]
            if set(cells) == {"—"}:
                continue  # the truth's row with one time: no spread of its area to show
            lines.append(f"| {m.method} | " + " | ".join(cells) + " |")
        return "\n".join(lines)


def score(model: ShapeModel, truths: list[Keyframe], times: list[float],
          kind: str | None = None, resolution: int = 128, same_order: bool = False,
          samples: int = 20000, seed: int = 0) -> Score:
    """Score ``model`` against ``truths[i]`` at ``times[i]`` (caller coordinates)."""
    if len(truths) != len(times):
        raise InvalidInput(f"one time per truth shape: {len(truths)} shape(s), "
                           f"{len(times)} time(s)")
    if not truths:
        raise InvalidInput("nothing to score: give at least one truth shape and its time")
    if not np.all(np.isfinite(times)):
        raise InvalidInput("times must be finite")
    if samples < 1:
        raise InvalidInput(f"samples must be at least 1, got {samples}")
    keys = model.keyframes
    if same_order:
        counts = {len(kf.vertices) for kf in keys} | {len(tr.vertices) for tr in truths}
        if len(counts) > 1:
            raise InvalidInput("same vertex order asked for, but the keyframes and truth "
                               f"shapes hold different numbers of points: {sorted(counts)}")
    ours: MethodScore | None = None
    served = ""
    nearest, linear = MethodScore(NEAREST), MethodScore(LINEAR) if same_order else None
    truth = MethodScore(TRUTH)
    for t, tr in zip(times, truths):
        frame = frame_at(model, float(t), kind, resolution=resolution)
        if ours is None:
            served, ours = frame.kind, MethodScore(f"ours ({frame.kind})")
        # The kinds that move a keyframe's own vertices (a cloud's advected surface is φ's).
        carried = frame.kind == "points" or (frame.kind == "advected"
                                             and keys[frame.source_keyframe].is_mesh)
        _add(ours, frame.vertices, frame.faces, tr, samples, seed,
             with_rmse=same_order and carried)
        near = keys[model.timeline.nearest_keyframe(float(t))]
        _add(nearest, near.vertices, near.faces, tr, samples, seed, with_rmse=same_order)
        if linear is not None:
            p, s = model.timeline.locate(float(t))
            a, b = keys[p], keys[p + 1]
            _add(linear, (1 - s) * a.vertices + s * b.vertices, a.faces, tr, samples, seed,
                 with_rmse=True)
        if tr.is_mesh:
            truth.area.append(surface_area(tr.vertices, tr.faces))
    methods = [ours, *([linear] if linear is not None else []), nearest, truth]
    return Score([float(t) for t in times], served, methods)


def _add(into: MethodScore, verts: np.ndarray, faces: np.ndarray | None, truth: Keyframe,
         samples: int, seed: int, with_rmse: bool) -> None:
    cd, hd = mesh_chamfer_hausdorff(verts, faces, truth.vertices, truth.faces, samples, seed)
    into.cd.append(cd)
    into.hd.append(hd)
    if faces is not None and len(faces):
        into.area.append(surface_area(verts, faces))
    if with_rmse:
        into.rmse.append(rmse(verts, truth.vertices))


def _fmt(value: float | None) -> str:
    return "—" if value is None else f"{value:.4g}"
