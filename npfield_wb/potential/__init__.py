"""Signed distance, the repulsive potential J_o, and labels: grid (paper) and exact (Coal)."""

from npfield_wb.potential.config import PotentialConfig, repulsive_potential
from npfield_wb.potential.sdf import signed_distance_field

__all__ = ["PotentialConfig", "repulsive_potential", "signed_distance_field"]
