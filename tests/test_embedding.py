"""The learned embedding's training data (procedural figures), its weights and its matcher."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh
from scipy.spatial import cKDTree

from core.correspondence import UnreliableMatches, estimate_correspondence, figures
from core.correspondence.canonical import canonical_match, pair_frames
from core.correspondence.embedding import WEIGHTS, EdgeConv, embed, knn, load_network
from core.correspondence.spectral import SpectralOptions, require_reliable, spectral_match
from core.correspondence.views import openness, seen_from, surface_kind
from core.keyframes import Keyframe
from core.normals import oriented_normals

ROOT = Path(__file__).resolve().parents[1]


def test_figure_samples_lie_on_the_union_of_the_posed_capsules():
    rng = np.random.default_rng(7)
    fig, pose = figures.random_figure(rng), figures.random_pose(rng)
    s = figures.sample_surface(fig, pose, 3000, rng)
    assert len(s.points) == 3000
    np.testing.assert_allclose(figures.inside_ratio(fig, pose, s.points), 1.0, atol=1e-6)
    assert np.all(np.abs(np.linalg.norm(s.normals, axis=1) - 1) < 1e-9)


def test_figure_meshes_are_closed_outward_and_on_the_union_of_the_capsules():
    rng = np.random.default_rng(17)
    fig, pose = figures.random_figure(rng), figures.random_pose(rng)
    verts, faces = figures.surface_mesh(fig, pose, spacing=0.015)
    mesh = trimesh.Trimesh(verts, faces, process=False)
    assert mesh.is_watertight and mesh.volume > 0       # closed, faces facing out
    # Marching cubes interpolates a field that is not a distance: on the surface to a few %.
    assert np.quantile(np.abs(figures.inside_ratio(fig, pose, verts) - 1.0), 0.99) < 0.1
    samples = figures.sample_surface(fig, pose, 4000, rng)
    gap, _ = cKDTree(verts).query(samples.points)
    assert np.quantile(gap, 0.99) < 0.015               # and it covers the whole figure


def test_canonical_positions_are_the_reference_figure_at_rest_whatever_the_pose():
    rng = np.random.default_rng(8)
    ref = figures.reference_figure()
    rest = figures.sample_surface(ref, figures.random_pose(rng, spread=0.0), 4000, rng)
    np.testing.assert_allclose(rest.canonical, rest.points, atol=1e-9)
    posed = figures.sample_surface(figures.random_figure(rng), figures.random_pose(rng), 4000, rng)
    assert np.abs(posed.points - posed.canonical).max() > 0.1   # it did move
    gap, _ = cKDTree(rest.canonical).query(posed.canonical)
    assert np.quantile(gap, 0.95) < 0.02                       # onto the same rest surface


def test_partial_views_keep_part_of_the_points():
    rng = np.random.default_rng(9)
    s = figures.sample_surface(figures.random_figure(rng), figures.random_pose(rng), 5000, rng)
    cut = figures.plane_cut(s, rng)
    assert 0.5 * len(s.points) < len(cut.points) < 0.95 * len(s.points)
    seen = figures.depth_view(s, rng)
    assert 0.1 * len(s.points) < len(seen.points) < 0.7 * len(s.points)
    boxed = figures.add_object(s, rng, 300)
    assert boxed.is_object.sum() == 300
    np.testing.assert_allclose(boxed.canonical[boxed.is_object], np.tile(
        figures.OBJECT_EMBEDDING, (300, 1)))


def test_an_edge_convolution_is_its_mlp_on_every_edge_maximised_over_the_neighbours():
    # The layer applies its linear map per point, not per edge; the sum must be the same.
    torch.manual_seed(0)
    conv = EdgeConv(5, 8)
    x = torch.randn(2, 50, 5)
    idx = knn(x, 6)
    nb = x[torch.arange(2)[:, None, None], idx]
    xi = x.unsqueeze(2).expand_as(nb)
    direct = conv.mlp(torch.cat([xi, nb - xi], dim=-1)).amax(dim=2)
    torch.testing.assert_close(conv(x, idx), direct)
    assert (idx[..., 0] == torch.arange(50)).all()  # each point is its own nearest


def test_weights_whose_checksum_does_not_match_are_refused(tmp_path):
    bad = tmp_path / "body_embedding.pt"
    shutil.copy(WEIGHTS, bad)
    bad.with_suffix(".sha256").write_text("0" * 64 + "  body_embedding.pt\n")
    with pytest.raises(RuntimeError, match="checksum"):
        load_network.__wrapped__(bad)


def test_the_training_script_writes_weights_the_loader_accepts(tmp_path):
    sys.path.insert(0, str(ROOT / "scripts"))
    try:
        import train_embedding
    finally:
        sys.path.remove(str(ROOT / "scripts"))
    out = tmp_path / "w.pt"
    train_embedding.main(["--minutes", "0.01", "--batch", "1", "--width", "8", "--out", str(out)])
    net = load_network.__wrapped__(out)
    pts = np.random.default_rng(0).normal(size=(2000, 3)) * [0.2, 0.1, 0.8]
    assert embed(pts, "z", 1.7, net=net).shape == (2000, 3)


def test_the_mesh_gate_calibration_cuts_meshes_cleanly_and_scores_a_pair(capsys):
    sys.path.insert(0, str(ROOT / "scripts"))
    try:
        import calibrate_kept_share as cal
    finally:
        sys.path.remove(str(ROOT / "scripts"))
    rng = np.random.default_rng(3)
    fig, pose = figures.random_figure(rng), figures.random_pose(rng)
    verts, faces, canonical = cal.posed_mesh(fig, pose, 0.02, rng)
    cut_v, cut_f, cut_c = cal.cut_by_plane(verts, faces, canonical, rng)
    assert 0.5 * len(verts) < len(cut_v) < len(verts) and cut_f.max() == len(cut_v) - 1
    # Every kept vertex is one of the whole mesh's, with its canonical position.
    gap, rows = cKDTree(verts).query(cut_v)
    assert gap.max() == 0.0 and np.array_equal(cut_c, canonical[rows])
    cal.main(["--pairs", "1", "--spacing", "0.03", "--kinds", "whole"])
    out = capsys.readouterr().out
    assert "| 0 | whole |" in out and "| 0.00 | no | 1 of 1 |" in out
    assert "| 0.00 | yes |" in out  # the same pairs behind the two-mesh distortion cap


def test_the_partial_calibration_matches_a_cut_pair_as_the_service_does_and_tallies_it(capsys):
    sys.path.insert(0, str(ROOT / "scripts"))
    try:
        import calibrate_partial as cal
    finally:
        sys.path.remove(str(ROOT / "scripts"))
    cal.main(["--pairs", "1", "--inputs", "mesh", "--spacing", "0.03", "--seed", "7"])
    out = capsys.readouterr().out
    row = next(line for line in out.splitlines() if line.startswith("| 0 | mesh | one |"))
    assert row.split("|")[5].strip() in ("spectral map", "anchors", "refused",
                                         "refused (anchors too)")
    (tally,) = [line for line in out.splitlines() if line.startswith("| mesh | one |")]
    assert sum(int(c) for c in tally.strip("|").split("|")[2:]) == 1  # the one pair, once


def test_two_poses_of_a_figure_are_matched_through_canonical_positions():
    """On the distribution it was trained on; the benchmark bodies are another matter."""
    rng = np.random.default_rng(12345)  # streams the training script never draws
    fig = figures.random_figure(rng)
    a = figures.sample_surface(fig, figures.random_pose(rng, spread=0.5), 4000, rng)
    b = figures.sample_surface(fig, figures.random_pose(rng, spread=0.5), 4000, rng)
    m = canonical_match(Keyframe(a.points), Keyframe(b.points))
    right = np.linalg.norm(b.canonical[m.dense] - a.canonical[m.source_rows], axis=1) < 0.05
    kept = np.linalg.norm(b.canonical[m.correspondence.target]
                          - a.canonical[m.correspondence.source], axis=1) < 0.05
    # Measured with the shipped weights: 98.8% right, 98.8% of the 3,830 kept.
    assert right.mean() > 0.9 and kept.mean() > 0.9
    assert len(m.correspondence) > 0.5 * len(a.points)


def _posed_pair(seed: int, n: int = 4000, spread: float = 0.6):
    rng = np.random.default_rng(seed)
    fig = figures.random_figure(rng)
    a = figures.sample_surface(fig, figures.random_pose(rng, spread=spread), n, rng)
    b = figures.sample_surface(fig, figures.random_pose(rng, spread=spread), n, rng)
    turn = figures.rotation(2, rng.uniform(0, 2 * np.pi))  # one capture, turned any way
    return a, b, turn


def _right(a, b, corr) -> np.ndarray:
    return np.linalg.norm(a.canonical[corr.source] - b.canonical[corr.target], axis=1) < 0.05


def test_the_default_estimator_matches_two_bare_clouds_of_a_posed_figure():
    # The path a client who uploads two bare clouds gets: spectral matching with the
    # embedding beside the WKS, and its agreement gate.
    a, b, turn = _posed_pair(2024)
    corr = estimate_correspondence(Keyframe(a.points @ turn.T), Keyframe(b.points @ turn.T))
    right = _right(a, b, corr)
    assert len(corr) > 0.15 * len(a.points), len(corr)
    assert right.mean() > 0.85, right.mean()


def test_a_bare_cloud_gets_one_map_whoever_estimated_its_normals():
    # Training estimates a cloud's normals on all its points for the SDF fit and passes them
    # on; the benchmark passes the bare cloud. Both must score the same map, also when the
    # cloud is larger than the working size and so is subsampled before matching.
    a, b, turn = _posed_pair(77, n=3000)
    options = SpectralOptions(sizes=(2000,))
    bare = [Keyframe(x.points @ turn.T) for x in (a, b)]
    with_normals = [Keyframe(k.vertices, None, oriented_normals(k.vertices)) for k in bare]
    m1 = spectral_match(*bare, seed=0, options=options)
    m2 = spectral_match(*with_normals, seed=0, options=options)
    np.testing.assert_array_equal(m1.dense, m2.dense)
    np.testing.assert_array_equal(m1.correspondence.source, m2.correspondence.source)
    assert m1.agreement == m2.agreement and len(m1.correspondence) > 0


def test_a_figure_that_turned_between_its_keyframes_is_matched_at_a_turn_for_each():
    # A subject turns between keyframes (73–79° between the first and last keys of the
    # benchmark's capture): with one turn for both, one keyframe is out of the ±25° the
    # network was trained on, whatever the turn.
    a, b, turn = _posed_pair(2024)
    turned = turn @ figures.rotation(2, np.deg2rad(80))
    src, tgt = a.points @ turn.T, b.points @ turned.T
    frames = pair_frames(src, tgt)
    assert frames[0].yaw == frames[0].target_yaw and len(frames) == 2
    # The second frame turns the target back by the 80° (to the nearest of the 8 turns).
    miss = np.angle(np.exp(1j * (frames[1].target_yaw - frames[1].yaw + np.deg2rad(80))))
    assert abs(miss) <= np.deg2rad(22.5 + 1e-6), np.rad2deg(miss)
    corr = estimate_correspondence(Keyframe(src), Keyframe(tgt))
    assert len(corr) > 0.15 * len(a.points), len(corr)
    assert _right(a, b, corr).mean() > 0.85, _right(a, b, corr).mean()


def test_plane_cut_copies_are_matched_on_their_overlap_or_refused_never_wrong():
    # Partial shapes are the embedding's weak side (scripts/calibrate_agreement.py: the cut
    # pairs are the least right): what the gate must guarantee is that those it lets through
    # are right. Measured with the shipped weights: agreement 0.47 / 0.16 / 0.17 (52.0 / 47.1
    # / 36.8% right, refused) and 0.63 (94.5% right, kept).
    outcomes = []
    for seed, cut in ((77, 5), (78, 6), (79, 7), (80, 8)):
        a, b, turn = _posed_pair(seed, spread=0.3)
        b = figures.plane_cut(b, np.random.default_rng(cut))
        match = spectral_match(Keyframe(a.points @ turn.T), Keyframe(b.points @ turn.T))
        try:
            require_reliable(match)
        except UnreliableMatches:
            outcomes.append("refused")
            continue
        assert _right(a, b, match.correspondence).mean() > 0.8, seed
        assert len(match.correspondence) > 0.1 * len(b.points)
        outcomes.append("matched")
    assert "matched" in outcomes, outcomes


def _whole_and_view(seed: int):
    """A figure as a whole cloud in one pose, and what one depth camera saw of another."""
    rng = np.random.default_rng(seed)
    fig = figures.random_figure(rng)
    a = figures.sample_surface(fig, figures.random_pose(rng, spread=0.5), 4000, rng)
    b = figures.sample_surface(fig, figures.random_pose(rng, spread=0.5), 8000, rng)
    b = figures.depth_view(b, rng)
    return a, b, figures.rotation(2, rng.uniform(0, 2 * np.pi))


@pytest.mark.parametrize("view_first", [False, True])
def test_a_whole_cloud_against_a_depth_view_is_matched_on_what_the_camera_saw(view_first):
    # A template against a scan, and a scan against a template. The whole side is cut to
    # what a camera where the view's normals point would see, and the two views are matched
    # (measured on this pair: 99.9% of 788 kept matches right, 91.5% of 1,512 the other way
    # round; on the whole cloud 37.9% of 496, refused).
    a, b, turn = _whole_and_view(100)
    whole, view = Keyframe(a.points @ turn.T), Keyframe(b.points @ turn.T)
    normals = [oriented_normals(k.vertices) for k in (whole, view)]
    assert [surface_kind(n) for n in normals] == ["whole", "view"]
    if view_first:
        match = spectral_match(view, whole)
        require_reliable(match)
        assert match.dense.max() < len(a.points)
        assert len(np.unique(match.dense)) < 0.8 * len(a.points)  # the unseen back unused
        assert _right(b, a, match.correspondence).mean() > 0.85
    else:
        match = spectral_match(whole, view)
        require_reliable(match)
        assert len(match.source_rows) < 0.8 * len(a.points)  # the unseen back is left out
        assert match.source_rows.max() < len(a.points)
        assert _right(a, b, match.correspondence).mean() > 0.9


def test_a_camera_far_along_a_sphere_s_view_sees_the_half_facing_it():
    rng = np.random.default_rng(0)
    p = rng.normal(size=(4000, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    seen = seen_from(p, p, np.array([0.0, 0.0, 20.0]))
    assert 0.4 < seen.mean() < 0.55
    assert (p[seen, 2] > -0.05).all()
    assert openness(p) < 0.05 and openness(p[seen]) > 0.45
    assert surface_kind(p) == "whole" and surface_kind(p[seen]) == "view"
    # A sphere less the cap below a plane is neither: its normals only partly cancel.
    assert surface_kind(p[p[:, 2] > -0.6]) == "cut"


def test_clouds_the_embedding_disagrees_with_are_refused_with_the_reason():
    # Two unrelated shapes: whatever map comes out, it is not the embedding's.
    rng = np.random.default_rng(3)
    sphere = rng.normal(size=(3000, 3))
    sphere = 0.3 * sphere / np.linalg.norm(sphere, axis=1, keepdims=True)
    a, _, _ = _posed_pair(9)
    match = spectral_match(Keyframe(a.points), Keyframe(sphere))
    with pytest.raises(UnreliableMatches) as info:
        require_reliable(match)
    assert "could not estimate reliable correspondences" in str(info.value)


def test_two_meshes_are_matched_without_the_embedding():
    # The body meshes are matched 97-100% right on their basis alone: nothing to add there.
    m = trimesh.creation.icosphere(subdivisions=3)
    match = spectral_match(Keyframe(m.vertices, m.faces), Keyframe(m.vertices * 1.1, m.faces))
    assert match.agreement is None


def test_the_validation_script_scores_weights_on_reproducible_held_out_figures():
    sys.path.insert(0, str(ROOT / "scripts"))
    try:
        import validate_embedding
    finally:
        sys.path.remove(str(ROOT / "scripts"))
    first, again = (validate_embedding.held_out(4, 7000) for _ in range(2))
    for (view, p, c), (view2, p2, c2) in zip(first, again):
        assert view == view2 and view in ("whole", "cut", "depth")
        np.testing.assert_array_equal(p, p2)
    rows = validate_embedding.score(WEIGHTS, first)
    assert sum(n for n, *_ in rows.values()) == 4
    for n, median, within, within_fine in rows.values():
        # The shipped weights on figures like those they were trained on: a few % of the
        # reference height (measured 0.024-0.039 median over 60 clouds).
        assert 0 < median < 0.1 and 0 <= within_fine <= within <= 1
