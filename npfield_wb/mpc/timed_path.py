"""Reference states along an SE(2) path: headings, rotations in place and reverse driven as planned.

The path's poses are timed: a step between two poses takes the longer of its distance at the
reference speed and its turn at the reference turn rate, so a rotation in place takes time
and holds the position, and a reverse segment has a negative reference speed. The robot's
progress is a time along that schedule: each control step it moves on by `dt`, never behind
the robot's own place (the nearest pose ahead, in position and heading) and never more than
`lead_s` ahead of it. The reference slows to a stop at every cusp and at the goal.

A path that starts with a rotation in place (a replan from where the robot stands, facing
the wrong way) holds at its end: the reference, horizon included, goes no further until the
robot has turned to within `hold_tolerance_rad` (and stands within `hold_tolerance_m`), as
Nav2's rotation shim turns the robot to the path before its controller drives it; or until
the robot has come no closer for `hold_patience_s` while the reference waits there (a
diff-drive robot beside a pose can not move sideways onto it; the reference then goes on at
its own pace). A horizon that showed the drive after the rotation would have the MPC creep
forward while it turns, off the plan that was checked, where the manoeuvre out of a tight
place has centimetres to spare. Holds at every cusp and at the end of every rotation in place
were tried too, and lost more runs than they saved (docs/benchmarks.md).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from npfield_wb.errors import InputError, require_positive
from npfield_wb.se2 import wrap_angle

_CREEP = 0.05  # m/s: the slowest reference speed short of a stop


@dataclass(frozen=True)
class TimedPathConfig:
    """How an SE(2) path is timed and followed.

    Attributes:
        speed: reference speed while driving, m/s.
        turn_rate: reference turn rate, rad/s (rotations in place and arcs).
        decel: m/s^2 with which the reference slows to a stop at cusps and at the goal.
        heading_weight_m: metres a radian of heading counts when the robot's place on the
            path is looked for.
        lead_s: how far (seconds of schedule) the reference may run ahead of the robot.
        search_s: how far ahead of the last progress the robot's place is looked for.
        hold_tolerance_m: the hold (the end of the rotation in place a path starts with) is
            reached within this distance of its position...
        hold_tolerance_rad: ...and this heading of its heading.
        hold_patience_s: the hold is given up once the robot has come no closer to it (by 1
            cm in position plus `heading_weight_m` per radian) for this long.
    """

    speed: float = 0.6
    turn_rate: float = 0.8
    decel: float = 0.5
    heading_weight_m: float = 0.3
    lead_s: float = 2.5
    search_s: float = 4.0
    hold_tolerance_m: float = 0.2
    hold_tolerance_rad: float = 0.15
    hold_patience_s: float = 1.0

    def __post_init__(self):
        names = ("speed", "turn_rate", "decel", "lead_s", "search_s")
        holding = ("hold_tolerance_m", "hold_tolerance_rad", "hold_patience_s")
        require_positive(self, (*names, *holding), "timed path")


class TimedPath:
    """An SE(2) path with times, for the MPC to track.

    Args:
        poses: `(K, 3)` world `x, y` metres, `theta` radians.
        direction: `(K,)` the direction of travel into each pose (`1`, `-1`, `0` in place).
        config: timing settings.
        clearance: `(K,)` metres, the exact clearance of each pose (None: not known).
    """

    def __init__(
        self,
        poses: np.ndarray,
        direction: np.ndarray,
        config: TimedPathConfig,
        clearance: np.ndarray | None = None,
    ):
        poses = np.asarray(poses, dtype=float)
        if poses.ndim != 2 or poses.shape[1] != 3 or len(poses) == 0:
            raise InputError("an SE(2) path needs poses (K, 3)")
        if clearance is not None and np.shape(clearance) != (len(poses),):
            raise InputError(f"path clearance must be ({len(poses)},), got {np.shape(clearance)}")
        self.clearance = None if clearance is None else np.asarray(clearance, dtype=float)
        self.config = config
        self.poses = poses.copy()
        self.poses[:, 2] = np.unwrap(poses[:, 2])
        step = np.diff(self.poses, axis=0)
        dist = np.hypot(step[:, 0], step[:, 1])
        turn = np.abs(step[:, 2])
        sign = np.asarray(direction, dtype=float)[1:]
        # Where the reference must stand: cusps (a change between forward and reverse) and the
        # goal; driving there, the speed falls so that it can stop at `decel`.
        moving = np.flatnonzero(sign != 0)
        stops = {len(poses) - 1}
        for a, b in itertools.pairwise(moving):
            if sign[a] != sign[b]:
                stops.add(int(a) + 1)  # the pose where the old direction ends
        arc = np.r_[0.0, np.cumsum(dist)]
        to_stop = np.empty(len(dist))
        for k in range(len(dist)):
            following = [s for s in stops if s >= k + 1]
            to_stop[k] = arc[min(following)] - arc[k + 1]
        cap = np.maximum(np.sqrt(2.0 * config.decel * to_stop), _CREEP)
        speed = np.minimum(config.speed, cap)
        duration = np.maximum(dist / speed, turn / config.turn_rate)
        self.times = np.r_[0.0, np.cumsum(duration)]
        with np.errstate(invalid="ignore", divide="ignore"):
            self._velocity = np.where(duration > 0, sign * dist / duration, 0.0)
        # The pose that ends a rotation in place the path starts with (turning steps with no
        # direction of travel), where that turns more than the hold's heading tolerance (a
        # robot at the start is within that of a smaller one's end already).
        rotating = (sign == 0) & (turn > 0)
        last = len(rotating) if rotating.all() else int(np.argmin(rotating))
        ends = last < len(poses) - 1 and turn[:last].sum() > config.hold_tolerance_rad
        self.holds = np.array([last] if ends else [], dtype=np.int64)
        """`(H,)` indices of the poses the reference waits at (the goal apart): none, or the
        end of the rotation the path starts with."""

    @property
    def duration_s(self) -> float:
        return float(self.times[-1])

    def pose_at(self, t: float) -> np.ndarray:
        """`(3,)` the scheduled pose at time `t` (clamped to the path)."""
        return self.poses_at(np.array([t]))[0]

    def poses_at(self, times: np.ndarray) -> np.ndarray:
        """`(M, 3)` the scheduled poses at `times (M,)` (clamped to the path)."""
        times = np.clip(np.asarray(times, dtype=float), 0.0, self.times[-1])
        if len(self.times) < 2:
            return np.repeat(self.poses[:1], len(times), axis=0)
        k = np.clip(np.searchsorted(self.times, times, side="right") - 1, 0, len(self.times) - 2)
        span = self.times[k + 1] - self.times[k]
        with np.errstate(invalid="ignore", divide="ignore"):
            u = np.where(span > 0, (times - self.times[k]) / span, 0.0)
        return self.poses[k] + u[:, None] * (self.poses[k + 1] - self.poses[k])

    def progress(self, state: np.ndarray, previous: float) -> float:
        """The schedule time of the robot's place on the path, looked for from `previous`."""
        c = self.config
        window = (self.times >= previous - 1e-9) & (self.times <= previous + c.search_s)
        rows = np.flatnonzero(window)
        if len(rows) == 0:
            return previous
        pose = np.array([state[0], state[1], state[3]])
        gap = np.hypot(*(self.poses[rows, :2] - pose[:2]).T) + c.heading_weight_m * np.abs(
            wrap_angle(self.poses[rows, 2] - pose[2])
        )
        return float(max(previous, self.times[rows[int(np.argmin(gap))]]))

    def lead(self, previous: float, here: float, dt: float) -> float:
        """Where the next reference starts: `previous + dt`, within `[here, here + lead_s]`."""
        return float(np.clip(previous + dt, here, here + self.config.lead_s))

    def clearance_at(self, times: np.ndarray) -> np.ndarray:
        """`(M,)` metres: the smaller clearance of the two poses around each schedule time
        (inf where the path's clearance is not known)."""
        times = np.clip(np.asarray(times, dtype=float), 0.0, self.times[-1])
        if self.clearance is None:
            return np.full(len(times), np.inf)
        last = len(self.times) - 1
        k = np.clip(np.searchsorted(self.times, times, side="right") - 1, 0, last)
        return np.minimum(self.clearance[k], self.clearance[np.minimum(k + 1, last)])

    def next_hold(self, t: float) -> float:
        """The schedule time of the first hold after time `t`, or of the goal."""
        times = self.times[self.holds]
        later = times[times > t + 1e-9]
        return float(later[0]) if len(later) else float(self.times[-1])

    def reached(self, state: np.ndarray, t: float) -> bool:
        """Whether the robot at `state (4,)` stands within the hold tolerances of the pose at
        schedule time `t`."""
        c, pose = self.config, self.pose_at(t)
        return bool(
            np.hypot(state[0] - pose[0], state[1] - pose[1]) <= c.hold_tolerance_m
            and abs(float(wrap_angle(state[3] - pose[2]))) <= c.hold_tolerance_rad
        )

    def gap(self, state: np.ndarray, t: float) -> float:
        """Metres from the robot at `state (4,)` to the pose at schedule time `t`, a radian of
        heading counting `heading_weight_m` (as `progress` measures)."""
        pose = self.pose_at(t)
        turn = abs(float(wrap_angle(state[3] - pose[2])))
        return float(np.hypot(state[0] - pose[0], state[1] - pose[1])) + (
            self.config.heading_weight_m * turn
        )

    def reference(
        self, t0: float, dt: float, horizon: int, until: float | None = None
    ) -> np.ndarray:
        """`(horizon + 1, 4)` states `(x, y, v, theta)` from schedule time `t0`, `dt` apart,
        standing at schedule time `until` from there on (None: the goal)."""
        until = self.times[-1] if until is None else min(float(until), self.times[-1])
        t = np.minimum(until, float(t0) + dt * np.arange(horizon + 1))
        poses = self.poses_at(t)
        v = np.zeros(horizon + 1)
        if len(self._velocity):
            seg = np.clip(
                np.searchsorted(self.times, t, side="right") - 1, 0, len(self._velocity) - 1
            )
            v = np.where(t < until, self._velocity[seg], 0.0)
        return np.column_stack([poses[:, :2], v, poses[:, 2]])


