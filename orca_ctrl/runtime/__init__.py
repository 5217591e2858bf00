"""The runtime: the one loop owner and what it needs -- records, clocks, the loop, the
compiled tick, the run log and the service wiring.  Scenes describe protocols
(references, stop conditions, metrics); only this package ticks."""
