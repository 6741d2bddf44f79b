"""The SE(2) path's smoother: shortcuts first, then nav2_smac_planner's smoothing, every
change checked again with the search's own conservative check.

The search's path is made of short arcs, rotations in place and, where it had to back up,
cusps; the MPC stops at each cusp and turns on the spot at each rotation. The smoother works on
each leg (the stretch driven with one arm configuration, `SE2Path.legs`) apart, the leg's
first and last pose fixed, in two passes:

- Shortcuts: from each knot (a pose about every `knot_m` metres of the leg, and every pose
  where the direction of travel changes) the farthest knot within `reach_m` that one cubic
  Hermite curve reaches, driven forward (or in reverse, where the stretch it replaces
  reverses), its tangents the two poses' headings. The curve is taken only where it bends
  at most `max_curvature`, costs no more than the stretch it replaces by the search's own
  cost (driven length, reverse, turns, cusps and the clearance term: `HybridAStarConfig`),
  comes no closer to obstacles by the pose table than that stretch did (or than the
  search's `clearance_m`), and is clear by the checker's motion check. Cusps and turns in
  place the path does not need go here.
- Smoothing: each run of one direction of travel, its knots moved as nav2_smac_planner's
  smoother moves a path's points (`w_data` toward where they were, `w_smooth` toward their
  neighbours' midpoint, until they move less than `tolerance`), then a clamped cubic spline
  through them, tangent to the run's end headings. A run whose smoothed form breaks one of
  the shortcut's rules stays as it was.

The result has the path's outcome and cost; its poses are sampled as finely as the checker
samples a motion, and its reconfigurations point at the same base poses.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

from npfield_wb.errors import InputError, require_positive
from npfield_wb.planning.motion_primitives import FORWARD, REVERSE, ROTATE
from npfield_wb.planning.se2_collision import AllOfCheckers, FootprintCollisionChecker
from npfield_wb.planning.se2_path import SE2Path
from npfield_wb.planning.search_config import HybridAStarConfig
from npfield_wb.se2 import poses_between, wrap_angle

Checker = FootprintCollisionChecker | AllOfCheckers


@dataclass(frozen=True)
class SmootherConfig:
    """Settings of the SE(2) path's smoother.

    Attributes:
        knot_m: spacing of the knots the shortcuts join and the smoothing moves, metres.
        reach_m: the longest stretch (its driven length, metres) one shortcut replaces.
        max_curvature: the sharpest bend a shortcut or a smoothed run may have, 1/m.
        w_smooth: weight of the pull toward the neighbours' midpoint (Nav2's `w_smooth`).
        w_data: weight of the pull back toward the knot's place (Nav2's `w_data`).
        tolerance: the smoothing stops when its knots move less than this in one sweep
            (summed, metres).
        max_iterations: and at most after this many sweeps.
    """

    knot_m: float = 0.25
    reach_m: float = 4.0
    max_curvature: float = 2.0
    w_smooth: float = 0.3
    w_data: float = 0.2
    tolerance: float = 1e-10
    max_iterations: int = 1000

    def __post_init__(self):
        require_positive(self, ("knot_m", "reach_m", "max_curvature", "tolerance"), "smoother")
        if not (0 <= self.w_smooth <= 0.5 and 0 <= self.w_data <= 1):
            raise InputError(
                f"smoother weights must lie in 0 <= w_smooth <= 0.5 and 0 <= w_data <= 1, got "
                f"{self.w_smooth} and {self.w_data}"
            )
        if not (isinstance(self.max_iterations, int) and self.max_iterations >= 0):
            raise InputError("smoother setting max_iterations must be an integer >= 0")


def smooth_path(
    path: SE2Path,
    checkers: Sequence[Checker],
    config: SmootherConfig | None = None,
    search: HybridAStarConfig | None = None,
) -> SE2Path:
    """`path` smoothed (see the module's docstring); unchanged where it was not found.

    Args:
        path: the SE(2) search's path.
        checkers: the conservative check of each arm mode (`path.modes` indexes it); the one
            check for a path without arm modes.
        config: smoother settings.
        search: the settings of the search that found the path, whose cost a change may not
            raise.
    """
    config = config or SmootherConfig()
    search = search or HybridAStarConfig()
    if not path.found or len(path.poses) < 3:
        return path
    modes = path.modes if len(path.modes) == len(path.poses) else np.zeros(len(path.poses), int)
    poses, dirs, kinds, rcs = [], [], [], []
    for k, leg in enumerate(path.legs()):
        mode = int(modes[leg.start])
        p, d = smooth_leg(path.poses[leg], path.direction[leg], checkers[mode], config, search)
        poses.append(p)
        dirs.append(d)
        kinds.append(np.full(len(p), mode, dtype=np.int64))
        if k < len(path.reconfigurations):
            at = sum(len(x) for x in poses) - 1
            rcs.append(dataclasses.replace(path.reconfigurations[k], index=at))
    return dataclasses.replace(
        path,
        poses=np.vstack(poses),
        direction=np.concatenate(dirs).astype(np.int64),
        modes=np.concatenate(kinds),
        reconfigurations=tuple(rcs),
    )


def smooth_leg(
    poses: np.ndarray,
    direction: np.ndarray,
    checker: Checker,
    config: SmootherConfig,
    search: HybridAStarConfig,
) -> tuple[np.ndarray, np.ndarray]:
    """One leg smoothed: `(poses (M, 3), direction (M,))` from `poses (K, 3)` and the
    `direction (K,)` of travel into each (`SE2Path`'s), its first and last pose kept."""
    poses = np.asarray(poses, dtype=float)
    direction = np.asarray(direction, dtype=np.int64)
    if len(poses) < 3:
        return poses, direction
    judge = _Judge(checker, config, search)
    poses, direction = _shortcut(poses, direction, judge)
    return _smoothed_runs(poses, direction, judge)


class _Judge:
    """Whether a replacement for a stretch of the leg may be taken (the module's rules)."""

    def __init__(self, checker: Checker, config: SmootherConfig, search: HybridAStarConfig):
        self.checker, self.config, self.search = checker, config, search
        self.ds, self.step_rad = checker.config.step_m, checker.config.step_rad

    def accepts(self, new, new_dirs, old, old_dirs, curvature: float) -> bool:
        """Whether the samples `new (M, 3)` driven as `new_dirs (M,)` may replace `old (K, 3)`
        driven as `old_dirs (K,)`, both from the same first pose to the same last pose;
        `curvature`: new's sharpest bend, 1/m."""
        if curvature > self.config.max_curvature or len(new) < 2:
            return False
        d_new = self.checker.table_distance(new)
        d_old = self.checker.table_distance(old)
        if d_new.min() < min(float(d_old.min()), self.search.clearance_m) - 1e-9:
            return False
        if self.cost(new, new_dirs, d_new) > self.cost(old, old_dirs, d_old) + 1e-9:
            return False
        moved = new[1:]
        return bool(self.checker.valid_motions(moved, np.zeros(len(moved), np.int64), True)[0])

    def cost(self, samples: np.ndarray, dirs: np.ndarray, d_table: np.ndarray) -> float:
        """The search's cost of driving through `samples (K, 3)` (`dirs[k]` into sample k),
        with `d_table (K,)` their table distances, metres (`HybridAStarConfig`'s terms)."""
        moving = dirs[1:][dirs[1:] != ROTATE]
        cusps = np.count_nonzero(moving[1:] != moving[:-1])
        return float(
            self.step_costs(samples, dirs, d_table).sum() + self.search.change_penalty_m * cusps
        )

    def step_costs(self, samples, dirs, d_table) -> np.ndarray:
        """`(..., K - 1)` the cost of each step between `samples (..., K, 3)` driven as `dirs
        (K,)`, with `d_table (..., K)` their table distances; cusps apart."""
        c = self.search
        step = np.diff(samples, axis=-2)
        length = np.hypot(step[..., 0], step[..., 1])
        turn = np.abs(wrap_angle(step[..., 2]))
        into = dirs[1:]
        rotating = into == ROTATE
        factor = np.where(into == REVERSE, c.reverse_penalty, 1.0)
        driven = np.where(
            rotating, c.rotation_cost_m * turn, length * factor + c.turn_penalty * turn
        )
        short = np.clip(c.clearance_m - d_table[..., 1:], 0.0, c.clearance_m)
        # A rotation in place pays the clearance term as a 5 cm motion per rotation step, as
        # the search's primitives do.
        span = np.where(rotating, 0.05 * turn / c.rotate_rad, length)
        return driven + c.clearance_weight * short * span

    def stretch_costs(self, leg, at: int, stops: np.ndarray) -> np.ndarray:
        """`(J,)`: `cost` of `leg` (its poses, directions and table distances) from its pose
        `at` to each of `stops (J,)`."""
        poses, dirs, d_leg = leg
        total = np.r_[0.0, np.cumsum(self.step_costs(poses, dirs, d_leg))]
        # A cusp counts at a moving step whose sense differs from the moving step before it
        # within the stretch.
        moving = np.flatnonzero(dirs != ROTATE)
        moving = moving[moving > at]
        flips = np.r_[False, dirs[moving[1:]] != dirs[moving[:-1]]]
        within = np.searchsorted(moving, stops, side="right")
        cusps = np.r_[0, np.cumsum(flips)][within]
        return total[stops] - total[at] + self.search.change_penalty_m * cusps


def _knots(poses: np.ndarray, direction: np.ndarray, knot_m: float) -> np.ndarray:
    """Indices of the leg's knots: its ends, every pose where the direction of travel
    changes, and a pose about every `knot_m` of driven length between."""
    step = np.r_[0.0, np.hypot(*np.diff(poses[:, :2], axis=0).T)]
    change = np.flatnonzero(direction[1:-1] != direction[2:]) + 1
    out, run = [0], 0.0
    changes = set(change.tolist())
    for i in range(1, len(poses) - 1):
        run += step[i]
        if i in changes or run >= knot_m:
            out.append(i)
            run = 0.0
    out.append(len(poses) - 1)
    return np.array(out, dtype=np.int64)


def _shortcut(poses, direction, judge: _Judge) -> tuple[np.ndarray, np.ndarray]:
    """The leg with stretches between knots replaced by Hermite curves where the rules allow."""
    config = judge.config
    knots = _knots(poses, direction, config.knot_m)
    leg = (poses, direction, judge.checker.table_distance(poses))
    along = np.r_[0.0, np.cumsum(np.hypot(*np.diff(poses[:, :2], axis=0).T))]
    out_p, out_d = [poses[:1]], [direction[:1]]
    k = 0
    while k < len(knots) - 1:
        a = knots[k]
        far = int(np.searchsorted(along[knots], along[a] + config.reach_m, side="right")) - 1
        taken = None
        ahead = knots[k + 2 : max(far, k + 1) + 1]
        old = direction[a + 1 : ahead[-1] + 1] if len(ahead) else direction[:0]
        moving = old[old != ROTATE]
        # Each candidate's sense: forward, unless the stretches reverse (then either).
        senses = [FORWARD] if not len(moving) or (moving == FORWARD).any() else []
        if (moving == REVERSE).any():
            senses.append(REVERSE)
        # The rules judged coarsely first, for all candidates at once: most fail them.
        worth = {
            sense: _screened(poses[a], poses[ahead], sense, judge, leg, a, ahead)
            for sense in senses
        }
        for j in range(len(ahead) - 1, -1, -1):
            b = ahead[j]
            for sense in senses:
                if not worth[sense][j]:
                    continue
                curve = _hermite(poses[a], poses[b], sense, judge)
                if curve is None:
                    continue
                senses_new = np.full(len(curve[0]), sense, dtype=np.int64)
                if judge.accepts(
                    curve[0], senses_new, poses[a : b + 1], direction[a : b + 1], curve[1]
                ):
                    taken = (k + 2 + j, curve[0][1:], sense)
                    break
            if taken is not None:
                break
        if taken is None:
            b = knots[k + 1]
            out_p.append(poses[a + 1 : b + 1])
            out_d.append(direction[a + 1 : b + 1])
            k += 1
        else:
            j, samples, sense = taken
            out_p.append(samples)
            out_d.append(np.full(len(samples), sense, dtype=np.int64))
            k = j
    return np.vstack(out_p), np.concatenate(out_d)


def _hermite(a, b, sense: int, judge: _Judge) -> tuple[np.ndarray, float] | None:
    """The cubic Hermite curve from pose `a (3,)` to `b (3,)` driven in `sense` (tangents of
    the chord's length along the headings, reversed in reverse): `(samples (M, 3) as the
    check samples a motion, a first and b last; its sharpest bend, 1/m)`; None where a and b
    coincide."""
    chord = float(math.hypot(b[0] - a[0], b[1] - a[1]))
    if chord < 1e-6:
        return None
    tangents = sense * chord * np.array([_unit(a[2]), _unit(b[2])])
    curve = _Hermite(a[:2], b[:2], tangents[0], tangents[1])
    c = judge.config
    return _sampled(curve, 0.0, 1.0, a, b, sense, judge.ds, judge.step_rad, c.max_curvature)


class _Hermite:
    """Cubic Hermite segments over `t` in `[0, 1]`, called as scipy's splines are
    (`curve(t, nu)`: the `nu`-th derivative at `t (T,)`): from `p0` to `p1` with tangents
    `m0`, `m1`, each `(2,)` or `(J, 2)` (J segments at once: `(J, T, 2)`; else `(T, 2)`)."""

    def __init__(self, p0, p1, m0, m1):
        self.p0, self.p1, self.m0, self.m1 = (np.asarray(v, dtype=float) for v in (p0, p1, m0, m1))

    def __call__(self, t, nu: int = 0) -> np.ndarray:
        t = np.asarray(t, dtype=float)[:, None]
        if nu == 0:
            w = (2 * t**3 - 3 * t**2 + 1, t**3 - 2 * t**2 + t, -2 * t**3 + 3 * t**2, t**3 - t**2)
        elif nu == 1:
            w = (6 * t**2 - 6 * t, 3 * t**2 - 4 * t + 1, -6 * t**2 + 6 * t, 3 * t**2 - 2 * t)
        else:
            w = (12 * t - 6, 6 * t - 4, -12 * t + 6, 6 * t - 2)
        p0, m0, p1, m1 = (v[..., None, :] for v in (self.p0, self.m0, self.p1, self.m1))
        return w[0] * p0 + w[1] * m0 + w[2] * p1 + w[3] * m1


def _unit(theta: float) -> np.ndarray:
    return np.array([math.cos(theta), math.sin(theta)])


def _screened(a, ends, sense: int, judge: _Judge, leg, at: int, stops) -> np.ndarray:
    """`(J,) bool`: which of `_hermite`'s curves from `a (3,)` (the pose `at` of `leg`: its
    poses, directions and table distances) to each of `ends (J, 3)` (its poses `stops
    (J,)`) may pass the rules, judged on 33 samples of each: their bend, the table's
    refusal, the table distance and the cost. Most fail here, for the price of one table
    lookup for all."""
    c, search = judge.config, judge.search
    t = np.linspace(0.0, 1.0, 33)
    chord = np.hypot(ends[:, 0] - a[0], ends[:, 1] - a[1])
    m0 = sense * chord[:, None] * _unit(a[2])[None, :]
    m1 = sense * chord[:, None] * np.column_stack([np.cos(ends[:, 2]), np.sin(ends[:, 2])])
    curve = _Hermite(a[:2], ends[:, :2], m0, m1)
    xy, d1, d2 = curve(t), curve(t, 1), curve(t, 2)  # (J, 33, 2)
    speed = np.hypot(d1[..., 0], d1[..., 1])
    cross = np.abs(d1[..., 0] * d2[..., 1] - d1[..., 1] * d2[..., 0])
    with np.errstate(divide="ignore", invalid="ignore"):
        bend = np.where(speed > 1e-9, cross / np.maximum(speed, 1e-300) ** 3, np.inf).max(axis=1)
    ok = (chord > 1e-6) & (bend <= c.max_curvature)
    if not ok.any():
        return ok
    heading = np.arctan2(d1[..., 1], d1[..., 0]) + (math.pi if sense == REVERSE else 0.0)
    coarse = np.concatenate([xy, heading[..., None]], axis=2)  # (J, 33, 3)
    count = coarse.shape[1]
    flat = coarse.reshape(-1, 3)
    refused, _, d_flat = judge.checker.screen(flat, np.repeat(np.arange(len(ends)), count))
    d_new = d_flat.reshape(len(ends), count)
    ok &= ~refused
    least = np.minimum.accumulate(leg[2][at:])[stops - at]
    ok &= d_new.min(axis=1) >= np.minimum(least, search.clearance_m) - 1e-9
    old = judge.stretch_costs(leg, at, stops)
    new = judge.step_costs(coarse, np.full(count, sense), d_new).sum(axis=-1)
    # The coarse samples misjudge a cost by little: only clear losses are dropped here.
    ok &= new <= 1.01 * old + 0.01
    return ok


def _sampled(spline, t0, t1, a, b, sense, ds, step_rad, max_curvature) -> tuple[np.ndarray, float]:
    """A planar curve `spline(t)`, `t0..t1`, as poses at most `ds` apart along it and
    `step_rad` apart in heading, headings along
    its tangent (turned half a turn in reverse), continuous from `a`'s and ending at `b`
    exactly; and its sharpest bend (1/m). A curve bending more than `max_curvature` comes
    back without samples."""
    fine = np.linspace(t0, t1, 64 + math.ceil(_length(spline, t0, t1) / ds))
    d1, d2 = spline(fine, 1), spline(fine, 2)
    speed = np.hypot(d1[:, 0], d1[:, 1])
    if speed.min() < 1e-9:
        return np.empty((0, 3)), math.inf  # a cusp within the curve
    bend = float(np.max(np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / speed**3))
    if bend > max_curvature:
        return np.empty((0, 3)), bend  # refused as it is: not sampled
    xy = spline(fine)
    along = np.r_[0.0, np.cumsum(np.hypot(*np.diff(xy, axis=0).T))]
    # At most a check step apart in position and, along this curve's sharpest bend, heading.
    count = max(1, math.ceil(along[-1] * max(1.0 / ds, bend / step_rad) / 0.9))
    t = np.interp(np.linspace(0.0, along[-1], count + 1), along, fine)
    tangent = spline(t, 1)
    heading = np.arctan2(tangent[:, 1], tangent[:, 0]) + (math.pi if sense == REVERSE else 0.0)
    heading = a[2] + np.r_[0.0, np.cumsum(wrap_angle(np.diff(heading)))]
    heading[0] = a[2]
    out = np.column_stack([spline(t), heading])
    out[0], out[-1] = a, b
    # b's heading continues the curve's turn, not the angle as b gives it.
    out[-1, 2] = heading[-1] + wrap_angle(b[2] - heading[-1])
    # The check's bound on the motion between samples needs them this close, to the last one.
    return np.vstack([out[:1], poses_between(out, ds, step_rad)[0]]), bend


def _length(spline, t0, t1) -> float:
    xy = spline(np.linspace(t0, t1, 65))
    return float(np.hypot(*np.diff(xy, axis=0).T).sum())


def _smoothed_runs(poses, direction, judge: _Judge) -> tuple[np.ndarray, np.ndarray]:
    """Each run of one direction of travel smoothed as Nav2's smoother does, where the rules
    allow; rotations in place and the runs' ends as they were."""
    out_p, out_d = [poses[:1]], [direction[:1]]
    start = 0
    for end in _run_ends(direction):
        sense = int(direction[end])
        old = poses[start : end + 1]
        new = _smoothed_run(old, sense, judge) if sense != ROTATE else None
        new_dirs = None if new is None else np.full(len(new[0]), sense, dtype=np.int64)
        if new is not None and judge.accepts(
            new[0], new_dirs, old, direction[start : end + 1], new[1]
        ):
            out_p.append(new[0][1:])
            out_d.append(np.full(len(new[0]) - 1, sense, dtype=np.int64))
        else:
            out_p.append(old[1:])
            out_d.append(direction[start + 1 : end + 1])
        start = end
    return np.vstack(out_p), np.concatenate(out_d)


def _run_ends(direction: np.ndarray) -> list[int]:
    """The last pose of each run of one direction of travel (`direction[1:]`), in order."""
    change = np.flatnonzero(direction[1:-1] != direction[2:]) + 1
    return [*change.tolist(), len(direction) - 1]


def _smoothed_run(run: np.ndarray, sense: int, judge: _Judge) -> tuple[np.ndarray, float] | None:
    """A run's knots moved by Nav2's smoothing, then a clamped cubic spline through them;
    None for a run too short to have knots between its ends."""
    config = judge.config
    along = np.r_[0.0, np.cumsum(np.hypot(*np.diff(run[:, :2], axis=0).T))]
    count = round(along[-1] / config.knot_m)
    if count < 2:
        return None
    at = np.linspace(0.0, along[-1], count + 1)
    data = np.column_stack([np.interp(at, along, run[:, 0]), np.interp(at, along, run[:, 1])])
    knots = data.copy()
    for _ in range(config.max_iterations):
        inner = knots[1:-1]
        moved = config.w_data * (data[1:-1] - inner) + config.w_smooth * (
            knots[2:] + knots[:-2] - 2.0 * inner
        )
        knots[1:-1] = inner + moved
        if np.abs(moved).sum() < config.tolerance:
            break
    chord = np.r_[0.0, np.cumsum(np.hypot(*np.diff(knots, axis=0).T))]
    if np.any(np.diff(chord) < 1e-9):
        return None
    ends = [sense * np.array([math.cos(p[2]), math.sin(p[2])]) for p in (run[0], run[-1])]
    spline = CubicSpline(chord, knots, bc_type=((1, ends[0]), (1, ends[1])))
    return _sampled(
        spline,
        0.0,
        chord[-1],
        run[0],
        run[-1],
        sense,
        judge.ds,
        judge.step_rad,
        config.max_curvature,
    )
