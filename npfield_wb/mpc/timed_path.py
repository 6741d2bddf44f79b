"""Reference states along an SE(2) path: headings, rotations in place and reverse driven as planned.

The path's poses are timed: a step between two poses takes the longer of its distance at the
reference speed and its turn at the reference turn rate, so a rotation in place takes time
and holds the position, and a reverse segment has a negative reference speed. The robot's
progress is a time along that schedule: each control step it moves on by `dt`, never behind
the robot's own place (the nearest pose ahead, in position and heading) and never more than
`lead_s` ahead of it. The reference slows to a stop at every cusp and at the goal.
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
    """

    speed: float = 0.6
    turn_rate: float = 0.8
    decel: float = 0.5
    heading_weight_m: float = 0.3
    lead_s: float = 2.5
    search_s: float = 4.0

    def __post_init__(self):
        require_positive(self, ("speed", "turn_rate", "decel", "lead_s", "search_s"), "timed path")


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

    def reference(self, t0: float, dt: float, horizon: int) -> np.ndarray:
        """`(horizon + 1, 4)` states `(x, y, v, theta)` from schedule time `t0`, `dt` apart."""
        t = np.minimum(self.times[-1], float(t0) + dt * np.arange(horizon + 1))
        poses = self.poses_at(t)
        v = np.zeros(horizon + 1)
        if len(self._velocity):
            seg = np.clip(
                np.searchsorted(self.times, t, side="right") - 1, 0, len(self._velocity) - 1
            )
            v = np.where(t < self.times[-1], self._velocity[seg], 0.0)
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

    def next(self, state: np.ndarray, hold: bool = False) -> np.ndarray:
        """`(horizon + 1, 4)` reference states for the robot at `state (4,)`; `hold` keeps the
        reference at the robot instead of moving it on."""
        self._here = self.path.progress(state, self._here)
        self._t = self._here if hold else self.path.lead(self._t, self._here, self.dt)
        return self.path.reference(self._t, self.dt, self.horizon)

    def clearance(self) -> np.ndarray:
        """`(horizon + 1,)` metres: the path's clearance at the last reference's stages."""
        return self.path.clearance_at(self._t + self.dt * np.arange(self.horizon + 1))
