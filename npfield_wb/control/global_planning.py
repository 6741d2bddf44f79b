"""The controller's global planning, as Nav2's planner server serves a navigator: the path
from where the robot stands to the goal for the footprints the arm will have, split into legs,
and whether a changed map blocks what is left of it.

The path is sized for the footprints the planner is told of, like the potential, and for the
arm the robot has, should that be another (changed without the planner told). A planner that
stows is told the carried arm alone, and where the arm is now (it may be stowed): its arm modes
hold the rest. A moving arm's path is planned for the configurations of the next
`LoopConfig.arm_window_s` of its trajectory (their swept footprint), or of shorter windows
where that finds none, down to the arm where it is; the arm then goes no further along its
trajectory than the path was planned for.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from npfield_wb.control.arm_execution import ArmExecution
from npfield_wb.control.loop_config import LoopConfig
from npfield_wb.control.path_legs import Leg, path_poses, se2_legs
from npfield_wb.errors import NoPathError
from npfield_wb.footprint.robot import WholeBodyRobot
from npfield_wb.maps.grid import OccupancyGrid
from npfield_wb.mpc.reference import PolylineReference
from npfield_wb.planning.global_path import plan_global_path
from npfield_wb.planning.path_metrics import path_length
from npfield_wb.planning.search_tables import SearchTables
from npfield_wb.planning.swept_arm import SWEPT_STEP_M, swept_configurations
from npfield_wb.potential.whole_body_distance import WholeBodyDistance


class GlobalPlanning:
    """Plans of one run (see the module's docstring).

    Attributes:
        global_path: the global planner's settings: the loop's, with the SE(2) search's path
            ending within the loop's goal tolerance where that is the tighter (so that a run
            that follows the path arrives).
        search_tables: the SE(2) search's boxes, tables and relaxed problems, kept between
            plans on the same map.
        se2: whether the last path is the SE(2) planner's.
        window_tried_at: when a moving arm's window was last planned for, seconds.
    """

    def __init__(self, robot: WholeBodyRobot, config: LoopConfig, horizon: int, dt: float):
        self.robot, self.config, self.horizon, self.dt = robot, config, horizon, dt
        self.search_tables = SearchTables()
        search = config.global_path.hybrid_astar
        self.global_path = replace(
            config.global_path,
            hybrid_astar=replace(
                search,
                goal_tolerance_m=min(search.goal_tolerance_m, config.goal_tolerance_m),
                goal_tolerance_rad=min(search.goal_tolerance_rad, config.goal_tolerance_rad),
            ),
        )
        self.se2 = False
        self.window_tried_at = -np.inf
        self._checked = None  # the last path's poses and arms, to check it on a map change
        self._told = None  # and the configurations it was planned for

    def plan(
        self,
        grid: OccupancyGrid,
        exact: WholeBodyDistance,
        pose: np.ndarray,
        goal: np.ndarray,
        arm: ArmExecution,
        t: float,
        longer_window: bool = False,
    ) -> tuple[np.ndarray, list[Leg], float]:
        """The global path from `pose (3,)` to `goal (3,)` at time `t`: its points `(K, 2)`,
        its legs and its travel time at the reference speed (arm motions included).
        `longer_window`: a moving arm's path only for windows that reach further than the
        arm may go now.

        Raises:
            NoPathError: no path (for a moving arm: for no window)."""
        c = self.config
        told = arm.planned.configurations
        if arm.schedule.moving:
            planned_path, told = self._windowed(grid, pose, goal, arm, t, longer_window)
        else:
            stowing = c.global_path.stow is not None
            if not stowing and not np.any(np.all(told == arm.q, axis=1)):
                told = np.vstack([told, arm.q])
            planned_path = plan_global_path(
                grid,
                self.robot,
                pose,
                goal,
                told,
                self.global_path,
                start_arm=arm.q if stowing else None,
                tables=self.search_tables,
            )
        self.se2 = planned_path.se2 is not None
        self._checked = path_poses(planned_path, told, arm.q)
        self._told = told
        if self.se2:
            return planned_path.points, *se2_legs(
                planned_path.se2, exact, told, arm.q, c.speed, self.dt, self.horizon
            )
        points = planned_path.points
        follower = PolylineReference(points, c.speed, self.dt, self.horizon, c.lead_m)
        return points, [Leg(follower, goal)], path_length(points) / c.speed

    def _windowed(self, grid, pose, goal, arm: ArmExecution, t: float, longer_window: bool):
        """A moving arm's path and the configurations it was planned for; sets how far along
        its trajectory the arm may go (`arm.until`)."""
        c, schedule, tau = self.config, arm.schedule, arm.clock
        windows = (c.arm_window_s, c.arm_window_s / 4, 0.0)
        if longer_window:
            windows = tuple(w for w in windows if tau + w > arm.until + 1e-9)
            if not windows:
                raise NoPathError("no longer window of the arm trajectory to plan for")
        # A window whose sweep does not fit where the robot stands is not planned around by
        # Theta*: a shorter window is tried instead. A try for a longer window, with a path
        # in hand, gets a fifth of the search's budget.
        global_path = replace(self.global_path, theta_star_fallback=False)
        if longer_window:
            global_path = global_path.shortened(5)
        self.window_tried_at = t
        for k, window in enumerate(windows):
            until = tau + window
            rows = (schedule.times > tau) & (schedule.times < until)
            ends = [arm.q, *schedule.configurations[rows], schedule.at(until)]
            told = swept_configurations(self.robot, np.array(ends), SWEPT_STEP_M)
            try:
                path = plan_global_path(
                    grid,
                    self.robot,
                    pose,
                    goal,
                    told,
                    global_path,
                    swept_step_m=SWEPT_STEP_M,
                    tables=self.search_tables,
                )
            except NoPathError:
                if k == len(windows) - 1:
                    raise
                continue
            arm.until = np.inf if until >= schedule.duration_s else until
            return path, told
        raise NoPathError("no window of the arm trajectory to plan for")

    def blocked(self, exact: WholeBodyDistance, pose: np.ndarray, kept_m: float) -> bool:
        """Whether the rest of the last path, from the pose nearest `pose (3,)` on, comes
        closer than `kept_m` to the map of `exact`."""
        if self._checked is None:
            return False
        poses, path_arms = self._checked
        ahead = int(np.argmin(np.linalg.norm(poses[:, :2] - pose[:2], axis=1)))
        if path_arms is None:  # many configurations: their swept footprint
            least = exact.swept(poses[ahead:], self._told).min()
        else:
            least = min(exact.along(poses[ahead:], a[ahead:]).distance.min() for a in path_arms)
        return bool(least < kept_m)
