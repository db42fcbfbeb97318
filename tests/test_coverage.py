"""Coverage matches: the part of a target that estimated matches leave bare gets partners
through the flow, and a limb the matcher dropped follows the motion."""

import numpy as np
import trimesh

from core.advect import advect
from core.config import TrainConfig
from core.coverage import coverage_matches
from core.keyframes import Keyframe, PairCorrespondence, Sequence
from core.train import Trainer, prepare

FAST = dict(steps=200, budget_s=None, pool_size=2000, batch_matches=256, batch_surface=128,
            batch_near=64, batch_box=256)


def _bar(n: int, seed: int) -> np.ndarray:
    """Points on the surface of a 2 × 0.2 × 0.2 bar along x."""
    pts, _ = trimesh.sample.sample_surface(trimesh.creation.box((2.0, 0.2, 0.2)), n, seed=seed)
    return np.asarray(pts)


def _bend(points: np.ndarray) -> np.ndarray:
    """The right half turned up about the bar's middle (a forearm raised at the elbow)."""
    out = points.copy()
    right = points[:, 0] > 0
    a = np.deg2rad(50)
    x, y = points[right, 0], points[right, 1]
    out[right, 0], out[right, 1] = x * np.cos(a) - y * np.sin(a), x * np.sin(a) + y * np.cos(a)
    return out


def test_only_the_uncovered_part_of_the_target_gets_partners():
    targets = _bar(4000, 0)
    matched = targets[targets[:, 0] < 0.0]
    carried = targets + [0.03, 0.0, 0.0]   # the source carried close to the target
    s, t = coverage_matches(carried, targets, matched, diameter=2.0)
    gap = 0.025 * 2.0
    far = np.nonzero(targets[:, 0] > gap + 0.01)[0]
    assert set(t) <= set(np.nonzero(targets[:, 0] > 0.0)[0])   # none where matches are
    assert set(far) <= set(t)                                   # every bare point has one
    # Each partner is the carried point nearest to its target point.
    assert np.linalg.norm(carried[s] - targets[t], axis=1).max() < 0.05


def test_no_partner_beyond_reach_and_nothing_from_nothing():
    targets = _bar(2000, 1)
    far_off = targets + [0.0, 0.5, 0.0]   # 0.5 > 0.1 × diameter 2
    s, t = coverage_matches(far_off, targets, np.zeros((0, 3)), diameter=2.0)
    assert len(s) == len(t) == 0
    s, t = coverage_matches(np.zeros((0, 3)), targets, targets, diameter=2.0)
    assert len(s) == len(t) == 0


def _bent_bar_trainer(cfg: TrainConfig) -> tuple[Trainer, np.ndarray, np.ndarray]:
    """A bar whose right half bends, with matches only on the rest: an estimated pair, as
    when the matcher's checks drop a swinging limb."""
    a = _bar(3000, 2)
    b = _bend(a)
    left = np.nonzero(a[:, 0] < -0.1)[0]
    corr = PairCorrespondence(left, left)
    prepared = prepare(Sequence([Keyframe(a), Keyframe(b)], [0.0, 1.0], [corr]), cfg)
    prepared.pairs[0].estimated = True   # as if the service had estimated these matches
    return Trainer(prepared, cfg), a, b


def _bent_bar_error(coverage: tuple[float, ...]) -> float:
    """RMSE at the second key of the bent half."""
    trainer, a, b = _bent_bar_trainer(TrainConfig(**FAST, coverage_checks=coverage))
    model = trainer.run().model
    right = a[:, 0] > 0.5
    carried = advect(model, a[right], 0.0, 1.0)
    return float(np.sqrt(np.mean(np.sum((carried - b[right]) ** 2, axis=1))))


def test_a_bent_limb_without_matches_follows_with_coverage():
    without, with_coverage = _bent_bar_error(()), _bent_bar_error((0.15, 0.3, 0.45, 0.6))
    assert with_coverage < 0.7 * without, (with_coverage, without)


def test_a_resumed_job_keeps_its_coverage_matches():
    cfg = TrainConfig(**{**FAST, "steps": 30}, coverage_checks=(0.1, 0.9))
    trainer, _, _ = _bent_bar_trainer(cfg)
    for _ in range(10):
        trainer.train_step()
    assert trainer.coverage_done == 1 and len(trainer.data.pairs[0].cover_source)
    resumed, _, _ = _bent_bar_trainer(cfg)
    resumed.restore(trainer.checkpoint())
    assert resumed.coverage_done == 1
    for name in ("cover_source", "cover_target"):
        np.testing.assert_array_equal(getattr(resumed.data.pairs[0], name).numpy(),
                                      getattr(trainer.data.pairs[0], name).numpy())
