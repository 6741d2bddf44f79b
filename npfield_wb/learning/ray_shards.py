"""Dataset shards as Ray tasks: each worker process keeps one `ShardMaker` (its robot and
labeller) per dataset config, makes the shard it is given and returns its `.npz` bytes through
Ray's object store; the driver writes them (`learning.generation.generate_dataset`)."""

from __future__ import annotations

from collections.abc import Iterator

from npfield_wb.cluster import RETRIES, ray_map
from npfield_wb.learning.dataset import DatasetConfig, ShardMaker
from npfield_wb.learning.shard_io import npz_bytes

_MAKERS: dict[str, ShardMaker] = {}  # per worker process, by config


def _shard_bytes(config_dict: dict, index: int) -> tuple[int, bytes]:
    config = DatasetConfig.from_dict(config_dict)
    key = config.content_hash()
    if key not in _MAKERS:
        _MAKERS[key] = ShardMaker(config)
    return index, npz_bytes(_MAKERS[key].make(index))


def make_shards_on_ray(
    config: DatasetConfig, indices: list[int], address: str | None, make=None
) -> Iterator[tuple[int, bytes]]:
    """`(index, npz bytes)` of each shard of `indices`, in the order they finish. A task that
    raises, or whose worker dies, runs again up to `RETRIES` times. `make(config_dict,
    index) -> (index, bytes)` replaces the shard maker (tests inject failures with it)."""
    return ray_map(make or _shard_bytes, config.to_dict(), list(indices), address, RETRIES)
