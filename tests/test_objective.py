"""The step's objective takes each loss on the rows it names: recomputed here block by block."""

import numpy as np
import torch
import trimesh

from core import losses as L
from core.config import TrainConfig
from core.keyframes import Keyframe, PairCorrespondence
from core.model import FourDeformNet
from core.objective import draw_batch, step_losses
from core.sampling import pair_data, surface_pool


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
    assert {"matching", "surface_flow", "level_set", "stretching", "eikonal"} <= set(terms)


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
