"""The evaluation metrics against shapes whose answer is known."""

import numpy as np
import pytest
import trimesh

from core.metrics import chamfer_hausdorff, extra_pieces, pieces_apart, torn_share


def _sphere_points(n: int = 3000, seed: int = 0) -> np.ndarray:
    m = trimesh.creation.icosphere(subdivisions=4, radius=0.3)
    pts, _ = trimesh.sample.sample_surface(m, n, seed=seed)
    return np.asarray(pts)


def _rotation(deg: float) -> np.ndarray:
    a = np.radians(deg)
    return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])


def test_chamfer_and_hausdorff_of_a_shifted_copy_are_the_shift():
    pts = np.random.default_rng(0).random((500, 3)) * 10.0  # spread wider than the shift
    cd, hd = chamfer_hausdorff(pts, pts + [0.0, 0.0, 1e-3])
    assert cd == pytest.approx(2e-6, rel=1e-3)
    assert hd == pytest.approx(1e-3, rel=1e-3)


def test_a_rigid_motion_with_a_uniform_scaling_tears_nothing():
    x = _sphere_points()
    assert torn_share(x, 0.6 * x @ _rotation(70).T + [0.4, -0.1, 0.2]) == 0.0


def test_a_bend_of_a_tube_tears_next_to_nothing():
    # Bending a thin tube along its axis is near-isometric, as a limb bending at a joint.
    u = np.random.default_rng(1).random((4000, 2))
    length, r = 1.0, 0.05
    s, a = u[:, 0] * length, u[:, 1] * 2 * np.pi
    straight = np.stack([s, r * np.cos(a), r * np.sin(a)], axis=1)
    radius = length / (np.pi / 2)  # a quarter circle
    theta = s / radius
    rho = radius + straight[:, 1]
    bent = np.stack([rho * np.sin(theta), radius - rho * np.cos(theta), straight[:, 2]], axis=1)
    assert torn_share(straight, bent) < 0.02


def test_a_patch_sent_to_the_wrong_places_is_torn():
    x = _sphere_points()
    patch = np.flatnonzero(x[:, 2] > 0.18)  # a cap of about a fifth of the points
    moved = x.copy()
    moved[patch] = x[np.random.default_rng(2).permutation(patch)]
    share = torn_share(x, moved)
    assert 0.1 < share < 0.3, share


def test_torn_share_needs_the_same_points_before_and_after():
    with pytest.raises(ValueError):
        torn_share(np.zeros((10, 3)), np.zeros((9, 3)))


def test_extra_pieces_count_what_breaks_off_and_not_specks():
    body = trimesh.creation.icosphere(subdivisions=3, radius=0.5)
    foot = trimesh.creation.icosphere(subdivisions=2, radius=0.15)
    speck = trimesh.creation.icosphere(subdivisions=1, radius=0.02)
    foot.apply_translation([1.0, 0, 0])
    speck.apply_translation([0, 1.0, 0])
    assert extra_pieces(body.vertices, body.faces) == 0
    both = trimesh.util.concatenate([body, foot, speck])
    assert extra_pieces(both.vertices, both.faces) == 1


def test_pieces_apart_are_those_away_from_the_true_surface():
    body = trimesh.creation.icosphere(subdivisions=3, radius=0.5)
    limb = trimesh.creation.icosphere(subdivisions=2, radius=0.15)
    blob = limb.copy()
    limb.apply_translation([0.6, 0, 0])    # broken off, but on the true body's arm
    blob.apply_translation([0, 1.5, 0])    # in empty space
    arm = trimesh.creation.cylinder(radius=0.15, height=0.6, sections=32)
    arm.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
    arm.apply_translation([0.6, 0, 0])
    truth = np.concatenate([body.sample(4000), arm.sample(2000)])
    both = trimesh.util.concatenate([body, limb])
    assert extra_pieces(both.vertices, both.faces) == 1
    assert pieces_apart(both.vertices, both.faces, truth, distance=0.05) == 0
    three = trimesh.util.concatenate([body, limb, blob])
    assert pieces_apart(three.vertices, three.faces, truth, distance=0.05) == 1
    assert pieces_apart(body.vertices, body.faces, truth, distance=0.05) == 0
