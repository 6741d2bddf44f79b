"""The global path the MPC tracks: Theta* sized by the footprint, then centred in its passages."""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from dataclasses import dataclass, field, replace

import numpy as np

from npfield_wb.errors import InputError, NoPathError
from npfield_wb.footprint.robot import WholeBodyRobot
from npfield_wb.maps.grid import OccupancyGrid
from npfield_wb.planning.arm_modes import ArmModes, StowConfig
from npfield_wb.planning.hybrid_astar import HybridAStar
from npfield_wb.planning.path_centring import PathCentringConfig, centre_path, shift_sideways
from npfield_wb.planning.path_smoother import SmootherConfig, smooth_path
from npfield_wb.planning.se2_path import SE2Path
from npfield_wb.planning.search_config import HybridAStarConfig
from npfield_wb.planning.search_tables import SearchTables
from npfield_wb.planning.theta_star import theta_star

GLOBAL_PLANNERS = ("theta_star", "hybrid_astar")


@dataclass(frozen=True)
class GlobalPathConfig:
    """How the global path is made.

    Attributes:
        inflation_m: Theta* plans on the map inflated by this radius. None: half the lateral
            span of the footprints the robot will have (across the direction of travel; for
            the folded or outstretched arm the base's half width, the inscribed circle,
            for the arm held sideways more), so a passage the footprint can not
            pass straight through is not planned through.
        margin_m: Theta* first tries the map inflated by this much more, so the path keeps
            off corners that the footprint sweeps while turning; where that closes every
            path, it plans with the bare inflation.
        centring: move the path away from walls (`planning.path_centring`); None keeps the
            shortest path as Theta* gives it.
        planner: `hybrid_astar` (the default: the SE(2) search over the footprints
            themselves, `planning.hybrid_astar`, whose poses and directions the MPC then
            tracks, reverse included: `mpc.timed_path`) or `theta_star` (on the inflated map,
            as above: the paper's configuration). docs/benchmarks.md has the comparison.
        hybrid_astar: the SE(2) search's settings: its heuristic weighted 2 (fast, not
            optimal), and a clearance term strong enough that the path keeps off walls where
            it can, since the MPC tracks it with some error (docs/benchmarks.md).
        budget_s: wall-clock seconds the SE(2) search may take, its heuristics included
            and its pose tables not (as Nav2 Smac's `max_planning_time`); None: it is
            bounded by `hybrid_astar.max_expansions` alone, so its result does not depend on
            how busy the machine is (what the benchmarks use). A search that runs out of
            either says so (`NoPathError`): a path may still exist.
        theta_star_fallback: when the arm takes several configurations on the way and the
            start or goal pose is not clear for all of them (the SE(2) search checks every
            pose with every footprint; a schedule may fold the arm only after the start),
            plan with Theta* instead, sized for their lateral span.
        stow: let the SE(2) search stow the arm to pass where the carried configuration does
            not fit, and take it back after (`planning.arm_modes`); None (default): the arm
            keeps the configurations it is given.
        window_m: the SE(2) search first plans on a window of the map: the box around the
            start and the goal, grown on every side by this much plus their distance, and
            walled in where it cuts the map (so a path clear there is clear on the whole
            map). Where that has no path, on one grown by twice as much, and so on up to the
            whole map, all within one budget. Its tables and heuristics then cost what the
            window's cells cost, not the map's. Only windows of at most a quarter of the
            map's cells are tried (a larger one saves too little to be worth a second
            search), so on a map little larger than the problem, the whole map is planned
            on at once. None: always the whole map.
        smoother: a smoother for the SE(2) path (`planning.path_smoother.SmootherConfig`:
            shortcuts that drop the cusps and turns in place the path does not need, then
            Nav2's smoothing, each checked again by the search's check; its time counts in
            the planning time). None (default): the path as the search found it. The
            smoothed path is smoother, but the MPC's driven path is not, and the NPField
            MPC stalled on more runs following it (docs/benchmarks.md, the SE(2) planner).
    """

    inflation_m: float | None = None
    margin_m: float = 0.15
    centring: PathCentringConfig | None = field(default_factory=PathCentringConfig)
    planner: str = "hybrid_astar"
    hybrid_astar: HybridAStarConfig = field(
        default_factory=lambda: HybridAStarConfig(
            heuristic_weight=2.0, clearance_weight=5.0, clearance_m=0.5
        )
    )
    budget_s: float | None = 10.0
    theta_star_fallback: bool = True
    stow: StowConfig | None = None
    window_m: float | None = 4.0
    smoother: SmootherConfig | None = None

    def __post_init__(self):
        inflation = 0.0 if self.inflation_m is None else self.inflation_m
        if not all(math.isfinite(v) and v >= 0 for v in (inflation, self.margin_m)):
            raise InputError(
                f"inflation_m and margin_m must be finite numbers >= 0 (inflation_m may be "
                f"None), got {self.inflation_m} and {self.margin_m}"
            )
        if self.budget_s is not None and not self.budget_s > 0:
            raise InputError(
                f"budget_s must be a positive number of seconds or None, got {self.budget_s}"
            )
        if self.window_m is not None and not (math.isfinite(self.window_m) and self.window_m > 0):
            raise InputError(f"window_m must be a positive number or None, got {self.window_m}")
        if self.stow is not None and self.planner != "hybrid_astar":
            raise InputError("stowing the arm needs the SE(2) planner (hybrid_astar)")
        if self.planner not in GLOBAL_PLANNERS:
            raise InputError(
                f"unknown global planner '{self.planner}' (known: {', '.join(GLOBAL_PLANNERS)})"
            )

    def shortened(self, factor: float) -> GlobalPathConfig:
        """This config with the SE(2) search's budget divided by `factor`: its seconds, or
        its expansions where it has no wall-clock budget."""
        if self.budget_s is not None:
            return replace(self, budget_s=self.budget_s / factor)
        search = self.hybrid_astar
        fewer = replace(search, max_expansions=max(1, int(search.max_expansions / factor)))
        return replace(self, hybrid_astar=fewer)

    def with_budget(self, expansions: int, seconds: float | None = None) -> GlobalPathConfig:
        """This config with the SE(2) search bounded by `expansions` and, if not None,
        `seconds` of wall-clock time. Without seconds a search's result does not depend on
        the machine's load."""
        search = replace(self.hybrid_astar, max_expansions=int(expansions))
        return replace(self, budget_s=seconds, hybrid_astar=search)


