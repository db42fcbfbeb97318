"""The step's objective takes each loss on the rows it names: recomputed here block by block."""

import numpy as np
import pytest
import torch
import trimesh

from core import losses as L
from core.config import LossWeights, TrainConfig
from core.keyframes import Keyframe, PairCorrespondence
from core.model import FourDeformNet
from core.objective import (Flow, Rows, _carried_normals, draw_batch, flowing_rows, level_times,
                            rollout, step_losses)
from core.sampling import CarriedSurface, pair_data, surface_pool


def _setup():
    cfg = TrainConfig()
    m = trimesh.creation.icosphere(subdivisions=3, radius=0.3)
    kfs = [Keyframe(np.asarray(m.vertices), np.asarray(m.faces)),
           Keyframe(np.asarray(m.vertices) + [0.2, 0, 0], np.asarray(m.faces))]
    rng = np.random.default_rng(0)
    pools = [surface_pool(k, 2000, cfg.near_knn, rng) for k in kfs]
    idx = np.arange(100)
    pairs = [pair_data(0, kfs[0], kfs[1], pools[0], pools[1], PairCorrespondence(idx, idx))]
    torch.manual_seed(0)
    batch = draw_batch(pairs, cfg, torch.tensor([-1.0] * 3), torch.tensor([1.0] * 3),
                       torch.Generator().manual_seed(1))
    return cfg, FourDeformNet(2, cfg), batch


def test_each_sdf_term_is_taken_on_its_own_block_of_rows():
    cfg, net, batch = _setup()
    terms = step_losses(net, batch, cfg, coupling=1.0, train_velocity=True)

    def phi(rows, s):
        return net.phi(rows.x, torch.full((len(rows.x), 1), s), net.pair_code(rows.pair))

    with torch.no_grad():
        surface = L.surface_loss(torch.cat([phi(batch.src_surface, 0.0),
                                            phi(batch.tgt_surface, 1.0)]))
        box = net.phi(batch.box.x, batch.box_s.unsqueeze(-1), net.pair_code(batch.box.pair))
        key = net.phi(batch.key_box.x, batch.key_box_s.unsqueeze(-1),
                      net.pair_code(batch.key_box.pair))
    torch.testing.assert_close(terms["surface"].detach(), surface, rtol=1e-5, atol=1e-7)
    torch.testing.assert_close(terms["surface_area"].detach(),
                               L.surface_area_loss(box, cfg.surface_area_sharpness),
                               rtol=1e-5, atol=1e-7)
    torch.testing.assert_close(terms["distance"].detach(),
                               L.distance_loss(key, batch.key_box_dist, cfg.distance_truncation),
                               rtol=1e-5, atol=1e-7)
    assert {"matching", "surface_flow", "level_set", "stretching", "eikonal",
            "normals_flow"} <= set(terms)


