"""The closed loop's settings: the controller's speed, goal tolerances, recoveries, replanning,
arm execution, and the global planner and safety filter it uses."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from npfield_wb.errors import InputError, require_non_negative, require_positive
from npfield_wb.mpc.safety_filter import SafetyFilterConfig
from npfield_wb.planning.global_path import GlobalPathConfig


@dataclass(frozen=True)
class LoopConfig:
    """Settings of the closed loop.

    Attributes:
        speed: reference speed, m/s.
        time_limit_s: simulated seconds before giving up.
        goal_tolerance_m: the goal is reached within this distance.
        goal_tolerance_rad: and, with the SE(2) planner (whose path ends in the goal's
            heading), within this heading of the goal's.
        global_path: how the global path is planned (`planning.global_path`).
        preview_arm: give each horizon stage the footprint of the arm pose it will have
            (False: the current one for the whole horizon, as the paper does).
        time_factor: the run may take this many times the reference's own travel time along
            the global path, when that exceeds `time_limit_s`.
        goal_relax_m: within this distance of the goal a stage's potential weight falls
            linearly, down to `goal_relax_min` at the goal. The potential's tail still pushes
            about 0.5 m away from walls; unrelaxed, a goal near one can not be reached to
            `goal_tolerance_m`, while J_o's steep rise close to contact is kept.
        goal_relax_min: the potential weight's factor at the goal. On an SE(2) path, once the
            robot is within `goal_tolerance_m` of the goal's position, the weight is 0: what
            is left is the plan's last rotation in place to the goal's heading, checked by
            the planner and by the safety filter.
        tight_clearance_m: with the SE(2) planner, a stage whose reference pose has less than
            this exact clearance on the checked plan gets a lower potential weight, linearly
            down to `tight_weight` at no clearance: where the plan passes a gap with
            centimetres to spare, the MPC follows it instead of being pushed back by the
            potential (whose tail reaches about 0.5 m), and the safety filter, not the
            potential, keeps it clear. 0: the weight is not lowered.
        tight_weight: see `tight_clearance_m`.
        lead_m: when the robot falls behind, its reference keeps moving at `speed` up to
            this far (metres of path) ahead of the robot's own place on the path. A reference
            that restarts at the robot every step exerts no more pull on a stalled robot than
            on a moving one, so it stops wherever the potential ahead rises (a doorway);
            the lead's growing tracking error carries it in. After a braking step (the
            safety filter refused the plan) the next reference restarts at the robot: a lead
            that grew while the robot stood would pull the plan across the corner it braked
            for. 0: always restart at the robot.
        lead_hold_potential: while the last plan's highest stage potential exceeds this, the
            lead shrinks instead of growing, so the pull never outgrows a barrier the plan
            would have to cross. None (default): the lead always grows; the safety filter,
            not the potential, keeps the robot off what it would run into (NPField
            overestimates narrow passages, and a held lead left robots in front of them:
            docs/benchmarks.md, "The MPC").
        progress_m: the progress checker (as Nav2's): a robot that has neither moved this far
            nor turned `progress_rad` within `progress_window_s` of simulated time is stalled;
            the global path is then planned again from where it stands (a recovery).
        progress_rad: see `progress_m`.
        progress_window_s: see `progress_m`.
        max_recoveries: after this many recoveries a stalled run ends (`stalled`). The
            recoveries alternate as Nav2's do: replan from where the robot stands; then back
            up `backup_m` straight (when the exact distance keeps the safety filter's clearance
            along it) and replan; and so on.
        backup_m: metres a back-up recovery reverses.
        clear_potential_s: after each recovery, every stage's potential weight is zero for
            this many seconds of simulated time: the robot follows the path alone, which was
            planned clear, as Nav2's clear-costmap recovery lets a controller past what its
            local costmap holds wrongly (a learned field's false alarm in front of a
            passage). The safety filter still checks every plan; without a filter nothing is
            cleared. 0: off.
        replan_period_s: plan the global path again from where the robot stands every this
            many seconds of simulated time (Nav2's default behaviour tree does so at 1 Hz);
            None: only on recoveries, map updates that block the path or free cells, and a
            moving arm's next window. (The path is planned for every arm configuration the
            planner is told of.)
        arm_window_s: with an arm trajectory (the arm moving while the base drives), the
            global path is planned for the configurations of the next `arm_window_s` of it
            (their swept footprint, `planning.swept_arm`), and the arm goes no further along
            its trajectory than the path was planned for: every configuration the robot may
            have on the path is one it was planned with. Once less than the MPC's horizon
            of the window is left, the path is planned again from where the robot stands for
            the next one (so the horizon's stages see the arm move on);
            where that finds no path, shorter windows are tried, down to the arm held where
            it is, and the arm waits at the end of its window until the path ahead opens
            (tries for a longer window get a fifth of the search's budget, and wait 1 s, then
            twice as long after each that finds none, up to 8 s).
        reconfigure_within_m: with stowing, a leg that ends in an arm motion is done once the
            robot stands (below 0.05 m/s) within this distance of its end, or reaches it to
            the goal tolerances: the potential, which knows nothing of the coming motion,
            can hold the carried arm short of the place the plan stows it. The motion is
            planned and checked where the robot stands.
        safety_filter: the plan's states within braking distance are checked with the exact
            whole-body distance, with the planned arm, before the plan is sent (see
            `SafetyFilter`). None: the potential alone keeps the robot clear.
    """

    speed: float = 0.6
    time_limit_s: float = 60.0
    goal_tolerance_m: float = 0.1
    goal_tolerance_rad: float = 0.15
    global_path: GlobalPathConfig = field(default_factory=GlobalPathConfig)
    preview_arm: bool = True
    time_factor: float = 3.0
    goal_relax_m: float = 1.0
    goal_relax_min: float = 0.25
    tight_clearance_m: float = 0.5
    tight_weight: float = 0.02
    lead_m: float = 1.5
    lead_hold_potential: float | None = None
    safety_filter: SafetyFilterConfig | None = field(default_factory=SafetyFilterConfig)
    progress_m: float = 0.5
    progress_rad: float = 0.5
    progress_window_s: float = 10.0
    max_recoveries: int = 3
    backup_m: float = 0.3
    clear_potential_s: float = 4.0
    replan_period_s: float | None = None
    reconfigure_within_m: float = 0.3
    arm_window_s: float = 5.0

    def __post_init__(self):
        names = ("speed", "time_limit_s", "goal_tolerance_m", "goal_tolerance_rad", "time_factor")
        require_positive(self, (*names, "progress_window_s", "backup_m", "arm_window_s"), "loop")
        if self.replan_period_s is not None:
            require_positive(self, ("replan_period_s",), "loop")
        at_least_zero = ("clear_potential_s", "goal_relax_m", "goal_relax_min", "tight_weight")
        at_least_zero += ("tight_clearance_m", "lead_m", "progress_m", "progress_rad")
        at_least_zero += ("reconfigure_within_m",)
        require_non_negative(self, at_least_zero, "loop")
        if self.lead_hold_potential is not None and not math.isfinite(self.lead_hold_potential):
            raise InputError(
                f"loop setting lead_hold_potential must be finite or None, got "
                f"{self.lead_hold_potential}"
            )
        recoveries = self.max_recoveries
        if isinstance(recoveries, bool) or not (isinstance(recoveries, int) and recoveries >= 0):
            raise InputError(
                f"loop setting max_recoveries must be an integer >= 0, got {recoveries}"
            )
