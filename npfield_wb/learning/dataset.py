"""Footprint-varied NPField datasets: maps x arm configurations x base poses, in shards.

Each shard is a pure function of the dataset config and its index (its random stream is
`SeedSequence([seed, index])`), so shards can be made on any machine, in any order, and the same
seed gives byte-identical files. This module draws shards; `learning.generation` writes them.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from npfield_wb.errors import InputError
from npfield_wb.footprint.arm_poses import ARM_PRESETS, preset, sample_arm_configurations
from npfield_wb.footprint.robot import WholeBodyRobot
from npfield_wb.learning.shard_io import sha256_of
from npfield_wb.maps.generate import MAP_KINDS, MapGeneratorConfig, generate_map
from npfield_wb.maps.grid import OccupancyGrid
from npfield_wb.maps.load import load_map
from npfield_wb.maps.sdf import sample_free_near_obstacles
from npfield_wb.potential.config import PotentialConfig
from npfield_wb.potential.grid_distance import GridDistance
from npfield_wb.potential.whole_body_distance import WholeBodyDistance

LABEL_METHODS = ("exact", "grid")


TRAINING_MAP_SEEDS = 2**31
"""Generated training maps draw their seeds from `[0, TRAINING_MAP_SEEDS)`; evaluation maps
use seeds from here on (`learning.evaluation.UNSEEN_MAP_SEEDS`), so the two never meet."""


@dataclass(frozen=True)
class DatasetConfig:
    """What a dataset holds and how it is drawn.

    Attributes:
        seed: master seed.
        shards: number of shards.
        maps_per_shard: maps generated (or crops of loaded maps) per shard.
        windows_per_map: local windows cropped per map.
        arms_per_shard: arm configurations per shard (presets first, then random valid ones).
        arms_per_window: of those, how many are paired with each window.
        poses_per_arm: base poses per (window, arm) pair.
        band_fraction: share of poses whose label lies in `band` (paper: 0.8); the rest uniform.
        band: `(low, high)` J_o values counted as intermediate (the paper's "intermediate
            potential values"; J_o spans (0, w1 * pi)).
        pose_margin_m: base positions are drawn at least this far inside the window's edge,
            and at least the footprint's radius (its farthest point from the base origin), so
            that every footprint lies inside its window at any heading: a label then depends
            only on obstacles the window shows.
        align_windows: centre windows so that their cells are the map's cells, as at run
            time (`OccupancyGrid.aligned_center`); False: on the sampled free cell's centre,
            as datasets were made before (kept for the ablation in docs/benchmarks.md).
        footprints_in_window: keep every sampled footprint inside its window (see
            `pose_margin_m`); False: only `pose_margin_m`, as before (for the ablation).
        label: `exact` (Coal whole-body signed distance) or `grid` (footprint-max SDF).
        map_kinds: generated map kinds, taken in turn.
        map_files: map files to crop windows from, taken in turn after the generated kinds.
        map_size_m: side of generated maps, metres.
        presets: preset arm poses included in every shard.
        potential: potential settings (resolution and window size included).
    """

    seed: int = 0
    shards: int = 8
    maps_per_shard: int = 2
    windows_per_map: int = 8
    arms_per_shard: int = 8
    arms_per_window: int = 4
    poses_per_arm: int = 64
    band_fraction: float = 0.8
    band: tuple[float, float] = (1.0, 46.0)
    pose_margin_m: float = 0.5
    align_windows: bool = True
    footprints_in_window: bool = True
    label: str = "exact"
    map_kinds: tuple[str, ...] = MAP_KINDS
    map_files: tuple[str, ...] = ()
    map_size_m: float = 20.0
    presets: tuple[str, ...] = tuple(ARM_PRESETS)
    potential: PotentialConfig = field(default_factory=PotentialConfig)

    def __post_init__(self):
        positive = (
            "shards",
            "maps_per_shard",
            "windows_per_map",
            "arms_per_shard",
            "arms_per_window",
            "poses_per_arm",
        )
        for name in positive:
            if int(getattr(self, name)) <= 0:
                raise InputError(f"dataset setting {name} must be positive")
        if isinstance(self.seed, bool) or not (
            isinstance(self.seed, int | np.integer) and self.seed >= 0
        ):
            raise InputError(
                f"dataset setting seed must be a non-negative integer, got {self.seed}"
            )
        if self.arms_per_window > self.arms_per_shard:
            raise InputError("arms_per_window cannot exceed arms_per_shard")
        if not 0.0 <= self.band_fraction <= 1.0:
            raise InputError("band_fraction must lie in [0, 1]")
        if not self.band[0] < self.band[1]:
            raise InputError("band must be (low, high) with low < high")
        if self.label not in LABEL_METHODS:
            raise InputError(f"label must be one of {LABEL_METHODS}, got {self.label!r}")
        for kind in self.map_kinds:
            MapGeneratorConfig(
                kind=kind,
                size_m=(self.map_size_m, self.map_size_m),
                resolution=self.potential.resolution,
            )
        for name in self.presets:
            preset(name)
        if not self.map_kinds and not self.map_files:
            raise InputError("a dataset needs map kinds to generate or map files to load")
        half = self.potential.window_size * self.potential.resolution / 2
        if not 0 <= self.pose_margin_m < half:
            raise InputError("pose_margin_m must be smaller than half the window")

    @property
    def map_sources(self) -> tuple[str, ...]:
        return (*(f"generated:{k}" for k in self.map_kinds), *(f"file:{f}" for f in self.map_files))

    @property
    def samples_per_shard(self) -> int:
        return (
            self.maps_per_shard * self.windows_per_map * self.arms_per_window * self.poses_per_arm
        )

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["potential"] = self.potential.to_dict()
        d["band"] = list(self.band)
        d["map_kinds"], d["map_files"], d["presets"] = (
            list(self.map_kinds),
            list(self.map_files),
            list(self.presets),
        )
        return d

    def content_hash(self) -> str:
        """Hash of everything that shapes a shard's content (the shard count does not)."""
        content = self.to_dict()
        del content["shards"]
        text = json.dumps(content, sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    @classmethod
    def from_dict(cls, data: dict) -> DatasetConfig:
        data = dict(data)
        data["potential"] = PotentialConfig.from_dict(data["potential"])
        for key in ("band", "map_kinds", "map_files", "presets"):
            data[key] = tuple(data[key])
        return cls(**data)


def file_digest(path: str) -> str:
    """SHA-256 of a map file a dataset crops (recorded in the manifest)."""
    return sha256_of(Path(path))


class ShardMaker:
    """Generates shards; one per process, holding the robot model."""

    def __init__(self, config: DatasetConfig):
        self.config = config
        self.robot = WholeBodyRobot()
        self._loaded: dict[str, OccupancyGrid] = {}

    def _source_map(self, source: str, rng: np.random.Generator) -> OccupancyGrid:
        kind, _, value = source.partition(":")
        if kind == "generated":
            generator = MapGeneratorConfig(
                kind=value,
                size_m=(self.config.map_size_m, self.config.map_size_m),
                resolution=self.config.potential.resolution,
            )
            return generate_map(int(rng.integers(TRAINING_MAP_SEEDS)), generator)
        if value not in self._loaded:
            self._loaded[value] = load_map(value, self.config.potential.resolution)
        return self._loaded[value]

    def _window_centres(self, grid: OccupancyGrid, count: int, rng) -> np.ndarray:
        # Near free cells within 2 m of an obstacle, so that most windows hold some; snapped
        # as at run time, so that each window's cells are the map's cells.
        points = sample_free_near_obstacles(grid, count, rng, within_m=2.0)
        if not self.config.align_windows:
            return points
        size = self.config.potential.window_size
        return np.array([grid.aligned_center(p, size) for p in points])

    def _arms(self, rng) -> tuple[np.ndarray, list[str]]:
        c = self.config
        names = list(c.presets[: c.arms_per_shard])
        qs = [preset(n) for n in names]
        extra = c.arms_per_shard - len(qs)
        if extra:
            qs.extend(sample_arm_configurations(self.robot, extra, rng))
            names.extend(["random"] * extra)
        return np.array(qs).reshape(-1, self.robot.nq), names

    def make(self, index: int) -> dict[str, np.ndarray]:
        """All arrays of shard `index`."""
        c = self.config
        pc = c.potential
        rng = np.random.default_rng(np.random.SeedSequence([c.seed, index]))
        size, res = pc.window_size, pc.resolution
        half = size * res / 2.0 - c.pose_margin_m
        arm_q, arm_kind = self._arms(rng)
        footprints = [self.robot.footprint(q) for q in arm_q]
        footprint_images = np.array(
            [f.image(res, size, pc.footprint_raster) for f in footprints], dtype=np.uint8
        )
        radii = [f.radius_m for f in footprints]
        if c.footprints_in_window and max(radii) >= size * res / 2.0:
            raise InputError(
                f"a footprint of radius {max(radii):.2f} m does not fit the "
                f"{size * res:.1f} m window"
            )

        map_ids, windows, centres, window_map = [], [], [], []
        columns = {
            k: []
            for k in (
                "window_index",
                "arm_index",
                "pose",
                "distance",
                "label",
                "gradient",
                "in_band",
            )
        }
        sources = c.map_sources
        for m in range(c.maps_per_shard):
            source = sources[(index * c.maps_per_shard + m) % len(sources)]
            grid = self._source_map(source, rng)
            map_ids.append(f"{source}:{grid.name}")
            grid_labeller = GridDistance(grid, pc)
            exact = WholeBodyDistance(self.robot, grid) if c.label == "exact" else None
            for centre in self._window_centres(grid, c.windows_per_map, rng):
                w = len(windows)
                windows.append(grid.window(centre, size, res).blocked.astype(np.uint8))
                centres.append(centre)
                window_map.append(m)
                for a in rng.choice(len(arm_q), size=c.arms_per_window, replace=False):
                    inside = half
                    if c.footprints_in_window:
                        inside = min(half, size * res / 2.0 - radii[a])
                    poses, d, grad, band = self._draw_poses(
                        rng, centre, inside, arm_q[a], footprints[a], grid_labeller, exact
                    )
                    n = len(poses)
                    columns["window_index"].append(np.full(n, w, dtype=np.int32))
                    columns["arm_index"].append(np.full(n, a, dtype=np.int32))
                    local = poses.copy()
                    local[:, :2] -= centre
                    columns["pose"].append(local)
                    columns["distance"].append(d)
                    columns["label"].append(pc.potential(d))
                    columns["gradient"].append(grad)
                    columns["in_band"].append(band)
        arrays = {k: np.concatenate(v) for k, v in columns.items()}
        arrays.update(
            windows=np.array(windows, dtype=np.uint8),
            window_centers=np.array(centres),
            window_map=np.array(window_map, dtype=np.int32),
            map_ids=np.array(map_ids),
            footprints=footprint_images,
            arm_q=arm_q,
            arm_kind=np.array(arm_kind),
            shard_index=np.array(index, dtype=np.int64),
        )
        return arrays

    def _label(self, poses, q, footprint, grid_labeller, exact):
        if exact is None:
            d, _ = grid_labeller.label(footprint, poses)
            return d, np.full((len(poses), 3), np.nan)
        result = exact.distance(poses, q)
        return result.distance, result.gradient

    def _draw_poses(self, rng, centre, half, q, footprint, grid_labeller, exact):
        c = self.config
        pc = c.potential
        n = c.poses_per_arm
        n_band = round(c.band_fraction * n)
        lo_d, hi_d = sorted(pc.distance_of(np.array(c.band)))  # band as distances

        def uniform(count):
            xy = centre + rng.uniform(-half, half, size=(count, 2))
            return np.column_stack([xy, rng.uniform(-np.pi, np.pi, count)])

        picked, distances, grads = [], [], []
        have = 0
        diagonal = np.sqrt(2) * grid_labeller.grid.resolution
        for _ in range(12):  # rounds of candidates; a window without obstacles fills few
            if have >= n_band:
                break
            candidates = uniform(8 * n)
            d_grid, _ = grid_labeller.label(footprint, candidates)
            # The grid is within a cell diagonal of the truth: pre-select with that slack.
            maybe = candidates[(d_grid > lo_d - diagonal) & (d_grid < hi_d + diagonal)]
            if len(maybe) == 0:
                continue
            d, g = self._label(maybe, q, footprint, grid_labeller, exact)
            keep = (d >= lo_d) & (d <= hi_d)
            take = np.flatnonzero(keep)[: n_band - have]
            picked.append(maybe[take])
            distances.append(d[take])
            grads.append(g[take])
            have += len(take)
        rest = n - have
        poses = uniform(rest)
        d, g = self._label(poses, q, footprint, grid_labeller, exact)
        picked.append(poses)
        distances.append(d)
        grads.append(g)
        band = np.r_[np.ones(have, dtype=bool), np.zeros(rest, dtype=bool)]
        return np.concatenate(picked), np.concatenate(distances), np.concatenate(grads), band


def shard_name(index: int) -> str:
    return f"shard-{index:05d}.npz"
