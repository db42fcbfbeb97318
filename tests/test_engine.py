"""End to end at small size: train, then query points and meshes at t."""

import hashlib
import io
import math

import numpy as np
import pytest
import torch
import trimesh

from core import artifact
from core.advect import UnmatchedPairs, check_carried, segments
from core.config import TrainConfig
from core.correspondence import PairMatches
from core.frames import (MAX_KEPT_SURFACES, default_kind, deform, frame_at,
                         keyframe_surface)
from core.keyframes import (Keyframe, Normalisation, PairCorrespondence, Sequence,
                            same_order_correspondence, subsample_correspondence)
from core.model import FourDeformNet, ShapeModel, Timeline
from core.train import Trainer, TrainingCancelled, fit_landing, prepare, train

FAST = dict(steps=300, budget_s=None, pool_size=3000, batch_matches=256, batch_surface=128,
            batch_near=64, batch_box=256)


def _rot_z(deg):
    a = math.radians(deg)
    return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])


@pytest.fixture(scope="module")
def translating():
    m = trimesh.creation.icosphere(subdivisions=2, radius=0.3)
    a = Keyframe(m.vertices, m.faces)
    b = Keyframe(m.vertices + [0.4, 0.0, 0.0], m.faces)
    seq = Sequence([a, b], correspondences=[same_order_correspondence(a, b)])
    return m, train(seq, TrainConfig(**FAST))


@pytest.fixture(scope="module")
def rotating():
    m = trimesh.creation.box(extents=(0.8, 0.25, 0.2))
    m = m.subdivide().subdivide()
    a = Keyframe(m.vertices, m.faces)
    b = Keyframe(m.vertices @ _rot_z(60).T, m.faces)
    seq = Sequence([a, b], times=np.array([0.0, 2.0]),
                   correspondences=[same_order_correspondence(a, b)])
    return m, train(seq, TrainConfig(**FAST))


def test_translation_is_recovered_in_between(translating):
    m, result = translating
    f = frame_at(result.model, 0.5, "points", source_keyframe=0)
    shift = f.vertices.mean(0) - m.vertices.mean(0)
    assert shift == pytest.approx([0.2, 0.0, 0.0], abs=0.03)


def test_translation_reaches_the_target_and_keeps_going(translating):
    m, result = translating
    end = frame_at(result.model, 1.0, "advected", source_keyframe=0)
    assert np.abs(end.vertices - (m.vertices + [0.4, 0, 0])).max() < 0.05
    beyond = frame_at(result.model, 1.5, "points", source_keyframe=1)
    assert beyond.extrapolated
    assert beyond.vertices.mean(0)[0] - m.vertices.mean(0)[0] == pytest.approx(0.6, abs=0.06)


def test_implicit_mesh_in_between_is_the_moved_sphere(translating):
    m, result = translating
    f = frame_at(result.model, 0.5, "mesh", resolution=48)
    assert len(f.faces) > 100
    centre = f.vertices.mean(0)
    assert centre == pytest.approx([0.2, 0.0, 0.0], abs=0.04)
    radii = np.linalg.norm(f.vertices - centre, axis=1)
    assert radii.mean() == pytest.approx(0.3, abs=0.04)


def test_rotation_is_recovered_at_half_time(rotating):
    m, result = rotating
    f = frame_at(result.model, 1.0, "advected", source_keyframe=0)  # t = 1 is half of [0, 2]
    expected = m.vertices @ _rot_z(30).T
    rmse = np.sqrt(((f.vertices - expected) ** 2).sum(1).mean())
    linear = 0.5 * (m.vertices + m.vertices @ _rot_z(60).T)
    rmse_linear = np.sqrt(((linear - expected) ** 2).sum(1).mean())
    assert rmse < 0.04
    assert rmse < rmse_linear  # a rotation, not a straight-line blend


def test_backward_advection_returns_to_the_source(rotating):
    m, result = rotating
    there = frame_at(result.model, 2.0, "points", source_keyframe=0).vertices
    from core.advect import advect
    back = advect(result.model, there, 2.0, 0.0)
    assert np.abs(back - m.vertices).max() < 0.02


