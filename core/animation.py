"""The motion over [t0, t1] as one glTF binary (glTF 2.0 animation: three.js, Blender).

- Carried kinds (``advected``, ``points``): one keyframe's mesh or points moved to every
  frame time, so the topology is constant and the motion is stored as morph targets: target
  i is frame i's displacement from frame 0, and the animation's weights step through them
  one-hot (linear between neighbours, which is linear interpolation between frames).
- Implicit meshes (``mesh``): topology may change, so each frame is its own mesh on its own
  node, and a step animation of the nodes' scale shows one at a time.

glTF 2.0 is written by hand (a JSON chunk and a binary chunk): the format is small, and the
writer then needs nothing beyond numpy.
"""

from __future__ import annotations

import json
import math
import struct
from dataclasses import dataclass

import numpy as np

from .frames import default_kind, frame_at
from .model import ShapeModel

FLOAT, UINT = 5126, 5125          # glTF component types
ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER = 34962, 34963
POINTS_MODE, TRIANGLES_MODE = 0, 4


class TooManyFrames(ValueError):
    """The animation asked for would be larger than allowed."""


def frame_times(t0: float, t1: float, fps: float, max_frames: int) -> np.ndarray:
    """The frame times from t0 to t1 inclusive at ``fps`` (t1 is always a frame)."""
    if not (math.isfinite(t0) and math.isfinite(t1) and t1 > t0):
        raise ValueError("t0 and t1 must be finite with t0 < t1")
    if not (math.isfinite(fps) and fps > 0):
        raise ValueError("fps must be a positive number")
    n = int(math.floor((t1 - t0) * fps + 1e-9)) + 1
    # Ends on t1 exactly: a span that is not a whole number of frames gets a short last one.
    count = n if abs(t0 + (n - 1) / fps - t1) < 1e-9 else n + 1
    if count > max_frames:
        raise TooManyFrames(f"{count} frames from t0={t0:g} to t1={t1:g} at {fps:g} fps "
                            f"exceed the limit of {max_frames}; lower fps or shorten the span")
    times = t0 + np.arange(n) / fps
    return times if count == n else np.append(times, t1)


@dataclass
class Animation:
    glb: bytes
    kind: str
    times: np.ndarray


def animate(model: ShapeModel, times: np.ndarray, kind: str | None = None,
            source_keyframe: int | None = None, resolution: int = 96,
            max_point_steps: int | None = None, components: str = "supported") -> Animation:
    """The frames at ``times`` as a GLB (``kind`` and ``components`` as for ``frame_at``;
    carried kinds move ``source_keyframe``, by default the keyframe nearest to the first
    time)."""
    kind = default_kind(model) if kind is None else kind
    if kind == "mesh":
        meshes = [frame_at(model, float(t), "mesh", resolution=resolution,
                           components=components, max_point_steps=max_point_steps)
                  for t in times]
        return Animation(sequence_glb([(f.vertices, f.faces) for f in meshes], times), kind,
                         times)
    k = model.timeline.nearest_keyframe(float(times[0])) if source_keyframe is None \
        else source_keyframe
    frames = [frame_at(model, float(t), kind, source_keyframe=k,
                       max_point_steps=max_point_steps) for t in times]
    return Animation(morph_glb([f.vertices for f in frames], frames[0].faces, times), kind,
                     times)


