"""Potentials of whole-body poses: J_o, the exact (Coal) and grid whole-body distances, pose
tables, the learned NPField at run time (checkpoint, encoders, numpy head) and its CasADi export.

Only `npfield`, `model` and `checkpoint` import torch; the rest is plain numpy, SciPy, Coal and
CasADi.
"""

from npfield_wb.potential.config import PotentialConfig, repulsive_potential

__all__ = ["PotentialConfig", "repulsive_potential"]