@dataclass(frozen=True)
class GlobalPath:
    """A planned global path.

    Attributes:
        points: `(K, 2)` metres, start to goal, for the base centre.
        inflation_m: the inflation Theta* planned with.
        lateral_offset_m: how far left of the base the footprint's lateral span is centred:
            the centred path is shifted right by it, away from the ends (0 when the path is
            not centred or `inflation_m` is given).
        se2: the SE(2) search's path (headings and directions), for `hybrid_astar`.
    """

    points: np.ndarray
    inflation_m: float
    lateral_offset_m: float
    se2: SE2Path | None = None


def lateral_span(robot: WholeBodyRobot, configurations: np.ndarray) -> tuple[float, float]:
    """`(right, left)` metres: the lowest and highest base-frame y of the footprints of
    `configurations (K, 6)` (right is negative)."""
    boxes = np.array([robot.footprint(q).bbox for q in np.atleast_2d(configurations)])
    return float(boxes[:, 1].min()), float(boxes[:, 3].max())


def plan_global_path(
    grid: OccupancyGrid,
    robot: WholeBodyRobot,
    start_xy,
    goal_xy,
    configurations: np.ndarray,
    config: GlobalPathConfig | None = None,
    start_arm=None,
    swept_step_m: float | None = None,
    tables: SearchTables | None = None,
) -> GlobalPath:
    """A path from `start_xy` to `goal_xy` for a robot whose arm takes `configurations (K, 6)`
    on the way: Theta* between the positions of `start_xy` and `goal_xy` (`(2,)`, or poses
    `(3,)` whose headings it ignores), or the SE(2) search between poses `(3,)`
    (`config.planner`; its path has `se2`, a Theta* fallback's does not).

    With `config.stow`, `configurations` is the one carried configuration, and the search may
    stow the arm on the way (the path's `se2.reconfigurations`); `start_arm` is the arm's
    configuration at the start, carried (default) or stowed.

    With `swept_step_m`, `configurations` sample a moving arm
    (`planning.swept_arm.swept_configurations` at that step): the SE(2) search checks every
    pose with their swept footprint (one table of their union, the exact distance the least
    over them) and keeps `swept_step_m / 2` more margin for the configurations between them.

    `tables`: the obstacle boxes, checkers and relaxed problems kept between searches on the
    whole of `grid` (a controller's replans: `planning.search_tables`); the same path, found
    without building them again. None: built for this search.

    Raises:
        NoPathError: no path (Theta*: on the map inflated by `inflation_m`; the message
            gives it: a footprint too wide for every passage is told so, not driven into
            one).
    """
    config = config or GlobalPathConfig()
    if config.planner == "hybrid_astar":
        found = _hybrid_astar_path(
            grid, robot, start_xy, goal_xy, configurations, config, start_arm, swept_step_m, tables
        )
        if found is not None:
            return found
    start_xy, goal_xy = np.asarray(start_xy, dtype=float)[:2], np.asarray(goal_xy, dtype=float)[:2]
    right, left = lateral_span(robot, configurations)
    inflation = config.inflation_m if config.inflation_m is not None else (left - right) / 2
    # Only a sized and centred path is moved to centre the span.
    offset = (left + right) / 2 if config.inflation_m is None and config.centring else 0.0
    path = None
    if config.margin_m > 0:
        try:
            path = theta_star(grid, start_xy, goal_xy, inflation + config.margin_m)
        except NoPathError:
            path = None  # the start or the goal lies within the margin: the bare inflation
    if path is None:
        path = theta_star(grid, start_xy, goal_xy, inflation)
    if path is None:
        raise NoPathError(
            f"no global path between start and goal for this footprint (the map inflated by "
            f"{inflation:.2f} m, half its lateral span, closes every passage)"
        )
    if config.centring is not None:
        path = centre_path(grid, path, inflation, config.centring)
        path = shift_sideways(path, -offset)
    return GlobalPath(np.asarray(path, dtype=float), float(inflation), float(offset))


