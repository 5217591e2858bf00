"""Simulated plant: the physics kernels, plant models, scenes and virtual instruments."""

from . import _numba_cache  # noqa: F401  (before numba is imported)
