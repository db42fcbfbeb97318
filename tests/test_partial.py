"""A whole shape against a part of one: geodesically consistent anchors (``partial``)."""

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from core.correspondence import ANCHORS, SPECTRAL, estimate_pair
from core.correspondence.partial import cloud_boundary, is_partial_pair, partial_match
from core.correspondence.spectral import reliable
from core.keyframes import Keyframe
from core.sampling import pair_data, surface_pool
from test_correspondence import _bend, _creature, _rot


def _bumpy(seed: int = 0, half_turn: bool = False) -> trimesh.Trimesh:
    """A blob with 14 bumps of random place, width and height: no symmetry at all; or, with
    ``half_turn``, 7 bumps each with its twin half a turn about the long axis."""
    rng = np.random.default_rng(seed)
    sphere = trimesh.creation.icosphere(subdivisions=4)
    d = sphere.vertices
    v = d * [0.45, 0.3, 1.0]
    for _ in range(7 if half_turn else 14):
        c = rng.normal(size=3)
        c /= np.linalg.norm(c)
        width, height = rng.uniform(0.1, 0.25), rng.uniform(0.1, 0.6)
        for centre in (c, c * [-1, -1, 1]) if half_turn else (c,):
            w = np.exp(-np.sum((d - centre) ** 2, axis=1) / (2 * width ** 2))
            v = v + height * w[:, None] * d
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
    estimate = estimate_pair(whole, part)
    if estimate.method == SPECTRAL:
        pytest.skip("the spectral matcher trusts this pair itself: no fallback to test")
    assert estimate.method == ANCHORS and not reliable(estimate.spectral)
    c = estimate.correspondence
    assert c is estimate.anchors.correspondence and estimate.refusal is None
    right = np.linalg.norm(whole.vertices[c.source] - whole.vertices[used[c.target]], axis=1)
    assert len(c) >= 20 and np.mean(right < 0.05 * diameter) > 0.9


def test_a_part_of_another_shape_gets_no_anchors():
    whole = _creature()
    tube = trimesh.creation.capsule(height=2.0, radius=0.25, count=[32, 32])
    part, _ = _cut(tube, 0.4)
    match = partial_match(Keyframe(whole.vertices, whole.faces), part)
    assert not match.reliable and len(match.correspondence) == 0


def test_only_a_clearly_smaller_open_shape_makes_a_partial_pair(bent_part):
    whole, part, _, _ = bent_part
    assert not is_partial_pair(whole, whole)                        # two whole shapes
    small = Keyframe(whole.vertices * 0.5, whole.faces)
    assert not is_partial_pair(whole, small)                        # smaller but closed
    closed_cloud = _cloud(trimesh.Trimesh(small.vertices, small.faces), 4000, 3)[0]
    assert not is_partial_pair(whole, closed_cloud)                 # no rim to speak of
    assert is_partial_pair(whole, _cloud(_mesh(part), 4000, 4)[0])  # a cloud of the part
    assert is_partial_pair(Keyframe(whole.vertices), part)          # a whole cloud, a cut mesh


def _mesh(kf: Keyframe) -> trimesh.Trimesh:
    return trimesh.Trimesh(kf.vertices, kf.faces, process=False)


def _cloud(mesh: trimesh.Trimesh, n: int, seed: int) -> tuple[Keyframe, np.ndarray]:
    """n random points on the mesh, and the vertex nearest each (its stand-in for truth)."""
    pts, _ = trimesh.sample.sample_surface(mesh, n, seed=seed)
    return Keyframe(np.asarray(pts)), cKDTree(mesh.vertices).query(pts)[1]


def test_a_cut_rim_is_found_on_a_cloud_and_nothing_on_a_closed_one():
    sphere = trimesh.creation.icosphere(subdivisions=4)
    closed, _ = _cloud(sphere, 4000, 0)
    cap, _ = _cut(sphere, 0.3)                  # a sphere with its top cut off at z = 0.3
    cut, _ = _cloud(_mesh(cap), 4000, 1)
    rim = cloud_boundary(cut.vertices, cut.vertices)  # a unit sphere's normals are its points
    assert len(rim) >= 30
    assert np.all(cut.vertices[rim][:, 2] > 0.15)     # on the rim, none far below it
    assert len(cloud_boundary(closed.vertices, closed.vertices)) < 0.25 * len(rim)


def test_a_bent_cut_copy_given_as_bare_clouds_is_anchored_on_its_overlap(bent_part):
    whole, part, used, diameter = bent_part
    whole_cloud, w_vertex = _cloud(_mesh(whole), 5000, 5)
    part_cloud, p_vertex = _cloud(_mesh(part), 5000, 6)
    c = partial_match(whole_cloud, part_cloud).correspondence
    assert len(c) >= 20
    truth = whole.vertices[used[p_vertex[c.target]]]
    right = np.linalg.norm(whole.vertices[w_vertex[c.source]] - truth, axis=1)
    assert np.mean(right < 0.05 * diameter) > 0.9


def test_a_mirror_image_is_refused_though_every_distance_agrees(bent_part):
    whole, part, _, _ = bent_part
    mirrored = Keyframe(part.vertices * [-1, 1, 1], part.faces[:, ::-1])  # still outward
    assert not partial_match(whole, mirrored).reliable


def test_a_part_of_a_half_turn_symmetric_shape_is_refused_as_ambiguous():
    """Bumps in pairs half a turn apart about the long axis: the identity and the half turn
    keep every distance and the handedness, so no anchor set can be trusted."""
    whole = _bumpy(3, half_turn=True)
    posed = trimesh.Trimesh(_bend(whole.vertices, 30) @ _rot([0, 0, 1], 40).T, whole.faces,
                            process=False)
    part, _ = _cut(posed, 0.45)
    assert not partial_match(Keyframe(whole.vertices, whole.faces), part).reliable


def test_estimated_anchors_on_a_part_are_not_landed_on(bent_part, anchored):
    whole, part, _, _ = bent_part
    rng = np.random.default_rng(0)
    pools = [surface_pool(kf, 500, 8, rng) for kf in (whole, part)]
    c = anchored.correspondence
    estimated = pair_data(0, whole, part, *pools, c, estimated=True, partial=True)
    given = pair_data(0, whole, part, *pools, c, estimated=False, partial=True)
    assert not estimated.landed_on and given.landed_on