class _Builder:
    """Accumulates buffer views and accessors of one binary buffer."""

    def __init__(self) -> None:
        self.blob = bytearray()
        self.views: list[dict] = []
        self.accessors: list[dict] = []

    def add(self, array: np.ndarray, kind: str, target: int | None = None,
            bounds: bool = False) -> int:
        component = UINT if array.dtype.kind in "ui" else FLOAT
        data = np.ascontiguousarray(array, np.uint32 if component == UINT else np.float32)
        self.blob += b"\0" * (-len(self.blob) % 4)
        view = {"buffer": 0, "byteOffset": len(self.blob), "byteLength": data.nbytes}
        if target is not None:
            view["target"] = target
        self.blob += data.tobytes()
        self.views.append(view)
        acc = {"bufferView": len(self.views) - 1, "componentType": component,
               "count": int(len(data)), "type": kind}
        if bounds:  # required for positions and animation inputs
            flat = data.reshape(len(data), -1)
            acc["min"] = flat.min(0).tolist()
            acc["max"] = flat.max(0).tolist()
        self.accessors.append(acc)
        return len(self.accessors) - 1

    def glb(self, doc: dict) -> bytes:
        doc = {"asset": {"version": "2.0", "generator": "fourdeform"}, **doc,
               "buffers": [{"byteLength": len(self.blob)}], "bufferViews": self.views,
               "accessors": self.accessors}
        text = json.dumps(doc, separators=(",", ":")).encode()
        text += b" " * (-len(text) % 4)
        binary = bytes(self.blob) + b"\0" * (-len(self.blob) % 4)
        total = 12 + 8 + len(text) + 8 + len(binary)
        return (struct.pack("<4sII", b"glTF", 2, total)
                + struct.pack("<I4s", len(text), b"JSON") + text
                + struct.pack("<I4s", len(binary), b"BIN\0") + binary)


def _primitive(b: _Builder, vertices: np.ndarray, faces: np.ndarray | None) -> dict:
    prim = {"attributes": {"POSITION": b.add(vertices, "VEC3", ARRAY_BUFFER, bounds=True)},
            "mode": POINTS_MODE if faces is None else TRIANGLES_MODE}
    if faces is not None:
        prim["indices"] = b.add(np.asarray(faces).reshape(-1), "SCALAR", ELEMENT_ARRAY_BUFFER)
    return prim


def morph_glb(frames: list[np.ndarray], faces: np.ndarray | None,
              times: np.ndarray) -> bytes:
    """One mesh (or point set) whose morph targets are the frames' displacements."""
    b = _Builder()
    base = np.asarray(frames[0], np.float64)
    if len(base) == 0:  # e.g. a cloud keyframe where φ has no zero set: nothing to show
        return b.glb({"scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"name": "shape"}]})
    prim = _primitive(b, base, faces)
    prim["targets"] = [{"POSITION": b.add(np.asarray(v) - base, "VEC3", ARRAY_BUFFER,
                                          bounds=True)} for v in frames[1:]]
    n = len(frames) - 1
    weights = np.zeros((len(frames), max(n, 1)))
    for i in range(1, len(frames)):
        weights[i, i - 1] = 1.0
    doc = {"scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0, "name": "shape"}],
           "meshes": [{"primitives": [prim], "weights": [0.0] * n, "name": "shape"}]}
    if n:
        inp = b.add(np.asarray(times) - times[0], "SCALAR", bounds=True)
        out = b.add(weights[:, :n].reshape(-1), "SCALAR")
        doc["animations"] = [{"name": "motion",
                              "samplers": [{"input": inp, "output": out,
                                            "interpolation": "LINEAR"}],
                              "channels": [{"sampler": 0,
                                            "target": {"node": 0, "path": "weights"}}]}]
    return b.glb(doc)


def sequence_glb(meshes: list[tuple[np.ndarray, np.ndarray]], times: np.ndarray) -> bytes:
    """One node per frame, each shown (scale 1) only from its time to the next one's."""
    b = _Builder()
    doc_meshes, nodes = [], []
    for i, (v, f) in enumerate(meshes):
        node = {"name": f"frame_{i:04d}", "scale": [1.0, 1.0, 1.0] if i == 0 else [0.0] * 3}
        if len(v):  # an empty level set is a node with nothing to show (glTF has no empty mesh)
            node["mesh"] = len(doc_meshes)
            doc_meshes.append({"primitives": [_primitive(b, v, f)], "name": node["name"]})
        nodes.append(node)
    inp = b.add(np.asarray(times) - times[0], "SCALAR", bounds=True)
    samplers, channels = [], []
    for i in range(len(meshes)):
        scale = np.zeros((len(times), 3))
        scale[i] = 1.0
        samplers.append({"input": inp, "output": b.add(scale, "VEC3"), "interpolation": "STEP"})
        channels.append({"sampler": i, "target": {"node": i, "path": "scale"}})
    doc = {"scene": 0, "scenes": [{"nodes": list(range(len(nodes)))}], "nodes": nodes,
           "meshes": doc_meshes,
           "animations": [{"name": "motion", "samplers": samplers, "channels": channels}]}
    return b.glb(doc)
