"""Reading keyframes from files and writing frames to bytes.

Readers accept what trimesh reads (PLY, OBJ, OFF, STL, GLB/GLTF) plus bare point clouds as
``.xyz`` text or ``.npy`` arrays. trimesh is permissive (NaNs pass, an empty file becomes an
empty Scene, garbage raises assorted exceptions), so every reader ends in
``Keyframe.validated`` and every failure becomes an ``InvalidInput`` naming the file.
"""

from __future__ import annotations

import io
import json
import struct
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import trimesh

from .keyframes import InvalidInput, Keyframe

MESH_FORMATS = ("ply", "obj", "off", "stl", "glb", "gltf")
CLOUD_FORMATS = ("xyz", "npy")
READ_FORMATS = MESH_FORMATS + CLOUD_FORMATS
WRITE_FORMATS = ("glb", "ply", "obj", "npy", "json")
MEDIA_TYPES = {
    "glb": "model/gltf-binary",
    "ply": "application/x-ply",
    "obj": "model/obj",
    "npy": "application/x-npy",
    "json": "application/json",
}


def format_of(name: str) -> str:
    ext = Path(name).suffix.lower().lstrip(".")
    if ext not in READ_FORMATS:
        raise InvalidInput(f"{name}: unsupported format {ext or '(none)'!r}; "
                           f"use one of {', '.join(READ_FORMATS)}")
    return ext


def read_keyframe(data: bytes, name: str) -> Keyframe:
    """Parse one keyframe from the bytes of a file called ``name``."""
    fmt = format_of(name)
    if not data:
        raise InvalidInput(f"{name}: file is empty")
    try:
        kf = _read(data, fmt)
    except InvalidInput as exc:
        raise InvalidInput(f"{name}: {exc}") from None
    except Exception as exc:  # trimesh and numpy raise many kinds on malformed input
        raise InvalidInput(f"{name}: cannot parse as {fmt}: {_short(exc)}") from None
    return kf.validated(name)


def read_keyframe_file(path: str | Path) -> Keyframe:
    p = Path(path)
    return read_keyframe(p.read_bytes(), p.name)


def _read(data: bytes, fmt: str) -> Keyframe:
    if fmt == "npy":
        arr = np.load(io.BytesIO(data), allow_pickle=False)
        arr = np.asarray(arr)
        if arr.ndim != 2 or arr.shape[1] not in (3, 6):
            raise InvalidInput(f"a .npy point cloud must be (n, 3) or (n, 6), got {arr.shape}")
        return Keyframe(arr[:, :3], None, arr[:, 3:6] if arr.shape[1] == 6 else None)
    if fmt == "xyz":
        arr = np.loadtxt(io.StringIO(data.decode("utf-8")), ndmin=2)
        if arr.shape[1] not in (3, 6):
            raise InvalidInput(f"an .xyz point cloud needs 3 or 6 columns, got {arr.shape[1]}")
        return Keyframe(arr[:, :3], None, arr[:, 3:6] if arr.shape[1] == 6 else None)
    if fmt == "ply":
        _check_ply_header(data)
    loaded = trimesh.load(io.BytesIO(data), file_type=fmt, process=False)
    if isinstance(loaded, trimesh.Scene):
        geoms = [g for g in loaded.dump() if hasattr(g, "vertices")] if loaded.geometry else []
        if not geoms:
            raise InvalidInput("file holds no geometry")
        loaded = trimesh.util.concatenate(geoms) if len(geoms) > 1 else geoms[0]
    if isinstance(loaded, trimesh.Trimesh):
        faces = np.asarray(loaded.faces) if len(loaded.faces) else None
        return Keyframe(np.asarray(loaded.vertices), faces)
    if isinstance(loaded, trimesh.PointCloud):
        return Keyframe(np.asarray(loaded.vertices))
    raise InvalidInput(f"unsupported geometry {type(loaded).__name__}")


PLY_FORMATS = (b"ascii", b"binary_little_endian", b"binary_big_endian")


