"""Whole-body robot model and its footprint on the ground for any arm configuration."""

from npfield_wb.footprint.arm_poses import ARM_PRESETS, preset, sample_arm_configurations
from npfield_wb.footprint.footprint import BaseOutline, Footprint, rasterize_convex
from npfield_wb.footprint.robot import RobotDescription, WholeBodyRobot

__all__ = [
    "ARM_PRESETS",
    "BaseOutline",
    "Footprint",
    "RobotDescription",
    "WholeBodyRobot",
    "preset",
    "rasterize_convex",
    "sample_arm_configurations",
]