class TimedPathReference:
    """The reference along a `TimedPath`, step after step (the same interface as
    `reference.PolylineReference`).

    Args:
        path: the timed path.
        dt: seconds per stage.
        horizon: stages.
    """

    def __init__(self, path: TimedPath, dt: float, horizon: int):
        self.path, self.dt, self.horizon = path, dt, horizon
        self._here = 0.0  # the robot's own place on the schedule
        self._t = 0.0  # where the reference starts
        self._until = path.next_hold(0.0)  # where it waits for the robot
        self._passed = 0.0  # the last hold it has gone on from
        self._closest = (np.inf, 0.0)  # the robot's least gap to the hold it waits at, and when
        self._clock = 0.0  # seconds of steps

    def next(self, state: np.ndarray, hold: bool = False) -> np.ndarray:
        """`(horizon + 1, 4)` reference states for the robot at `state (4,)`; `hold` keeps the
        reference at the robot instead of moving it on."""
        path, c = self.path, self.path.config
        self._clock += self.dt
        self._here = path.progress(state, self._here)
        until = path.next_hold(max(self._here, self._passed))
        waiting = until == self._until and self._t >= until - 1e-9
        if not waiting:
            self._closest = (np.inf, self._clock)
        self._until = until
        if until < path.duration_s:
            if waiting:
                gap = path.gap(state, until)
                if gap < self._closest[0] - 0.01:
                    self._closest = (gap, self._clock)
            stuck = waiting and self._clock - self._closest[1] >= c.hold_patience_s - 1e-9
            if stuck or path.reached(state, until):
                self._passed, self._until = until, path.next_hold(until)
        self._t = self._here if hold else path.lead(self._t, self._here, self.dt)
        self._t = min(self._t, self._until)
        return path.reference(self._t, self.dt, self.horizon, self._until)

    def clearance(self) -> np.ndarray:
        """`(horizon + 1,)` metres: the path's clearance at the last reference's stages."""
        times = self._t + self.dt * np.arange(self.horizon + 1)
        return self.path.clearance_at(np.minimum(times, self._until))
