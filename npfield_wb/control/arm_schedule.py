"""The arm configuration over a run: piecewise constant, read from a CSV `t,q1,...,q6`."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from npfield_wb.csv_files import read_numeric_csv
from npfield_wb.errors import InputError

SCHEDULE_COLUMNS = ("t", "q1", "q2", "q3", "q4", "q5", "q6")
"""Header of an arm schedule file: seconds from the run's start, then radians."""


@dataclass(frozen=True)
class ArmSchedule:
    """The arm configuration over time: `q(t)` is the last entry whose time is <= t.

    Attributes:
        times: `(K,)` seconds, increasing, the first 0.
        configurations: `(K, 6)` radians.
    """

    times: np.ndarray
    configurations: np.ndarray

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

    def at(self, t: float) -> np.ndarray:
        k = int(np.searchsorted(self.times, t, side="right")) - 1
        return self.configurations[max(k, 0)]


def read_arm_schedule(path: str | Path) -> ArmSchedule:
    """An arm schedule from a CSV with the header `t,q1,...,q6` (t in seconds from 0).

    Raises:
        InputError: see `read_numeric_csv`, and times that do not start at 0 and increase.
    """
    data = read_numeric_csv(path, "arm schedule", columns=SCHEDULE_COLUMNS)[1]
    try:
        return ArmSchedule(data[:, 0], data[:, 1:])
    except InputError as exc:
        raise InputError(f"{path}: {exc}") from None
