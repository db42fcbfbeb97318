"""Landing: carried points reach the matches the flow was trained on, against a known flow."""

import numpy as np
import torch
import trimesh
from scipy.spatial import cKDTree

from core import artifact
from core.advect import advect
from core.config import TrainConfig
from core.keyframes import Keyframe, Normalisation
from core.landing import PairLanding, fit_pair, on_mesh
from core.model import FourDeformNet, ShapeModel, Timeline
from core.sampling import PairData, surface_pool
from core.train import fit_landing

SHIFT = np.array([0.2, -0.1, 0.05])


def _still_model_of_a_shifted_cloud(n: int = 600) -> ShapeModel:
    """V ≡ 0, but keyframe 1 is keyframe 0 moved by SHIFT: the flow misses every target."""
    net = FourDeformNet(2, TrainConfig())
    with torch.no_grad():
        net.velocity.linears[-1].weight.zero_()
        net.velocity.linears[-1].bias.zero_()
    pts = np.random.default_rng(0).normal(size=(n, 3)) * 0.2
    kfs = [Keyframe(pts), Keyframe(pts + SHIFT)]
    return ShapeModel(net, Timeline(np.array([0.0, 2.0])), Normalisation(np.zeros(3), 1.0),
                      kfs, TrainConfig())


def _matches(model: ShapeModel, rows: np.ndarray) -> list[PairData]:
    t = lambda a: torch.as_tensor(a, dtype=torch.float32)  # noqa: E731
    src, tgt = model.keyframes[0].vertices[rows], model.keyframes[1].vertices[rows]
    return [PairData(0, None, None, t(src), t(tgt), t(np.ones(len(rows))))]


def test_matched_points_land_on_their_targets_and_move_halfway_at_mid_pair():
    model = _still_model_of_a_shifted_cloud()
    src = model.keyframes[0].vertices
    assert np.allclose(advect(model, src, 0.0, 2.0), src, atol=1e-6)   # the flow alone
    model.landing = fit_landing(model, _matches(model, np.arange(len(src))))
    np.testing.assert_allclose(model.landing[0].forward, np.tile(SHIFT, (len(src), 1)),
                               atol=1e-6)
    landed = advect(model, src, 0.0, 2.0)
    assert np.abs(landed - (src + SHIFT)).max() < 1e-5          # every point is an anchor
    half = advect(model, src, 0.0, 1.0)
    assert np.abs(half - (src + 0.5 * SHIFT)).max() < 1e-5
    back = advect(model, src + SHIFT, 2.0, 0.0)                          # and backward
    assert np.abs(back - src).max() < 1e-5
    # Beyond the last keyframe, points leaving it are the flow's alone (V ≡ 0: they stay).
    assert np.allclose(advect(model, src + SHIFT, 2.0, 2.5), src + SHIFT, atol=1e-6)


def test_sparse_matches_carry_their_neighbours_and_fade_far_from_every_anchor():
    model = _still_model_of_a_shifted_cloud()
    src = model.keyframes[0].vertices
    anchors = np.arange(0, len(src), 10)                                  # 10% of the points
    model.landing = fit_landing(model, _matches(model, anchors))
    others = np.setdiff1d(np.arange(len(src)), anchors)
    near = advect(model, src[others], 0.0, 2.0)
    err = np.linalg.norm(near - (src[others] + SHIFT), axis=1)
    assert np.median(err) < 0.2 * np.linalg.norm(SHIFT)
    far = np.array([[5.0, 5.0, 5.0]])
    assert np.allclose(advect(model, far, 0.0, 2.0), far, atol=1e-6)


def test_an_estimated_anchor_far_off_the_typical_residual_is_not_obeyed():
    rng = np.random.default_rng(1)
    src = rng.normal(size=(200, 3))
    carried = src + 0.01
    tgt = carried.copy()
    tgt[7] += 3.0                                       # a wrong match the flow ignored
    pl = fit_pair(src, tgt, carried, tgt, estimated=True)
    assert len(pl.forward_at) == 199
    assert np.abs(pl.field(src[7:8], forward=True)).max() < 0.1
    # A given match is the caller's truth: obeyed, however far the flow missed it.
    given = fit_pair(src, tgt, carried, tgt)
    assert len(given.forward_at) == 200
    np.testing.assert_allclose(given.field(src[7:8], forward=True), [[3.0, 3.0, 3.0]],
                               atol=1e-6)


