"""The embedded demo: everything it needs is shipped or generated, nothing is downloaded."""

from __future__ import annotations

import json
from pathlib import Path

from npfield_wb.footprint.arm_poses import ARM_PRESETS, preset, sample_arm_configurations
from npfield_wb.footprint.robot import WholeBodyRobot
from npfield_wb.viz.figures import plot_footprint


def run_demo(out: Path, seed: int = 0) -> dict:
    """Write footprint pictures for the preset arm poses and a few random valid ones.

    Args:
        out: folder for the pictures and `summary.json`.
        seed: seed of the random arm configurations.

    Returns:
        The summary (also written to `out/summary.json`).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    robot = WholeBodyRobot()
    poses = {name: preset(name) for name in ARM_PRESETS}
    for k, q in enumerate(sample_arm_configurations(robot, 3, seed)):
        poses[f"random_{k}"] = q
    summary = {"out": str(out), "footprints": {}}
    for name, q in poses.items():
        footprint = robot.footprint(q)
        picture = plot_footprint(
            footprint, out / f"footprint_{name}.png", title=f"arm pose: {name}"
        )
        summary["footprints"][name] = {
            "q": [round(float(v), 6) for v in q],
            "area_m2": footprint.area_m2,
            "bbox_m": footprint.bbox.tolist(),
            "png": str(picture),
        }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary
