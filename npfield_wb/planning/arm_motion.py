"""Arm motions while the base stands still: joint-space paths, timed by joint speed, checked
continuously against self-collision, the ground and the map.

The check is exact in the sense of a bound, not of samples. Along a straight joint-space
segment `q(s) = q_a + s (q_b - q_a)`, `s` in [0, 1], a point `p` of the link after joint `k`
moves at `|dp/ds| <= sum_j |dq_j| |p - o_j|` over the joints `j <= k` (`o_j` a point on joint
`j`'s axis). `|p - o_j|` is bounded for every configuration by the chain of fixed distances
between successive joint origins from `j` to `k` plus `|p - o_k|`, which is rigid: that gives
per joint a reach `r_j` (metres per radian, `footprint.joint_reach`). So, with
`L = sum_j r_j |dq_j|`:

- the distance to the map (1-Lipschitz in the robot's points) changes by at most `L ds`;
- the lowest point's height changes by at most `L ds`;
- the distance of a self-collision pair changes only through the joints between its two
  bodies, by at most `L_pair ds` (the same sum over those joints, with the distal body's
  reach).

From a configuration whose slacks (distance less margin) are all positive, the segment is
therefore clear for `ds = min(slack / L)`; the check steps by that much (sphere tracing) and
measures again, until the segment's end. It fails where a slack is negative, or where the
steps shrink below `min_step` (a motion that grazes its margin). Measuring: Coal's signed
distance between the posed convex pieces and the map's boxes (`WholeBodyDistance.moving`),
and Pinocchio's pairwise distances for self-collision.

A motion is first tried as the straight segment between the two configurations (each
revolute joint turning the shorter way round where its limits allow, then the other way);
where neither is clear, OMPL's RRT-Connect searches the joint space near them, its states
checked as above, and its path is shortcut and checked again segment by segment with this
check (OMPL's checks between states are sampled, this one is not).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from npfield_wb.errors import InputError, require_non_negative, require_positive
from npfield_wb.footprint.joint_reach import joint_reaches
from npfield_wb.footprint.robot import WholeBodyRobot
from npfield_wb.maps.grid import OccupancyGrid
from npfield_wb.planning.ompl_budget import termination
from npfield_wb.potential.whole_body_distance import ObstacleBoxes, WholeBodyDistance


@dataclass(frozen=True)
class ArmMotionConfig:
    """How arm motions are planned, checked and timed.

    Attributes:
        joint_speed_rad_s: every joint's speed limit; a segment takes its largest joint
            change over this (the joints move together and arrive together).
        margin_m: the whole robot keeps at least this exact distance off the map during a
            motion.
        self_margin_m: two bodies of a self-collision pair keep at least this distance.
        map_slack_m: a configuration the check measures must have this much more than
            `margin_m` to the map, so its steps never shrink below `map_slack_m / L` (a
            motion that grazes its margin is refused rather than traced in ever smaller
            steps).
        min_step: the continuous check gives up (not clear) where its steps along a segment
            fall below this fraction of it.
        planner_budget_s: seconds OMPL's RRT-Connect may search when the straight segment is
            not clear (0: straight segments only; None: no time limit, `planner_checks`
            bounds it).
        planner_checks: validity checks that search may spend (None: no such limit); bounded
            by checks alone, a plan does not depend on how busy the machine is (what the
            benchmarks use).
        planner_window_rad: OMPL searches each joint within this much beyond the range
            spanned by the two configurations (and within its limits).
        seed: OMPL's random seed, so a plan is repeatable.
    """

    joint_speed_rad_s: float = 1.0
    margin_m: float = 0.05
    self_margin_m: float = 0.001
    map_slack_m: float = 0.005
    min_step: float = 1e-4
    planner_budget_s: float | None = 0.3
    planner_checks: int | None = None
    planner_window_rad: float = 1.0
    seed: int = 0

    def __post_init__(self):
        require_positive(self, ("joint_speed_rad_s", "min_step"), "arm motion")
        names = ("margin_m", "self_margin_m", "map_slack_m", "planner_window_rad")
        budget = () if self.planner_budget_s is None else ("planner_budget_s",)
        require_non_negative(self, (*names, *budget), "arm motion")
        if self.planner_checks is not None and not self.planner_checks > 0:
            raise InputError("arm motion setting planner_checks must be positive or None")
        if self.planner_budget_s is None and self.planner_checks is None:
            raise InputError("arm motion needs planner_budget_s or planner_checks")


@dataclass(frozen=True)
class ArmMotion:
    """A timed joint-space path: straight segments between waypoints.

    Attributes:
        configurations: `(M, 6)` radians, the waypoints, first the start.
        times: `(M,)` seconds from the motion's start, the first 0.
    """

    configurations: np.ndarray
    times: np.ndarray

    @property
    def duration_s(self) -> float:
        return float(self.times[-1])

    @property
    def start(self) -> np.ndarray:
        return self.configurations[0]

    @property
    def end(self) -> np.ndarray:
        return self.configurations[-1]

    def at(self, t) -> np.ndarray:
        """`(6,)` radians at `t` seconds from the start (held before and after); `(N, 6)`
        for `t (N,)`."""
        t = np.asarray(t, dtype=float)
        joints = range(self.configurations.shape[1])
        return np.stack(
            [np.interp(t, self.times, self.configurations[:, j]) for j in joints], axis=-1
        )

    def samples(self, step_rad: float) -> np.ndarray:
        """`(S, 6)` configurations along the path, no joint moving more than `step_rad`
        between neighbours, the waypoints included."""
        out = [self.configurations[:1]]
        for a, b in itertools.pairwise(self.configurations):
            n = max(1, math.ceil(np.abs(b - a).max() / step_rad))
            out.append(a + np.linspace(0.0, 1.0, n + 1)[1:, None] * (b - a))
        return np.vstack(out)


def timed(configurations: np.ndarray, joint_speed_rad_s: float) -> ArmMotion:
    """The waypoints `(M, 6)` timed at `joint_speed_rad_s` (the slowest joint sets each
    segment's time)."""
    qs = np.atleast_2d(np.asarray(configurations, dtype=float))
    steps = np.abs(np.diff(qs, axis=0)).max(axis=1) / joint_speed_rad_s
    return ArmMotion(qs, np.r_[0.0, np.cumsum(steps)])


class ArmMotionPlanner:
    """Plans and checks arm motions of one robot on one map, at given base poses.

    Args:
        robot: the whole-body model.
        grid: the map, or prebuilt `ObstacleBoxes`.
        config: settings.
    """

    def __init__(
        self,
        robot: WholeBodyRobot,
        grid: OccupancyGrid | ObstacleBoxes,
        config: ArmMotionConfig | None = None,
    ):
        self.robot = robot
        self.config = config or ArmMotionConfig()
        self.exact = WholeBodyDistance(robot, grid)
        self._reach, self._pair_reach = joint_reaches(robot)
        self._data = robot.collision_model.createData()
        self._own: dict[bytes, bool] = {}  # segment -> clear of self-collision and ground
        self.checks = 0  # configurations measured

    # ------------------------------------------------------------------ checks
    def _slacks(self, pose, q) -> tuple[float, np.ndarray, float]:
        """Map, self-collision `(P,)` and ground slacks (metres above their margins) at `q`
        (the map's only where `pose` is given)."""
        self.checks += 1
        c, robot = self.config, self.robot
        d_map = np.inf if pose is None else float(self.exact.moving(pose, q[None])[0])
        pin.computeDistances(robot.model, robot.data, robot.collision_model, self._data, q)
        d_pairs = np.array([r.min_distance for r in self._data.distanceResults])
        ground = robot.ground_clearance(q)
        return d_map - c.margin_m, d_pairs - c.self_margin_m, ground - robot.ground_margin

    def segment_clear(self, pose, q_a, q_b) -> bool:
        """Whether the straight joint-space segment `q_a -> q_b` (`(6,)` radians) is clear at
        base pose `pose (3,)` for every configuration along it (module docstring).

        Self-collision and the ground depend on the configurations alone: their part of the
        check is made once per segment and kept, so the same motion at another base pose
        costs only the map's part."""
        q_a, q_b = np.asarray(q_a, dtype=float), np.asarray(q_b, dtype=float)
        return self.self_clear(q_a, q_b) and self._traced(np.asarray(pose, dtype=float), q_a, q_b)

    def self_clear(self, q_a, q_b) -> bool:
        """Whether the straight segment `q_a -> q_b` keeps within the joint limits, free of
        self-collision and above the ground margin at every configuration along it (the part
        of `segment_clear` that needs no map; kept per segment)."""
        q_a, q_b = np.asarray(q_a, dtype=float), np.asarray(q_b, dtype=float)
        if not (self._within_limits(q_a) and self._within_limits(q_b)):
            return False
        key = q_a.tobytes() + q_b.tobytes()
        if key not in self._own:
            self._own[key] = self._traced(None, q_a, q_b)
        return self._own[key]

    def map_clear(self, pose, q_a, q_b) -> bool:
        """Whether every configuration of the straight segment `q_a -> q_b` keeps `margin_m`
        (and `map_slack_m`) off the map at base pose `pose (3,)`: the map's part of
        `segment_clear`, for an arm whose path was checked for itself already."""
        q_a, q_b = np.asarray(q_a, dtype=float), np.asarray(q_b, dtype=float)
        return self._traced(np.asarray(pose, dtype=float), q_a, q_b)

    def _traced(self, pose, q_a, q_b) -> bool:
        """Sphere tracing along the segment: against the map at `pose`, or (`pose` None)
        against self-collision and the ground."""
        dq = np.abs(q_b - q_a)
        rate = float(self._reach @ dq)
        pair_rate = self._pair_reach @ dq
        moving = pair_rate > 0
        s = 0.0
        while True:
            q = q_a + s * (q_b - q_a)
            if pose is None:
                _, slack_pairs, slack_ground = self._slacks(None, q)
                if slack_ground < 0 or np.any(slack_pairs < 0):
                    return False
                pairs = np.min(slack_pairs[moving] / pair_rate[moving]) if moving.any() else np.inf
                step = min(slack_ground / rate if rate > 0 else np.inf, float(pairs))
            else:
                self.checks += 1
                slack = float(self.exact.moving(pose, q[None])[0]) - self.config.margin_m
                if slack < self.config.map_slack_m:
                    return False
                step = slack / rate if rate > 0 else np.inf
            if s >= 1.0:
                return True
            if step < self.config.min_step:
                return False
            s = min(1.0, s + step)

    def path_clear(self, pose, configurations: np.ndarray) -> bool:
        """Whether every segment of the joint-space path `(M, 6)` is clear at `pose`."""
        qs = np.atleast_2d(configurations)
        return all(self.segment_clear(pose, a, b) for a, b in itertools.pairwise(qs))

    def _within_limits(self, q: np.ndarray) -> bool:
        return bool(np.all(q >= self.robot.lower) and np.all(q <= self.robot.upper))

    # ------------------------------------------------------------------ planning
    def nearest_equivalent(self, q_from, q_to) -> np.ndarray:
        """`q_to` with each joint moved by whole turns to lie nearest `q_from` within its
        limits: the same arm pose, reached by the shorter turn."""
        q_from, q_to = np.asarray(q_from, dtype=float), np.asarray(q_to, dtype=float)
        turns = np.round((q_from - q_to) / (2 * math.pi))
        out = q_to.copy()
        for k in (turns, turns - np.sign(turns), np.zeros(6)):
            moved = q_to + 2 * math.pi * k
            ok = (moved >= self.robot.lower) & (moved <= self.robot.upper)
            better = ok & (np.abs(moved - q_from) < np.abs(out - q_from))
            out[better] = moved[better]
        return out

    def plan(self, pose, q_from, q_to) -> ArmMotion | None:
        """A checked, timed motion from `q_from` to `q_to` (the pose `q_to` names, reached
        by the shorter turn of each joint) at base pose `pose (3,)`: the straight segment
        where it is clear, else OMPL's path (`searched`); None where neither is."""
        return self.straight(pose, q_from, q_to) or self.searched(pose, q_from, q_to)

    def straight(self, pose, q_from, q_to) -> ArmMotion | None:
        """The straight segment (see `plan`) where it is clear, else None."""
        pose = np.asarray(pose, dtype=float)
        q_from = self.robot.validate_q(q_from)
        q_to = self.robot.validate_q(q_to)
        for target in _unique_rows([self.nearest_equivalent(q_from, q_to), q_to]):
            if self.segment_clear(pose, q_from, target):
                return timed(np.vstack([q_from, target]), self.config.joint_speed_rad_s)
        return None

    def searched(self, pose, q_from, q_to) -> ArmMotion | None:
        """OMPL's RRT-Connect path (see `plan`), checked segment by segment; None where it
        finds none within `planner_budget_s` or its path is not clear."""
        if self.config.planner_budget_s is not None and self.config.planner_budget_s <= 0:
            return None
        pose = np.asarray(pose, dtype=float)
        q_from = self.robot.validate_q(q_from)
        q_to = self.nearest_equivalent(q_from, self.robot.validate_q(q_to))
        path = self._ompl(pose, q_from, q_to)
        if path is None or not self.path_clear(pose, path):
            return None
        return timed(path, self.config.joint_speed_rad_s)

    def _ompl(self, pose, q_from, q_to) -> np.ndarray | None:
        from ompl import base as ob
        from ompl import geometric as og
        from ompl import util as ou

        c = self.config
        ou.setLogLevel(ou.LOG_NONE)
        ou.RNG.setSeed(c.seed + 1)
        space = ob.RealVectorStateSpace(6)
        bounds = ob.RealVectorBounds(6)
        lo = np.maximum(np.minimum(q_from, q_to) - c.planner_window_rad, self.robot.lower)
        hi = np.minimum(np.maximum(q_from, q_to) + c.planner_window_rad, self.robot.upper)
        for j in range(6):
            bounds.setLow(j, float(lo[j]))
            bounds.setHigh(j, float(hi[j]))
        space.setBounds(bounds)
        setup = og.SimpleSetup(space)

        checks = [0]

        def valid(state) -> bool:
            checks[0] += 1
            q = np.array([state[j] for j in range(6)])
            slack_map, slack_pairs, slack_ground = self._slacks(pose, q)
            return bool(slack_map >= 0 and slack_ground >= 0 and np.all(slack_pairs >= 0))

        setup.setStateValidityChecker(valid)
        start, goal = space.allocState(), space.allocState()
        for j in range(6):
            start[j], goal[j] = float(q_from[j]), float(q_to[j])
        setup.setStartAndGoalStates(start, goal)
        si = setup.getSpaceInformation()
        si.setStateValidityCheckingResolution(0.02 / space.getMaximumExtent())
        setup.setPlanner(og.RRTConnect(si))
        stop = termination(lambda: checks[0], c.planner_checks, c.planner_budget_s)
        if not setup.solve(stop) or not setup.haveExactSolutionPath():
            return None
        path = setup.getSolutionPath()
        states = [path.getState(i) for i in range(path.getStateCount())]
        return self._shortcut(pose, np.array([[state[j] for j in range(6)] for state in states]))

    def _shortcut(self, pose, path: np.ndarray) -> np.ndarray:
        """`path (M, 6)` with each waypoint joined to the farthest later one its straight
        segment reaches clear (OMPL's own simplifier overruns its time limit by seconds here)."""
        out, i = [path[0]], 0
        while i < len(path) - 1:
            j = len(path) - 1
            while j > i + 1 and not self.segment_clear(pose, path[i], path[j]):
                j -= 1
            out.append(path[j])
            i = j
        return np.array(out)


def _unique_rows(rows) -> list[np.ndarray]:
    out: list[np.ndarray] = []
    for r in rows:
        if not any(np.array_equal(r, o) for o in out):
            out.append(r)
    return out
