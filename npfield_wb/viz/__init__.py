"""Pictures of robots, maps and runs: matplotlib figures and the Meshcat scene."""