def _hybrid_astar_path(
    grid, robot, start, goal, configurations, config, start_arm, swept_step_m=None, tables=None
) -> GlobalPath | None:
    """The SE(2) search's path, on growing windows of the map (`GlobalPathConfig.window_m`);
    None where Theta* is to plan instead (`theta_star_fallback`)."""
    start, goal = np.asarray(start, dtype=float), np.asarray(goal, dtype=float)
    if start.shape != (3,) or goal.shape != (3,):
        raise InputError("the SE(2) planner needs start and goal poses x, y, theta")
    unique = np.unique(np.atleast_2d(configurations), axis=0)
    if config.stow is not None and len(unique) != 1:
        raise InputError(
            "stowing the arm needs one carried arm configuration, not an arm schedule of "
            f"{len(unique)}"
        )
    # What the searches spent, their tables apart (as `SE2Path.planning_s`), and what is left.
    spent, spent_s = 0, 0.0
    left, left_s = config.hybrid_astar.max_expansions, config.budget_s
    for window in _windows(grid, start, goal, config.window_m):
        search = replace(config.hybrid_astar, max_expansions=left)
        path = _search_on(
            window,
            robot,
            start,
            goal,
            unique,
            config,
            search,
            start_arm,
            left_s,
            swept_step_m,
            tables if window is grid else None,  # a window is a new map at every plan
        )
        spent, spent_s = spent + path.expansions, spent_s + path.planning_s
        left = config.hybrid_astar.max_expansions - spent
        left_s = None if config.budget_s is None else config.budget_s - spent_s
        if (
            path.outcome not in ("no_path", "budget")
            or left <= 0
            or (left_s is not None and left_s <= 0)
        ):
            break  # found, the start or the goal not clear (on any window), or out of budget
    path.expansions, path.planning_s = spent, spent_s
    ends = ("start_in_collision", "goal_in_collision")
    if path.outcome in ends and len(unique) > 1 and config.theta_star_fallback:
        return None
    if not path.found:
        raise NoPathError(_no_path_message(path, config, grid, start, goal))
    points = path.poses[:, :2]
    # Rotations in place repeat a position; the path the MPC follows keeps distinct points.
    keep = np.r_[True, np.any(np.abs(np.diff(points, axis=0)) > 1e-9, axis=1)]
    return GlobalPath(points[keep], 0.0, 0.0, se2=path)


