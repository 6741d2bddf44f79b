"""Datasets through Ray: byte-identical to the process pool, resumable, Ray optional."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from npfield_wb import InputError
from npfield_wb.learning.dataset import shard_name

# 4 shards of the dataset tests' small configuration.
FLAGS = [
    "--shards", "4", "--maps-per-shard", "1", "--windows-per-map", "2", "--arms-per-shard",
    "4", "--arms-per-window", "2", "--poses-per-arm", "20",
]  # fmt: skip


def generate(folder, *extra):
    return [
        sys.executable, "-m", "npfield_wb", "dataset", "generate", "--out", str(folder),
        *FLAGS, *extra,
    ]  # fmt: skip


def checksums(folder):
    manifest = json.loads((folder / "manifest.json").read_text())
    return {k: v["sha256"] for k, v in manifest["shards"].items()}


@pytest.fixture(scope="module")
def ray_available():
    pytest.importorskip("ray")


def test_shards_made_through_ray_equal_the_process_pools(ray_available, tmp_path):
    pool, on_ray = tmp_path / "pool", tmp_path / "ray"
    subprocess.run(generate(pool, "--workers", "2"), check=True, capture_output=True, timeout=300)
    # `--ray` alone: a local Ray with this machine's cores (CI's 2); the shards come back
    # through the object store and the driver writes them.
    done = subprocess.run(
        generate(on_ray, "--ray", "--json"), capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["shards"] == 4
    assert checksums(on_ray) == checksums(pool) and len(checksums(pool)) == 4
    for index in range(4):
        name = shard_name(index)
        assert (on_ray / name).read_bytes() == (pool / name).read_bytes()


def test_a_ray_run_killed_midway_resumes_to_the_same_checksums(ray_available, tmp_path):
    reference = tmp_path / "reference"
    subprocess.run(
        generate(reference, "--workers", "2"), check=True, capture_output=True, timeout=300
    )
    folder = tmp_path / "killed"
    process = subprocess.Popen(
        generate(folder, "--ray"),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    deadline = time.time() + 300
    while time.time() < deadline and not (folder / shard_name(0)).exists():
        if (folder / shard_name(1)).exists():
            break
        time.sleep(0.05)
    # The driver and the local Ray it started, all at once.
    os.killpg(process.pid, signal.SIGKILL)
    process.wait()
    before = set(checksums(folder))
    assert len(before) < 4, "killed too late to test resuming"
    done = subprocess.run(
        generate(folder, "--ray", "--resume", "--json"), capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, done.stderr
    assert checksums(folder) == checksums(reference)
    assert sorted(p.name for p in folder.iterdir()) == sorted(
        ["manifest.json", *(shard_name(i) for i in range(4))]
    )


def test_without_ray_the_error_names_the_extra(monkeypatch):
    from npfield_wb.cluster import ray_session

    monkeypatch.setitem(sys.modules, "ray", None)  # as if not installed
    with pytest.raises(InputError, match=r"npfield-wb\[ray\]"):
        ray_session()
    # The default path does not import Ray.
    loaded = subprocess.run(
        [sys.executable, "-c", "import sys, npfield_wb.learning.generation, npfield_wb.cli.dataset;"
         " print('ray' in sys.modules)"],
        capture_output=True, text=True,
    )  # fmt: skip
    assert loaded.stdout.strip() == "False"


def _fails_once(config_dict, index):
    """The shard maker, but shard 1's first attempt raises (the marker file records it)."""
    from pathlib import Path

    from npfield_wb.learning.ray_shards import _shard_bytes

    flag = Path(os.environ["NPFIELD_WB_TEST_MARKER"])
    if index == 1 and not flag.exists():
        flag.write_text("failed once")
        raise RuntimeError("injected failure")
    return _shard_bytes(config_dict, index)


