"""Symmetry augmentation: the eight rotations and reflections of the square window (D4).

Turning the whole scene by a multiple of 90 degrees turns the window, the pose and the gradient
and leaves the footprint (drawn in the base frame) and the label as they are; mirroring the scene
also mirrors the robot, so the footprint image is mirrored too. Labels stay exact either way.
"""

from __future__ import annotations

import numpy as np
import torch


def _transforms() -> list[tuple[np.ndarray, bool]]:
    # (2x2 matrix acting on world (x, y), whether it mirrors)
    out = []
    for k in range(4):
        c, s = np.cos(k * np.pi / 2), np.sin(k * np.pi / 2)
        rot = np.round(np.array([[c, -s], [s, c]]))
        out.append((rot, False))
        out.append((rot @ np.diag([1.0, -1.0]), True))
    return out


TRANSFORMS = _transforms()


def _index_map(matrix: np.ndarray, size: int) -> np.ndarray:
    """Flat source index of each cell of the transformed `size x size` image."""
    centres = np.arange(size) - size / 2 + 0.5
    x, y = np.meshgrid(centres, centres)  # new image: rows are y, columns x
    inverse = np.linalg.inv(matrix)
    sx = inverse[0, 0] * x + inverse[0, 1] * y
    sy = inverse[1, 0] * x + inverse[1, 1] * y
    cols = np.rint(sx + size / 2 - 0.5).astype(int)
    rows = np.rint(sy + size / 2 - 0.5).astype(int)
    return (rows * size + cols).ravel()


class D4Augmenter:
    """Applies a random element of D4 to each group of a batch.

    Args:
        size: image side in cells.
        seed: seed of the draws.
    """

    def __init__(self, size: int, seed: int = 0):
        self.size = size
        self.rng = np.random.default_rng(seed)
        self.maps = [torch.as_tensor(_index_map(m, size)) for m, _ in TRANSFORMS]
        mirror = np.diag([1.0, -1.0])
        self.footprints = [
            torch.as_tensor(_index_map(mirror, size)) if mirrored else None
            for _, mirrored in TRANSFORMS
        ]
        self.matrices = [torch.as_tensor(m, dtype=torch.float32) for m, _ in TRANSFORMS]
        self.angles = [float(np.arctan2(m[1, 0], m[0, 0])) for m, _ in TRANSFORMS]

    def __call__(self, batch):
        maps, footprints, poses, target, direction = batch
        maps, footprints = maps.clone(), footprints.clone()
        poses, direction = poses.clone(), direction.clone()
        side = self.size
        for g, k in enumerate(self.rng.integers(len(TRANSFORMS), size=len(maps))):
            mirrored = TRANSFORMS[k][1]
            maps[g] = maps[g].reshape(-1)[self.maps[k]].reshape(side, side)
            if mirrored:
                footprints[g] = footprints[g].reshape(-1)[self.footprints[k]].reshape(side, side)
            m = self.matrices[k]
            poses[g, :, :2] = poses[g, :, :2] @ m.T
            direction[g] = direction[g] @ m.T
            # A heading turns with the scene; a mirror also reverses its sense.
            theta = (-poses[g, :, 2] if mirrored else poses[g, :, 2]) + self.angles[k]
            poses[g, :, 2] = torch.atan2(torch.sin(theta), torch.cos(theta))
        return maps, footprints, poses, target, direction
