"""A safety filter: the motion the robot will drive, checked with the exact whole-body distance.

The obstacle potential is a cost: the solver may pay it, and a learned potential may miss a
contact altogether (a thin arm link over a small block). Before a plan is sent, the motion the
robot could no longer avoid (its controls simulated from where it stands, up to braking
distance, and braking from where the first control leaves it) is sampled densely
(`mpc.dynamics.motion_between`), each sample placed with the arm it will have and measured
against the map by Coal, the same exact signed distance that judges a run; a plan that comes
too close is replaced by braking. Far from obstacles a grid bound proves samples clear and
Coal is not called for them.

What is guaranteed, and why
---------------------------
Notation: `h` the map's cell size; `d(P)` the exact whole-body signed distance of a pose `P`
with its arm; `c` = `clearance_m`, `tol` = `tolerance_m`; `R` the largest distance of a
footprint point from the base's vertical axis (`Footprint.radius_m`).

1. *The grid bound never exceeds the exact distance where it is positive*
   (`GridDistance.lower_bound`, whose docstring proves it: the grid signed distance of the
   footprint's sample points less `GRID_BOUND_CELLS` = sqrt(2) - 1/4, about 1.16, cells).
2. *Every sample of the checked motion keeps `d >= min(c, d0 - tol)`*, where `d0` is the
   distance where the robot stands: samples that the grid bound does not clear are
   measured by Coal.
3. *Between samples*: neighbouring samples are at most `step_m` and `step_rad` apart along
   the simulated motion, so no point of the robot moves more than
   `step_m + R step_rad` between them, and `d` is 1-Lipschitz in the robot's points: every
   intermediate pose keeps `d >= min(c, d0 - tol) - (step_m + R step_rad) / 2`
   (`guaranteed_m`). With the defaults and the outstretched UR5 (R = 1.26 m) that is
   0.05 - 0.023 = 0.027 m of clearance along the whole motion, arm changes between stages
   included (a sample where the arm changes is checked with both arms).
4. *A pose that is off*: with `pose_error_m` / `pose_error_rad` (the localisation's error
   bound), samples must keep `c + pose_error_m + R pose_error_rad`; no point of the true
   robot lies further than that extra from where the given pose puts it, so 2. and 3. hold
   for the true robot.
5. *An arm that moves while the base drives* (an arm trajectory): during step `k` the arm
   goes in a straight joint-space line from the stage's configuration `q_k` to the next,
   `q_k+1`, so every arm point lies within `A_k = sum_j r_j |q_k+1,j - q_k,j|` of where
   `q_k` puts it (`r` the joints' reaches, `footprint.joint_reach.joint_reaches`), at every
   base pose. Each sample of step `k` is measured with `q_k` and must keep `A_k` more
   (`arm_motion_m`); 2. to 4. then hold for the moving arm.
6. What the robot drives is what was checked: the sampled motion ends each step in exactly
   the state `simulate` gives, the simulator's plant.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from npfield_wb.errors import InputError, require_non_negative
from npfield_wb.footprint.configurations import PerConfiguration, group_by_configuration
from npfield_wb.footprint.robot import WholeBodyRobot
from npfield_wb.maps.grid import OccupancyGrid
from npfield_wb.potential.grid_distance import GridDistance, footprint_samples
from npfield_wb.potential.whole_body_distance import ObstacleBoxes, WholeBodyDistance


@dataclass(frozen=True)
class SafetyFilterConfig:
    """Settings of the safety filter.

    Attributes:
        clearance_m: a plan whose checked motion comes closer to an obstacle than this
            (exact whole-body signed distance of a sample, metres) is not sent.
        tolerance_m: a robot already closer than `clearance_m` (a tight doorway, an arm
            that swung near a wall) may still move while it gets no closer than this below
            its own distance, so it can leave.
        step_m: the motion is sampled at most this far apart (the base's path, metres).
        step_rad: and this far apart in heading at most.
        pose_error_m: how far the pose the controller is given may lie from the true one
            (localisation error, metres); every sample must then keep `clearance_m` plus
            what that error can move a point of the robot, `pose_error_m + R
            pose_error_rad`, so the true robot keeps `clearance_m`. 0: the pose is exact.
        pose_error_rad: the heading's error bound, radians (see `pose_error_m`).
    """

    clearance_m: float = 0.05
    tolerance_m: float = 0.005
    step_m: float = 0.02
    step_rad: float = 0.02
    pose_error_m: float = 0.0
    pose_error_rad: float = 0.0

    def __post_init__(self):
        names = ("clearance_m", "tolerance_m", "step_m", "step_rad", "pose_error_m")
        require_non_negative(self, (*names, "pose_error_rad"), "safety filter")
        for name in ("step_m", "step_rad"):
            if getattr(self, name) <= 0:
                raise InputError(f"safety filter setting {name} must be > 0")

    def guaranteed_m(self, radius_m: float) -> float:
        """Metres of exact clearance the filter keeps along the whole motion, between samples
        included, for a footprint of `radius_m` (module docstring, step 3), where the robot
        did not start closer than `clearance_m`."""
        return self.clearance_m - 0.5 * (self.step_m + radius_m * self.step_rad)


class SafetyFilter:
    """Exact whole-body clearance of the motion a plan drives, on one map.

    Args:
        robot: the robot.
        grid: the map.
        config: filter settings.
    """

    def __init__(
        self, robot: WholeBodyRobot, grid: OccupancyGrid, config: SafetyFilterConfig | None = None
    ):
        self.robot = robot
        self.grid = grid
        self.config = config or SafetyFilterConfig()
        self._exact = WholeBodyDistance(robot, ObstacleBoxes(grid))
        self._grid = GridDistance(grid)
        self._samples = PerConfiguration(
            lambda q: footprint_samples(robot.footprint(q), grid.resolution)
        )
        self._radius = PerConfiguration(lambda q: robot.footprint(q).radius_m)

    def prepare(self, configurations: np.ndarray) -> None:
        """Compute the footprint samples of arm configurations `(M, 6)` the run will have (an
        arm trajectory's), when it starts instead of during its steps."""
        for q, _ in group_by_configuration(configurations):
            self._samples(q)
            self._radius(q)

    def clearance(self, states: np.ndarray, arm: np.ndarray) -> np.ndarray:
        """`(K,)` metres: exact signed distance of `states (K, 4)` (x, y, v, theta) with the
        arm of each `(K, 6)`."""
        states = np.atleast_2d(np.asarray(states, dtype=float))
        return self._exact.along(states[:, [0, 1, 3]], arm).distance

    def lower_bound(self, states: np.ndarray, arm: np.ndarray) -> np.ndarray:
        """`(K,)` metres that the exact clearance of `states (K, 4)` with `arm (K, 6)` is not
        below where it is positive: the grid distance of the footprint's sample points less
        `GRID_BOUND_CELLS` cells."""
        states = np.atleast_2d(np.asarray(states, dtype=float))
        out = np.empty(len(states))
        for q, rows in group_by_configuration(arm):
            out[rows] = self._grid.lower_bound(self._samples(q), states[rows][:, [0, 1, 3]])
        return out

    def blocks(
        self,
        states: np.ndarray,
        arm: np.ndarray,
        stage: np.ndarray | None = None,
        arm_motion_m: np.ndarray | None = None,
    ) -> bool:
        """Whether the sampled motion `states (K, 4)` (the first is where the robot stands;
        neighbours at most `step_m` / `step_rad` apart, as `mpc.dynamics.motion_between`
        samples it), with the arm of each `(K, 6)`, comes closer than allowed.

        With `stage (K,) int` (each sample's control step, as `motion_between` gives it, so
        that each step's samples run from its state to the next), a step is cleared at once
        where the grid bound at its two ends, less what the robot can move from the nearer
        end (half the step's sub-steps, each at most `step_m + R step_rad`), keeps the
        clearance; only the samples of the other steps are bounded one by one, and Coal
        measures those the bound does not clear.

        `arm_motion_m (K,)`: metres the arm's points may lie from where each sample's arm puts
        them (a moving arm, module docstring 5.); each sample must keep that much more.
        """
        states = np.atleast_2d(np.asarray(states, dtype=float))
        arm = np.atleast_2d(np.asarray(arm, dtype=float))
        c = self.config
        needed = self._needed(arm)
        extra = np.zeros(len(states)) if arm_motion_m is None else np.asarray(arm_motion_m)
        check = np.ones(len(states), dtype=bool)
        check[0] = False  # where the robot stands: the reference, not a candidate
        if stage is not None:
            check &= ~self._cleared_steps(states, arm, np.asarray(stage), needed + extra)
        # A sample equal to its predecessor (with the same arm) adds nothing.
        same = np.all(states[1:] == states[:-1], axis=1) & np.all(arm[1:] == arm[:-1], axis=1)
        check[1:] &= ~same
        rows = np.flatnonzero(check)
        if len(rows) == 0:
            return False
        bound = self.lower_bound(states[rows], arm[rows]) - extra[rows]
        near = rows[bound < needed]
        if len(near) == 0:
            return False
        # Coal only where the grid bound does not already clear the sample.
        d = self.clearance(states[np.r_[0, near]], arm[np.r_[0, near]])
        return bool((d[1:] - extra[near]).min() < min(needed, d[0] - c.tolerance_m))

    def _needed(self, arm: np.ndarray) -> float:
        """Metres each sample must keep: the clearance, and what the pose's error can move
        the robot's points by, for the widest of the arms `(K, 6)`."""
        c = self.config
        if c.pose_error_m == 0 and c.pose_error_rad == 0:
            return c.clearance_m
        radius = max(self._radius(q) for q, _ in group_by_configuration(arm))
        return c.clearance_m + c.pose_error_m + radius * c.pose_error_rad

    def _cleared_steps(
        self, states: np.ndarray, arm: np.ndarray, stage: np.ndarray, needed: np.ndarray
    ) -> np.ndarray:
        """`(K,) bool`: the samples of steps the grid bound at their ends clears whole, each
        sample needing `needed (K,)` metres."""
        c = self.config
        starts = np.flatnonzero(np.r_[True, stage[1:] != stage[:-1]])
        ends = np.r_[starts[1:] - 1, len(stage) - 1]
        corners = np.r_[starts, ends]
        bound = self.lower_bound(states[corners], arm[corners])
        first, last = bound[: len(starts)], bound[len(starts) :]
        radius = np.array([self._radius(q) for q in arm[starts]])
        half = (ends - starts) // 2 + (ends - starts) % 2
        room = np.minimum(first, last) - half * (c.step_m + radius * c.step_rad)
        return np.repeat(room >= np.maximum.reduceat(needed, starts), ends - starts + 1)
