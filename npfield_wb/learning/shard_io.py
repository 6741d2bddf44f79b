"""Byte-reproducible `.npz` shards and their checksums."""

from __future__ import annotations

import hashlib
import io
import zipfile
from pathlib import Path

import numpy as np

from npfield_wb.files import write_atomic

_EPOCH = (1980, 1, 1, 0, 0, 0)  # fixed zip timestamps: the same arrays give the same bytes


def write_npz(path: Path, arrays: dict[str, np.ndarray]) -> str:
    """Write arrays as a compressed `.npz` atomically; returns the file's SHA-256."""
    data = npz_bytes(arrays)
    write_atomic(Path(path), data)
    return hashlib.sha256(data).hexdigest()


def npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    """The bytes of a compressed `.npz` of `arrays`. Unlike `numpy.savez_compressed`, entries
    carry a fixed timestamp and a fixed order, so equal arrays give byte-identical files."""
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        for name in sorted(arrays):
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_EPOCH)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            member = io.BytesIO()
            np.lib.format.write_array(
                member, np.ascontiguousarray(arrays[name]), allow_pickle=False
            )
            archive.writestr(info, member.getvalue(), compresslevel=6)
    return buffer.getvalue()


def sha256_of(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def read_npz(path: Path) -> dict[str, np.ndarray]:
    """All arrays of an `.npz` file (no pickles)."""
    with np.load(path, allow_pickle=False) as data:
        return {name: data[name] for name in data.files}


def shard_samples(data: bytes) -> int:
    """The number of labels in a shard given as `.npz` bytes."""
    with np.load(io.BytesIO(data), allow_pickle=False) as arrays:
        return len(arrays["label"])
