"""Benchmark runs by key, made in this process or as Ray tasks: a benchmark's setup (what its
runs share, hashable and picklable) makes its runner once per process, and the runner makes
one record per key. Either way the caller gets the records and writes them, so a run folder
resumes across local and Ray runs."""

from __future__ import annotations

import hashlib
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Protocol

from npfield_wb.errors import InputError


class Runner(Protocol):
    def run(self, key: str) -> dict: ...


class Setup(Protocol):
    def runner(self) -> Runner: ...


def make_records(
    setup: Setup, keys: list[str], ray: str | None, runner: Runner | None = None
) -> Iterator[dict]:
    """The records of `keys`: made here in turn (by `runner`, default `setup.runner()`), or
    with `ray` (`local`, `auto`, `ray://host:port`) as Ray tasks, yielded in the order they
    finish. torch uses one thread in both, so a run rounds the same wherever it is made."""
    if not keys:
        return
    if ray is None:
        with one_torch_thread():
            runner = runner or setup.runner()
            for key in keys:
                yield runner.run(key)
        return
    from npfield_wb.cluster import ray_map

    yield from ray_map(_run_on_worker, setup, keys, ray)


_RUNNERS: dict[int, Runner] = {}  # per Ray worker process, for the setup it last ran


def _run_on_worker(setup: Setup, key: str) -> dict:
    import torch

    torch.set_num_threads(1)
    digest = hash(setup)
    if digest not in _RUNNERS:
        _RUNNERS.clear()
        _RUNNERS[digest] = setup.runner()
    return _RUNNERS[digest].run(key)


@contextmanager
def one_torch_thread():
    """torch on one thread meanwhile, as on a Ray worker, which has one core: its float
    reductions, and so NPField's runs, then round the same wherever they are made."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def checkpoint_bytes(model: str | Path | None) -> bytes | None:
    """A model checkpoint's bytes (None: the shipped model), sent to the workers, which need
    not see the driver's files."""
    if model is None:
        return None
    path = Path(model)
    if not path.is_file():
        raise InputError(f"{path}: no such model checkpoint")
    return path.read_bytes()


def checkpoint_digest(data: bytes | None) -> str | None:
    """The SHA-256 of `checkpoint_bytes`'s result (None: the shipped model), for a folder's
    settings (`bench.records.check_settings`)."""
    return None if data is None else hashlib.sha256(data).hexdigest()


def load_checkpoint(data: bytes | None):
    """The NPField of `checkpoint_bytes`'s result."""
    import tempfile

    from npfield_wb.potential.npfield import NPField

    if data is None:
        return NPField()
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "model.pt"
        path.write_bytes(data)
        return NPField(path)
