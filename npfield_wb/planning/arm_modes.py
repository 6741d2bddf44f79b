"""Arm modes of the SE(2) search: the carried configuration, and a stowed one the planner may
switch to while the base stands still, to pass where the carried footprint does not fit.

A switch is an arm motion (`planning.arm_motion`) planned and checked at the base pose where
it happens. Its cost, in the search's metres: `penalty_m`, plus `time_cost_m_per_s` per second
the motion takes. Driving stowed costs `stowed_factor` times more per metre, so the search
stows only where the carried pose has no way on, and returns to it as soon as it fits again.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from npfield_wb.errors import InputError, require_non_negative, require_positive
from npfield_wb.footprint.arm_poses import ARM_PRESETS
from npfield_wb.footprint.robot import WholeBodyRobot
from npfield_wb.maps.grid import OccupancyGrid
from npfield_wb.planning.arm_motion import ArmMotion, ArmMotionConfig, ArmMotionPlanner
from npfield_wb.planning.se2_collision import FootprintCollisionChecker
from npfield_wb.potential.whole_body_distance import ObstacleBoxes
from npfield_wb.se2 import wrap_angle

CARRIED, STOWED = 0, 1
"""The search's arm modes."""


@dataclass(frozen=True)
class StowConfig:
    """Stowing the arm to pass.

    Attributes:
        stow: the stowed configuration, radians (default: the `folded` preset).
        motion: how arm motions are planned, checked and timed.
        penalty_m: cost of each reconfiguration (metres of driving it is worth).
        time_cost_m_per_s: cost per second of arm motion (about the reference speed: a second
            standing costs what a second of driving does).
        stowed_factor: cost factor on driving with the arm stowed, so the carried pose is
            taken back as soon as it fits. Well below the search's heuristic weight, the
            weighted search sees too little gain in unstowing early: at weight 3, 1.5 left
            the arm stowed to the goal (docs/benchmarks.md).
        carried_first_s: seconds (at most half the search's budget) a search that starts
            carried first spends without switches; where that finds a path, it is the plan.
            Where it does not and the search with switches finds a path that stows, the
            carried search goes on with what is left of the budget, and its path, where it
            finds one, is the plan. So the arm is folded only where the carried pose finds
            no way within the whole budget less what the search that stows took; this share
            decides how soon a way that stows is found, not whether a carried way is taken
            (the default: half of the default 10 s).
        carried_first_expansions: the same in expansions (at most half of the search's),
            for a search bounded by expansions alone (no wall-clock budget; the default:
            half of `bench planning`'s 100,000).
        throughout_s: seconds (at most a third of the search's budget) kept from the search
            with switches: should that run out, a search with the arm stowed from the start
            to the goal (stowed at the start, unstowed at the goal) gets them.
        throughout_expansions: the same in expansions (at most a third of those left), for a
            search bounded by expansions alone.
        max_planned_motions: per search, at most this many switches may call the joint-space
            planner (OMPL) where the straight motion is not clear; the rest are dropped.
    """

    stow: tuple[float, ...] = ARM_PRESETS["folded"]
    motion: ArmMotionConfig = field(default_factory=ArmMotionConfig)
    penalty_m: float = 1.0
    time_cost_m_per_s: float = 0.6
    stowed_factor: float = 1.5
    carried_first_s: float = 5.0
    carried_first_expansions: int = 50_000
    throughout_s: float = 3.0
    throughout_expansions: int = 3000
    max_planned_motions: int = 4

    def __post_init__(self):
        require_positive(self, ("penalty_m", "time_cost_m_per_s"), "stowing")
        if len(self.stow) != 6 or not all(math.isfinite(v) for v in self.stow):
            raise InputError("the stowed arm configuration must be six finite angles")
        if not self.stowed_factor >= 1:
            raise InputError("stowing setting stowed_factor must be at least 1")
        require_non_negative(
            self,
            (
                "carried_first_s",
                "carried_first_expansions",
                "throughout_s",
                "throughout_expansions",
            ),
            "stowing",
        )
        if self.max_planned_motions < 0:
            raise InputError("stowing setting max_planned_motions must be >= 0")


@dataclass(frozen=True)
class Reconfiguration:
    """An arm motion of a planned path, made while the base stands at `pose`.

    Attributes:
        index: the path's pose index where the motion starts (the pose after it is the same
            base pose with the new arm mode).
        pose: `(3,)` the base pose, metres and radians.
        from_mode, to_mode: arm modes (`CARRIED`, `STOWED`).
        motion: the timed joint-space path.
    """

    index: int
    pose: np.ndarray
    from_mode: int
    to_mode: int
    motion: ArmMotion


def same_arm_pose(a, b, tol: float = 1e-6) -> bool:
    """Whether two configurations `(6,)` differ by whole turns of their joints only."""
    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    return bool(np.all(np.abs(wrap_angle(d)) <= tol))


class ArmModes:
    """The carried and the stowed mode for one map: their collision checkers and the arm
    motions between them.

    Args:
        robot: the whole-body model.
        grid: the map.
        carried: `(6,)` radians, the carried configuration (mode `CARRIED`).
        config: stowing settings.
        carried_checker: the carried configuration's checker, where one is built already.
        boxes: the map's obstacle boxes, to share.
    """

    def __init__(
        self,
        robot: WholeBodyRobot,
        grid: OccupancyGrid,
        carried,
        config: StowConfig | None = None,
        carried_checker: FootprintCollisionChecker | None = None,
        boxes: ObstacleBoxes | None = None,
    ):
        self.config = config or StowConfig()
        boxes = boxes or ObstacleBoxes(grid)
        carried = robot.require_valid(carried)
        stowed = robot.require_valid(self.config.stow)
        self.configurations = np.stack([carried, stowed])
        self.checkers = [
            carried_checker or FootprintCollisionChecker(robot, grid, carried, boxes=boxes),
            FootprintCollisionChecker(robot, grid, stowed, boxes=boxes),
        ]
        self.planner = ArmMotionPlanner(robot, boxes, self.config.motion)
        self.planned_motions = 0

    def mode_of(self, q) -> int:
        """The mode whose configuration `q (6,)` is (up to whole turns).

        Raises:
            InputError: `q` is neither the carried nor the stowed configuration.
        """
        for mode, configuration in enumerate(self.configurations):
            if same_arm_pose(q, configuration):
                return mode
        raise InputError(
            f"arm configuration {np.round(q, 4).tolist()} is neither the carried nor the stowed one"
        )

    def cost(self, motion: ArmMotion) -> float:
        """The search's cost (metres) of a reconfiguration by `motion`."""
        c = self.config
        return c.penalty_m + c.time_cost_m_per_s * motion.duration_s

    def least_cost(self) -> float:
        """A lower bound of any one reconfiguration's cost (the straight motion's time)."""
        a, b = self.configurations
        b = self.planner.nearest_equivalent(a, b)
        c = self.config
        return c.penalty_m + c.time_cost_m_per_s * float(
            np.abs(b - a).max() / c.motion.joint_speed_rad_s
        )

    def motion(self, pose, q_from, mode_to: int) -> ArmMotion | None:
        """A checked arm motion at `pose (3,)` from `q_from (6,)` to the configuration of
        `mode_to`, or None (`max_planned_motions` caps the calls that need OMPL)."""
        planner, target = self.planner, self.configurations[mode_to]
        found = planner.straight(pose, q_from, target)
        if found is not None or self.planned_motions >= self.config.max_planned_motions:
            return found
        self.planned_motions += 1
        return planner.searched(pose, q_from, target)
