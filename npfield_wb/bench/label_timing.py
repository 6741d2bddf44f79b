"""Throughput and agreement of the grid and exact labellers, and of dataset generation."""

from __future__ import annotations

import tempfile
import time

import numpy as np

from npfield_wb.footprint.arm_poses import ARM_PRESETS, preset, sample_arm_configurations
from npfield_wb.footprint.robot import WholeBodyRobot
from npfield_wb.learning.dataset import DatasetConfig
from npfield_wb.learning.generation import generate_dataset
from npfield_wb.maps.generate import MapGeneratorConfig, generate_map
from npfield_wb.maps.sdf import sample_free_near_obstacles
from npfield_wb.potential.config import PotentialConfig
from npfield_wb.potential.grid_distance import GridDistance
from npfield_wb.potential.whole_body_distance import WholeBodyDistance


def bench_labels(
    robot: WholeBodyRobot,
    poses_per_arm: int = 2000,
    random_arms: int = 3,
    seed: int = 0,
    dataset_workers: int = 2,
    progress=None,
) -> dict:
    """Measure labels per second (one process) and grid-vs-exact agreement.

    Poses lie on free cells within 1.5 m of an obstacle of generated city and corridor maps
    (where labels matter), with the preset arm poses and a few random valid ones.

    Returns:
        `grid_labels_per_s`, `exact_labels_per_s`, `agreement_separated` (share of separated
        poses whose grid distance is within one cell diagonal of the exact one), figures for the
        penetrating poses, and `dataset_samples_per_s` (a small dataset, `dataset_workers`
        processes).
    """
    rng = np.random.default_rng(seed)
    arms = [preset(n) for n in ARM_PRESETS] + list(
        sample_arm_configurations(robot, random_arms, seed)
    )
    grid_time = exact_time = 0.0
    count = 0
    d_grid_all, d_exact_all = [], []
    for kind in ("city", "corridors"):
        grid = generate_map(seed, MapGeneratorConfig(kind=kind))
        grid_labeller = GridDistance(grid, PotentialConfig(resolution=grid.resolution))
        exact = WholeBodyDistance(robot, grid)
        for q in arms:
            xy = sample_free_near_obstacles(grid, poses_per_arm, rng, within_m=1.5, jitter=True)
            poses = np.column_stack([xy, rng.uniform(-np.pi, np.pi, poses_per_arm)])
            footprint = robot.footprint(q)
            exact.distance(poses[:1], q)  # per-arm set-up is not what is timed
            start = time.perf_counter()
            d_grid, _ = grid_labeller.label(footprint, poses)
            grid_time += time.perf_counter() - start
            start = time.perf_counter()
            d_exact = exact.distance(poses, q).distance
            exact_time += time.perf_counter() - start
            count += len(poses)
            d_grid_all.append(d_grid)
            d_exact_all.append(d_exact)
            if progress is not None:
                progress(1)
    d_grid, d_exact = np.concatenate(d_grid_all), np.concatenate(d_exact_all)
    diagonal = np.sqrt(2) * 0.10
    separated = d_exact > 0
    penetrating = ~separated

    dataset = DatasetConfig(shards=4, seed=seed)
    with tempfile.TemporaryDirectory() as folder:
        start = time.perf_counter()
        generate_dataset(dataset, folder, workers=dataset_workers)
        dataset_time = time.perf_counter() - start
    return {
        "benchmark": "labels",
        "poses": int(count),
        "arm_configs": len(arms),
        "grid_labels_per_s": count / grid_time,
        "exact_labels_per_s": count / exact_time,
        "agreement_separated": float(np.mean(np.abs(d_grid - d_exact)[separated] <= diagonal)),
        "separated_fraction": float(separated.mean()),
        "separated_abs_error_m_median": float(np.median(np.abs(d_grid - d_exact)[separated])),
        "penetrating_sign_agreement": float(np.mean(d_grid[penetrating] <= 0))
        if penetrating.any()
        else None,
        "penetrating_abs_error_m_median": float(np.median(np.abs(d_grid - d_exact)[penetrating]))
        if penetrating.any()
        else None,
        "dataset_samples": dataset.shards * dataset.samples_per_shard,
        "dataset_workers": dataset_workers,
        "dataset_samples_per_s": dataset.shards * dataset.samples_per_shard / dataset_time,
    }
