"""A whole mesh against a part of one: geodesically consistent anchors (``partial``)."""

import numpy as np
import pytest
import trimesh

from core.correspondence import estimate_correspondence, spectral_match
from core.correspondence.partial import is_partial_pair, partial_match
from core.correspondence.spectral import reliable
from core.keyframes import Keyframe
from core.sampling import pair_data, surface_pool
from test_correspondence import _bend, _creature, _rot


def _bumpy(seed: int = 0) -> trimesh.Trimesh:
    """A blob with 14 bumps of random place, width and height: no symmetry at all."""
    rng = np.random.default_rng(seed)
    sphere = trimesh.creation.icosphere(subdivisions=4)
    d = sphere.vertices
    v = d * [0.45, 0.3, 1.0]
    for _ in range(14):
        c = rng.normal(size=3)
        c /= np.linalg.norm(c)
        w = np.exp(-np.sum((d - c) ** 2, axis=1) / (2 * rng.uniform(0.1, 0.25) ** 2))
        v = v + rng.uniform(0.1, 0.6) * w[:, None] * d
    return trimesh.Trimesh(v, sphere.faces, process=False)


def _cut(mesh: trimesh.Trimesh, height: float) -> tuple[Keyframe, np.ndarray]:
    """The faces below ``height`` (head and arms gone), and the whole's vertex each kept
    vertex is."""
    faces = mesh.faces[(mesh.vertices[mesh.faces][:, :, 2] < height).all(1)]
    used = np.unique(faces)
    remap = np.full(len(mesh.vertices), -1)
    remap[used] = np.arange(len(used))
    return Keyframe(mesh.vertices[used], remap[faces]), used


@pytest.fixture(scope="module")
def bent_part():
    """A bumpy blob against its own bent, turned and cut copy: near-isometric, one side open
    (a third of the area gone)."""
    m = _bumpy()
    posed = trimesh.Trimesh(_bend(m.vertices, 30) @ _rot([0, 0, 1], 40).T, m.faces,
                            process=False)
    part, used = _cut(posed, 0.45)
    return Keyframe(m.vertices, m.faces), part, used, float(np.linalg.norm(m.extents))


@pytest.fixture(scope="module")
def anchored(bent_part):
    whole, part, _, _ = bent_part
    return partial_match(whole, part)


def test_a_bent_cut_copy_is_anchored_on_its_own_overlap(bent_part, anchored):
    whole, part, used, diameter = bent_part
    assert is_partial_pair(whole, part)
    match = anchored
    c = match.correspondence
    assert match.reliable and len(c) >= 20
    # Target k of the part is vertex used[k] of the whole: a right anchor lands near it.
    right = np.linalg.norm(whole.vertices[c.source] - whole.vertices[used[c.target]], axis=1)
    assert np.mean(right < 0.05 * diameter) > 0.9
    assert match.handedness > 0.7
    assert c.confidence.min() >= 0 and c.confidence.max() <= 1
    assert 0.3 < match.area_ratio < 0.95


def test_the_part_may_be_either_side_and_the_matches_run_source_to_target(bent_part):
    whole, part, used, diameter = bent_part
    c = partial_match(part, whole).correspondence
    assert len(c) >= 20
    right = np.linalg.norm(whole.vertices[used[c.source]] - whole.vertices[c.target], axis=1)
    assert np.mean(right < 0.05 * diameter) > 0.9


def test_estimation_falls_back_to_anchors_where_the_spectral_matcher_refuses(bent_part):
    whole, part, used, diameter = bent_part
    if reliable(spectral_match(whole, part)):
        pytest.skip("the spectral matcher trusts this pair itself: no fallback to test")
    c = estimate_correspondence(whole, part)
    right = np.linalg.norm(whole.vertices[c.source] - whole.vertices[used[c.target]], axis=1)
    assert len(c) >= 20 and np.mean(right < 0.05 * diameter) > 0.9


def test_a_part_of_another_shape_gets_no_anchors():
    whole = _creature()
    tube = trimesh.creation.capsule(height=2.0, radius=0.25, count=[32, 32])
    part, _ = _cut(tube, 0.4)
    match = partial_match(Keyframe(whole.vertices, whole.faces), part)
    assert not match.reliable and len(match.correspondence) == 0


def test_only_two_meshes_one_open_and_clearly_smaller_are_a_partial_pair(bent_part):
    whole, part, _, _ = bent_part
    assert not is_partial_pair(whole, whole)                       # two whole shapes
    assert not is_partial_pair(Keyframe(whole.vertices), part)      # a bare cloud
    small = Keyframe(whole.vertices * 0.5, whole.faces)
    assert not is_partial_pair(whole, small)                        # smaller but closed


def test_a_mirror_image_is_refused_though_every_distance_agrees(bent_part):
    whole, part, _, _ = bent_part
    mirrored = Keyframe(part.vertices * [-1, 1, 1], part.faces[:, ::-1])  # still outward
    assert not partial_match(whole, mirrored).reliable


def test_estimated_anchors_on_a_part_are_not_landed_on(bent_part, anchored):
    whole, part, _, _ = bent_part
    rng = np.random.default_rng(0)
    pools = [surface_pool(kf, 500, 8, rng) for kf in (whole, part)]
    c = anchored.correspondence
    estimated = pair_data(0, whole, part, *pools, c, estimated=True, partial=True)
    given = pair_data(0, whole, part, *pools, c, estimated=False, partial=True)
    assert not estimated.landed_on and given.landed_on
