"""OMPL's termination condition for a budget of validity checks and/or wall-clock seconds."""

from __future__ import annotations

from collections.abc import Callable

from npfield_wb.errors import InputError


def termination(checks_made: Callable[[], int], checks: int | None, seconds: float | None):
    """An `ompl.base.PlannerTerminationCondition` that stops a search once `checks` more
    validity checks have been made (`checks_made()` counts them) or `seconds` have passed,
    whichever comes first; None leaves out that limit, and one must be given. Bounded by
    checks alone, a seeded search gives the same result however busy the machine is."""
    from ompl import base as ob

    if checks is None and seconds is None:
        raise InputError("a sampling search needs a budget of checks or of seconds")
    conditions = []
    if checks is not None:
        stop_at = checks_made() + int(checks)
        conditions.append(ob.PlannerTerminationCondition(lambda: checks_made() >= stop_at))
    if seconds is not None:
        conditions.append(ob.timedPlannerTerminationCondition(float(seconds)))
    if len(conditions) == 1:
        return conditions[0]
    return ob.plannerOrTerminationCondition(*conditions)
