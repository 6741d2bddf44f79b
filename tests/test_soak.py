"""The soak benchmark: every fault class injected, answered, and no NaN command or touch."""

import itertools
import json
import subprocess
import sys

import pytest

from npfield_wb import InputError
from npfield_wb.bench.soak import SoakConfig
from npfield_wb.sim.faults import FAULT_CLASSES, FaultConfig, Faults


def _quick_soak(out):
    command = [sys.executable, "-m", "npfield_wb", "bench", "soak", "--quick", "--json"]
    return subprocess.run(
        [*command, "--out", str(out)], capture_output=True, text=True, timeout=600
    )


def test_a_quick_soak_has_no_nan_command_and_no_touch(tmp_path):
    out = tmp_path / "soak"
    done = _quick_soak(out)
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)
    assert result["runs"] == 7 and result["steps"] >= 700
    assert set(result["faults"]) == set(FAULT_CLASSES)
    assert all(count > 0 for count in result["faults"].values())
    assert result["nan_commands"] == 0
    assert result["touches"] == 0
    # Every failed solve, NaN parameter and overrun fell back.
    assert result["unanswered"] == 0
    assert result["braking_at_unavoidable"]
    # An obstacle beyond braking distance is planned around or waited for, never hit.
    far = result["by_fault"]["obstacle_far"]
    assert far["touches"] == 0 and far["unavoidable"] == 0
    records = [json.loads(line) for line in (out / "runs.jsonl").read_text().splitlines()]
    (far_run,) = [r for r in records if r["fault"] == "obstacle_far"]
    assert far_run["map_updates"][0]["blocked"] and far_run["map_updates"][0]["replanned"]
    # Resuming finds every run done and gives the same figures.
    again = _quick_soak(out)
    assert json.loads(again.stdout)["steps"] == result["steps"]


def test_faults_are_logged_with_their_steps_and_bad_settings_named():
    faults = Faults(FaultConfig(kind="solver", seed=1, rate=0.2, burst=3))
    failed = [s for s in range(100) if faults.solver_fault(s) == "solver"]
    assert failed and [e["step"] for e in faults.log] == failed
    # Bursts: some failures come on consecutive steps.
    assert any(b - a == 1 for a, b in itertools.pairwise(failed))
    with pytest.raises(InputError, match="unknown fault"):
        FaultConfig(kind="gremlins")
    with pytest.raises(InputError, match="npfield or grid"):
        SoakConfig(potential="none")
