"""Global planning over the map for the robot's footprints: the SE(2) Hybrid-A* for a
differential-drive base (`hybrid_astar`, with its collision checker and motion primitives; what
the closed loop follows by default), Theta* on an inflated grid with path centring (the
paper's configuration), the path smoother, arm modes and motions, and path metrics."""