def test_landing_survives_the_artifact_and_old_models_load_without_it():
    model = _still_model_of_a_shifted_cloud(200)
    src = model.keyframes[0].vertices
    model.landing = fit_landing(model, _matches(model, np.arange(len(src))))
    back = artifact.loads(artifact.dumps(model))
    assert set(back.landing) == {0}
    np.testing.assert_allclose(advect(back, src, 0.0, 2.0), advect(model, src, 0.0, 2.0),
                               atol=1e-5)
    model.landing = {}
    assert artifact.loads(artifact.dumps(model)).landing == {}
    assert isinstance(back.landing[0], PairLanding)


def _hairpin(n_along: int = 41, n_across: int = 5, gap: float = 0.04):
    """A strip folded back on itself: two arms ``gap`` apart in space, 1 + π·gap/2 apart along
    the surface at their tips, 2 at their roots. Returns vertices, faces and which arm."""
    u = np.linspace(0.0, 1.0, n_along)
    r = gap / 2
    bend = np.linspace(0.0, np.pi, 7)[1:-1]
    centre = np.concatenate([np.stack([u, np.zeros_like(u)], 1),
                             np.stack([1 + r * np.sin(bend), r - r * np.cos(bend)], 1),
                             np.stack([u[::-1], np.full_like(u, gap)], 1)])
    arm = np.concatenate([np.zeros(n_along), np.full(len(bend), -1), np.ones(n_along)])
    y = np.linspace(0.0, 0.2, n_across)
    verts = np.array([[x, yy, z] for (x, z) in centre for yy in y])
    arm = np.repeat(arm, n_across)
    faces = []
    for i in range(len(centre) - 1):
        for j in range(n_across - 1):
            a, b = i * n_across + j, (i + 1) * n_across + j
            faces += [[a, b, a + 1], [a + 1, b, b + 1]]
    return verts, np.array(faces), arm


def test_residuals_spread_along_the_surface_not_across_a_gap():
    # An arm that passes near the torso: Euclidean neighbours mix the two arms' residuals,
    # the surface does not (the bend is far along it).
    verts, faces, arm = _hairpin()
    residual = np.where(arm[:, None] == 0, [0.1, 0.0, 0.0], [-0.1, 0.0, 0.0])
    on_arm = np.flatnonzero(arm >= 0)
    anchors = on_arm[::3]
    at, res = on_mesh((verts, faces), verts[anchors], residual[anchors])
    assert len(at) == len(verts)
    spread = dict(zip(map(tuple, np.round(at, 9)), res))
    free = np.setdiff1d(on_arm, anchors)
    # Away from the bend, every free vertex takes its own arm's residual.
    inner = free[np.abs(verts[free, 0] - 0.5) < 0.35]
    got = np.array([spread[tuple(np.round(verts[i], 9))] for i in inner])
    np.testing.assert_allclose(got, residual[inner], atol=1e-3)
    # The matches alone (what a cloud gets) mix the arms there.
    sparse = PairLanding(verts[anchors], residual[anchors], verts[anchors], residual[anchors],
                         1.0)
    mixed = sparse.field(verts[inner], forward=True)
    assert np.abs(mixed - residual[inner]).max() > 0.02


def test_a_constant_residual_spreads_exactly_and_components_without_a_match_are_left_out():
    a = trimesh.creation.icosphere(subdivisions=3, radius=0.3)
    b = trimesh.creation.icosphere(subdivisions=1, radius=0.1)
    verts = np.concatenate([a.vertices, b.vertices + [1.0, 0.0, 0.0]])
    faces = np.concatenate([a.faces, b.faces + len(a.vertices)])
    anchors = np.arange(0, len(a.vertices), 10)
    at, res = on_mesh((verts, faces), verts[anchors], np.tile(SHIFT, (len(anchors), 1)))
    np.testing.assert_allclose(at, a.vertices)            # the unmatched sphere is left out
    np.testing.assert_allclose(res, np.tile(SHIFT, (len(at), 1)), atol=1e-9)
    # Anchors that are not vertices of the mesh keep the matches as they are.
    off = verts[anchors] + 0.01
    at, res = on_mesh((verts, faces), off, np.tile(SHIFT, (len(anchors), 1)))
    np.testing.assert_array_equal(at, off)