def test_the_ramp_holds_each_carried_sample_to_its_share_of_where_the_flow_ends():
    """With ``flow_level_ramp`` a sample carried to level s is held to s × its level at
    s = 1 (detached), zero only at s = 1, and the level-set residual allows the path that
    constant rate."""
    _, net, batch = _setup()
    cfg = TrainConfig(flow_level_ramp=True)
    terms = step_losses(net, batch, cfg, coupling=1.0, train_velocity=True)
    flowing = Rows.cat([batch.match, batch.src_surface, batch.src_near])
    on = len(batch.match.x) + len(batch.src_surface.x)
    code = net.pair_code(flowing.pair)
    flow = rollout(net, flowing.x, code, cfg, jet_at_end=True, level_s=batch.level_s)
    phi, grad, dphi = [], [], []
    for x, s in zip(flow.levels, flow.s):
        p, g, d = net.phi_with_grad(x, torch.full((len(x), 1), s), code)
        phi.append(p.detach()), grad.append(g.detach()), dphi.append(d.detach())
    end, start = phi[-1], phi[0]
    held = [phi[j][:on] - s * end[:on] for j, s in enumerate(flow.s[1:-1], 1)] + [end[:on]]
    torch.testing.assert_close(terms["surface_flow"].detach(),
                               L.surface_loss(torch.cat(held)), rtol=1e-5, atol=1e-7)
    residual = L.level_set_residual(torch.cat(phi), torch.cat(grad), torch.cat(dphi),
                                    torch.cat(flow.v).detach(), torch.cat(flow.jac).detach(),
                                    cfg.level_set_lambda,
                                    torch.cat([end - start] * len(flow.levels)))
    torch.testing.assert_close(terms["level_set"].detach(), residual, rtol=1e-4, atol=1e-7)
    # Without the ramp every carried level is held to zero, which differs wherever the flow
    # does not end on φ's zero set.
    plain = step_losses(net, batch, TrainConfig(flow_level_ramp=False), coupling=1.0,
                        train_velocity=True)
    torch.testing.assert_close(plain["surface_flow"].detach(),
                               L.surface_loss(torch.cat([p[:on] for p in phi[1:]])),
                               rtol=1e-5, atol=1e-7)
    assert float(plain["surface_flow"]) != pytest.approx(float(terms["surface_flow"]))


def test_landed_paths_move_every_carried_level_by_its_share_of_the_residual():
    """With V frozen, ``landed`` moves a row carried to level s by s·R and its velocity by R:
    the surface and level-set terms along the flow are taken there."""
    cfg, net, batch = _setup()
    flowing = flowing_rows(batch)
    landed = 0.05 * torch.randn(len(flowing.x), 3, generator=torch.Generator().manual_seed(2))
    terms = step_losses(net, batch, cfg, coupling=1.0, train_velocity=False, landed=landed)
    on = len(batch.match.x) + len(batch.src_surface.x)
    code = net.pair_code(flowing.pair)
    flow = rollout(net, flowing.x, code, cfg, jet_at_end=True, level_s=batch.level_s)
    phi, grad, dphi = [], [], []
    for x, s in zip(flow.levels, flow.s):
        p, g, d = net.phi_with_grad(x + s * landed, torch.full((len(x), 1), s), code)
        phi.append(p.detach()), grad.append(g.detach()), dphi.append(d.detach())
    torch.testing.assert_close(terms["surface_flow"].detach(),
                               L.surface_loss(torch.cat([p[:on] for p in phi[1:]])),
                               rtol=1e-5, atol=1e-7)
    residual = L.level_set_residual(torch.cat(phi), torch.cat(grad), torch.cat(dphi),
                                    torch.cat([v + landed for v in flow.v]).detach(),
                                    torch.cat(flow.jac).detach(), cfg.level_set_lambda)
    torch.testing.assert_close(terms["level_set"].detach(), residual, rtol=1e-4, atol=1e-7)
    # The keyframe's own samples (level 0) do not move.
    plain = step_losses(net, batch, cfg, coupling=1.0, train_velocity=False)
    torch.testing.assert_close(terms["surface"], plain["surface"])
    assert float(plain["surface_flow"]) != pytest.approx(float(terms["surface_flow"]))
    with pytest.raises(ValueError, match="frozen"):
        step_losses(net, batch, cfg, coupling=1.0, train_velocity=True, landed=landed)


def test_normals_along_the_flow_only_where_the_normals_come_from_faces():
    cfg = TrainConfig()
    m = trimesh.creation.icosphere(subdivisions=3, radius=0.3)
    v, n = np.asarray(m.vertices), np.asarray(m.vertex_normals)
    clouds = [Keyframe(v, None, n), Keyframe(v + [0.2, 0, 0], None, n)]
    rng = np.random.default_rng(0)
    pools = [surface_pool(k, 500, cfg.near_knn, rng) for k in clouds]
    idx = np.arange(100)
    pairs = [pair_data(0, clouds[0], clouds[1], pools[0], pools[1], PairCorrespondence(idx, idx))]
    batch = draw_batch(pairs, cfg, torch.tensor([-1.0] * 3), torch.tensor([1.0] * 3),
                       torch.Generator().manual_seed(1))
    terms = step_losses(FourDeformNet(2, cfg), batch, cfg, coupling=1.0, train_velocity=True)
    assert "normals" in terms and "normals_flow" not in terms


