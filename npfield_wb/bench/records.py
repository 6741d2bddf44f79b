"""Benchmark records on disk: one JSON line per finished job, so a study resumes after a stop."""

from __future__ import annotations

import json
from pathlib import Path

RUNS_FILE = "runs.jsonl"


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


def append_record(folder: str | Path, record: dict) -> None:
    """Append one record (with its `key`) and flush it to disk."""
    with open(Path(folder) / RUNS_FILE, "a") as sink:
        sink.write(json.dumps(record) + "\n")
        sink.flush()
