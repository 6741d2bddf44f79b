"""Closed-loop simulation around the controller: the run loop, map events, injected faults,
generated scenarios, run files on disk and their exact clearance."""
