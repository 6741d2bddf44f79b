"""Ray, the optional engine for datasets and benchmarks on a cluster (`pip install
npfield-wb[ray]`): imported only when `--ray` asks for it."""

from __future__ import annotations

import os

from npfield_wb.errors import InputError

LOCAL = "local"
"""The `--ray` address that starts a Ray on this machine, with its cores."""


def ray_session(address: str | None = LOCAL, num_cpus: int | None = None):
    """The `ray` module, connected: `local` (or None) starts a Ray on this machine with
    `num_cpus` workers (default: its cores); `auto` or `ray://host:port` joins a running
    cluster. A session already started in this process is kept.

    Raises:
        InputError: Ray is not installed (the message names the extra).
    """
    try:
        import ray
    except ImportError:
        raise InputError("--ray needs Ray: pip install 'npfield-wb[ray]'") from None
    if not ray.is_initialized():
        options = {"include_dashboard": False, "log_to_driver": False}
        if address in (None, LOCAL):
            ray.init(num_cpus=num_cpus or os.cpu_count(), **options)
        else:
            ray.init(address=address, **options)
    return ray


RETRIES = 3
"""Times Ray runs a task again whose worker died or that raised (`max_retries`)."""


def ray_map(task, shared, items: list, address: str | None = LOCAL, retries: int = RETRIES):
    """`task(shared, item)` for each of `items` as Ray tasks; yields their results in the
    order they finish. `shared` travels once through the object store. A task that raises,
    or whose worker dies, runs again up to `retries` times; tasks still pending when the
    caller stops (or is interrupted) are cancelled."""
    if not items:
        return
    ray = ray_session(address)
    remote = ray.remote(max_retries=retries, retry_exceptions=True)(task)
    shared_ref = ray.put(shared)
    pending = [remote.remote(shared_ref, item) for item in items]
    try:
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)
