"""Closed-loop simulation: the run loop around the MPC, arm schedules, generated scenarios,
run files on disk and their exact clearance."""
