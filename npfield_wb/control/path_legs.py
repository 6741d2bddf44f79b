"""The global path as the controller follows it: its legs (one arm configuration each, split
at the plan's arm motions), each with its timed reference, and the poses and arms to check it
with when the map changes."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from npfield_wb.mpc.reference import PolylineReference
from npfield_wb.mpc.timed_path import TimedPath, TimedPathConfig, TimedPathReference
from npfield_wb.planning.arm_modes import Reconfiguration

MAX_CHECKED_CONFIGURATIONS = 8  # beyond this many, a path is checked with their swept footprint


@dataclass(frozen=True)
class Leg:
    """A part of the global path driven with one arm configuration: its follower, the pose it
    ends at, and the arm motion made there (None: the last leg, ending at the goal)."""

    follower: TimedPathReference | PolylineReference
    end: np.ndarray
    reconfiguration: Reconfiguration | None = None


def path_poses(planned_path, configurations, arm_q) -> tuple[np.ndarray, np.ndarray]:
    """The global path's poses `(K, 3)` and arms `(C, K, 6)` to check them with (any of the
    `C` may block), to see whether a changed map blocks it: the SE(2) path's poses with the
    arm of their leg (or each planned configuration in turn), a Theta* path's points
    heading along their segments."""
    se2_path = planned_path.se2
    if se2_path is not None and se2_path.reconfigurations:
        poses = se2_path.poses
        arm = np.empty((len(poses), 6))
        for k, rows in enumerate(se2_path.legs()):
            arm[rows] = arm_q if k == 0 else se2_path.reconfigurations[k - 1].motion.end
        return poses, arm[None]
    if se2_path is not None:
        poses = se2_path.poses
    else:
        points = planned_path.points
        step = np.diff(points, axis=0)
        heading = np.arctan2(step[:, 1], step[:, 0]) if len(step) else np.zeros(0)
        poses = np.column_stack([points, np.r_[heading, heading[-1:] if len(step) else 0.0]])
    qs = np.unique(np.atleast_2d(configurations), axis=0)
    if len(qs) > MAX_CHECKED_CONFIGURATIONS:
        return poses, None  # checked with their swept footprint instead
    return poses, np.repeat(qs[:, None], len(poses), axis=1)


def se2_legs(se2_path, exact, configurations, arm_q, speed, dt, n):
    """The SE(2) path's legs, split at its arm motions, and its travel time (arm motions
    included). Each pose's clearance is the exact one with the arm its leg has (without arm
    motions: the least over `configurations`)."""
    rcs = se2_path.reconfigurations
    legs, travel = [], 0.0
    for k, rows in enumerate(se2_path.legs()):
        poses, directions = se2_path.poses[rows], se2_path.direction[rows]
        if rcs:
            q = arm_q if k == 0 else rcs[k - 1].motion.end
            clearance = exact.distance(poses, q).distance
        elif len(configurations) <= MAX_CHECKED_CONFIGURATIONS:
            clearance = exact.swept(poses, configurations)
        else:
            # A swept footprint costs a few milliseconds a pose: measured every 5th pose (and
            # the last), each pose given the least of the two measured around it. This only
            # weights the potential in tight places (`LoopConfig.tight_clearance_m`).
            every = np.unique(np.r_[np.arange(0, len(poses), 5), len(poses) - 1])
            measured = exact.swept(poses[every], configurations)
            after = np.minimum(np.searchsorted(every, np.arange(len(poses))), len(every) - 1)
            before = np.maximum(after - 1, 0)
            clearance = np.minimum(measured[before], measured[after])
        timed = TimedPath(poses, directions, TimedPathConfig(speed=speed), clearance)
        rc = rcs[k] if k < len(rcs) else None
        legs.append(Leg(TimedPathReference(timed, dt, n), poses[-1], rc))
        travel += timed.duration_s + (rc.motion.duration_s if rc is not None else 0.0)
    return legs, travel
