"""Animation export: a glTF binary read back by an independent reader (pygltflib)."""

import numpy as np
import pytest
import torch
import trimesh

from core.animation import TooManyFrames, animate, frame_times
from core.config import TrainConfig
from core.frames import frame_at, keyframe_surface
from core.keyframes import Keyframe, Normalisation
from core.model import FourDeformNet, ShapeModel, Timeline
from core.sampling import PairData
from core.train import fit_landing
from service_harness import gltf_accessor

pygltflib = pytest.importorskip("pygltflib", reason="pygltflib is a dev extra")
SHIFT = np.array([0.3, 0.0, 0.1])


class _Sphere(torch.nn.Module):
    """φ = distance to a sphere that moves with SHIFT over the pair (input 3 is scaled s)."""

    def __init__(self, time_scale: float, radius: float = 0.3) -> None:
        super().__init__()
        self.time_scale, self.radius = time_scale, radius

    def forward(self, inputs):
        s = (inputs[:, 3:4] / self.time_scale).clamp(0.0, 1.0)
        centre = s * torch.tensor(SHIFT, dtype=torch.float32)
        return ((inputs[:, :3] - centre).norm(dim=1) - self.radius).unsqueeze(-1)


def _moving_sphere(clouds: bool = False, radius: float = 0.3) -> ShapeModel:
    """V ≡ 0 with landing toward the shifted keyframe: vertices move by t/2 · SHIFT exactly.
    ``clouds`` gives the keyframes as bare points; a negative ``radius`` leaves φ > 0."""
    net = FourDeformNet(2, TrainConfig())
    net.implicit = _Sphere(net.time_scale, radius)
    with torch.no_grad():
        net.velocity.linears[-1].weight.zero_()
        net.velocity.linears[-1].bias.zero_()
    m = trimesh.creation.icosphere(subdivisions=2, radius=0.3)
    faces = None if clouds else np.asarray(m.faces)
    kfs = [Keyframe(np.asarray(m.vertices), faces),
           Keyframe(np.asarray(m.vertices) + SHIFT, faces)]
    model = ShapeModel(net, Timeline(np.array([0.0, 2.0])), Normalisation(np.zeros(3), 1.0),
                       kfs, TrainConfig())
    t = lambda a: torch.as_tensor(a, dtype=torch.float32)  # noqa: E731
    model.landing = fit_landing(model, [PairData(0, None, None, t(kfs[0].vertices),
                                                 t(kfs[1].vertices), t(np.ones(len(m.vertices))))])
    return model


def test_frame_times_end_on_t1_and_are_bounded():
    np.testing.assert_allclose(frame_times(0.0, 1.0, 4, 100), [0, 0.25, 0.5, 0.75, 1.0])
    np.testing.assert_allclose(frame_times(0.0, 0.9, 2, 100), [0, 0.5, 0.9])
    with pytest.raises(TooManyFrames, match="exceed the limit of 10"):
        frame_times(0.0, 1.0, 30, 10)
    for bad in ((1.0, 0.0, 4), (0.0, float("nan"), 4), (0.0, 1.0, 0)):
        with pytest.raises(ValueError):
            frame_times(*bad, 100)


def test_advected_animation_is_morph_targets_that_replay_the_frames():
    model = _moving_sphere()
    times = frame_times(0.0, 2.5, 4, 100)              # into the extrapolation, too
    anim = animate(model, times, "advected", source_keyframe=0)
    gltf = pygltflib.GLTF2.load_from_bytes(anim.glb)
    (prim,) = gltf.meshes[0].primitives
    assert len(prim.targets) == len(times) - 1 == 10
    (sampler,) = gltf.animations[0].samplers
    np.testing.assert_allclose(gltf_accessor(gltf, sampler.input), times - times[0], atol=1e-6)
    weights = gltf_accessor(gltf, sampler.output).reshape(len(times), -1)
    base = gltf_accessor(gltf, prim.attributes.POSITION)
    faces = gltf_accessor(gltf, prim.indices).reshape(-1, 3)
    assert np.array_equal(faces, model.keyframes[0].faces)
    for i, t in enumerate(times):
        shown = base + sum(w * gltf_accessor(gltf, prim.targets[j]["POSITION"])
                           for j, w in enumerate(weights[i]) if w)
        np.testing.assert_allclose(shown, frame_at(model, t, "advected", source_keyframe=0)
                                   .vertices, atol=1e-5)
    np.testing.assert_allclose(frame_at(model, 1.0, "advected", source_keyframe=0).vertices,
                               model.keyframes[0].vertices + SHIFT / 2, atol=1e-5)


def test_implicit_animation_shows_one_mesh_per_frame_in_turn():
    model = _moving_sphere()
    times = frame_times(0.0, 2.0, 2, 100)
    gltf = pygltflib.GLTF2.load_from_bytes(animate(model, times, "mesh", resolution=32).glb)
    assert len(gltf.nodes) == len(gltf.meshes) == len(times) == 5
    samplers = gltf.animations[0].samplers
    for i, t in enumerate(times):
        shown = [n for n, s in enumerate(samplers) if gltf_accessor(gltf, s.output)[i].max() == 1.0]
        assert shown == [i] and samplers[i].interpolation == "STEP"
        centre = gltf_accessor(gltf, gltf.meshes[i].primitives[0].attributes.POSITION).mean(0)
        np.testing.assert_allclose(centre, SHIFT * t / 2, atol=0.02)


def test_an_empty_level_set_is_a_frame_with_nothing_to_show():
    from core.animation import sequence_glb
    sphere = trimesh.creation.icosphere(subdivisions=1)
    glb = sequence_glb([(sphere.vertices, sphere.faces), (np.zeros((0, 3)), np.zeros((0, 3)))],
                       np.array([0.0, 0.5]))
    gltf = pygltflib.GLTF2.load_from_bytes(glb)
    assert len(gltf.nodes) == 2 and len(gltf.meshes) == 1 and gltf.nodes[1].mesh is None


def test_cloud_keyframes_animate_as_the_surface_phi_gives_them():
    model = _moving_sphere(clouds=True)
    times = frame_times(0.0, 2.0, 2, 100)
    anim = animate(model, times)                       # matched clouds: advected by default
    assert anim.kind == "advected"
    gltf = pygltflib.GLTF2.load_from_bytes(anim.glb)
    (prim,) = gltf.meshes[0].primitives
    base = gltf_accessor(gltf, prim.attributes.POSITION)
    verts, faces = keyframe_surface(model, 0)
    np.testing.assert_array_equal(gltf_accessor(gltf, prim.indices).reshape(-1, 3), faces)
    np.testing.assert_allclose(base, verts, atol=1e-5)
    # φ's surface at key 0 is the sphere of radius 0.3, carried half the shift by t = 1.
    assert np.linalg.norm(verts, axis=1) == pytest.approx(0.3, abs=0.01)
    half = base + gltf_accessor(gltf, prim.targets[1]["POSITION"])
    np.testing.assert_allclose(half, verts + SHIFT / 2, atol=1e-5)


def test_a_cloud_keyframe_without_a_surface_animates_to_an_empty_scene():
    model = _moving_sphere(clouds=True, radius=-0.1)  # φ ≥ 0.1: no zero level set anywhere
    gltf = pygltflib.GLTF2.load_from_bytes(animate(model, frame_times(0.0, 2.0, 1, 100)).glb)
    assert len(gltf.nodes) == 1 and gltf.nodes[0].mesh is None and not gltf.meshes
