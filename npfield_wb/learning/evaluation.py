"""Evaluating a trained NPField against exact labels on maps and arm poses it never saw."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
import shapely.affinity

from npfield_wb.errors import InputError
from npfield_wb.footprint.arm_poses import ARM_PRESETS, preset, sample_arm_configurations
from npfield_wb.footprint.robot import WholeBodyRobot
from npfield_wb.learning.dataset import TRAINING_MAP_SEEDS
from npfield_wb.maps.generate import MAP_KINDS, MapGeneratorConfig, generate_map
from npfield_wb.maps.grid import OccupancyGrid
from npfield_wb.maps.sdf import sample_free_near_obstacles
from npfield_wb.potential.npfield import NPField
from npfield_wb.potential.whole_body_distance import ObstacleBoxes, WholeBodyDistance

UNSEEN_MAP_SEEDS = TRAINING_MAP_SEEDS
"""Generated evaluation maps use seeds from here on: above every seed a training map draws
(`learning.dataset.TRAINING_MAP_SEEDS`), so no evaluation map is a training map."""


@dataclass(frozen=True)
class EvalConfig:
    """What the evaluation draws.

    Attributes:
        poses_per_arm: base poses per (map, arm configuration).
        within_m: base positions are free cells within this distance of an obstacle.
        unseen_arms: random valid arm configurations drawn from `arm_seed`.
        arm_seed: seed of those configurations (and of the poses).
        fd_step_m: central-difference step for the exact distance gradient.
    """

    poses_per_arm: int = 300
    within_m: float = 1.5
    unseen_arms: int = 4
    arm_seed: int = 2024
    fd_step_m: float = 1e-3

    def __post_init__(self):
        for name in ("poses_per_arm", "unseen_arms"):
            if not (isinstance(getattr(self, name), int) and getattr(self, name) > 0):
                raise InputError(f"evaluation setting {name} must be a positive integer")
        if self.arm_seed < 0:
            raise InputError("evaluation setting arm_seed must be a non-negative integer")
        if not (self.within_m > 0 and self.fd_step_m > 0):
            raise InputError("evaluation settings within_m and fd_step_m must be positive")


def default_eval_maps(count: int = 4, resolution: float = 0.10) -> list[OccupancyGrid]:
    """Freshly generated maps (both kinds) with seeds training does not use."""
    return [
        generate_map(
            UNSEEN_MAP_SEEDS + k, MapGeneratorConfig(kind=MAP_KINDS[k % 2], resolution=resolution)
        )
        for k in range(count)
    ]


def _poses(grid: OccupancyGrid, count: int, within: float, rng) -> np.ndarray:
    xy = sample_free_near_obstacles(grid, count, rng, within_m=within, jitter=True)
    return np.column_stack([xy, rng.uniform(-np.pi, np.pi, count)])


def base_clear(robot: WholeBodyRobot, boxes: ObstacleBoxes, poses: np.ndarray) -> np.ndarray:
    """`(N,) bool`: the base alone (chassis, wheels, bumpers, top plate: `robot.base_outline`)
    overlaps no obstacle at each of `poses (N, 3)` (world metres, radians). Obstacles are
    boxes taller than the base, so this is the plan view's overlap."""
    outline = robot.base_outline
    radius = float(np.linalg.norm(np.concatenate(outline.pieces), axis=1).max())
    out = np.ones(len(poses), dtype=bool)
    for k, (x, y, theta) in enumerate(np.atleast_2d(poses)):
        near = boxes.near(x, y, radius)
        if not len(near):
            continue
        c, s = np.cos(theta), np.sin(theta)
        placed = shapely.affinity.affine_transform(outline.polygon, [c, -s, s, c, x, y])
        b = boxes.boxes[near]
        cells = shapely.box(b[:, 0], b[:, 1], b[:, 2], b[:, 3])
        out[k] = not np.any(shapely.area(shapely.intersection(cells, placed)) > 1e-12)
    return out