def test_a_mesh_keyframe_lands_every_vertex_from_a_tenth_of_its_matches():
    net = FourDeformNet(2, TrainConfig())
    with torch.no_grad():
        net.velocity.linears[-1].weight.zero_()
        net.velocity.linears[-1].bias.zero_()
    m = trimesh.creation.icosphere(subdivisions=3, radius=0.3)
    kfs = [Keyframe(m.vertices, m.faces), Keyframe(m.vertices + SHIFT, m.faces)]
    model = ShapeModel(net, Timeline(np.array([0.0, 2.0])), Normalisation(np.zeros(3), 1.0),
                       kfs, TrainConfig())
    model.landing = fit_landing(model, _matches(model, np.arange(0, len(m.vertices), 10)))
    assert len(model.landing[0].forward_at) == len(m.vertices)
    landed = advect(model, m.vertices, 0.0, 2.0)
    assert np.abs(landed - (m.vertices + SHIFT)).max() < 1e-5
    back = advect(model, m.vertices + SHIFT, 2.0, 0.0)
    assert np.abs(back - m.vertices).max() < 1e-5


def test_estimated_matches_are_landed_on_between_two_meshes_only():
    """Against a bare cloud an estimated match's target is a noisy sample and some are wrong:
    the flow alone carries the points there (docs/method.md, *Inference*)."""
    net = FourDeformNet(2, TrainConfig())
    m = trimesh.creation.icosphere(subdivisions=2, radius=0.3)
    rng = np.random.default_rng(0)
    rows = np.arange(0, len(m.vertices), 4)
    t = lambda a: torch.as_tensor(a, dtype=torch.float32)  # noqa: E731
    for target_faces, landed in ((m.faces, True), (None, False)):
        kfs = [Keyframe(m.vertices, m.faces), Keyframe(m.vertices + SHIFT, target_faces)]
        model = ShapeModel(net, Timeline(np.array([0.0, 2.0])),
                           Normalisation(np.zeros(3), 1.0), kfs, TrainConfig())
        pools = [surface_pool(kf, 200, 8, rng) for kf in kfs]
        pair = PairData(0, *pools, t(kfs[0].vertices[rows]), t(kfs[1].vertices[rows]),
                        t(np.ones(len(rows))), estimated=True)
        assert set(fit_landing(model, [pair])) == ({0} if landed else set())


def test_residuals_are_not_extrapolated_beyond_the_reach_of_the_matches():
    # A body matched to a partial shape: the unmatched part keeps the old fade, not a guess.
    verts, faces, _ = _hairpin(gap=0.5)
    first_half = np.flatnonzero((verts[:, 0] < 0.3) & (verts[:, 2] < 0.01))
    anchors = first_half[::2]
    res = np.tile(SHIFT, (len(anchors), 1))
    at, _ = on_mesh((verts, faces), verts[anchors], res)
    assert 0.3 < np.max(at[:, 0]) < 0.6        # a few match spacings past the last one
    assert np.all(at[:, 2] < 0.01)             # nothing of the bend or the other arm
    assert len(on_mesh((verts, faces), verts[anchors], res, reach=np.inf)[0]) == len(verts)


def test_a_mesh_whose_operator_cannot_be_solved_keeps_the_matches(monkeypatch):
    import core.landing as landing
    m = trimesh.creation.icosphere(subdivisions=2, radius=0.3)
    at, res = m.vertices[::10], np.tile(SHIFT, (len(m.vertices[::10]), 1))

    def singular(*_):
        raise RuntimeError("Factor is exactly singular")

    monkeypatch.setattr(landing, "_biharmonic", singular)
    got = on_mesh((m.vertices, m.faces), at, res)
    np.testing.assert_array_equal(got[0], at)
    monkeypatch.setattr(landing, "_biharmonic", lambda *_: (m.vertices, 1e3 * m.vertices))
    np.testing.assert_array_equal(on_mesh((m.vertices, m.faces), at, res)[0], at)
