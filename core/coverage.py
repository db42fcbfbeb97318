"""Matches for what the estimated ones leave uncovered, found through the flow being trained.

The matcher's checks drop matches where it is unsure, and that is where the shape moves most
(a swinging hand, a foot): measured on the 13k-vertex clouds of a 0→1, the 18% of cloud 0
farther than 5 cm from every kept match carried 58% of the squared error at the second
keyframe (10.9 and 22.8 cm RMSE against 4.6 cm where matches are near). No other term asks
that every part of the target be reached: the level-set coupling puts carried points *on*
the target surface, not *all over* it, so a limb that falls short is not pulled on. Once V
has learned the motion of what is matched, the carried source lies near the target and the
reverse half of a Chamfer distance gives each uncovered target point a partner.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

# Pool points per side that a coverage check carries and compares (a subset: its cost is a
# few V evaluations and two k-d trees, whatever the pool's size).
POINTS = 4000
# The weight of a coverage match in the matching term beside an estimated one's confidence
# (at most 1): a guess from the flow so far, not the matcher's evidence.
WEIGHT = 0.5


def coverage_matches(carried: np.ndarray, targets: np.ndarray, matched_targets: np.ndarray,
                     diameter: float, gap: float = 0.025,
                     reach: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """Matches for the target's uncovered parts: (rows of ``carried``, rows of ``targets``).

    ``carried`` are source points carried to the target's time, ``targets`` target points.
    Every target point farther than ``gap`` × ``diameter`` from all matched targets (a hand
    whose matches the matcher's checks dropped) is given the carried source point nearest
    to it, if one lies within ``reach`` × ``diameter``: the reverse half of a Chamfer
    distance, which the training's other terms lack (they put carried points on the target
    surface, not every part of the target under some carried point), and which pulls a
    limb that fell short towards the part of the target it should cover.
    """
    if len(carried) == 0 or len(targets) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    if len(matched_targets):
        uncovered = cKDTree(matched_targets).query(targets)[0] > gap * diameter
    else:
        uncovered = np.ones(len(targets), bool)
    rows = np.nonzero(uncovered)[0]
    dist, nearest = cKDTree(carried).query(targets[rows])
    near = dist < reach * diameter
    return nearest[near], rows[near]