def _check_ply_header(data: bytes) -> None:
    """trimesh reads an unknown PLY format as binary; refuse what the PLY spec does not know."""
    head = data[:4096]
    if not head.startswith(b"ply") or b"end_header" not in head:
        raise InvalidInput("not a PLY file: missing 'ply' magic or 'end_header'")
    for line in head.split(b"end_header")[0].splitlines():
        parts = line.split()
        if parts[:1] == [b"format"] and (len(parts) < 2 or parts[1] not in PLY_FORMATS):
            raise InvalidInput(f"unknown PLY format {line.decode(errors='replace').strip()!r}")


def _short(exc: Exception) -> str:
    text = str(exc).strip().splitlines()
    return (text[0] if text else type(exc).__name__)[:200]


def write_frame(vertices: np.ndarray, faces: np.ndarray | None, fmt: str,
                extra: dict | None = None) -> bytes:
    """Serialise a mesh (faces given) or a point set to ``fmt``."""
    if fmt not in WRITE_FORMATS:
        raise ValueError(f"format must be one of {', '.join(WRITE_FORMATS)}")
    v = np.asarray(vertices, dtype=np.float32)
    f = None if faces is None else np.asarray(faces, dtype=np.int64)
    if fmt == "npy":
        buf = io.BytesIO()
        np.save(buf, v)
        return buf.getvalue()
    if fmt == "json":
        body = {"vertices": v.round(6).tolist(), "faces": None if f is None else f.tolist()}
        body.update(extra or {})
        return json.dumps(body, separators=(",", ":")).encode()
    if len(v) == 0:
        return _empty(fmt)
    if f is not None and len(f):
        geom = trimesh.Trimesh(v, f, process=False)
    else:
        geom = trimesh.PointCloud(v)
        if fmt == "obj":
            return "".join(f"v {a:.6f} {b:.6f} {c:.6f}\n" for a, b, c in v).encode()
    out = geom.export(file_type=fmt)
    return out.encode() if isinstance(out, str) else out


def stream_frames(frames: Iterator[np.ndarray], count: int, n_points: int,
                  faces: np.ndarray | None, fmt: str, times: list[float]) -> Iterator[bytes]:
    """Several frames of one point set as one ``npy`` array of shape (count·N, 3) or one
    ``json`` document, written frame by frame: only one frame is ever held."""
    if fmt == "npy":
        header = io.BytesIO()
        np.lib.format.write_array_header_1_0(header, {
            "descr": np.lib.format.dtype_to_descr(np.dtype(np.float32)),
            "fortran_order": False, "shape": (count * n_points, 3)})
        yield header.getvalue()
        for v in frames:
            yield np.ascontiguousarray(v, np.float32).tobytes()
        return
    if fmt != "json":
        raise ValueError("several frames are written as npy or json")
    f = None if faces is None else np.asarray(faces, np.int64).tolist()
    yield (json.dumps({"t": times, "faces": f}, separators=(",", ":"))[:-1]
           + ',"vertices":[').encode()
    for i, v in enumerate(frames):
        rows = np.asarray(v, np.float32).round(6).tolist()
        yield (("," if i else "") + json.dumps(rows, separators=(",", ":"))).encode()
    yield b"]}"


def _empty(fmt: str) -> bytes:
    """A valid file holding no geometry (a level set can be empty; exporters refuse that)."""
    if fmt == "ply":
        return (b"ply\nformat binary_little_endian 1.0\nelement vertex 0\nproperty float x\n"
                b"property float y\nproperty float z\nelement face 0\n"
                b"property list uchar int vertex_indices\nend_header\n")
    if fmt == "obj":
        return b""
    body = json.dumps({"asset": {"version": "2.0"}, "scenes": [{}], "scene": 0}).encode()
    body += b" " * (-len(body) % 4)  # GLB chunks are 4-byte aligned, JSON padded with spaces
    chunk = struct.pack("<II", len(body), 0x4E4F534A) + body
    return struct.pack("<4sII", b"glTF", 2, 12 + len(chunk)) + chunk
