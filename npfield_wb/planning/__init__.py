"""Global planning over the map for the robot's footprints: Theta* on an inflated grid with path
centring (what the closed loop follows today), the SE(2) Hybrid-A* for a differential-drive base
(`hybrid_astar`, with its collision checker and motion primitives), and path metrics."""
