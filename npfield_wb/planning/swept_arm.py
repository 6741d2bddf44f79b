"""The arm configurations a moving arm passes through, for planning with its swept footprint.

Where the base will be when the arm has a given configuration is not known when the global
path is planned: the MPC's speed, holds of the arm where it would come too close, stops and
recoveries all shift it. The global planner therefore sizes every path pose for the whole
trajectory: the union of the footprints of every configuration the arm passes through (the
swept footprint). That is conservative, and it is exact for the arm's geometry: between two
neighbouring samples of a straight joint-space segment, each arm point lies within
`sum_j r_j |dq_j| / 2` of where the nearer sample puts it (`r` the joints' reaches,
`footprint.joint_reach`), and the samples are spaced so that this is at most `step_m / 2`,
which the check's margin adds.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from npfield_wb.footprint.joint_reach import joint_reaches
from npfield_wb.footprint.robot import WholeBodyRobot

SWEPT_STEP_M = 0.05
"""Metres of arm motion between neighbouring samples of a sweep (the check adds half)."""


def swept_configurations(
    robot: WholeBodyRobot, waypoints: np.ndarray, step_m: float = SWEPT_STEP_M
) -> np.ndarray:
    """`(M, 6)` radians: the configurations of the joint-space path through `waypoints (K, 6)`
    (straight segments), sampled so that no arm point moves more than `step_m` between
    neighbours; the waypoints included, a repeated one once."""
    reach = joint_reaches(robot)[0]
    qs = np.atleast_2d(np.asarray(waypoints, dtype=float))
    out = [qs[0]]
    for a, b in itertools.pairwise(qs):
        count = max(1, math.ceil(float(np.abs(b - a) @ reach) / step_m))
        if np.array_equal(a, b):
            continue
        s = np.arange(1, count + 1) / count
        out.extend(a + s[:, None] * (b - a))
    return np.unique(np.array(out), axis=0)
