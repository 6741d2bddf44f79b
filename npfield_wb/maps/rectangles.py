"""Merging occupied cells into axis-aligned rectangles (obstacle boxes for Coal and Meshcat)."""

from __future__ import annotations

import numpy as np


def merge_rectangles(blocked: np.ndarray) -> np.ndarray:
    """Cover the blocked cells exactly with few non-overlapping rectangles.

    Greedy: each row is split into runs of blocked cells; a run is extended upwards while the
    rows above hold the very same run. City blocks and walls come out as one rectangle each.

    Args:
        blocked: `(H, W) bool`.

    Returns:
        `(K, 4) int64` rectangles `[row0, col0, row1, col1]` (half-open: rows row0..row1-1,
        columns col0..col1-1), covering every blocked cell once.
    """
    blocked = np.asarray(blocked, dtype=bool)
    height, width = blocked.shape
    padded = np.zeros((height, width + 2), dtype=np.int8)
    padded[:, 1:-1] = blocked
    steps = np.diff(padded, axis=1)
    open_runs: dict[tuple[int, int], int] = {}  # (col0, col1) -> first row
    rectangles = []
    for row in range(height + 1):
        if row < height:
            starts = np.flatnonzero(steps[row] == 1)
            ends = np.flatnonzero(steps[row] == -1)
            runs = set(zip(starts.tolist(), ends.tolist(), strict=True))
        else:
            runs = set()
        for run in list(open_runs):
            if run not in runs:
                rectangles.append((open_runs.pop(run), run[0], row, run[1]))
        for run in runs:
            open_runs.setdefault(run, row)
    return np.array(sorted(rectangles), dtype=np.int64).reshape(-1, 4)


def rectangles_to_world(rectangles: np.ndarray, resolution: float, origin) -> np.ndarray:
    """`(K, 4)` cell rectangles -> `(K, 4)` world boxes `[xmin, ymin, xmax, ymax]` metres."""
    r = np.asarray(rectangles, dtype=float)
    x0, y0 = origin
    return np.column_stack(
        [
            x0 + r[:, 1] * resolution,
            y0 + r[:, 0] * resolution,
            x0 + r[:, 3] * resolution,
            y0 + r[:, 2] * resolution,
        ]
    )
