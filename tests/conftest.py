import json
import subprocess
import sys

import pytest

from npfield_wb.footprint import WholeBodyRobot


@pytest.fixture(scope="session")
def robot() -> WholeBodyRobot:
    return WholeBodyRobot()


@pytest.fixture(scope="session")
def quick_planning_bench(tmp_path_factory):
    """`bench planning --quick`, run here (not on Ray) once for every test that reads it:
    `(its folder, its JSON summary)`."""
    folder = tmp_path_factory.mktemp("quick_planning")
    result = subprocess.run(
        # The solver compiled (cached by content under `resources.cache_dir`): faster, the
        # compilation included, than the solver in CasADi's VM.
        [sys.executable, "-m", "npfield_wb", "bench", "planning", "--quick"]
        + ["--json", "--out", str(folder)],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert result.returncode == 0, result.stderr
    return folder, json.loads(result.stdout)
