"""Benchmark records on disk: one JSON line per finished job, so a study resumes after a stop."""

from __future__ import annotations

import json
import math
from pathlib import Path

from npfield_wb.errors import InputError

RUNS_FILE = "runs.jsonl"
SETTINGS_FILE = "settings.json"


def read_records(folder: str | Path) -> dict[str, dict]:
    """Records already in `folder/runs.jsonl`, by their `key` (a torn last line is dropped: that
    job runs again)."""
    path = Path(folder) / RUNS_FILE
    records = {}
    if path.exists():
        for line in path.read_text().splitlines():
            try:
                record = json.loads(line)
            except json.JSONDecodeError:
                continue
            records[record["key"]] = record
    return records


def check_settings(folder: str | Path, settings: dict) -> None:
    """Keep in `folder` the settings that shape its records (`settings`, JSON values), or
    refuse a run whose settings differ from those kept there: the records it would resume
    were made with the others, and its summary would be taken as made with these."""
    path = Path(folder) / SETTINGS_FILE
    settings = json.loads(json.dumps(settings))
    if not path.exists():
        path.write_text(json.dumps(settings, indent=1, sort_keys=True) + "\n")
        return
    try:
        saved = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError):
        raise InputError(f"{path}: not valid JSON; remove it or use a new folder") from None
    changed = sorted(k for k in set(saved) | set(settings) if saved.get(k) != settings.get(k))
    if changed:
        was = ", ".join(f"{k} {saved.get(k)!r} (now {settings.get(k)!r})" for k in changed)
        raise InputError(
            f"{folder} holds runs made with {was}; use a new folder for these settings"
        )


def append_record(folder: str | Path, record: dict) -> None:
    """Append one record (with its `key`) and flush it to disk."""
    with open(Path(folder) / RUNS_FILE, "a") as sink:
        sink.write(json.dumps(record) + "\n")
        sink.flush()


def differing_runs(
    first: dict[str, dict], second: dict[str, dict], timings: frozenset[str], tolerance=1e-6
) -> list[str]:
    """Keys of the runs whose records differ between two sets (by key), apart from the
    wall-clock `timings` (keys, at any depth): the same keys, the same values, and numbers
    within `tolerance`, relative or absolute (Coal's distances vary at its 1e-10 m
    tolerance with what the process measured before, docs/benchmarks.md)."""
    keys = sorted(set(first) | set(second))
    return [
        key
        for key in keys
        if key not in first
        or key not in second
        or not _same(first[key], second[key], timings, tolerance)
    ]


def _same(a, b, timings, tolerance) -> bool:
    if isinstance(a, dict) and isinstance(b, dict):
        names = (set(a) | set(b)) - timings
        return all(
            name in a and name in b and _same(a[name], b[name], timings, tolerance)
            for name in names
        )
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(
            _same(x, y, timings, tolerance) for x, y in zip(a, b, strict=True)
        )
    if isinstance(a, bool) or isinstance(b, bool) or not isinstance(a, int | float):
        return a == b
    if not isinstance(b, int | float):
        return False
    return math.isclose(a, b, rel_tol=tolerance, abs_tol=tolerance)
