"""Arm configurations as keys: group a run's steps by configuration, and cache per configuration.

Geometry is posed once per arm configuration (footprints, Coal pieces, images, tables), so work
over many steps is done a configuration at a time, and what a configuration gives is kept.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Generic, TypeVar

import numpy as np

T = TypeVar("T")


def configuration_key(q) -> bytes:
    """A hashable key for `q (6,)` radians: equal keys for bit-equal configurations."""
    return np.ascontiguousarray(q, dtype=np.float64).tobytes()


def group_by_configuration(arm: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """`(q (6,), rows)` for each distinct configuration of `arm (T, 6)`: the rows that have it."""
    arm = np.atleast_2d(np.asarray(arm, dtype=float))
    if np.all(arm == arm[0]):  # an arm that holds still: one group, without sorting
        return [(arm[0].copy(), np.arange(len(arm)))]
    qs, inverse = np.unique(arm, axis=0, return_inverse=True)
    order = np.argsort(inverse.ravel(), kind="stable")  # rows of each group in their order
    bounds = np.searchsorted(inverse.ravel()[order], np.arange(len(qs) + 1))
    return [(q, order[bounds[i] : bounds[i + 1]]) for i, q in enumerate(qs)]


class PerConfiguration(Generic[T]):
    """What `make(q)` gives for each arm configuration, computed once per configuration.

    Args:
        make: `q (6,) -> value`.
    """

    def __init__(self, make: Callable[[np.ndarray], T]):
        self._make = make
        self._values: dict[bytes, T] = {}

    def __call__(self, q) -> T:
        key = configuration_key(q)
        if key not in self._values:
            self._values[key] = self._make(np.frombuffer(key))
        return self._values[key]

    def __contains__(self, key: bytes) -> bool:
        """Whether the configuration of `key` (`configuration_key`) has been made."""
        return key in self._values

    def values(self) -> list[T]:
        """What has been made so far, in the order the configurations first came."""
        return list(self._values.values())

    def __len__(self) -> int:
        return len(self._values)

    def clear(self) -> None:
        self._values.clear()
