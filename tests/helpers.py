"""Small pieces several test modules share."""

import numpy as np

from npfield_wb.maps import OccupancyGrid
from npfield_wb.mpc.providers import ZeroPotential


class RecordingPotential(ZeroPotential):
    """No obstacle potential; keeps the stage arms `(N, 6)` of every step it was asked for."""

    def __init__(self):
        self.seen: list[np.ndarray] = []

    def step_parameters(self, grid, pose, arm):
        self.seen.append(np.array(arm, copy=True))
        return super().step_parameters(grid, pose, arm)


def walled_map(size: int = 60) -> OccupancyGrid:
    """`size` x `size` free cells of 0.1 m inside a one-cell wall."""
    blocked = np.zeros((size, size), dtype=bool)
    blocked[[0, -1], :] = blocked[:, [0, -1]] = True
    return OccupancyGrid(blocked, 0.1)
