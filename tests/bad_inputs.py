"""A corpus of malformed uploads, made by code: each entry is something a client could send.

``corpus()`` yields (label, files, manifest): files is a list of (filename, bytes). Every entry
must be refused with a 422 problem+json whose detail contains ``EXPECTED[label]`` (what the
client must learn from it: which file, and what is wrong), and must leave nothing stored.
"""

from __future__ import annotations

import io
import json
import struct
import zlib

import numpy as np
import trimesh

_SPHERE = trimesh.creation.icosphere(subdivisions=1, radius=0.3)


def _ply(vertices: np.ndarray, faces: np.ndarray | None = None) -> bytes:
    mesh = trimesh.Trimesh(vertices, faces, process=False) if faces is not None else \
        trimesh.PointCloud(vertices)
    return mesh.export(file_type="ply")


def _npy(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, a)
    return buf.getvalue()


def _glb(json_chunk: dict, bin_chunk: bytes = b"") -> bytes:
    j = json.dumps(json_chunk).encode()
    j += b" " * (-len(j) % 4)
    body = struct.pack("<II", len(j), 0x4E4F534A) + j
    if bin_chunk:
        bin_chunk += b"\x00" * (-len(bin_chunk) % 4)
        body += struct.pack("<II", len(bin_chunk), 0x004E4942) + bin_chunk
    return struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body


GOOD = _ply(_SPHERE.vertices, _SPHERE.faces)
GOOD2 = _ply(_SPHERE.vertices + [0.2, 0, 0], _SPHERE.faces)


