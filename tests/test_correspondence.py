"""The rigid + mutual-nearest-neighbour estimator used when a pair comes without matches."""

import numpy as np
import pytest
import trimesh

from core.correspondence import estimate_correspondence
from core.keyframes import InvalidInput, Keyframe


def _rot(axis, deg):
    return trimesh.transformations.rotation_matrix(np.radians(deg), axis)[:3, :3]


def test_small_rigid_motion_is_matched_correctly():
    m = trimesh.creation.capsule(height=1.0, radius=0.2, count=[24, 24])
    src = Keyframe(m.vertices, m.faces)
    tgt = Keyframe(m.vertices @ _rot([0, 1, 0], 10).T + [0.05, 0.02, 0.0], m.faces)
    c = estimate_correspondence(src, tgt)
    assert len(c) > 0.3 * len(m.vertices)
    err = np.linalg.norm(tgt.vertices[c.target] - tgt.vertices[c.source], axis=1)
    assert np.median(err) < 0.03
    assert c.confidence.min() > 0 and c.confidence.max() <= 1


def test_a_mirrored_shape_is_never_matched_through_a_reflection():
    rng = np.random.default_rng(1)
    # An asymmetric blob: a box with a bump on its +x side.
    box = trimesh.creation.box(extents=(1.0, 0.5, 0.3)).subdivide().subdivide()
    bump = trimesh.creation.icosphere(radius=0.15).apply_translation([0.45, 0.2, 0.0])
    shape = trimesh.util.concatenate([box, bump])
    src = Keyframe(shape.vertices, shape.faces)
    tgt = Keyframe(shape.vertices @ _rot([0, 0, 1], 170).T + rng.normal(0, 1e-3, (len(shape.vertices), 3)),
                   shape.faces)
    c = estimate_correspondence(src, tgt)
    # The true map is the identity on indices: the bump must land on the bump.
    on_bump = c.source >= len(box.vertices)
    assert on_bump.any()
    assert np.mean(c.target[on_bump] >= len(box.vertices)) > 0.9


def test_bad_inputs_are_refused():
    ok = Keyframe(np.random.default_rng(0).normal(size=(50, 3)))
    with pytest.raises(InvalidInput):
        estimate_correspondence(Keyframe(np.zeros((1, 3))), ok)
    nan = np.random.default_rng(0).normal(size=(50, 3))
    nan[3] = np.nan
    with pytest.raises(InvalidInput):
        estimate_correspondence(ok, Keyframe(nan))
