"""The command line: JSON output and one-line errors with exit status 2."""

import json
import subprocess
import sys

import pytest


def run(*args):
    return subprocess.run(
        [sys.executable, "-m", "npfield_wb", *args], capture_output=True, text=True, timeout=120
    )


def test_footprint_json_has_the_documented_keys():
    result = run("footprint", "--pose", "outstretched", "--json")
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert {"area_m2", "bbox_m", "q", "polygon", "cells"} <= data.keys()
    assert len(data["q"]) == 6 and data["bbox_m"][2] > 1.0
    assert data["cells"] and all(len(c) == 2 for c in data["cells"])


def test_footprint_custom_q_and_png(tmp_path):
    png = tmp_path / "fp.png"
    result = run("footprint", "--q=1.5707963,0,0,0,0,0", "--png", str(png), "--json")
    assert result.returncode == 0, result.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert json.loads(result.stdout)["bbox_m"][2] > 1.2


@pytest.mark.parametrize(
    "args,needle",
    [
        (["footprint", "--q=1,2,3"], "expected 6"),
        (["footprint", "--q=0,0,0,nan,0,0"], "ur5_wrist_1_joint"),
        (["footprint", "--q=0,0,4,0,0,0"], "ur5_elbow_joint"),
        (["footprint", "--q=a,b"], "comma-separated"),
        (["footprint", "--pose", "handstand"], "unknown arm pose"),
        (["footprint", "--bogus"], "unrecognized arguments"),
    ],
)
def test_user_errors_are_one_line_with_exit_2(args, needle):
    result = run(*args)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert needle in lines[0]
    assert "Traceback" not in result.stderr
    assert result.stdout == ""


def test_unwritable_png_path_is_a_one_line_error(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    result = run("footprint", "--png", str(blocker / "fp.png"))
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1
    assert "a-file" in result.stderr and "Traceback" not in result.stderr
