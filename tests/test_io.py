"""Reading keyframes from real files, refusing malformed ones, writing frames."""

import io
import json

import numpy as np
import pytest
import trimesh

from core.io import read_keyframe, read_keyframe_file, write_frame
from core.keyframes import (InvalidInput, Keyframe, Normalisation, PairCorrespondence, Sequence,
                            same_order_correspondence)


@pytest.fixture
def sphere():
    return trimesh.creation.icosphere(subdivisions=2, radius=0.5)


@pytest.mark.parametrize("fmt", ["ply", "obj", "off", "stl", "glb"])
def test_mesh_formats_round_trip(tmp_path, sphere, fmt):
    path = tmp_path / f"kf.{fmt}"
    sphere.export(path)
    kf = read_keyframe_file(path)
    assert kf.is_mesh
    assert len(kf.faces) == len(sphere.faces)
    assert np.abs(kf.vertices).max() == pytest.approx(0.5, abs=1e-4)


def test_point_cloud_formats(tmp_path):
    pts = np.random.default_rng(0).normal(size=(50, 3))
    buf = io.BytesIO()
    np.save(buf, pts)
    kf = read_keyframe(buf.getvalue(), "cloud.npy")
    assert not kf.is_mesh and kf.vertices.shape == (50, 3)
    text = "\n".join(" ".join(f"{c:.6f}" for c in p) for p in pts).encode()
    assert read_keyframe(text, "cloud.xyz").vertices.shape == (50, 3)
    normals = np.tile([0.0, 0.0, 1.0], (50, 1))
    buf = io.BytesIO()
    np.save(buf, np.hstack([pts, normals]))
    assert read_keyframe(buf.getvalue(), "cloud.npy").normals is not None


@pytest.mark.parametrize("data,name,message", [
    (b"", "a.ply", "empty"),
    (b"ply\nformat ascii 1.0\nelement vertex 10\n", "a.ply", "end_header"),
    (b"ply\nformat binary_middle_endian 1.0\nend_header\n", "a.ply", "unknown PLY format"),
    (b"\x00\xff" * 300, "a.glb", "cannot parse"),
    (b"hello", "a.xyz", "cannot parse"),
    (b"0 0 0\n1 1 1\n", "a.xyz", "at least 4"),
    (b"nan 0 0\n1 0 0\n0 1 0\n0 0 1\n", "a.xyz", "NaN"),
    (b"1 1 1\n1 1 1\n1 1 1\n1 1 1\n", "a.xyz", "coincide"),
    (b"solid x", "a.step", "unsupported format"),
])
def test_malformed_files_are_refused_clearly(data, name, message):
    with pytest.raises(InvalidInput, match=message):
        read_keyframe(data, name)


def test_validation_of_faces_normals_and_sequences(sphere):
    with pytest.raises(InvalidInput, match="outside"):
        Keyframe(sphere.vertices, sphere.faces + 10_000).validated()
    flat = np.zeros((4, 3))
    flat[:, 0] = [0, 1, 2, 3]
    with pytest.raises(InvalidInput, match="zero area"):
        Keyframe(flat, np.array([[0, 1, 2], [1, 2, 3]])).validated()
    kf = Keyframe(sphere.vertices, sphere.faces)
    with pytest.raises(InvalidInput, match="at least 2 keyframes"):
        Sequence([kf]).validated()
    with pytest.raises(InvalidInput, match="strictly increasing"):
        Sequence([kf, kf], times=np.array([1.0, 1.0])).validated()
    with pytest.raises(InvalidInput, match="finite"):
        Sequence([kf, kf], times=np.array([0.0, np.nan])).validated()
    bad = PairCorrespondence(np.array([0, 1]), np.array([0, 99999]))
    with pytest.raises(InvalidInput, match="target index"):
        Sequence([kf, kf], correspondences=[bad]).validated()
    with pytest.raises(InvalidInput, match="equal vertex counts"):
        same_order_correspondence(kf, Keyframe(sphere.vertices[:10]))
    with pytest.raises(InvalidInput, match=r"\(M, 2\)"):
        PairCorrespondence.from_array(np.zeros((3, 3)))


def test_normalisation_is_joint_and_invertible(sphere):
    a = Keyframe(sphere.vertices)
    b = Keyframe(sphere.vertices * 2 + 5)
    norm = Normalisation.fit([a, b])
    both = np.concatenate([norm.forward(a.vertices), norm.forward(b.vertices)])
    assert np.abs(both).max() == pytest.approx(0.8)
    np.testing.assert_allclose(norm.inverse(norm.forward(b.vertices)), b.vertices)


@pytest.mark.parametrize("fmt", ["glb", "ply", "obj"])
def test_written_meshes_read_back(sphere, fmt):
    blob = write_frame(sphere.vertices, sphere.faces, fmt)
    back = read_keyframe(blob, f"frame.{fmt}")
    assert len(back.faces) == len(sphere.faces)


def test_written_points_and_json(sphere):
    blob = write_frame(sphere.vertices, None, "npy")
    assert np.load(io.BytesIO(blob)).shape == sphere.vertices.shape
    body = json.loads(write_frame(sphere.vertices, sphere.faces, "json", {"t": 0.5}))
    assert body["t"] == 0.5 and len(body["faces"]) == len(sphere.faces)
    assert read_keyframe(write_frame(sphere.vertices, None, "ply"), "p.ply").faces is None


@pytest.mark.parametrize("fmt", ["glb", "ply", "obj", "npy", "json"])
def test_an_empty_frame_is_a_valid_empty_file(fmt):
    # A level set can be empty (φ never changes sign in the box); exporters refuse that.
    blob = write_frame(np.zeros((0, 3)), np.zeros((0, 3), np.int64), fmt)
    if fmt == "npy":
        assert np.load(io.BytesIO(blob)).shape == (0, 3)
    elif fmt == "json":
        assert json.loads(blob)["vertices"] == []
    elif fmt == "obj":
        assert blob == b""
    else:  # a reader takes it, and finds nothing in it
        scene = trimesh.load(trimesh.util.wrap_as_stream(blob), file_type=fmt)
        assert isinstance(scene, trimesh.Scene) and len(scene.geometry) == 0


def test_streamed_frames_are_the_arrays_a_reader_expects():
    import io as _io
    import json as _json
    from core.io import stream_frames
    frames = [np.random.default_rng(i).normal(size=(5, 3)) for i in range(3)]
    npy = b"".join(stream_frames(iter(frames), 3, 5, None, "npy", [0.1, 0.2, 0.3]))
    np.testing.assert_allclose(np.load(_io.BytesIO(npy)), np.concatenate(frames), rtol=1e-6)
    faces = np.array([[0, 1, 2]])
    doc = _json.loads(b"".join(stream_frames(iter(frames), 3, 5, faces, "json", [0.1, 0.2, 0.3])))
    assert doc["t"] == [0.1, 0.2, 0.3] and doc["faces"] == [[0, 1, 2]]
    np.testing.assert_allclose(np.array(doc["vertices"]), np.stack(frames), atol=1e-5)