def _constant_gradient_flow(jac: torch.Tensor, n_rows: int, steps: int) -> Flow:
    j = jac.expand(n_rows, 3, 3)
    return Flow([torch.zeros(n_rows, 3)] * (steps + 1), [k / steps for k in range(steps + 1)],
                [torch.zeros(n_rows, 3)] * (steps + 1), [j] * (steps + 1))


def test_carried_normals_turn_with_a_rotation_and_follow_a_stretch_by_the_inverse_transpose():
    steps = 32
    # V = ω × x with |ω| = π/2 about z: every normal turns a quarter turn by s = 1.
    w = torch.pi / 2
    spin = torch.tensor([[0.0, -w, 0.0], [w, 0.0, 0.0], [0.0, 0.0, 0.0]])
    n0 = L.unit(torch.tensor([[1.0, 0.0, 0.0], [1.0, 1.0, 0.5]]))
    carried = _carried_normals(_constant_gradient_flow(spin, 2, steps), n0, slice(None))
    assert carried.shape == (2 * steps, 3)  # every later level, stacked like the levels
    angle = torch.tensor(w)
    rot = torch.tensor([[torch.cos(angle), -torch.sin(angle), 0.0],
                        [torch.sin(angle), torch.cos(angle), 0.0], [0.0, 0.0, 1.0]])
    torch.testing.assert_close(carried[-2:], n0 @ rot.T, atol=5e-3, rtol=0)
    # V = (a·x, 0, 0) stretches x by e^a: the plane x = y tilts, its normal goes to (1, e^a).
    a = 0.7
    stretch = torch.diag(torch.tensor([a, 0.0, 0.0]))
    n0 = L.unit(torch.tensor([[1.0, 1.0, 0.0]]))
    carried = _carried_normals(_constant_gradient_flow(stretch, 1, steps), n0, slice(None))
    expected = L.unit(torch.tensor([[1.0, float(np.exp(a)), 0.0]]))
    torch.testing.assert_close(carried[-1:], expected, atol=5e-3, rtol=0)


def _three_keyframes():
    cfg = TrainConfig()
    m = trimesh.creation.icosphere(subdivisions=2, radius=0.3)
    kfs = [Keyframe(np.asarray(m.vertices) + [0.1 * k, 0, 0], np.asarray(m.faces))
           for k in range(3)]
    rng = np.random.default_rng(0)
    pools = [surface_pool(k, 1000, cfg.near_knn, rng) for k in kfs]
    idx = np.arange(50)
    pairs = [pair_data(p, kfs[p], kfs[p + 1], pools[p], pools[p + 1],
                       PairCorrespondence(idx, idx)) for p in range(2)]
    batch = draw_batch(pairs, cfg, torch.tensor([-1.0] * 3), torch.tensor([1.0] * 3),
                       torch.Generator().manual_seed(1))
    torch.manual_seed(0)
    return cfg, FourDeformNet(3, cfg), batch