def test_a_shard_task_that_raises_once_is_retried(ray_available, tmp_path, monkeypatch):
    import hashlib

    import ray

    from npfield_wb.cluster import ray_session
    from npfield_wb.learning.dataset import DatasetConfig
    from npfield_wb.learning.ray_shards import make_shards_on_ray

    reference = tmp_path / "reference"
    subprocess.run(
        generate(reference, "--workers", "2"), check=True, capture_output=True, timeout=300
    )
    marker = tmp_path / "marker"
    monkeypatch.setenv("NPFIELD_WB_TEST_MARKER", str(marker))
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    config = DatasetConfig(
        shards=4, maps_per_shard=1, windows_per_map=2, arms_per_shard=4, arms_per_window=2,
        poses_per_arm=20,
    )  # fmt: skip
    ray_session("local", num_cpus=2)
    try:
        made = dict(make_shards_on_ray(config, [0, 1, 2, 3], "local", make=_fails_once))
    finally:
        ray.shutdown()
    assert marker.read_text() == "failed once"  # the failure did happen
    digests = {str(i): hashlib.sha256(data).hexdigest() for i, data in made.items()}
    assert digests == checksums(reference)


def _bench(*args):
    return subprocess.run(
        [sys.executable, "-m", "npfield_wb", "bench", *args, "--json"],
        capture_output=True,
        text=True,
        timeout=900,
    )


def test_a_quick_planning_benchmark_on_ray_equals_the_local_one(
    ray_available, quick_planning_bench, tmp_path
):
    from npfield_wb.bench.planning import TIMINGS
    from npfield_wb.bench.records import RUNS_FILE, differing_runs, read_records

    local, local_summary = quick_planning_bench
    reference = read_records(local)
    # The folder made here, less the last run of each planner: on Ray, the benchmark makes
    # only the runs it lacks, one per planner, and each records what it recorded here.
    lines = (local / RUNS_FILE).read_text().splitlines()
    last = {json.loads(line)["planner"]: k for k, line in enumerate(lines)}
    assert last.keys() == local_summary["planners"].keys()
    on_ray = tmp_path / "ray"
    on_ray.mkdir()
    kept = [line for k, line in enumerate(lines) if k not in set(last.values())]
    (on_ray / RUNS_FILE).write_text("\n".join(kept) + "\n")
    result = _bench("planning", "--quick", "--ray", "--out", str(on_ray))
    assert result.returncode == 0, result.stderr
    made = read_records(on_ray)
    assert len(made) == len(reference) >= 44
    assert len((on_ray / RUNS_FILE).read_text().splitlines()) == len(lines)
    assert differing_runs(made, reference, TIMINGS) == []
    # And so the table: the same figures, row for row, but for the wall-clock columns.
    summary = json.loads(result.stdout)
    assert summary["planners"].keys() == local_summary["planners"].keys()
    for name, entry in summary["planners"].items():
        for key in ("success_rate", "collisions", "outcomes", "length_m_mean", "safety_m_mean"):
            assert entry[key] == pytest.approx(local_summary["planners"][name][key]), (name, key)


def test_an_mpc_study_on_ray_equals_the_local_one(ray_available, tmp_path):
    from npfield_wb.bench.mpc_study import TIMINGS
    from npfield_wb.bench.records import differing_runs, read_records

    flags = ["--scenarios", "1", "--first-seed", "3", "--arms", "side"]
    flags += ["--providers", "grid,npfield", "--no-mismatch", "--time-limit", "10"]
    for folder, extra in ((tmp_path / "local", []), (tmp_path / "ray", ["--ray"])):
        result = _bench("mpc", *flags, *extra, "--out", str(folder))
        assert result.returncode == 0, result.stderr
    made, reference = read_records(tmp_path / "ray"), read_records(tmp_path / "local")
    assert len(made) == 2 and all(r["steps"] > 0 for r in made.values())
    assert differing_runs(made, reference, TIMINGS) == []
    # As many steps on either side (their times apart).
    assert all(len(made[k]["step_ms"]) == len(reference[k]["step_ms"]) for k in made)


def test_records_that_differ_beyond_their_timings_are_found():
    from npfield_wb.bench.planning import TIMINGS
    from npfield_wb.bench.records import differing_runs

    a = {"p/folded/rrt": {"success": True, "safety_m": 0.1, "time_s": 1.0, "path": [[0, 1]]}}
    timing_only = {"p/folded/rrt": {**a["p/folded/rrt"], "time_s": 7.0}}
    assert differing_runs(a, timing_only, TIMINGS) == []
    for change in ({"success": False}, {"safety_m": 0.1001}, {"path": [[0, 1.01]]}):
        other = {"p/folded/rrt": {**a["p/folded/rrt"], **change}}
        assert differing_runs(a, other, TIMINGS) == ["p/folded/rrt"], change
    assert differing_runs(a, {}, TIMINGS) == ["p/folded/rrt"]
