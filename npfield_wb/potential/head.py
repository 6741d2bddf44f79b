"""The NPFunction head in numpy: its weights, and its value and exact gradient over poses.

The head is what runs inside the solver; numpy (here) and CasADi (`export`) evaluate it without
torch, which only the encoders need.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class HeadWeights:
    """NPFunction weights as numpy arrays (float64)."""

    pose_w: np.ndarray  # (E, 4)
    pose_b: np.ndarray  # (E,)
    first_pose_w: np.ndarray  # (H1, E)
    hidden: tuple[tuple[np.ndarray, np.ndarray], ...]
    out_w: np.ndarray  # (1, Hk)
    out_b: np.ndarray  # (1,)
    half_extent: float


def head_weights(model) -> HeadWeights:
    f = model.npfunction

    def arr(t):
        return t.detach().cpu().double().numpy()

    return HeadWeights(
        pose_w=arr(f.pose.weight),
        pose_b=arr(f.pose.bias),
        first_pose_w=arr(f.first_pose.weight),
        hidden=tuple((arr(layer.weight), arr(layer.bias)) for layer in f.hidden),
        out_w=arr(f.out.weight),
        out_b=arr(f.out.bias),
        half_extent=float(f.half_extent),
    )


def _features(weights: HeadWeights, poses: np.ndarray) -> np.ndarray:
    """`(N, 4)` the head's input features of window-frame poses `(N, 3)`."""
    L = weights.half_extent
    th = poses[:, 2]
    return np.stack([poses[:, 0] / L, poses[:, 1] / L, np.sin(th), np.cos(th)], axis=1)


def head_value(weights: HeadWeights, poses: np.ndarray, bias: np.ndarray) -> np.ndarray:
    """`(N,)` the potential (network units) of window-frame `poses (N, 3)`, without its
    gradient (`head_value_and_gradient`), with the scene bias `(H1,)` or `(N, H1)`."""
    h = np.tanh(_features(weights, np.atleast_2d(poses)) @ weights.pose_w.T + weights.pose_b)
    h = np.tanh(h @ weights.first_pose_w.T + bias)
    for w, b in weights.hidden:
        h = np.tanh(h @ w.T + b)
    return h @ weights.out_w[0] + weights.out_b[0]


def head_value_and_gradient(weights: HeadWeights, poses: np.ndarray, bias: np.ndarray):
    """Potential (network units) and its gradient over `(x, y, theta)` for window-frame poses.

    The gradient is propagated forward (three tangents through the layers), which keeps it to
    a few matrix products for any number of poses.

    Args:
        weights: the head's weights.
        poses: `(N, 3)`.
        bias: `(H1,)` or `(N, H1)` scene bias.

    Returns:
        `(value (N,), gradient (N, 3))`.
    """
    poses = np.atleast_2d(poses)
    n = len(poses)
    th = poses[:, 2]
    L = weights.half_extent
    feat = _features(weights, poses)
    tangents = np.zeros((3, n, 4))  # d feat / d (x, y, theta)
    tangents[0, :, 0] = 1.0 / L
    tangents[1, :, 1] = 1.0 / L
    tangents[2, :, 2] = np.cos(th)
    tangents[2, :, 3] = -np.sin(th)

    def layer(h, t, w, b):
        h = np.tanh(h @ w.T + b)
        return h, (1.0 - h**2)[None] * (t @ w.T)

    h, t = layer(feat, tangents, weights.pose_w, weights.pose_b)
    h, t = layer(h, t, weights.first_pose_w, bias)
    for w, b in weights.hidden:
        h, t = layer(h, t, w, b)
    value = h @ weights.out_w[0] + weights.out_b[0]
    gradient = (t @ weights.out_w[0]).T
    return value, gradient
