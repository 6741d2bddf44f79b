"""What the SE(2) searches on one map can share: obstacle boxes, checkers, relaxed problems.

A controller replans on the map it has, for the arm it has, from wherever the robot stands,
and each search built the same obstacle boxes, pose tables and relaxed problem again (on a
large map, seconds: docs/benchmarks.md). `SearchTables` keeps them for the latest map: a
collision checker per arm configuration (or swept set) and check settings, with the exact
distances it has measured, and each checker's relaxed problem per heuristic setting. Each is
what a fresh build gives, so a search with them makes the same expansions and finds the same
path; a different map drops them all.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np

from npfield_wb.footprint.robot import WholeBodyRobot
from npfield_wb.maps.grid import OccupancyGrid
from npfield_wb.planning.se2_collision import (
    AllOfCheckers,
    CollisionCheckConfig,
    FootprintCollisionChecker,
)
from npfield_wb.potential.whole_body_distance import ObstacleBoxes


class SearchTables:
    """The tables kept for the latest map.

    Args:
        max_checkers: checkers kept, the least recently used dropped first (an arm that moves
            on its trajectory asks for a new swept set at every window).
        max_bytes: and at most this much in their tables (on the whole Freiburg map at 5 cm,
            about 220 MB a checker; its relaxed problem holds about half as much again).
    """

    def __init__(self, max_checkers: int = 8, max_bytes: int = 1_000_000_000):
        self.max_checkers = max_checkers
        self.max_bytes = max_bytes
        self._grid: OccupancyGrid | None = None
        self._boxes: ObstacleBoxes | None = None
        self._checkers: dict[tuple, FootprintCollisionChecker] = {}
        self._derived: dict[tuple, object] = {}

    def _on(self, grid: OccupancyGrid) -> None:
        if grid is not self._grid:
            self._grid, self._boxes = grid, None
            self._checkers.clear()
            self._derived.clear()

    def boxes(self, grid: OccupancyGrid) -> ObstacleBoxes:
        """The obstacle boxes of `grid`."""
        self._on(grid)
        if self._boxes is None:
            self._boxes = ObstacleBoxes(grid)
        return self._boxes

    def checker(
        self,
        robot: WholeBodyRobot,
        grid: OccupancyGrid,
        q,
        config: CollisionCheckConfig | None = None,
    ) -> FootprintCollisionChecker:
        """The checker of `q` (`(6,)`, or `(K, 6)` a swept set) on `grid`, built once."""
        qs = np.atleast_2d(np.asarray(q, dtype=float))
        # The robot itself in the key (hashed by identity): it lives as long as its checker.
        key = (robot, qs.shape, qs.tobytes(), config or CollisionCheckConfig())
        boxes = self.boxes(grid)
        kept = self._checkers.pop(key, None)
        if kept is None:
            kept = FootprintCollisionChecker(robot, grid, q, config, boxes=boxes)
        self._checkers[key] = kept  # the most recently used last
        while len(self._checkers) > 1 and (
            len(self._checkers) > self.max_checkers
            or sum(_bytes(c) for c in self._checkers.values()) > self.max_bytes
        ):
            self._drop(next(iter(self._checkers)))
        return kept

    def search_checker(
        self,
        robot: WholeBodyRobot,
        grid: OccupancyGrid,
        configurations: np.ndarray,
        swept_step_m: float | None = None,
    ) -> FootprintCollisionChecker | AllOfCheckers:
        """The SE(2) search's check for arm configurations `(K, 6)` on `grid`: with
        `swept_step_m`, one checker of their swept footprint, keeping `swept_step_m / 2` more
        margin for the configurations between them; else one checker per configuration, a
        pose clear where it is clear for all."""
        if swept_step_m is not None:
            check = CollisionCheckConfig()
            check = replace(check, margin_m=check.margin_m + swept_step_m / 2)
            return self.checker(robot, grid, configurations, check)
        checkers = [self.checker(robot, grid, q) for q in configurations]
        return checkers[0] if len(checkers) == 1 else AllOfCheckers(checkers)

    def derived(self, checker, setting: tuple, build: Callable[[], object]):
        """What `build()` derives from `checker` (one of this object's, or all of them in
        an `AllOfCheckers`) for `setting`, built once; any other checker is built for."""
        keys = self._keys(checker)
        if keys is None:
            return build()
        key = (keys, setting)
        if key not in self._derived:
            self._derived[key] = build()
        return self._derived[key]

    def _keys(self, checker) -> tuple | None:
        members = checker.checkers if isinstance(checker, AllOfCheckers) else [checker]
        keys = []
        for member in members:
            found = [k for k, kept in self._checkers.items() if kept is member]
            if not found:
                return None
            keys.append(found[0])
        return tuple(keys)

    def _drop(self, key: tuple) -> None:
        del self._checkers[key]
        for derived in [d for d in self._derived if key in d[0]]:
            del self._derived[derived]


def _bytes(checker: FootprintCollisionChecker) -> int:
    return checker.table.distance.nbytes + checker.inside.nbytes
