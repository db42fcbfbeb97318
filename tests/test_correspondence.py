"""Correspondence estimation: rigid alignment and the spectral matcher, on synthetic shapes."""

import re
from dataclasses import replace

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from core.correspondence import (SAME_FACES, UnreliableMatches, estimate_correspondence,
                                 estimate_pair, match_summary, resolve_correspondences,
                                 rigid_correspondence, spectral_match)
from core.correspondence import figures, spectral
from core.correspondence.functional_map import (area_distortion, map_to_functional,
                                                 nearest_orthogonal, nearest_rows, point_map,
                                                 zoomout)
from core.correspondence.mixed import as_cloud, on_vertices
from core.correspondence.rigid import rigid_alignment
from core.correspondence.spectral import SpectralOptions, reliable
from core.correspondence.surface import Surface, build_surface
from core.keyframes import (InvalidInput, Keyframe, PairCorrespondence, Sequence,
                            same_order_correspondence)
from service_harness import unmatchable_clouds


def _rot(axis, deg):
    return trimesh.transformations.rotation_matrix(np.radians(deg), axis)[:3, :3]


def _creature(subdivisions: int = 4) -> trimesh.Trimesh:
    """A left/right symmetric blob: a body with arms, legs, a head and a nose in front.

    x is left/right, y back/front, z up; only x → −x maps it onto itself, so intrinsic
    descriptors confuse the arms, and nothing else.
    """
    m = trimesh.creation.icosphere(subdivisions=subdivisions)
    v = m.vertices * [0.45, 0.3, 1.0]
    d = m.vertices
    for centre, height, width in (((1, 0, 0.4), 0.7, 0.15), ((-1, 0, 0.4), 0.7, 0.15),  # arms
                                  ((0.5, 0, -1), 0.5, 0.2), ((-0.5, 0, -1), 0.5, 0.2),  # legs
                                  ((0, -1, 0.6), 0.3, 0.15), ((0, 0, 1), 0.4, 0.25)):  # nose, head
        c = np.asarray(centre, float) / np.linalg.norm(centre)
        w = np.exp(-np.sum((d - c) ** 2, axis=1) / (2 * width**2))
        v = v + height * w[:, None] * d
    return trimesh.Trimesh(v, m.faces, process=False)


def _bend(v: np.ndarray, degrees: float) -> np.ndarray:
    """Bend forward about the x axis, more the higher up: close to an isometry."""
    ang = np.radians(degrees) * np.clip(v[:, 2], 0, None)
    out = v.copy()
    out[:, 1] = v[:, 1] * np.cos(ang) - v[:, 2] * np.sin(ang)
    out[:, 2] = v[:, 1] * np.sin(ang) + v[:, 2] * np.cos(ang)
    return out


def _correct(src: np.ndarray, c, diameter: float) -> np.ndarray:
    """Match i → j is right when j sits where i's own copy sits (same vertex order)."""
    return np.linalg.norm(src[c.target] - src[c.source], axis=1) < 0.05 * diameter


def test_small_rigid_motion_is_matched_correctly():
    m = trimesh.creation.capsule(height=1.0, radius=0.2, count=[24, 24])
    src = Keyframe(m.vertices, m.faces)
    tgt = Keyframe(m.vertices @ _rot([0, 1, 0], 10).T + [0.05, 0.02, 0.0], m.faces)
    c = rigid_correspondence(src, tgt)
    assert len(c) > 0.3 * len(m.vertices)
    err = np.linalg.norm(tgt.vertices[c.target] - tgt.vertices[c.source], axis=1)
    assert np.median(err) < 0.03
    assert c.confidence.min() > 0 and c.confidence.max() <= 1


def test_rigid_alignment_never_uses_a_reflection():
    v = _creature().vertices
    mirrored = v * [-1, 1, 1]
    r, _ = rigid_alignment(v, mirrored @ _rot([0, 0, 1], 170).T)
    assert np.linalg.det(r) == pytest.approx(1.0)