def test_continuity_compares_velocities_in_caller_time_at_the_shared_keyframe():
    cfg, net, batch = _three_keyframes()
    durations = torch.tensor([1.0, 2.0])
    terms = step_losses(net, batch, cfg, coupling=0.0, train_velocity=True,
                        durations=durations)
    # Only pair 0's target samples sit on a keyframe a next pair starts from (keyframe 1).
    rows = batch.tgt_surface.pair == 0
    x = batch.tgt_surface.x[rows]
    with torch.no_grad():
        end = net.v(x, torch.ones(len(x)), net.pair_code(torch.zeros(len(x), dtype=torch.long)))
        start = net.v(x, torch.zeros(len(x)), net.pair_code(torch.ones(len(x), dtype=torch.long)))
    # Pair 0 lasts 1 s, pair 1 2 s: per second, pair 0 moves V_0 and pair 1 V_1 / 2; both
    # are then taken per 1.5 s, the mean duration.
    expected = L.continuity_loss(end * 1.5, start * 0.75)
    torch.testing.assert_close(terms["continuity"].detach(), expected, rtol=1e-5, atol=1e-8)
    # A single pair, or no durations, has no keyframe to be continuous across.
    assert "continuity" not in step_losses(net, batch, cfg, 0.0, True)
    _, net2, single = _setup()
    assert "continuity" not in step_losses(net2, single, cfg, 0.0, True, torch.tensor([1.0]))


def test_jittered_time_levels_stay_in_their_strata_and_the_flow_goes_through_them():
    fixed = TrainConfig()
    assert level_times(fixed, torch.Generator().manual_seed(0)) == [0.0, 0.25, 0.5, 0.75, 1.0]
    cfg = TrainConfig(flow_level_jitter=1.0)
    gen = torch.Generator().manual_seed(0)
    draws = np.array([level_times(cfg, gen) for _ in range(200)])
    assert np.all(draws[:, 0] == 0.0) and np.all(draws[:, -1] == 1.0)
    inner = draws[:, 1:-1]
    grid = np.arange(1, cfg.flow_steps) / cfg.flow_steps
    assert np.abs(inner - grid).max() <= 0.5 / cfg.flow_steps  # within half a step of j/n
    assert np.all(np.diff(draws, axis=1) > 0)                  # so always in order
    assert np.abs(inner - grid).max() > 0.4 / cfg.flow_steps   # and they do move
    with pytest.raises(ValueError, match="flow_level_jitter"):
        level_times(TrainConfig(flow_level_jitter=1.5), gen)
    # The flow passes through the drawn levels and lands where the fixed grid lands it.
    _, net, batch = _setup()
    x0 = batch.src_surface.x
    code = net.pair_code(batch.src_surface.pair)
    with torch.no_grad():
        flow = rollout(net, x0, code, cfg, jet_at_end=True, level_s=list(draws[0]))
        grid_flow = rollout(net, x0, code, fixed, jet_at_end=True)
    assert flow.s == list(draws[0]) and len(flow.levels) == len(flow.jac) == 5
    moved = (grid_flow.levels[-1] - x0).norm(dim=-1).mean()
    assert moved > 0
    assert (flow.levels[-1] - grid_flow.levels[-1]).norm(dim=-1).mean() < 0.05 * moved


def test_acceleration_is_taken_on_the_velocities_the_flow_carried_its_points_with():
    cfg, net, batch = _setup()
    cfg = cfg.with_regularisers(acceleration=2.0)
    flowing = Rows.cat([batch.match, batch.src_surface, batch.src_near])
    for coupling in (0.0, 1.0):  # coupled, V is also taken at the end of the flow
        terms = step_losses(net, batch, cfg, coupling, train_velocity=True)
        with torch.no_grad():
            flow = rollout(net, flowing.x, net.pair_code(flowing.pair), cfg,
                           jet_at_end=coupling > 0)
        assert len(flow.v) == cfg.flow_steps + (coupling > 0)
        torch.testing.assert_close(terms["acceleration"].detach(),
                                   L.acceleration_loss(flow.v, 1.0 / cfg.flow_steps),
                                   rtol=1e-5, atol=1e-8)
    # On jittered levels each velocity change is divided by its own step.
    batch.level_s = [0.0, 0.2, 0.55, 0.7, 1.0]
    terms = step_losses(net, batch, cfg, 1.0, train_velocity=True)
    with torch.no_grad():
        flow = rollout(net, flowing.x, net.pair_code(flowing.pair), cfg, True, batch.level_s)
    torch.testing.assert_close(terms["acceleration"].detach(),
                               L.acceleration_loss(flow.v, [0.2, 0.35, 0.15, 0.3]),
                               rtol=1e-4, atol=1e-8)
    # V is frozen in the fine-tune: no regulariser of it is taken.
    assert "acceleration" not in step_losses(net, batch, cfg, 1.0, train_velocity=False)


