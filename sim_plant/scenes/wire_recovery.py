"""wire-recovery: isotonic strain recovery, T1 imposed (no Joule heating).

Protocol: the cold twinned wire (20 degC, zero load) is loaded to sigma, then T1
ramps 20 -> 100 -> 20 degC at the given rate.  ``unrecovered_strain`` is the
strain left at the end of the cycle against its start (0 for a closed loop);
``strain_at_T_max`` and ``xi_at_T_max`` say how far heating went.
"""

from __future__ import annotations

import numpy as np

from ..actuator import Actuator
from ..physics import layout as L
from ..physics.sma import sma_advance, sma_init

T_LOW = 20.0
T_HIGH = 100.0


def wire_recovery(actuator: Actuator, sigma: float, rate_C_per_min: float = 10.0, dT_sample: float = 0.5) -> dict:
    if not (0.0 <= sigma <= 600.0):
        raise ValueError(f"sigma: must be in [0, 600] MPa (got {sigma})")
    if not (0.1 <= rate_C_per_min <= 1000.0):
        raise ValueError(f"rate_C_per_min: must be in [0.1, 1000] degC/min (got {rate_C_per_min})")
    p = actuator.to_params()
    s = np.zeros(L.N_S)
    sma_init(T_LOW, 0.0, 0.0, 1.0, s, p)  # cold, unloaded, twinned
    for sig in np.linspace(0.0, sigma, 61)[1:]:  # isothermal loading
        sma_advance(T_LOW, sig, s, p)
    eps_start = s[L.S_EPS]
    n = int(round((T_HIGH - T_LOW) / dT_sample))
    temps = np.concatenate((np.linspace(T_LOW, T_HIGH, n + 1), np.linspace(T_HIGH, T_LOW, n + 1)[1:]))
    loop = []
    at_max = None
    for i, T in enumerate(temps):
        sma_advance(T, sigma, s, p)
        loop.append((float(T), float(s[L.S_EPS])))
        if i == n:
            at_max = (float(s[L.S_EPS]), float(s[L.S_XI_S] + s[L.S_XI_T]))
    return {
        "sigma_MPa": sigma,
        "rate_C_per_min": rate_C_per_min,
        "duration_s": 2 * (T_HIGH - T_LOW) / rate_C_per_min * 60.0,
        "loop": loop,
        "strain_start": float(eps_start),
        "strain_at_T_max": at_max[0],
        "xi_at_T_max": at_max[1],
        "unrecovered_strain": float(s[L.S_EPS] - eps_start),
    }
