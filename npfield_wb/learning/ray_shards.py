"""Dataset shards as Ray tasks: each worker process keeps one `ShardMaker` (its robot and
labeller) per dataset config, makes the shard it is given and returns its `.npz` bytes through
Ray's object store; the driver writes them (`learning.generation.generate_dataset`)."""

from __future__ import annotations

from collections.abc import Iterator

from npfield_wb.cluster import ray_session
from npfield_wb.learning.dataset import DatasetConfig, ShardMaker
from npfield_wb.learning.shard_io import npz_bytes

RETRIES = 3
"""Times Ray runs a shard again whose worker died or failed (`max_retries`)."""

_MAKERS: dict[str, ShardMaker] = {}  # per worker process, by config


def _shard_bytes(config_dict: dict, index: int) -> tuple[int, bytes]:
    from npfield_wb.learning.generation import config_hash

    config = DatasetConfig.from_dict(config_dict)
    key = config_hash(config)
    if key not in _MAKERS:
        _MAKERS[key] = ShardMaker(config)
    return index, npz_bytes(_MAKERS[key].make(index))


def make_shards_on_ray(
    config: DatasetConfig, indices: list[int], address: str | None, make=None
) -> Iterator[tuple[int, bytes]]:
    """`(index, npz bytes)` of each shard of `indices`, in the order they finish. A task that
    raises, or whose worker dies, runs again up to `RETRIES` times. `make(config_dict,
    index) -> (index, bytes)` replaces the shard maker (tests inject failures with it)."""
    if not indices:
        return
    ray = ray_session(address)
    task = ray.remote(max_retries=RETRIES, retry_exceptions=True)(make or _shard_bytes)
    config_ref = ray.put(config.to_dict())
    pending = [task.remote(config_ref, i) for i in indices]
    try:
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)
