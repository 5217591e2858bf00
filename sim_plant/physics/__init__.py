"""The physics of the sheathed SMA actuator (shared/spec/physics.md), once.

Pure numba kernels over plain float64 arrays: parameters are passed in (never
globals), state arrays are updated in place, nothing allocates per step.  The
simulated plant and the estimator both call these kernels.
"""
