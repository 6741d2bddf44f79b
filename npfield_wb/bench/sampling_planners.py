"""OMPL's sampling planners on a benchmark problem, with the exact whole-body checker, and the
exact check of a path's poses."""

from __future__ import annotations

import time

import numpy as np

from npfield_wb.footprint.robot import WholeBodyRobot
from npfield_wb.maps.grid import OccupancyGrid
from npfield_wb.planning.ompl_budget import termination
from npfield_wb.potential.whole_body_distance import ObstacleBoxes, WholeBodyDistance
from npfield_wb.se2 import poses_between
from npfield_wb.sim.scenarios import Scenario


class ExactChecker:
    """Whole-body validity of base poses for a set of arm configurations (exact, Coal; many
    configurations, a swept arm's, in one branch-and-bound: `WholeBodyDistance.swept`)."""

    def __init__(self, robot: WholeBodyRobot, grid: OccupancyGrid, configurations: np.ndarray):
        self.exact = WholeBodyDistance(robot, ObstacleBoxes(grid))
        self.configurations = np.atleast_2d(configurations)
        self.calls = 0

    def distance(self, poses: np.ndarray) -> np.ndarray:
        """`(N,)` the smallest signed distance over the configurations, metres."""
        poses = np.atleast_2d(poses)
        self.calls += len(poses)
        if len(self.configurations) > 1:
            return self.exact.swept(poses, self.configurations)
        return self.exact.distance(poses, self.configurations[0]).distance


def densify(poses: np.ndarray, step_m: float = 0.02, step_rad: float = 0.02) -> np.ndarray:
    """Poses `(N, 3)` with intermediate ones so no step exceeds `step_m` or `step_rad`."""
    poses = np.atleast_2d(np.asarray(poses, dtype=float))
    if len(poses) < 2:
        return poses
    return np.vstack([poses[:1], poses_between(poses, step_m, step_rad)[0]])


SE2_PLANNERS = ("rrt", "rrtstar", "informed_rrtstar", "lbkpiece1", "rrt_simplified")
"""OMPL's planners in the holonomic SE(2) space: they may slide sideways, as a Husky cannot."""
REEDS_SHEPP_PLANNERS = ("rrt_reeds_shepp",)
"""Planners over Reeds-Shepp curves (forward and reverse arcs and segments): drivable by a
differential-drive base."""
REEDS_SHEPP_RADIUS_M = 0.25
"""Turning radius of the Reeds-Shepp space: small, as a skid-steered base turns nearly in place."""


def _ompl_planner(name: str, si):
    from ompl import geometric as og

    return {
        "rrt": og.RRT,
        "rrt_simplified": og.RRT,
        "rrtstar": og.RRTstar,
        "informed_rrtstar": og.InformedRRTstar,
        "lbkpiece1": og.LBKPIECE1,
        "rrt_reeds_shepp": og.RRT,
    }[name](si)


def run_sampling(
    name: str,
    problem: Scenario,
    checker: ExactChecker,
    time_s: float | None,
    seed: int,
    checks: int | None = None,
) -> dict:
    """One OMPL planner on one problem; poses are checked with the exact distance, motions every
    5 cm (OMPL's validity resolution; the benchmark checks the result again every 2 cm).

    The planner stops at its first solution (RRT*, Informed RRT*: never) or when its budget
    is spent: `time_s` seconds, or `checks` validity checks, whichever comes first (None: no
    such limit; one of them must be given). Seeded and bounded by checks alone, a run gives
    the same path on any machine, however busy."""
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    ou.setLogLevel(ou.LOG_NONE)
    ou.RNG.setSeed(seed + 1)
    if name in REEDS_SHEPP_PLANNERS:
        space = ob.ReedsSheppStateSpace(REEDS_SHEPP_RADIUS_M)
    else:
        space = ob.SE2StateSpace()
    bounds = ob.RealVectorBounds(2)
    x0, y0, x1, y1 = problem.grid.extent
    bounds.setLow(0, x0)
    bounds.setHigh(0, x1)
    bounds.setLow(1, y0)
    bounds.setHigh(1, y1)
    space.setBounds(bounds)
    setup = og.SimpleSetup(space)
    setup.setStateValidityChecker(
        lambda s: bool(checker.distance(np.array([s.getX(), s.getY(), s.getYaw()]))[0] > 0)
    )
    start, goal = space.allocState(), space.allocState()
    for state, pose in ((start, problem.start), (goal, problem.goal)):
        state.setX(float(pose[0]))
        state.setY(float(pose[1]))
        state.setYaw(float(pose[2]))
    setup.setStartAndGoalStates(start, goal, 0.1)
    si = setup.getSpaceInformation()
    si.setStateValidityCheckingResolution(0.05 / space.getMaximumExtent())
    setup.setPlanner(_ompl_planner(name, si))
    began = time.perf_counter()
    status = setup.solve(termination(lambda: checker.calls, checks, time_s))
    solved = bool(setup.haveExactSolutionPath())
    if solved and name == "rrt_simplified":
        og.PathSimplifier(si).simplifyMax(setup.getSolutionPath())
    elapsed = time.perf_counter() - began
    if not solved:
        return {"reached": False, "time_s": elapsed, "status": str(status)}
    path = setup.getSolutionPath()
    if name in REEDS_SHEPP_PLANNERS:
        # The states along the curves themselves, not the chords between the tree's states.
        path.interpolate(int(path.length() / 0.02) + 2)
    poses = np.array(
        [
            [path.getState(i).getX(), path.getState(i).getY(), path.getState(i).getYaw()]
            for i in range(path.getStateCount())
        ]
    )
    return {"reached": True, "time_s": elapsed, "poses": poses}
