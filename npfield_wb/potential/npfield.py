"""The trained NPField at run time: encode a window and a footprint, evaluate the potential.

The NPFunction head is evaluated with plain numpy (value and exact gradient), so queries, the
evaluation and the planner need torch only for the encoders.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from npfield_wb.errors import InputError
from npfield_wb.maps.grid import OccupancyGrid
from npfield_wb.potential.checkpoint import load_model
from npfield_wb.potential.head import head_value_and_gradient, head_weights
from npfield_wb.resources import data_dir

DEFAULT_MODEL = "npfield_default.pt"


def default_model_path() -> Path:
    """The shipped checkpoint, `data/npfield_default.pt`."""
    path = data_dir() / DEFAULT_MODEL
    if not path.exists():
        raise InputError(f"the shipped model {path} is missing")
    return path


@dataclass(frozen=True)
class WindowPlacement:
    """Where the local window goes for a base pose: centred `lookahead_m` ahead of the base,
    snapped to the map's cell corners so that window cells are map cells.

    Attributes:
        lookahead_m: metres ahead of the base along its heading.
    """

    lookahead_m: float = 1.0

    def center(
        self, grid: OccupancyGrid, x: float, y: float, theta: float, size: int
    ) -> np.ndarray:
        cx = x + self.lookahead_m * math.cos(theta)
        cy = y + self.lookahead_m * math.sin(theta)
        return grid.aligned_center((cx, cy), size)


class NPField:
    """A trained NPField model ready for queries.

    Args:
        path: checkpoint (default: the shipped model).
        placement: where windows go for a pose.
    """

    def __init__(self, path: str | Path | None = None, placement: WindowPlacement | None = None):
        self.path = Path(path) if path is not None else default_model_path()
        self.model, self.potential_config, self.payload = load_model(self.path)
        self.config = self.model.config
        self.placement = placement or WindowPlacement()
        self.weights = head_weights(self.model)
        # The encoders at run time in float64: a scene bias then does not depend on how many
        # images were encoded together (float32 convolutions round differently by batch).
        self._encoders = copy.deepcopy(self.model).double().eval()
        self.scale = self.potential_config.w1 * math.pi

    @property
    def resolution(self) -> float:
        return self.config.resolution

    @property
    def image_size(self) -> int:
        return self.config.image_size

    @property
    def footprint_raster(self) -> str:
        """How this model's footprint images mark cells (its dataset's raster)."""
        return self.potential_config.footprint_raster

    def footprint_image(self, footprint) -> np.ndarray:
        """`(S, S) bool`: a `Footprint`'s image as this model was trained on it."""
        return footprint.image(self.resolution, self.image_size, self.footprint_raster)

    def encode(self, windows: np.ndarray, footprints: np.ndarray) -> np.ndarray:
        """Scene biases `(B, H1)` for `(B, S, S)` window and footprint images: `map_bias` plus
        `footprint_bias`, the first layer evaluated in float64."""
        windows, footprints = np.asarray(windows), np.asarray(footprints)
        return self.map_bias(windows) + self.footprint_bias(footprints)

    @torch.no_grad()
    def map_bias(self, windows: np.ndarray) -> np.ndarray:
        """`(B, H1)`: the map's part of the scene bias of `(B, S, S)` windows. The first layer
        is linear in the embeddings side by side, so the scene bias of a window and a
        footprint is `map_bias(window) + footprint_bias(footprint)`, as `encode` gives it:
        the map encoder runs once per window, whatever the footprints."""
        m = self._encoders.map_encoder(self._images(windows))
        layer = self._encoders.npfunction.first_scene
        return (m @ layer.weight[:, : m.shape[1]].T + layer.bias).numpy()

    @torch.no_grad()
    def footprint_bias(self, footprints: np.ndarray) -> np.ndarray:
        """`(B, H1)`: the footprint's part of the scene bias of `(B, S, S)` footprint images
        (see `map_bias`)."""
        f = self._encoders.footprint_encoder(self._images(footprints))
        return (f @ self._encoders.npfunction.first_scene.weight[:, -f.shape[1] :].T).numpy()

    def _images(self, images: np.ndarray) -> torch.Tensor:
        s = self.image_size
        images = np.asarray(images)
        if images.shape[-2:] != (s, s):
            raise InputError(f"the model takes {s}x{s} images, got {images.shape[-2:]}")
        return torch.from_numpy(np.array(images, dtype=np.float64).reshape(-1, 1, s, s))

    def window_center(self, grid: OccupancyGrid, pose) -> np.ndarray:
        """`(2,)` world metres: where the window goes for a world pose `(x, y, theta)`."""
        return self.placement.center(grid, *pose, self.image_size)

    def window_at(self, grid: OccupancyGrid, center) -> OccupancyGrid:
        """The model's window of `grid` centred on `center (2,)`. Beyond the map's edge
        (`OccupancyGrid.window(..., continue_walls=True)`):
        - an open side shows free space, as the exact distance, the planner and the safety
          filter see it (`maps.sdf.signed_distance_field`): a wall there that only the field
          saw held robots whose arm reached past an open edge off their goals;
        - a side that is a wall (every generated map's, so every training window's) stays a
          wall outward, as the training windows showed it: free space shown behind such a
          wall is an image the model never saw, and it changed the field along the wall.
        Continuing each edge cell outward instead showed obstacles beyond a map cut through
        them, which the exact distance does not see (docs/benchmarks.md). A map whose outside
        blocks is closed (`OccupancyGrid.closed`)."""
        return grid.window(center, self.image_size, self.resolution, continue_walls=True)

    def window(self, grid: OccupancyGrid, pose) -> OccupancyGrid:
        """The local window the model sees for a world pose `(x, y, theta)`."""
        return self.window_at(grid, self.window_center(grid, pose))

    def potential_local(self, poses_local: np.ndarray, bias: np.ndarray):
        """J (potential units) and dJ/d(x, y, theta) of window-frame poses for one scene."""
        value, gradient = head_value_and_gradient(self.weights, poses_local, bias)
        return value * self.scale, gradient * self.scale

    def query(self, grid: OccupancyGrid, poses: np.ndarray, footprint_images: np.ndarray):
        """Potential and world-frame gradient of world poses, each with its own window.

        Args:
            grid: the map.
            poses: `(N, 3)` world poses.
            footprint_images: `(N, S, S)` footprint image of each pose's arm configuration.

        Returns:
            `(potential (N,), gradient (N, 3))`.
        """
        poses = np.atleast_2d(np.asarray(poses, dtype=float))
        windows, centres = [], []
        for pose in poses:
            w = self.window(grid, pose)
            windows.append(w.blocked)
            centres.append(np.array(w.origin) + self.image_size * self.resolution / 2)
        potential = np.empty(len(poses))
        gradient = np.empty((len(poses), 3))
        for start in range(0, len(poses), 256):
            block = slice(start, start + 256)
            bias = self.encode(np.array(windows[block]), np.asarray(footprint_images[block]))
            local = poses[block].copy()
            local[:, :2] -= np.array(centres[block])
            value, grad = head_value_and_gradient(self.weights, local, bias)
            potential[block], gradient[block] = value * self.scale, grad * self.scale
        return potential, gradient
