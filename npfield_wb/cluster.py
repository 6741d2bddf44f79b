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