def test_model_round_trips_through_bytes(translating):
    _, result = translating
    blob = artifact.dumps(result.model)
    again = artifact.loads(blob)
    a = frame_at(result.model, 0.3, "points").vertices
    b = frame_at(again, 0.3, "points").vertices
    np.testing.assert_allclose(a, b, atol=1e-5)


def test_corrupt_or_foreign_artifacts_are_refused(translating):
    _, result = translating
    blob = bytearray(artifact.dumps(result.model))
    blob[len(blob) // 2] ^= 0xFF
    with pytest.raises(artifact.ArtifactError, match="corrupt"):
        artifact.loads(bytes(blob))
    with pytest.raises(artifact.ArtifactError, match="magic"):
        artifact.loads(b"PK\x03\x04" + b"\x00" * 100)
    with pytest.raises(artifact.ArtifactError, match="too short"):
        artifact.loads(b"4D")
    future = bytearray(artifact.dumps(result.model))
    future[8] = 99
    with pytest.raises(artifact.ArtifactError, match="not supported"):
        artifact.loads(bytes(future))


def _with_config(model, change) -> bytes:
    """The model's artifact with its stored config edited, as an older build wrote it."""
    import json
    blob = artifact.dumps(model)
    payload = torch.load(io.BytesIO(blob[artifact._HEADER.size:]), weights_only=True)
    config = json.loads(payload["config"])
    change(config)
    payload["config"] = json.dumps(config)
    buf = io.BytesIO()
    torch.save(payload, buf)
    body = buf.getvalue()
    return artifact._HEADER.pack(artifact.MAGIC, artifact.FORMAT_VERSION,
                                 hashlib.sha256(body).digest()) + body


def test_a_model_stored_with_an_option_since_removed_still_loads(translating):
    _, result = translating
    old = _with_config(result.model, lambda c: c.update(retired_option=3))
    again = artifact.loads(old)
    np.testing.assert_allclose(frame_at(again, 0.3, "points").vertices,
                               frame_at(result.model, 0.3, "points").vertices, atol=1e-5)
    with pytest.raises(ValueError, match="retired_option"):  # user input stays strict
        TrainConfig.from_dict({"retired_option": 3})


def test_a_model_whose_weights_no_longer_fit_the_network_is_refused(translating):
    _, result = translating

    def wider(config):
        config["network"]["implicit_hidden"] = config["network"]["implicit_hidden"] * 2
    with pytest.raises(artifact.ArtifactError, match="incompatible"):
        artifact.loads(_with_config(result.model, wider))


def test_cancel_checkpoint_and_resume():
    m = trimesh.creation.icosphere(subdivisions=1, radius=0.3)
    a, b = Keyframe(m.vertices, m.faces), Keyframe(m.vertices + [0.2, 0, 0], m.faces)
    seq = Sequence([a, b], correspondences=[same_order_correspondence(a, b)])
    cfg = TrainConfig(**{**FAST, "steps": 60})
    saved = []
    with pytest.raises(TrainingCancelled):
        train(seq, cfg, on_progress=lambda p: p.step >= 20, on_checkpoint=saved.append)
    assert saved, "a cancel must leave a checkpoint behind"
    resumed = train(seq, cfg, resume_from=saved[-1])
    assert resumed.steps == 60
    full = train(seq, cfg)
    np.testing.assert_allclose(frame_at(resumed.model, 0.5, "points").vertices,
                               frame_at(full.model, 0.5, "points").vertices, atol=1e-4)


def test_one_seed_trains_the_same_weights_on_several_threads():
    """``options.seed`` reproduces a model bit for bit. The suite runs one thread per worker,
    where sums in thread order cannot show, so this test asks for two."""
    m = trimesh.creation.icosphere(subdivisions=2, radius=0.3)
    a, b = Keyframe(m.vertices, m.faces), Keyframe(m.vertices * [1.2, 0.9, 1.0], m.faces)
    seq = Sequence([a, b], correspondences=[same_order_correspondence(a, b)])
    cfg = TrainConfig(**{**FAST, "steps": 30})
    threads = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        runs = [train(seq, cfg).model.net.state_dict() for _ in range(2)]
    finally:
        torch.set_num_threads(threads)
    for name, value in runs[0].items():
        assert torch.equal(value, runs[1][name]), name


def test_a_landed_fine_tune_serves_the_landing_it_was_fitted_to():
    """The fine-tune holds φ to the paths landing serves; measured once V froze, that landing
    is the one the model keeps, the same as measuring it again on the final model."""
    m = trimesh.creation.icosphere(subdivisions=2, radius=0.3)
    a, b = Keyframe(m.vertices, m.faces), Keyframe(m.vertices + [0.3, 0, 0], m.faces)
    matches = subsample_correspondence(same_order_correspondence(a, b), 0.1,
                                       np.random.default_rng(0))
    cfg = TrainConfig(**{**FAST, "steps": 60, "finetune_fraction": 0.3,
                         "landed_finetune": True})
    trainer = Trainer(prepare(Sequence([a, b], correspondences=[matches]), cfg), cfg)
    fresh = trainer.checkpoint()
    result = trainer.run()
    assert trainer.landing is not None and 0 in trainer.landing  # measured in the fine-tune
    again = fit_landing(result.model, trainer.data.pairs)[0]
    np.testing.assert_allclose(result.model.landing[0].forward, again.forward, atol=1e-6)
    np.testing.assert_allclose(result.model.landing[0].backward, again.backward, atol=1e-6)
    assert np.abs(again.forward).max() > 1e-4  # a residual to land, not an empty field
    trainer.restore(fresh)  # another V: the landing measured on this one no longer holds
    assert trainer.landing is None


def test_matching_is_reported_and_can_be_cancelled_before_training():
    m = trimesh.creation.icosphere(subdivisions=2, radius=0.3)  # small: the rigid matcher
    seq = Sequence([Keyframe(m.vertices, m.faces), Keyframe(m.vertices + [0.05, 0, 0], m.faces)])
    seen = []
    result = train(seq, TrainConfig(**dict(FAST, steps=20)), on_progress=seen.append)
    assert (seen[0].phase, seen[0].matched) == ("matching", (0, 1))
    assert all(p.matched is None for p in seen[1:]) and seen[-1].step == 20
    assert result.matches[0].origin == "estimated" and result.matches[0].count > 50
    with pytest.raises(TrainingCancelled, match="while matching pair 1 of 1"):
        train(seq, TrainConfig(**FAST), on_progress=lambda p: p.phase == "matching")


def test_segments_cut_the_path_at_keyframes():
    tl = Timeline(np.array([0.0, 1.0, 3.0]))
    assert list(segments(tl, 0.5, 2.0)) == [(0, 0.5, 1.0), (1, 0.0, 0.5)]
    assert list(segments(tl, 2.0, 0.5)) == [(1, 0.5, 0.0), (0, 1.0, 0.5)]
    assert list(segments(tl, 3.0, 4.0)) == [(1, 1.0, 1.5)]
    assert list(segments(tl, 0.0, -1.0)) == [(0, 0.0, -1.0)]
    assert list(segments(tl, 1.0, 1.0)) == []


def test_a_pair_trained_without_matches_fits_both_keyframes_with_phi():
    # "none": no matching term, V driven by φ through the level-set coupling alone. What φ
    # gives is still the interpolation of the two surfaces.
    m = trimesh.creation.icosphere(subdivisions=2, radius=0.3)
    a = Keyframe(m.vertices, m.faces)
    b = Keyframe(m.vertices + [0.4, 0.0, 0.0], m.faces)
    seq = Sequence([a, b], correspondences=[PairCorrespondence.none()])
    result = train(seq, TrainConfig(**FAST))
    assert all(np.isfinite(p.losses["total"]) and "matching" not in p.losses
               for p in result.history)
    centres = [frame_at(result.model, t, "mesh", resolution=48).vertices.mean(0)[0]
               for t in (0.0, 0.5, 1.0)]
    assert centres[0] == pytest.approx(0.0, abs=0.04)
    assert centres[2] == pytest.approx(0.4, abs=0.04)
    assert centres[0] < centres[1] < centres[2]
    # Carried points have nothing tying them to the surface: refused, and the record says why.
    assert result.matches == [PairMatches(0, "none", 0, None)]
    for model in (result.model, artifact.loads(artifact.dumps(result.model))):
        assert model.unmatched_pairs == {0}
        with pytest.raises(UnmatchedPairs, match="pair 0→1 was trained without"):
            frame_at(model, 0.5, "points")
        with pytest.raises(UnmatchedPairs, match="kind=mesh"):
            deform(model, m.vertices, 0, 1.0)
        with pytest.raises(UnmatchedPairs):  # an extrapolated mesh is carried by V too
            frame_at(model, 1.2, "mesh", resolution=32)
        # At a keyframe's own time nothing is carried: its points are served as they are.
        np.testing.assert_allclose(frame_at(model, 0.0, "points").vertices, m.vertices,
                                   atol=1e-6)


def test_only_paths_through_an_unmatched_pair_are_refused():
    times = np.array([0.0, 1.0, 2.0])
    cfg = TrainConfig(**FAST)
    kfs = [Keyframe(np.eye(3)) for _ in times]
    model = ShapeModel(FourDeformNet(3, cfg), Timeline(times), Normalisation(np.zeros(3), 1.0),
                       kfs, cfg, unmatched_pairs=[1])
    for t_from, t_to in ((0.0, 1.0), (1.0, 0.2), (0.0, -0.5), (1.0, 1.0)):
        check_carried(model, t_from, t_to)  # pair 0 only (or nothing at all)
    for t_from, t_to in ((0.0, 1.5), (2.0, 1.0), (2.0, 2.5), (1.0, 1.01)):
        with pytest.raises(UnmatchedPairs) as err:
            check_carried(model, t_from, t_to)
        assert err.value.pairs == [1]


@pytest.fixture(scope="module")
def translating_clouds():
    pts = trimesh.creation.icosphere(subdivisions=3, radius=0.3).vertices
    a, b = Keyframe(pts), Keyframe(pts + [0.4, 0.0, 0.0])
    seq = Sequence([a, b], correspondences=[same_order_correspondence(a, b)])
    return pts, train(seq, TrainConfig(**FAST))


def test_a_cloud_keyframe_is_advected_as_the_surface_phi_gives_it(translating_clouds):
    pts, result = translating_clouds
    model = result.model
    assert default_kind(model) == "advected"
    at_key = frame_at(model, 0.0, "advected", resolution=48, source_keyframe=0)
    phi_key = frame_at(model, 0.0, "mesh", resolution=48)
    np.testing.assert_allclose(at_key.vertices, phi_key.vertices, atol=1e-6)
    np.testing.assert_array_equal(at_key.faces, phi_key.faces)
    # Carried, the surface keeps its faces and is the sphere moved half way.
    mid = frame_at(model, 0.5, "advected", resolution=48, source_keyframe=0)
    np.testing.assert_array_equal(mid.faces, at_key.faces)
    centre = mid.vertices.mean(0)
    assert centre == pytest.approx([0.2, 0.0, 0.0], abs=0.04)
    assert np.linalg.norm(mid.vertices - centre, axis=1).mean() == pytest.approx(0.3, abs=0.04)
    # Extracted once per resolution; the cloud's own points stay what `points` carries.
    assert keyframe_surface(model, 0, 48)[0] is keyframe_surface(model, 0, 48)[0]
    for resolution in range(16, 16 + MAX_KEPT_SURFACES + 2):  # a bounded cache
        keyframe_surface(model, 1, resolution)
    assert len(model.surfaces) == MAX_KEPT_SURFACES and (1, 16, False) not in model.surfaces
    assert frame_at(model, 0.5, "points", source_keyframe=0).vertices.shape == pts.shape


def test_a_mesh_keyframe_surface_is_its_own_mesh(translating):
    m, result = translating
    verts, faces = keyframe_surface(result.model, 1)
    np.testing.assert_allclose(verts, m.vertices + [0.4, 0.0, 0.0], atol=1e-9)
    np.testing.assert_array_equal(faces, m.faces)