def metrics(potential, gradient, distance, ascent, config, arm_only=None) -> dict:
    """The evaluation figures from predictions and exact truth.

    Args:
        potential: `(N,)` predicted J.
        gradient: `(N, 3)` predicted dJ/d(x, y, theta).
        distance: `(N,)` exact signed distance.
        ascent: `(N, 2)` direction in which J_o(d) rises fastest (minus grad d), NaN if unused.
        config: the potential config.
        arm_only: `(N,) bool`, the contacts (distance <= 0) where the base is clear, so that
            only the arm touches (`base_clear`); None: not reported.
    """
    truth = config.potential(distance)
    error = potential - truth
    unsafe = potential > config.unsafe_threshold
    positive = distance <= 0
    negative = distance >= 2 * config.scale
    tp = int(np.sum(unsafe & positive))
    fn = int(np.sum(~unsafe & positive))
    fp = int(np.sum(unsafe & negative))
    precision = tp / (tp + fp) if tp + fp else 1.0
    recall = tp / (tp + fn) if tp + fn else 1.0
    f1 = 2 * precision * recall / (precision + recall) if precision + recall else 0.0
    use = np.isfinite(ascent).all(axis=1)
    g = gradient[use, :2]
    a = ascent[use]
    cos = (g * a).sum(axis=1) / (np.linalg.norm(g, axis=1) * np.linalg.norm(a, axis=1) + 1e-12)
    return {
        "samples": len(distance),
        "rmse": float(np.sqrt(np.mean(error**2))),
        "mae": float(np.mean(np.abs(error))),
        "collision_f1": float(f1),
        "collision_recall": float(recall),
        "collision_precision": float(precision),
        "false_alarm_rate": float(fp / max(int(negative.sum()), 1)),
        "positives": int(positive.sum()),
        "negatives": int(negative.sum()),
        "grad_cosine": float(cos.mean()) if len(cos) else None,
        "grad_cosine_median": float(np.median(cos)) if len(cos) else None,
        "grad_samples": len(cos),
        **({} if arm_only is None else _arm_only(unsafe, positive & arm_only)),
    }


def _arm_only(unsafe: np.ndarray, arm_only: np.ndarray) -> dict:
    count = int(arm_only.sum())
    return {
        "arm_only_contacts": count,
        # Of the poses where only the arm touches, the share the field calls unsafe.
        "arm_only_recall": float((unsafe & arm_only).sum() / count) if count else None,
    }


def evaluate(
    npfield: NPField,
    robot: WholeBodyRobot,
    grids: list[OccupancyGrid],
    config: EvalConfig | None = None,
    progress=None,
) -> dict:
    """Evaluate on maps, separately for seen (preset) and unseen (random) arm configurations.

    Ground truth is the exact (Coal) whole-body signed distance; each pose's window is cropped
    around it as in one control step (`npfield.placement`). Each map is closed by a frame of
    occupied cells as wide as a window (`OccupancyGrid.closed`) before poses are drawn, so a
    map whose edge is open (a MovingAI map) is judged, as the training maps are, with walls
    at its edge, which the windows and the truth both see.
    """
    config = config or EvalConfig()
    pc = npfield.potential_config
    rng = np.random.default_rng(config.arm_seed)
    arm_sets = {
        "seen_arms": np.array([preset(n) for n in ARM_PRESETS]),
        "unseen_arms": sample_arm_configurations(robot, config.unseen_arms, config.arm_seed + 1),
    }
    grids = [grid.closed(npfield.image_size) for grid in grids]
    scenes = [(grid, ObstacleBoxes(grid)) for grid in grids]
    report = {
        "maps": [g.name for g in grids],
        "model": str(npfield.path),
        "potential_config": pc.to_dict(),
    }
    for label, arms in arm_sets.items():
        collected = {k: [] for k in ("J", "dJ", "d", "ascent", "arm_only")}
        for grid, boxes in scenes:
            exact = WholeBodyDistance(robot, boxes)
            for q in arms:
                poses = _poses(grid, config.poses_per_arm, config.within_m, rng)
                image = npfield.footprint_image(robot.footprint(q))
                J, dJ = npfield.query(grid, poses, np.repeat(image[None], len(poses), axis=0))
                d = exact.distance(poses, q).distance
                ascent = np.full((len(poses), 2), np.nan)
                near = np.flatnonzero((d > 0) & (d < 3 * pc.scale))
                h = config.fd_step_m
                if len(near):
                    base = poses[near]
                    grad = np.empty((len(near), 2))
                    for axis in range(2):
                        step = np.zeros(3)
                        step[axis] = h
                        plus = exact.distance(base + step, q).distance
                        minus = exact.distance(base - step, q).distance
                        grad[:, axis] = (plus - minus) / (2 * h)
                    ascent[near] = -grad
                collected["J"].append(J)
                collected["dJ"].append(dJ)
                collected["d"].append(d)
                collected["ascent"].append(ascent)
                arm_only = np.zeros(len(poses), dtype=bool)
                contacts = np.flatnonzero(d <= 0)
                arm_only[contacts] = base_clear(robot, boxes, poses[contacts])
                collected["arm_only"].append(arm_only)
                if progress is not None:
                    progress(1)
        report[label] = metrics(
            np.concatenate(collected["J"]),
            np.concatenate(collected["dJ"]),
            np.concatenate(collected["d"]),
            np.concatenate(collected["ascent"]),
            pc,
            np.concatenate(collected["arm_only"]),
        )
        report[label]["arm_configs"] = len(arms)
    return report
