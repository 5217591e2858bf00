"""The one way our kernels are compiled.

cache=True: compiled code is reused across processes (the folder is keyed by
source, see sim_plant._numba_cache).  error_model="numpy": a division by zero
yields inf/NaN instead of a per-division Python check; our kernels guard their
denominators explicitly (physics.md's numerical hazards), and the check cost
about a third of a lumped step.
"""
from numba import njit

kernel = njit(cache=True, error_model="numpy")
