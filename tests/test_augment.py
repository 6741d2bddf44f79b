"""D4 augmentation keeps labels exact: the turned/mirrored scene has the same clearance."""

import numpy as np
import torch

from npfield_wb.footprint import preset
from npfield_wb.footprint.footprint import BaseOutline, Footprint
from npfield_wb.learning.augment import TRANSFORMS, D4Augmenter
from npfield_wb.maps import OccupancyGrid
from npfield_wb.potential.grid_distance import GridDistance


class Fixed:
    def __init__(self, k):
        self.k = k

    def integers(self, n, size):
        return np.full(size, self.k)


def mirrored(footprint):
    def flip(p):
        return p[::-1] * [1.0, -1.0]  # mirror y, keep counter-clockwise order

    base = BaseOutline(tuple(flip(p) for p in footprint.base.pieces))
    return Footprint(footprint.q, tuple(flip(p) for p in footprint.arm_pieces), base)


def test_every_d4_element_preserves_the_clearance(robot):
    rng = np.random.default_rng(0)
    blocked = np.zeros((50, 50), dtype=bool)
    for _ in range(6):
        r, c = rng.integers(0, 45, 2)
        blocked[r : r + rng.integers(2, 6), c : c + rng.integers(2, 6)] = True
    footprint = robot.footprint(preset("side"))  # not symmetric: the arm is on the left
    image = footprint.image(0.1, 50)
    poses = np.column_stack([rng.uniform(-1.5, 1.5, (40, 2)), rng.uniform(-np.pi, np.pi, 40)])
    direction = rng.normal(size=(40, 2))
    batch = (
        torch.tensor(blocked[None], dtype=torch.float32),
        torch.tensor(image[None], dtype=torch.float32),
        torch.tensor(poses[None], dtype=torch.float32),
        torch.zeros(1, 40),
        torch.tensor(direction[None], dtype=torch.float32),
    )

    def clearance(window, fp, p):
        grid = OccupancyGrid(window, 0.1, (-2.5, -2.5))
        return GridDistance(grid, outside_is_obstacle=False).label(fp, p)[0]

    reference = clearance(blocked, footprint, batch[2][0].numpy().astype(float))
    augmenter = D4Augmenter(50)
    for k, (matrix, is_mirror) in enumerate(TRANSFORMS):
        augmenter.rng = Fixed(k)
        maps, fps, new_poses, _, new_direction = augmenter(batch)
        fp = mirrored(footprint) if is_mirror else footprint
        np.testing.assert_array_equal(fps[0].numpy() > 0.5, fp.image(0.1, 50))
        d = clearance(maps[0].numpy() > 0.5, fp, new_poses[0].numpy().astype(float))
        np.testing.assert_allclose(d, reference, atol=1e-9)
        np.testing.assert_allclose(new_direction[0].numpy(), direction @ matrix.T, atol=1e-5)
