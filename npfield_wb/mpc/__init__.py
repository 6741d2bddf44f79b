"""Local planning: vehicle models, the Theta* global path, path metrics (and the MPC to come)."""
