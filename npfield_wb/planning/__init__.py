"""Global planning over the map for the robot's footprints: Theta* on an inflated grid, path
centring, and path metrics (Bench-MR)."""
