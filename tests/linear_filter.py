"""The linear special case of the filter (estimator.make_linear_filter) as the variance floor's and
lift's tests drive it: a force reading, and one scalar state read directly once."""

from __future__ import annotations

import numpy as np

from drivers.interface import S_FORCE, S_VALID, new_sample
from orca_ctrl.estimator import make_linear_filter
from orca_ctrl.interfaces import N_X

DT = 0.005  # the tick Q is stated per (no scaling)


def reading(y: float) -> np.ndarray:
    """A valid sample whose force channel, the linear filter's reading, holds ``y``."""
    smp = new_sample()
    smp[S_VALID] = 1.0
    smp[S_FORCE] = y
    return smp


def one_direct_reading(P: float, R: float, nu: float, **limit: float):
    """State 0 (variance ``P``, estimate 0) read directly once, reading ``nu``, with ``limit``
    (``P_floor=`` or ``P_lift=``) on state 0 alone: the filter after that update."""
    H = np.zeros(N_X)
    H[0] = 1.0
    P0 = np.eye(N_X)
    P0[0, 0] = P
    vectors = {}
    for name, v in limit.items():
        vectors[name] = np.zeros(N_X)
        vectors[name][0] = v
    est = make_linear_filter(np.eye(N_X), np.zeros(N_X), H, np.zeros(N_X), R, np.zeros(N_X), P0, **vectors)
    est.update(0.0, reading(nu), DT)
    return est
