"""The arm configuration over a run, read from a CSV `t,q1,...,q6`: piecewise constant (an arm
schedule: the arm changes at the listed times) or interpolated in joint space between the rows
(an arm trajectory: the arm moves while the base drives)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from npfield_wb.csv_files import read_numeric_csv
from npfield_wb.errors import InputError
from npfield_wb.maps.grid import OccupancyGrid
from npfield_wb.planning.arm_motion import ArmMotionPlanner

SCHEDULE_COLUMNS = ("t", "q1", "q2", "q3", "q4", "q5", "q6")
"""Header of an arm schedule or trajectory file: seconds from the run's start, then radians."""


@dataclass(frozen=True)
class ArmSchedule:
    """The arm configuration over time.

    Piecewise constant (`interpolate` False): `q(t)` is the last entry whose time is <= t.
    Interpolated: `q(t)` runs linearly in joint space from each entry to the next, and holds
    the last entry after its time.

    Attributes:
        times: `(K,)` seconds, increasing, the first 0.
        configurations: `(K, 6)` radians.
        interpolate: whether the arm moves continuously between the entries.
    """

    times: np.ndarray
    configurations: np.ndarray
    interpolate: bool = False

    @classmethod
    def constant(cls, q) -> ArmSchedule:
        return cls(np.array([0.0]), np.asarray(q, dtype=float)[None])

    def __post_init__(self):
        times = np.asarray(self.times, dtype=float)
        qs = np.atleast_2d(np.asarray(self.configurations, dtype=float))
        if len(times) != len(qs) or len(times) == 0:
            raise InputError("an arm schedule needs one time per configuration")
        if not np.all(np.isfinite(times)):
            raise InputError("arm schedule times must be finite numbers of seconds")
        if times[0] != 0.0 or np.any(np.diff(times) <= 0):
            raise InputError("arm schedule times must start at 0 and increase")
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "configurations", qs)

    @property
    def moving(self) -> bool:
        """Whether the arm moves continuously (an interpolated schedule of several entries)."""
        return self.interpolate and len(self.times) > 1

    @property
    def provider_configurations(self) -> np.ndarray:
        """`(K, 6)` the configurations a grid provider tabulates before the run: every entry
        of a schedule; an arm trajectory's first (the provider takes keys along the rest,
        `GridPotentialProvider.prepare`)."""
        return self.configurations[:1] if self.moving else self.configurations

    @property
    def duration_s(self) -> float:
        """Seconds to the last entry."""
        return float(self.times[-1])

    def at(self, t: float) -> np.ndarray:
        """`(6,)` radians, the configuration at time `t` (seconds): before the first entry's
        time the first configuration, after the last the last (never extrapolated)."""
        k = max(int(np.searchsorted(self.times, t, side="right")) - 1, 0)
        if not self.interpolate or k + 1 >= len(self.times) or t <= self.times[k]:
            return self.configurations[k]
        s = (t - self.times[k]) / (self.times[k + 1] - self.times[k])
        a, b = self.configurations[k], self.configurations[k + 1]
        return a + s * (b - a)

    def sampled(self, step_s: float, until_s: float | None = None) -> np.ndarray:
        """`(M, 6)` the configurations at `0, step_s, 2 step_s, ...` up to `until_s` (default
        the last entry's time), both ends included."""
        end = self.duration_s if until_s is None else float(until_s)
        if not (math.isfinite(step_s) and step_s > 0 and math.isfinite(end)):
            raise InputError(
                f"sampling needs a positive step and a finite end, got {step_s} and {end}"
            )
        if end / step_s > 1e6:
            raise InputError(f"sampling every {step_s:g} s to {end:g} s is more than 1e6 samples")
        count = int(np.floor(end / step_s + 1e-9)) + 1
        return np.stack([self.at(t) for t in np.round(step_s * np.arange(count), 9)])


def read_arm_schedule(path: str | Path, interpolate: bool = False) -> ArmSchedule:
    """An arm schedule (or, `interpolate`, an arm trajectory) from a CSV with the header
    `t,q1,...,q6` (t in seconds from 0).

    Raises:
        InputError: see `read_numeric_csv`, and times that do not start at 0 and increase.
    """
    kind = "arm trajectory" if interpolate else "arm schedule"
    data = read_numeric_csv(path, kind, columns=SCHEDULE_COLUMNS)[1]
    try:
        return ArmSchedule(data[:, 0], data[:, 1:], interpolate)
    except InputError as exc:
        raise InputError(f"{path}: {exc}") from None


def validate_schedule(robot, schedule: ArmSchedule) -> None:
    """Check every entry of `schedule` (joint limits, self-collision, ground) and, for an
    arm trajectory, every configuration between its entries (continuously:
    `planning.arm_motion.ArmMotionPlanner.self_clear`).

    Raises:
        InputError: naming the entry (row 1 is the first after the header) or the segment.
    """
    source = "arm trajectory" if schedule.interpolate else "arm schedule"
    for row, q in enumerate(schedule.configurations, start=1):
        try:
            robot.require_valid(q)
        except InputError as exc:
            raise InputError(f"{source} row {row}: {exc}") from None
    if schedule.moving:
        checker = ArmMotionPlanner(robot, OccupancyGrid(np.zeros((1, 1), dtype=bool), 1.0))
        qs = schedule.configurations
        for row in range(1, len(qs)):
            if not checker.self_clear(qs[row - 1], qs[row]):
                raise InputError(
                    f"{source} rows {row}-{row + 1}: the arm between them comes into "
                    "self-collision, under the ground margin or out of its joint limits"
                )
