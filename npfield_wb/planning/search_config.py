"""Settings of the SE(2) search (`planning.hybrid_astar`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from npfield_wb.errors import InputError, require_non_negative, require_positive


@dataclass(frozen=True)
class HybridAStarConfig:
    """Settings of the SE(2) search.

    Attributes:
        step_m: driven length of one straight or arc motion.
        turn_rad: heading change of one arc (its radius is `step_m / turn_rad`).
        rotate_rad: heading change of one rotation in place.
        fine_rotate_rad: heading change of a second, shorter rotation in place (0: none). The
            arcs and the longer rotation reach only headings a multiple of 15 degrees from the
            start's, and a passage the footprint fits within a few degrees of its axis may
            need one in between.
        reverse: plan reverse motions (False: forward and rotations in place only, for a
            follower that drives forward).
        reverse_penalty: factor on the length driven in reverse.
        turn_penalty: cost (metres) per radian turned while driving.
        rotation_cost_m: cost (metres) per radian turned in place.
        change_penalty_m: cost (metres) of each change of direction of travel.
        clearance_m: below this tabulated distance a motion pays the clearance term.
        clearance_weight: cost per metre driven per metre below `clearance_m`.
        analytic_every: try the analytic expansion every this many expansions (and always
            within `analytic_radius_m` of the goal).
        analytic_radius_m: see `analytic_every`.
        goal_tolerance_m: a pose this close to the goal position, within `goal_tolerance_rad`
            of its heading, ends the search.
        goal_tolerance_rad: see `goal_tolerance_m`.
        max_expansions: the search gives up after this many expansions (outcome `budget`).
        heuristic_weight: factor on the heuristic (above 1: faster, no longer optimal).
        heading_bins: heading bins of the search's visited set (the table's headings are the
            collision check's).
        heuristic_headings: heading groups of the relaxed problem (they must divide the
            table's headings): more are more informed and slower to compute.
        uncertain_factor: the relaxed problem's cost factor where some heading of a group is
            not clear by the table's nominal distance.
        lateral_factor: the relaxed problem's cost factor of a step across the heading.
        heuristic_reach: the relaxed cost-to-go is first computed only out to this factor
            times the start's straight-line distance to the goal (plus 2 m); beyond, the
            heuristic takes that reach, and where the start lies beyond it the whole field
            is computed.
        departure_m: a start closer than a motion's margin (a robot that stopped within a
            few centimetres of the margin, beside a wall) has its motions checked as finely
            as its distance needs (`FootprintCollisionChecker.confirm_departure`), and so
            does every pose reached from it while it stays that close, out to this far from
            the start; beyond, motions are checked as usual. 0: off.
    """

    step_m: float = 0.2
    turn_rad: float = math.radians(15.0)
    rotate_rad: float = math.radians(15.0)
    fine_rotate_rad: float = math.radians(5.0)
    reverse: bool = True
    reverse_penalty: float = 2.0
    turn_penalty: float = 0.1
    rotation_cost_m: float = 0.15
    change_penalty_m: float = 0.5
    clearance_m: float = 0.3
    clearance_weight: float = 1.0
    analytic_every: int = 10
    analytic_radius_m: float = 1.0
    goal_tolerance_m: float = 0.1
    goal_tolerance_rad: float = 0.15
    max_expansions: int = 200_000
    heuristic_weight: float = 1.0
    heading_bins: int = 72
    heuristic_headings: int = 12
    uncertain_factor: float = 20.0
    heuristic_reach: float = 3.0
    lateral_factor: float = 20.0
    departure_m: float = 1.0

    def __post_init__(self):
        positive = ("step_m", "turn_rad", "rotate_rad", "goal_tolerance_m", "goal_tolerance_rad")
        require_positive(
            self, (*positive, "heuristic_weight", "heuristic_headings"), "SE(2) planner"
        )
        for name in ("uncertain_factor", "heuristic_reach", "lateral_factor"):
            if not getattr(self, name) >= 1:
                raise InputError(f"SE(2) planner setting {name} must be at least 1")
        if not (math.isfinite(self.reverse_penalty) and self.reverse_penalty >= 1):
            raise InputError("SE(2) planner setting reverse_penalty must be at least 1")
        # A negative cost would let the search loop (and its relaxed problem's Dijkstra
        # fail); NaN would make every cost NaN.
        costs = ("turn_penalty", "rotation_cost_m", "change_penalty_m", "clearance_m")
        costs += ("clearance_weight", "analytic_radius_m", "fine_rotate_rad", "departure_m")
        require_non_negative(self, costs, "SE(2) planner")
        counts = ("analytic_every", "max_expansions", "heading_bins")
        for name in counts:
            value = getattr(self, name)
            if isinstance(value, bool) or not (isinstance(value, int) and value >= 1):
                raise InputError(
                    f"SE(2) planner setting {name} must be a positive integer, got {value}"
                )