def test_acceleration_is_on_by_default_only_where_a_cloud_pair_has_estimated_matches():
    from core.config import CLOUD_ACCELERATION
    from core.keyframes import Sequence
    from core.train import Trainer, prepare

    assert TrainConfig().weights.acceleration is None
    m = trimesh.creation.icosphere(subdivisions=2, radius=0.3)
    v, f = np.asarray(m.vertices), np.asarray(m.faces)
    idx = np.arange(len(v))
    given = [PairCorrespondence(idx, idx)]
    meshes = [Keyframe(v, f), Keyframe(v + [0.2, 0, 0], f)]
    mixed = [Keyframe(v, f), Keyframe(v + [0.2, 0, 0], None)]
    cases = ((meshes, given, 0.0), (meshes, [None], 0.0), (mixed, given, 0.0),
             (mixed, [None], CLOUD_ACCELERATION))
    for kfs, corr, expected in cases:
        seq = Sequence(kfs, None, corr)
        cfg = TrainConfig(pool_size=500)
        prepared = prepare(seq, cfg)
        assert Trainer(prepared, cfg).cfg.weights.acceleration == expected
        for chosen in (0.0, 0.5):  # a weight the caller sets is kept, 0 included
            own = cfg.with_regularisers(acceleration=chosen)
            assert Trainer(prepared, own).cfg.weights.acceleration == chosen
    # And the term is then taken from the first step.
    cfg = TrainConfig(pool_size=500, steps=12, budget_s=None)
    assert "acceleration" in Trainer(prepare(seq, cfg), cfg).train_step().losses


def test_box_samples_between_the_keyframes_are_fit_to_their_distance_from_the_carried_surface():
    _, net, _ = _setup()
    cfg = TrainConfig(weights=LossWeights(distance_flow=100.0))
    m = trimesh.creation.icosphere(subdivisions=3, radius=0.3)
    kfs = [Keyframe(np.asarray(m.vertices), np.asarray(m.faces)),
           Keyframe(np.asarray(m.vertices) + [0.2, 0, 0], np.asarray(m.faces))]
    rng = np.random.default_rng(0)
    pools = [surface_pool(k, 2000, cfg.near_knn, rng) for k in kfs]
    pair = pair_data(0, kfs[0], kfs[1], pools[0], pools[1], PairCorrespondence.none())
    lo, hi = torch.tensor([-1.0] * 3), torch.tensor([1.0] * 3)
    # Before the flow has carried anything there is nothing to measure against.
    assert len(draw_batch([pair], cfg, lo, hi, torch.Generator().manual_seed(1)).flow_box.x) == 0
    shift = torch.tensor([0.2, 0, 0])
    pair.carried = CarriedSurface(torch.stack([pools[0].points + shift * j / 4
                                               for j in range(5)]))
    batch = draw_batch([pair], cfg, lo, hi, torch.Generator().manual_seed(1))
    # One time drawn in each third of (0, 1), not the flow's fixed levels.
    times = sorted(set(batch.flow_box_s.tolist()))
    assert len(times) == 3 and all(i / 3 < s < (i + 1) / 3 for i, s in enumerate(times))
    assert not {0.25, 0.5, 0.75} & set(times)
    # Each row's distance is to the surface at its own time: the sphere moved 0.2 s along x
    # (up to the spacing of the carried samples).
    centre = batch.flow_box_s.unsqueeze(-1) * shift
    exact = ((batch.flow_box.x - centre).norm(dim=-1) - 0.3).abs()
    assert (batch.flow_box_dist - exact).abs().max() < 0.03
    terms = step_losses(net, batch, cfg, coupling=1.0, train_velocity=True)
    with torch.no_grad():
        phi = net.phi(batch.flow_box.x, batch.flow_box_s.unsqueeze(-1),
                      net.pair_code(batch.flow_box.pair))
    torch.testing.assert_close(terms["distance_flow"].detach(),
                               L.distance_loss(phi, batch.flow_box_dist, cfg.distance_truncation),
                               rtol=1e-5, atol=1e-7)
    # A coupled term: not taken while φ and V are still apart, nor by default (weight 0).
    assert "distance_flow" not in step_losses(net, batch, cfg, 0.0, True)
    assert len(draw_batch([pair], TrainConfig(), lo, hi,
                          torch.Generator().manual_seed(1)).flow_box.x) == 0