def _no_path_message(path: SE2Path, config: GlobalPathConfig, grid, start, goal) -> str:
    """What a search that found no path tells the user: whether none exists, the start or
    the goal is off the map or not clear, or the budget ran out first (then a path may
    still exist)."""
    what = "no global path between start and goal for this footprint"
    if path.outcome in ("start_in_collision", "goal_in_collision"):
        end = path.outcome.split("_")[0]
        x, y = (start if end == "start" else goal)[:2]
        x0, y0, x1, y1 = grid.extent
        if not (x0 <= x <= x1 and y0 <= y <= y1):
            return (
                f"{what}: the {end} pose ({x:g}, {y:g}) lies off the map, which covers x "
                f"{x0:g} to {x1:g} m and y {y0:g} to {y1:g} m"
            )
        return (
            f"{what}: the {end} pose is not clear (closer to an obstacle than the SE(2) "
            f"search's margin, CollisionCheckConfig.margin_m)"
        )
    if path.outcome == "budget":
        spent = f"{path.expansions} of {config.hybrid_astar.max_expansions} expansions"
        if config.budget_s is not None:
            spent += f" in {path.planning_s:.1f} s of {config.budget_s:g} s"
        ended = "the time limit" if path.limit == "time" else "the expansion limit"
        return (
            f"{what} found within the SE(2) search's budget ({spent}; {ended} ended it): "
            f"a path may still "
            f"exist, and a larger budget may find it (GlobalPathConfig.budget_s and "
            f"hybrid_astar.max_expansions; `plan --planning-time`)"
        )
    if path.expansions == 0:
        return (
            f"{what}: no sequence of cells and headings where it may fit joins the start to "
            f"the goal (SE(2) search, before any expansion)"
        )
    return f"{what}: the SE(2) search ran out of poses to try ({path.expansions} expansions)"


def _windows(grid, start, goal, window_m) -> Iterator[OccupancyGrid]:
    """The maps the search plans on, in turn: windows around `start` and `goal`, each walled
    in where it cuts the map, then the whole map."""
    if window_m is not None:
        lo, hi = np.minimum(start[:2], goal[:2]), np.maximum(start[:2], goal[:2])
        pad = window_m + float(np.hypot(*(goal[:2] - start[:2])))
        x0, y0, x1, y1 = grid.extent
        while lo[0] - pad > x0 or lo[1] - pad > y0 or hi[0] + pad < x1 or hi[1] + pad < y1:
            window = grid.cropped(lo - pad, hi + pad, wall_cuts=True)
            if window.occupied.size * 4 > grid.occupied.size:
                break  # it would save too little of the map to be worth a second search
            yield window
            pad *= 2
    yield grid


def _search_on(
    grid, robot, start, goal, unique, config, search, start_arm, budget_s, swept_step_m, tables
):
    """One SE(2) search on `grid` for the arm configurations `unique (K, 6)`, with `tables`
    (None: tables of its own)."""
    tables = tables if tables is not None else SearchTables()
    boxes = tables.boxes(grid)
    swept = swept_step_m if len(unique) > 1 else None
    checker = tables.search_checker(robot, grid, unique, swept)
    modes = None
    if config.stow is not None:
        modes = ArmModes(robot, grid, unique[0], config.stow, carried_checker=checker, boxes=boxes)
    planner = HybridAStar(checker, search, modes, tables)
    path = planner.plan(start, goal, budget_s=budget_s, start_arm=start_arm)
    if path.found and config.smoother is not None:
        began = time.perf_counter()
        smoothed = smooth_path(path, planner.checkers, config.smoother, search)
        smoothed.planning_s += time.perf_counter() - began
        return smoothed
    return path