def corpus():
    v, f = _SPHERE.vertices, _SPHERE.faces
    pair = lambda bad, name="bad.ply": [(name, bad), ("ok.ply", GOOD2)]  # noqa: E731

    # --- broken files
    yield "empty file", pair(b""), None
    yield "truncated binary ply", pair(GOOD[: len(GOOD) // 2]), None
    yield "ply header only", pair(GOOD.split(b"end_header")[0] + b"end_header\n"), None
    yield "ply wrong magic", pair(b"plx\n" + GOOD[4:]), None
    yield "ply unknown format", pair(GOOD.replace(b"binary_little_endian", b"binary_middle")), None
    yield "ply negative count", pair(b"ply\nformat ascii 1.0\nelement vertex -5\n"
                                     b"property float x\nend_header\n"), None
    yield "ply ascii short rows", pair(b"ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\n"
                                       b"property float y\nproperty float z\nend_header\n1 2\n3\n"), None
    yield "obj garbage", pair(b"v 1 2\nf 1 2 3 4 5\nxyz\n", "bad.obj"), None
    yield "obj faces out of range", pair(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 99\n",
                                         "bad.obj"), None
    yield "off wrong header", pair(b"OFFX\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n", "bad.off"), None
    yield "stl truncated", pair(_SPHERE.export(file_type="stl")[:300], "bad.stl"), None
    yield "binary garbage ply", pair(bytes(np.random.default_rng(0).integers(0, 256, 4096,
                                                                           dtype=np.uint8))), None
    yield "binary garbage glb", pair(b"glTF" + bytes(range(256)) * 8, "bad.glb"), None
    yield "glb claims a huge buffer", pair(_glb({
        "asset": {"version": "2.0"}, "buffers": [{"byteLength": 2**40}],
        "bufferViews": [{"buffer": 0, "byteLength": 2**40}],
        "accessors": [{"bufferView": 0, "componentType": 5126, "count": 2**36, "type": "VEC3"}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
        "nodes": [{"mesh": 0}], "scenes": [{"nodes": [0]}]}), "bomb.glb"), None
    yield "glb deflate bomb lookalike", pair(b"glTF" + zlib.compress(b"\x00" * 10_000_000),
                                             "bomb2.glb"), None
    yield "glb empty scene", pair(_glb({"asset": {"version": "2.0"}, "scenes": [{"nodes": []}]}),
                                  "empty.glb"), None
    yield "npy pickle", pair(b"\x93NUMPY\x01\x00v\x00{'descr': '|O', 'fortran_order': False, "
                             b"'shape': (3,), }" + b" " * 40 + b"\n" + b"\x80\x04N.", "p.npy"), None
    yield "npy wrong shape", pair(_npy(np.zeros((10, 2))), "p.npy"), None
    yield "npy 1-d", pair(_npy(np.zeros(30)), "p.npy"), None
    yield "npy strings", pair(_npy(np.array([["a", "b", "c"]] * 5)), "p.npy"), None
    yield "npy truncated", pair(_npy(np.zeros((100, 3)))[:60], "p.npy"), None
    yield "xyz text garbage", pair(b"hello world\n", "p.xyz"), None
    yield "xyz ragged", pair(b"0 0 0\n1 1\n2 2 2\n", "p.xyz"), None
    yield "xyz not utf8", pair(b"\xff\xfe\x00\x01", "p.xyz"), None

    # --- bad geometry
    nan = v.copy()
    nan[3] = np.nan
    yield "NaN vertex", pair(_ply(nan, f)), None
    inf = v.copy()
    inf[5, 1] = np.inf
    yield "inf vertex", pair(_ply(inf, f)), None
    yield "huge coordinates", pair(_ply(v * 1e30, f)), None
    yield "single point", pair(_npy(np.zeros((1, 3))), "p.npy"), None
    yield "three points", pair(_npy(np.eye(3)), "p.npy"), None
    yield "all points equal", pair(_npy(np.ones((50, 3))), "p.npy"), None
    flat = np.zeros((4, 3))
    flat[:, 0] = [0, 1, 2, 3]
    yield "zero-area faces only", pair(_ply(flat, np.array([[0, 1, 2], [1, 2, 3]]))), None
    yield "too many points", pair(_npy(np.zeros((2_000_001, 3), np.float32)), "big.npy"), None
    yield "npy NaN cloud", pair(_npy(np.full((20, 3), np.nan)), "p.npy"), None

    # --- bad requests
    yield "one keyframe", [("a.ply", GOOD)], None
    yield "no extension", [("keyframe", GOOD), ("b.ply", GOOD2)], None
    yield "unknown format", [("a.step", GOOD), ("b.ply", GOOD2)], None
    yield "path traversal name", [("../../etc/passwd", GOOD), ("b.ply", GOOD2)], None
    yield "dot name", [("..", GOOD), ("b.ply", GOOD2)], None
    good = [("a.ply", GOOD), ("b.ply", GOOD2)]
    yield "manifest not json", good, "{times: [0, 1]"
    yield "manifest a list", good, "[1, 2]"
    yield "manifest unknown key", good, json.dumps({"colour": "red"})
    yield "duplicate times", good, json.dumps({"times": [0.5, 0.5]})
    yield "decreasing times", good, json.dumps({"times": [1, 0]})
    yield "NaN time", good, '{"times": [0, NaN]}'
    yield "too many times", good, json.dumps({"times": [0, 1, 2]})
    yield "times as text", good, json.dumps({"times": ["a", "b"]})
    yield "correspondences wrong count", good, json.dumps({"correspondences": [None, None]})
    yield "correspondences out of range", good, json.dumps({"correspondences": [[[0, 10**6]]]})
    yield "correspondences negative", good, json.dumps({"correspondences": [[[-1, 0]]]})
    yield "correspondences wrong width", good, json.dumps({"correspondences": [[[0, 1, 2]]]})
    yield "correspondences empty", good, json.dumps({"correspondences": [[]]})
    yield "correspondences beyond int64", good, json.dumps({"correspondences": [[[2**70, 0]]]})
    yield "correspondences ragged", good, json.dumps({"correspondences": [[[1, 2], [3]]]})
    yield "same order with different counts", [("a.ply", GOOD), ("b.npy", _npy(v[:20]))], \
        json.dumps({"correspondences": "same_order"})
    yield "fraction zero", good, json.dumps({"correspondence_fraction": 0})
    yield "fraction above one", good, json.dumps({"correspondence_fraction": 1.5})
    yield "negative budget", good, json.dumps({"options": {"budget_s": -1}})
    yield "budget too long", good, json.dumps({"options": {"budget_s": 1e9}})
    yield "unknown preset", good, json.dumps({"options": {"preset": "ultra"}})
    yield "steps too few", good, json.dumps({"options": {"steps": 1}})
    yield "negative weight", good, json.dumps({"options": {"weights": {"distortion": -1}}})
    yield "unknown weight", good, json.dumps({"options": {"weights": {"rigidity": 1}}})
    yield "coverage not a switch", good, json.dumps({"options": {"coverage_matches": "often"}})


# What each refusal must tell the client (a part of its detail); every one is a 422.
EXPECTED = {
    'empty file': 'bad.ply: file is empty',
    'truncated binary ply': 'bad.ply: cannot parse as ply',
    'ply header only': 'bad.ply: cannot parse as ply',
    'ply wrong magic': 'bad.ply: not a PLY file',
    'ply unknown format': "unknown PLY format 'format binary_middle 1.0'",
    'ply negative count': 'bad.ply: cannot parse as ply',
    'ply ascii short rows': 'bad.ply: cannot parse as ply',
    'obj garbage': 'bad.obj: cannot parse as obj',
    'obj faces out of range': 'bad.obj: cannot parse as obj',
    'off wrong header': 'bad.off: cannot parse as off',
    'stl truncated': 'bad.stl: file holds no geometry',
    'binary garbage ply': 'bad.ply: not a PLY file',
    'binary garbage glb': 'bad.glb: cannot parse as glb',
    'glb claims a huge buffer': 'bomb.glb: cannot parse as glb',
    'glb deflate bomb lookalike': 'bomb2.glb: cannot parse as glb',
    'glb empty scene': 'empty.glb: file holds no geometry',
    'npy pickle': 'p.npy: cannot parse as npy',
    'npy wrong shape': 'must be (n, 3) or (n, 6), got (10, 2)',
    'npy 1-d': 'must be (n, 3) or (n, 6), got (30,)',
    'npy strings': 'p.npy: vertices must be numbers',
    'npy truncated': 'p.npy: cannot parse as npy',
    'xyz text garbage': 'p.xyz: cannot parse as xyz',
    'xyz ragged': 'p.xyz: cannot parse as xyz',
    'xyz not utf8': 'p.xyz: cannot parse as xyz',
    'NaN vertex': 'bad.ply: vertices contain NaN or infinite values',
    'inf vertex': 'bad.ply: vertices contain NaN or infinite values',
    'huge coordinates': 'bad.ply: coordinates exceed 1e7 in magnitude',
    'single point': 'needs at least 4 points, got 1',
    'three points': 'needs at least 4 points, got 3',
    'all points equal': 'p.npy: all points coincide',
    'zero-area faces only': 'bad.ply: every face has zero area',
    'too many points': 'big.npy: 2000001 points exceed the limit of 2000000',
    'npy NaN cloud': 'p.npy: vertices contain NaN or infinite values',
    'one keyframe': 'a sequence needs at least 2 keyframes, got 1',
    'no extension': "keyframe: unsupported format '(none)'",
    'unknown format': "a.step: unsupported format 'step'",
    'path traversal name': 'passwd: unsupported format',
    'dot name': 'keyframe 0 needs a file name with an extension',
    'manifest not json': 'manifest is not valid JSON',
    'manifest a list': 'manifest: : Input should be a valid dictionary',
    'manifest unknown key': 'manifest: colour: Extra inputs are not permitted',
    'duplicate times': 'keyframe times must be strictly increasing',
    'decreasing times': 'keyframe times must be strictly increasing',
    'NaN time': 'times must be finite numbers',
    'too many times': 'expected 2 keyframe times, got 3',
    'times as text': 'manifest: times.0: Input should be a valid number',
    'correspondences wrong count': 'expected 1 entries (one per consecutive pair), got 2',
    'correspondences out of range': 'correspondences 0->1: target index outside 0..41',
    'correspondences negative': 'correspondences 0->1: source index outside 0..41',
    'correspondences wrong width': 'correspondences must be an (M, 2) array, got shape (1, 3)',
    'correspondences empty': 'use null to have them estimated, or "none" to train without matches',
    'correspondences beyond int64': 'pairs of integers',
    'correspondences ragged': 'pairs of integers',
    'same order with different counts': 'same vertex order needs equal vertex counts, got 42 and 20',
    'fraction zero': 'correspondence_fraction: Input should be greater than 0',
    'fraction above one': 'correspondence_fraction: Input should be less than or equal to 1',
    'negative budget': 'options.budget_s: Input should be greater than 0',
    'budget too long': 'options.budget_s: Input should be less than or equal to 3600',
    'unknown preset': "options.preset: Input should be 'draft', 'default' or 'high'",
    'steps too few': 'options.steps: Input should be greater than or equal to 10',
    'negative weight': 'options.weights.distortion: Input should be greater than or equal to 0',
    'unknown weight': 'options.weights.rigidity: Extra inputs are not permitted',
    'coverage not a switch': 'options.coverage_matches: Input should be a valid boolean',
}
