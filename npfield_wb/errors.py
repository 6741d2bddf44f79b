"""Exceptions raised for problems a user can fix (bad input, missing files)."""

import math


class NPFieldError(Exception):
    """Base class of every error the library raises on purpose."""


class InputError(NPFieldError, ValueError):
    """A value handed in by the user is malformed, out of range or inconsistent.

    The message names the offending item (a joint, a file, a row) so that the CLI can print it
    as a one-line diagnostic.
    """


class NoPathError(InputError):
    """No path between start and goal fits the robot's footprint.

    Attributes:
        planning_s: wall-clock seconds spent before the planner gave up, where the caller
            measured them (`Controller.set_goal` does); None otherwise.
    """

    def __init__(self, message: str, planning_s: float | None = None):
        super().__init__(message)
        self.planning_s = planning_s


def require_positive(config, names: tuple[str, ...], what: str) -> None:
    """Raise `InputError` naming every field of `names` of `config` that is not a finite
    number above 0 (`what` says whose settings they are)."""
    bad = []
    for name in names:
        value = getattr(config, name)
        if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
            bad.append(f"{name}={value}")
    if bad:
        raise InputError(f"{what} settings must be positive numbers, got {', '.join(bad)}")


def require_non_negative(config, names: tuple[str, ...], what: str) -> None:
    """Raise `InputError` naming every field of `names` of `config` that is not a finite
    number at least 0 (`what` says whose settings they are)."""
    bad = []
    for name in names:
        value = getattr(config, name)
        if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
            bad.append(f"{name}={value}")
    if bad:
        raise InputError(f"{what} settings must be finite numbers >= 0, got {', '.join(bad)}")