def test_a_bent_posed_pair_is_matched_correctly_by_the_spectral_matcher():
    m = _creature()
    src = Keyframe(m.vertices, m.faces)
    tgt = Keyframe(_bend(m.vertices, 40) @ _rot([0, 0, 1], 25).T + [0.3, 0, 0], m.faces)
    match = spectral_match(src, tgt)
    diameter = float(np.linalg.norm(m.extents))
    dense = np.linalg.norm(m.vertices[match.dense] - m.vertices[match.source_rows], axis=1)
    assert np.mean(dense < 0.05 * diameter) > 0.9
    c = match.correspondence
    assert len(c) > 0.2 * len(m.vertices)
    assert np.mean(_correct(m.vertices, c, diameter)) > 0.97
    assert c.confidence.min() > 0 and c.confidence.max() <= 1
    assert match.two_meshes and match.area_distortion < 0.5 and reliable(match)


def test_two_meshes_whose_map_does_not_keep_area_are_refused_and_only_they():
    n = 1000
    kept = PairCorrespondence(np.arange(n // 2), np.arange(n // 2))
    match = spectral.SpectralMatch(kept, np.arange(n), np.arange(n), 0.7, area_distortion=0.9)
    assert reliable(match)  # a cloud pair: the cap was not calibrated on them
    match.two_meshes = True
    with pytest.raises(UnreliableMatches, match=r"far from keeping area \(distortion 0.90\)"):
        spectral.require_reliable(match)
    assert reliable(match, SpectralOptions(max_area_distortion=0.95))
    match.area_distortion = 0.5
    assert reliable(match)


@pytest.mark.parametrize("mesh_side", ["source", "target"])
def test_a_mesh_against_a_bare_cloud_is_matched_on_the_mesh_s_own_vertices(mesh_side):
    # A template mesh against a capture: both are matched as clouds, the matches indexing
    # the mesh's vertices. The embedding is off: it knows human figures, not this creature.
    m = _creature()
    moved = _bend(m.vertices, 40) @ _rot([0, 0, 1], 25).T
    pts, fid = trimesh.sample.sample_surface(trimesh.Trimesh(moved, m.faces, process=False),
                                             3000, seed=1)
    bary = trimesh.triangles.points_to_barycentric(
        trimesh.Trimesh(moved, m.faces, process=False).triangles[fid], pts)
    cloud_vertex = m.faces[fid, np.argmax(bary, axis=1)]  # where each cloud point truly is
    mesh, cloud = Keyframe(m.vertices, m.faces), Keyframe(np.asarray(pts))
    options = SpectralOptions(embedding_weight=0.0)
    if mesh_side == "source":
        match = spectral_match(mesh, cloud, options=options)
        c = match.correspondence
        src_vertex, tgt_vertex = c.source, cloud_vertex[c.target]
        assert c.source.max() < len(m.vertices) and len(np.unique(c.source)) == len(c)
    else:
        match = spectral_match(cloud, mesh, options=options)
        c = match.correspondence
        src_vertex, tgt_vertex = cloud_vertex[c.source], c.target
        assert c.target.max() < len(m.vertices)
    diameter = float(np.linalg.norm(m.extents))
    right = np.linalg.norm(m.vertices[src_vertex] - m.vertices[tgt_vertex], axis=1) \
        < 0.05 * diameter
    assert len(c) > 0.2 * len(match.source_rows)
    assert right.mean() > 0.9, right.mean()
    assert len(match.dense) == len(match.source_rows)


def test_a_mesh_against_a_cloud_keeps_the_sample_draw_that_tears_clearly_less():
    m = _creature(3)
    moved = _bend(m.vertices, 40)
    pts = trimesh.sample.sample_surface(trimesh.Trimesh(moved, m.faces, process=False), 2500,
                                        seed=1)[0]
    mesh, cloud = Keyframe(m.vertices, m.faces), Keyframe(np.asarray(pts))
    one = SpectralOptions(embedding_weight=0.0, mesh_draws=1)
    # Draw k of seed s is the single draw of seed s + 2k.
    first, second = (spectral_match(mesh, cloud, seed=s, options=one) for s in (0, 2))
    both = spectral_match(mesh, cloud, seed=0, options=replace(one, mesh_draws=2))
    assert reliable(first, one) and reliable(second, one)
    chosen = second if second.tear < 0.6 * first.tear else first
    assert first.tear != second.tear            # two draws, two maps
    np.testing.assert_array_equal(both.dense, chosen.dense)
    np.testing.assert_array_equal(both.correspondence.source, chosen.correspondence.source)
    assert both.tear == chosen.tear


def test_a_mesh_against_a_cloud_whose_first_draw_is_refused_is_refused_without_a_second(
        monkeypatch):
    m = _creature(3)
    pts = trimesh.sample.sample_surface(trimesh.Trimesh(_bend(m.vertices, 40), m.faces,
                                                        process=False), 2500, seed=1)[0]
    mesh, cloud = Keyframe(m.vertices, m.faces), Keyframe(np.asarray(pts))
    strict = SpectralOptions(embedding_weight=0.0, mesh_draws=1, min_kept_share=1.0)
    single = spectral_match(mesh, cloud, seed=0, options=strict)
    drawn = []
    monkeypatch.setattr(spectral, "as_cloud",
                        lambda kf, seed: drawn.append(seed) or as_cloud(kf, seed))
    both = spectral_match(mesh, cloud, seed=0, options=replace(strict, mesh_draws=2))
    assert not reliable(both, strict) and drawn == [0, 1]
    np.testing.assert_array_equal(both.dense, single.dense)


def test_matches_of_samples_put_on_vertices_keep_the_most_confident_per_vertex():
    c = PairCorrespondence(np.array([0, 1, 2, 3]), np.array([0, 1, 2, 3]),
                           np.array([0.2, 0.9, 0.5, 0.4]))
    s_vertex = np.array([7, 7, 5, 9])     # samples 0 and 1 stand for vertex 7
    t_vertex = np.array([10, 11, 12, 13])
    kept, dense, rows = on_vertices(c, np.array([3, 2, 1, 0]), np.arange(4), s_vertex, t_vertex)
    assert kept.source.tolist() == [5, 7, 9] and kept.target.tolist() == [12, 11, 13]
    assert kept.confidence.tolist() == [0.5, 0.9, 0.4]
    assert rows.tolist() == [5, 7, 9] and dense.tolist() == [11, 13, 10]


def test_a_turned_copy_is_not_confused_with_its_left_right_flip():
    m = _creature()
    src = Keyframe(m.vertices, m.faces)
    # Turned to face the other way: its left arm is now where the right one was.
    tgt = Keyframe(_bend(m.vertices, 20) @ _rot([0, 0, 1], 180).T, m.faces)
    c = estimate_correspondence(src, tgt)
    arm = np.abs(m.vertices[c.source, 0]) > 0.6
    assert arm.sum() > 20
    same_side = np.sign(m.vertices[c.target[arm], 0]) == np.sign(m.vertices[c.source[arm], 0])
    assert np.mean(same_side) > 0.95


def test_an_orthogonalised_functional_map_of_the_truth_is_the_identity_on_a_copy():
    m = _creature()
    surf = build_surface(Keyframe(m.vertices, m.faces), 30, "shape")
    c = nearest_orthogonal(map_to_functional(surf, surf, np.arange(len(m.vertices)), 30))
    np.testing.assert_allclose(c, np.eye(30), atol=1e-6)
    # Eigenvectors are mass-orthonormal, and the spectrum starts at zero.
    gram = surf.evecs.T @ (surf.mass[:, None] * surf.evecs)
    np.testing.assert_allclose(gram, np.eye(30), atol=1e-6)
    assert abs(surf.evals[0]) < 1e-6 and np.all(np.diff(surf.evals) >= -1e-9)


def test_a_functional_map_fitted_on_some_rows_is_the_least_squares_fit():
    m = _creature()
    surf = build_surface(Keyframe(m.vertices, m.faces), 30, "shape")
    rng = np.random.default_rng(4)
    p = rng.permutation(len(m.vertices))
    for n_rows in (60, 800):  # below 4 × k rows by lstsq, above by the normal equations
        rows = np.sort(rng.choice(len(m.vertices), n_rows, replace=False))
        w = np.sqrt(surf.mass[rows])[:, None]
        truth = np.linalg.lstsq(w * surf.evecs[rows], w * surf.evecs[p[rows]], rcond=None)[0]
        np.testing.assert_allclose(map_to_functional(surf, surf, p[rows], 30, rows), truth,
                                   atol=1e-9)


def test_zoomout_takes_a_blurred_small_map_of_a_copy_to_the_identity_the_surer_in_small_steps():
    m = _creature()
    surf = build_surface(Keyframe(m.vertices, m.faces), 40, "shape")
    identity = np.arange(len(m.vertices))
    diameter = float(np.linalg.norm(m.extents))
    blur = 0.1 * np.random.default_rng(5).standard_normal((12, 12))
    exact = []
    for step in (1, 5, 10):
        c, p = zoomout(surf, surf, np.eye(12) + blur, 40, step)
        assert c.shape == (40, 40)
        near = np.linalg.norm(m.vertices[p] - m.vertices, axis=1) < 0.02 * diameter
        assert np.mean(near) > 0.95
        exact.append(np.mean(p == identity))
    # The trade-off behind SpectralOptions.zoomout_step: fewer, larger steps land less exactly.
    assert exact[0] > 0.99 and exact[0] >= exact[1] >= exact[2]


def test_the_matcher_adds_the_asked_number_of_eigenfunctions_per_zoomout_step(monkeypatch):
    m = _creature()
    src = Keyframe(m.vertices, m.faces)
    tgt = Keyframe(_bend(m.vertices, 20), m.faces)
    steps, real = [], spectral.zoomout

    def recording(s, t, c, k, step=5, src_rows=None, extra=None):
        steps.append(step)
        return real(s, t, c, k, step, src_rows, extra)

    monkeypatch.setattr(spectral, "zoomout", recording)
    match = spectral_match(src, tgt, options=SpectralOptions(zoomout_step=10))
    # Every screened candidate and both final maps (forward and the cycle test's reverse).
    assert len(steps) > 2 and set(steps) == {10}
    assert reliable(match)


def test_area_distortion_is_zero_for_the_identity_and_large_for_a_scrambled_map():
    m = _creature()
    surf = build_surface(Keyframe(m.vertices, m.faces), 30, "shape")
    identity = np.arange(len(m.vertices))
    assert area_distortion(surf, surf, identity) < 1e-6
    # A fold (the left half sent onto the right half, the shape's mirror) keeps no area.
    folded = np.where(m.vertices[:, 0] > 0, identity,
                      cKDTree(m.vertices).query(m.vertices * [-1, 1, 1])[1])
    scrambled = np.random.default_rng(0).permutation(identity)
    assert 0.2 < area_distortion(surf, surf, folded) < area_distortion(surf, surf, scrambled)


def test_nearest_rows_agrees_with_a_k_d_tree_in_high_dimension():
    rng = np.random.default_rng(3)
    # Rows far from the origin compared with their spacing (a spectral embedding's constant
    # first column is such an offset, far milder); queries close to the points, so that
    # neighbours nearly tie. Single precision without centring loses the differences here.
    points = rng.standard_normal((3000, 60)) * 0.05 + 1000.0
    queries = points[rng.integers(0, 3000, 2500)] + rng.standard_normal((2500, 60)) * 0.01
    _, truth = cKDTree(points).query(queries)  # 2,500 queries: more than one block of rows
    found = nearest_rows(queries, points)
    # Single precision may swap only near-ties: then both are (almost) equally near.
    d_found = np.linalg.norm(points[found] - queries, axis=1)
    d_truth = np.linalg.norm(points[truth] - queries, axis=1)
    assert np.mean(found == truth) > 0.99
    np.testing.assert_allclose(d_found, d_truth, rtol=1e-3)


def test_normals_beside_the_spectral_rows_tell_apart_points_those_rows_cannot():
    # Points 0 and 1 share a spectral row, as a limb's front and back can under a map that
    # turns the limb about its axis; their normals differ, and the target has them swapped.
    rows = np.array([[1.0, 0.5], [1.0, 0.5], [1.0, -0.5]])
    normals = np.array([[0.0, 1.0, 0.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]])

    def surface(n: np.ndarray) -> Surface:
        return Surface(np.zeros((3, 3)), n, np.full(3, 1 / 3), np.zeros(2), rows,
                       np.zeros((3, 1), np.int64), 1.0)

    src, tgt = surface(normals), surface(normals[[1, 0, 2]])
    alone = point_map(src, tgt, np.eye(2))
    assert alone[0] == alone[1]  # the spectral rows alone send both to one point
    beside = point_map(src, tgt, np.eye(2), extra=(0.3 * src.normals, 0.3 * tgt.normals))
    assert beside.tolist() == [1, 0, 2]


def test_a_cloud_pair_is_matched_again_with_normals_turned_by_its_first_map(monkeypatch):
    m = _creature()
    turn_truth = _rot([0, 0, 1], 20)
    src = Keyframe(m.vertices, None)
    tgt = Keyframe(_bend(m.vertices, 10) @ turn_truth.T + [0.2, 0, 0], None)
    turns, starts = [], []
    finish, start = spectral._finish, spectral._start

    def finishing(prep, options, begun, turn):
        turns.append(turn)
        return finish(prep, options, begun, turn)

    def starting(prep, options, embedded):
        starts.append(prep)
        return start(prep, options, embedded)

    monkeypatch.setattr(spectral, "_finish", finishing)
    monkeypatch.setattr(spectral, "_start", starting)
    match = spectral_match(src, tgt)
    second = [t for t in turns if t is not None]
    assert second and len(second) == len(turns) // 2  # every candidate, matched again
    assert len(starts) == len(second)  # ... from the start its first map had
    # The first map's matches imply the turn between the keyframes (the bend adds a little).
    assert np.degrees(np.arccos((np.trace(second[0] @ turn_truth.T) - 1) / 2)) < 10
    diameter = float(np.linalg.norm(m.extents))
    assert np.mean(_correct(m.vertices, match.correspondence, diameter)) > 0.95
    # Two meshes are matched once: their basis needs no help.
    turns.clear()
    spectral_match(Keyframe(m.vertices, m.faces), Keyframe(tgt.vertices, m.faces))
    assert turns and all(t is None for t in turns)


def test_the_second_mapping_checks_its_cycle_with_the_same_normals(monkeypatch):
    # Two poses of a procedural figure, independent samples: the normals mend the forward
    # map where a limb's spectral rows alone leave its front and back unsure, and a reverse
    # map without them would undo that and fail the points they mended in the cycle test.
    rng = np.random.default_rng(2)
    fig = figures.random_figure(rng)
    a, b = (figures.sample_surface(fig, figures.random_pose(rng, 1.0), 3000, rng)
            for _ in range(2))
    src, tgt = Keyframe(a.points, None), Keyframe(b.points, None)
    with_normals = spectral_match(src, tgt)
    zoomout, guided = spectral.zoomout, {}

    def reverse_without_normals(s, t, c, k, step=5, src_rows=None, extra=None):
        if extra is not None and guided.get("target") is s:
            extra = None
        elif extra is not None:
            guided["target"] = t
        return zoomout(s, t, c, k, step, src_rows, extra)

    monkeypatch.setattr(spectral, "zoomout", reverse_without_normals)
    without = spectral_match(src, tgt)
    np.testing.assert_array_equal(with_normals.dense, without.dense)  # the same forward map
    kept = with_normals.correspondence
    assert len(kept) > 1.1 * len(without.correspondence)
    apart = np.linalg.norm(b.canonical[kept.target] - a.canonical[kept.source], axis=1)
    assert np.mean(apart < 0.05 * np.linalg.norm(np.ptp(figures.REST, axis=0))) > 0.9


def test_point_clouds_get_a_connected_basis_and_outward_normals():
    m = _creature()
    pts, fid = trimesh.sample.sample_surface(m, 3000, seed=0)
    surf = build_surface(Keyframe(np.asarray(pts)), 20, "cloud")
    assert surf.evals[1] > 1e-3  # one connected piece: a single zero eigenvalue
    agree = np.einsum("ij,ij->i", surf.normals, m.face_normals[fid]) > 0
    assert agree.mean() > 0.9


@pytest.mark.parametrize("bad, message", [
    (np.zeros((1, 3)), "at least"),
    (np.full((50, 3), np.nan), "NaN"),
])
def test_bad_inputs_are_refused_with_a_clear_error(bad, message):
    ok = Keyframe(np.random.default_rng(0).normal(size=(300, 3)))
    with pytest.raises(InvalidInput, match=message):
        estimate_correspondence(Keyframe(bad), ok)
    with pytest.raises(InvalidInput, match=message):
        estimate_correspondence(ok, Keyframe(bad))


def test_a_shape_in_many_fragments_is_refused():
    rng = np.random.default_rng(0)
    pieces = [trimesh.creation.icosphere(subdivisions=1, radius=0.05).apply_translation(
        rng.uniform(-1, 1, 3) * 3) for _ in range(40)]
    frag = trimesh.util.concatenate(pieces)
    whole = _creature()
    with pytest.raises(InvalidInput, match="disconnected"):
        estimate_correspondence(Keyframe(frag.vertices, frag.faces),
                                Keyframe(whole.vertices, whole.faces))


def test_estimation_is_deterministic_so_a_resumed_job_sees_the_same_matches():
    m = _creature()
    src = Keyframe(m.vertices, m.faces)
    tgt = Keyframe(_bend(m.vertices, 30), m.faces)
    a, b = estimate_correspondence(src, tgt, seed=3), estimate_correspondence(src, tgt, seed=3)
    np.testing.assert_array_equal(a.source, b.source)
    np.testing.assert_array_equal(a.target, b.target)
    np.testing.assert_allclose(a.confidence, b.confidence)


def test_a_large_mesh_is_matched_on_a_decimated_copy_and_indexed_in_the_original():
    m = _creature(subdivisions=5)  # 10,242 vertices: above the matching size
    src = Keyframe(m.vertices, m.faces)
    tgt = Keyframe(_bend(m.vertices, 20), m.faces)
    c = estimate_correspondence(src, tgt)
    assert c.source.max() < len(m.vertices) and len(np.unique(c.source)) == len(c)
    assert np.mean(_correct(m.vertices, c, float(np.linalg.norm(m.extents)))) > 0.97


def test_the_match_summary_says_where_each_pair_s_matches_came_from():
    kfs = [Keyframe(np.random.default_rng(i).standard_normal((30, 3))) for i in range(4)]
    given = PairCorrespondence(np.arange(10), np.arange(10), np.full(10, 0.5))
    before = Sequence(kfs, correspondences=[given, None, PairCorrespondence.none()]).validated()
    estimated = PairCorrespondence(np.arange(5), np.arange(5), np.array([1.0, 1, 1, 0, 0]))
    after = Sequence(before.keyframes, before.times,
                     [before.correspondences[0], estimated, before.correspondences[2]])
    # Only estimated matches name the method that found them.
    methods = {0: "rigid", 1: "spectral map"}
    assert [m.to_dict() for m in match_summary(before, after, methods=methods)] == [
        {"pair": 0, "origin": "given", "count": 10, "mean_confidence": 0.5, "reason": None,
         "method": None, "note": None},
        {"pair": 1, "origin": "estimated", "count": 5, "mean_confidence": 0.6, "reason": None,
         "method": "spectral map", "note": None},
        {"pair": 2, "origin": "none", "count": 0, "mean_confidence": None, "reason": None,
         "method": None, "note": None}]


def test_meshes_left_to_estimation_that_share_their_triangles_are_told_of_same_order():
    m = trimesh.creation.icosphere(subdivisions=1)
    moved = Keyframe(m.vertices * 1.1, m.faces)
    shuffled = np.random.default_rng(0).permutation(len(m.faces))
    kfs = [Keyframe(m.vertices, m.faces), moved, Keyframe(m.vertices, m.faces[shuffled]),
           Keyframe(m.vertices), moved]
    seq = Sequence(kfs, correspondences=[None, None, None, None]).validated()
    resolved = Sequence(seq.keyframes, seq.times, [PairCorrespondence.none()] * 4)
    notes = [s.note for s in match_summary(seq, resolved)]
    # Same triangles: told. Other triangles, or a cloud: nothing to say.
    assert notes == [SAME_FACES, None, None, None]
    assert '"same_order"' in SAME_FACES
    # Matches the client gave need no advice, whatever the triangles.
    exact = same_order_correspondence(*kfs[:2])
    given = Sequence(kfs[:2], correspondences=[exact]).validated()
    assert match_summary(given, given)[0].note is None


def _unmatchable_pair() -> list[Keyframe]:
    return [Keyframe(pts) for pts in unmatchable_clouds()]


def test_a_pair_without_trustworthy_matches_is_trained_without_them_and_says_why():
    given = Sequence(_unmatchable_pair(), correspondences=[None]).validated()
    resolved, reasons, methods = resolve_correspondences(given)
    assert len(resolved.correspondences[0]) == 0 and methods == {}
    assert re.search(r"only \d+ of 642 matches passed the consistency checks", reasons[0])
    (summary,) = match_summary(given, resolved, reasons, methods)
    assert (summary.origin, summary.count, summary.reason) == ("none", 0, reasons[0])
    assert summary.method is None


def test_each_estimate_names_the_path_that_found_its_matches():
    m = _creature()
    posed = estimate_pair(Keyframe(m.vertices, m.faces),
                          Keyframe(_bend(m.vertices, 30), m.faces))
    assert posed.method == "spectral map" and posed.refusal is None and posed.anchors is None
    assert posed.correspondence is posed.spectral.correspondence
    small = Keyframe(np.random.default_rng(0).normal(size=(150, 3)))
    rigid = estimate_pair(small, Keyframe(small.vertices + [0.01, 0.0, 0.0]))
    assert rigid.method == "rigid" and rigid.spectral is None and len(rigid.correspondence)
    # Refused, and not a whole against a part: the spectral map is kept for scoring, and
    # the matches alone are refused with the same reason.
    refused = estimate_pair(*_unmatchable_pair())
    assert refused.correspondence is None and refused.method is None
    assert refused.anchors is None and not reliable(refused.spectral)
    assert "passed the consistency checks" in refused.refusal.why
    with pytest.raises(UnreliableMatches, match=re.escape(refused.refusal.why)):
        estimate_correspondence(*_unmatchable_pair())


def test_a_caller_who_asks_for_it_gets_the_refusal_instead():
    given = Sequence(_unmatchable_pair(), correspondences=[None]).validated()
    with pytest.raises(UnreliableMatches, match="could not estimate reliable correspondences"):
        resolve_correspondences(given, refuse_unreliable=True)


def test_traded_legs_swap_sides_below_the_hips_only():
    canonical = np.array([[0.1, 0.0, 0.2], [-0.1, 0.05, 0.44], [0.2, 0.0, 0.46], [-0.3, 0, 0.9]])
    traded = spectral._legs_traded(canonical)
    np.testing.assert_array_equal(traded[:, 0], [-0.1, 0.1, 0.2, -0.3])
    np.testing.assert_array_equal(traded[:, 1:], canonical[:, 1:])


def _view(n: int = 600, seed: int = 0) -> Keyframe:
    """A half sphere with outward normals: one-sided, as a depth view is."""
    rng = np.random.default_rng(seed)
    d = rng.standard_normal((n, 3))
    d[:, 1] = -np.abs(d[:, 1])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return Keyframe(d, None, d.copy())


def _sphere_cloud(n: int = 600, seed: int = 0) -> Keyframe:
    """A unit sphere's cloud with outward normals: a closed surface."""
    d = np.random.default_rng(seed).standard_normal((n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return Keyframe(d, None, d.copy())


def _map_moving(source: Keyframe, target: Keyframe, shift: int, kept: int,
                agreement: float = 0.9) -> spectral.SpectralMatch:
    """A map sending source point i to target point i + shift, keeping its first ``kept``."""
    n = len(source.vertices)
    dense = (np.arange(n) + shift) % len(target.vertices)
    corr = PairCorrespondence(np.arange(kept), dense[:kept], np.ones(kept))
    return spectral.SpectralMatch(corr, dense, np.arange(n), 1.0, agreement, 0.1)


def test_two_views_keep_the_trusted_map_that_moves_the_points_less(monkeypatch):
    source, target = _view(seed=1), _view(seed=1)  # the same view: the identity moves least
    asked = []

    def mapping(src, tgt, seed, options, trades):
        asked.extend(trades)
        if maps is None:  # a map of whatever it is given
            return [_map_moving(src, tgt, 0, len(src.vertices) // 2) for _ in trades]
        return [maps[trade] for trade in trades]

    monkeypatch.setattr(spectral, "_maps", mapping)
    still, moved = _map_moving(source, target, 0, 300), _map_moving(source, target, 7, 300)
    for maps, expected in (({False: moved, True: still}, still),    # traded: moves less
                           ({False: still, True: moved}, still),    # as embedded: moves less
                           # the traded map moves less but the gate refuses it
                           ({False: moved, True: _map_moving(source, target, 0, 10)}, moved),
                           # the gate trusts neither: the map as embedded, refused
                           ({False: _map_moving(source, target, 7, 300, agreement=0.2),
                             True: _map_moving(source, target, 0, 300, agreement=0.2)}, None)):
        asked.clear()
        got = spectral_match(source, target)
        assert asked == [False, True]
        assert got is (expected or maps[False])
    # A whole against a view is matched on what the view's camera saw of it: two views too.
    maps = None
    asked.clear()
    whole = _sphere_cloud(seed=2)
    match = spectral_match(whole, target)
    assert asked == [False, True]
    assert len(match.source_rows) < len(whole.vertices)  # the seen part only
    # Off, there is one mapping only, for two views and for a whole against a view.
    asked.clear()
    off = SpectralOptions(trade_view_legs=False)
    spectral_match(source, target, options=off)
    spectral_match(whole, target, options=off)
    assert asked == [False, False]


def test_two_whole_clouds_take_the_traded_legs_only_where_they_tear_less(monkeypatch):
    source, target = _sphere_cloud(seed=3), _sphere_cloud(seed=4)
    asked = []

    def mapping(src, tgt, seed, options, trades):  # lazy, as ``_maps`` is
        for trade in trades:
            asked.append(trade)
            yield maps[trade]

    def a_map(distortion: float, tear: float, kept: int = 300) -> spectral.SpectralMatch:
        return replace(_map_moving(source, target, 0, kept), area_distortion=distortion,
                       tear=tear)

    monkeypatch.setattr(spectral, "_maps", mapping)
    embedded = a_map(0.4, 0.003)
    for traded, expected in ((a_map(0.3, 0.002), "traded"),        # tears less
                             (a_map(0.5, 0.002), "traded"),        # keeps area worse: no matter
                             (a_map(0.3, 0.004), "embedded"),      # keeps area, tears more
                             (a_map(0.3, 0.003), "embedded"),      # tears as much
                             (a_map(0.3, 0.002, kept=10), "embedded")):  # refused by the gate
        maps = {False: embedded, True: traded}
        asked.clear()
        got = spectral_match(source, target)
        assert asked == [False, True]
        assert got is (traded if expected == "traded" else embedded)
    # The map as embedded refused: the traded one could not rescue the pair, so is not made.
    maps = {False: a_map(0.4, 0.003, kept=10), True: a_map(0.3, 0.002)}
    asked.clear()
    assert spectral_match(source, target) is maps[False]
    assert asked == [False]
    asked.clear()
    maps = {False: embedded}
    assert spectral_match(source, target, options=SpectralOptions(trade_whole_legs=False)) \
        is embedded
    assert asked == [False]
    # A cut cloud is not whole (its mean normal 0.2 long, neither closed nor a view): once.
    cut = target.vertices[target.vertices[:, 2] > -0.6]
    asked.clear()
    spectral_match(source, Keyframe(cut, None, cut.copy()))
    assert asked == [False]