def test_the_surface_carried_between_the_keyframes_is_keyframe_k_and_what_it_does_not_reach():
    """Under a V that translates keyframe 0 onto keyframe 1's body, keyframe 0 carried
    forward lies on the moved sphere at every time; of keyframe 1 only the part keyframe 0
    lacks (a small ball) is carried back, and it too moves with V."""
    from core.keyframes import Sequence
    from core.train import Trainer, prepare

    m = trimesh.creation.icosphere(subdivisions=3, radius=0.3)
    ball = trimesh.creation.icosphere(subdivisions=2, radius=0.1)
    v, f = np.asarray(m.vertices), np.asarray(m.faces)
    target = trimesh.util.concatenate([trimesh.Trimesh(v + [0.2, 0, 0], f, process=False),
                                       ball.apply_translation([0.2, 0.8, 0])])
    idx = np.arange(len(v))
    cfg = TrainConfig(pool_size=2000, carried_points=500, steps=100, budget_s=None,
                      weights=LossWeights(distance_flow=100.0))
    prepared = prepare(Sequence([Keyframe(v, f), Keyframe(target.vertices, target.faces)],
                                None, [PairCorrespondence(idx, idx)]), cfg)
    trainer = Trainer(prepared, cfg)
    norm = prepared.normalisation
    c0, c1, b1 = (torch.tensor(norm.forward(c), dtype=torch.float32)
                  for c in ([0.0, 0, 0], [0.2, 0, 0], [0.2, 0.8, 0]))
    trainer.net.v = lambda x, s, code: (c1 - c0).expand_as(x)
    trainer.update_carried()
    carried = prepared.pairs[0].carried
    assert carried.levels.shape[0] == cfg.flow_steps + 1
    assert 500 < carried.levels.shape[1] < 600   # keyframe 0's 500, and the ball's share
    for s in (0.0, 0.25, 0.4, 0.5, 0.9, 1.0):
        x = carried.at(s)
        on_body = (x[:500] - (c0 + s * (c1 - c0))).norm(dim=-1) - 0.3 * norm.scale
        on_ball = (x[500:] - (b1 - (1 - s) * (c1 - c0))).norm(dim=-1) - 0.1 * norm.scale
        assert on_body.abs().max() < 0.006 and on_ball.abs().max() < 0.006, s
    # A checkpoint keeps them, so a resumed run measures against the same surface.
    blob = trainer.checkpoint()
    prepared.pairs[0].carried = None
    Trainer(prepared, cfg).restore(blob)
    torch.testing.assert_close(prepared.pairs[0].carried.levels, carried.levels)
    # Training carries it anew every ``carried_refresh`` steps once φ and V are coupled.
    fresh = Trainer(prepared, cfg)
    prepared.pairs[0].carried = None
    assert "distance_flow" not in fresh.train_step().losses and \
        prepared.pairs[0].carried is None  # the warm-up: nothing carried yet
    fresh.step = 2 * cfg.carried_refresh
    assert "distance_flow" in fresh.train_step().losses
    assert prepared.pairs[0].carried is not None
