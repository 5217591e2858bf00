"""The zone selector of the estimator (control.md §1 "Zone logic").

The filter's process model is a different set of equations in each SMA zone; this
kernel decides which one from the *estimated* T1 and sigma:

- the zone conditions are ``sim_plant.physics.sma.classify_zone`` (the one copy);
- T1 and sigma are low-pass filtered (first order, 50 Hz, backward Euler: stable at
  any dt) before they are differentiated, and the derivatives are turned into
  direction flags through a deadband with hysteresis (a flag changes only when the
  derivative leaves the deadband on the other side), so zone 5's path split does
  not chatter on noise;
- a newly selected zone is held for at least ``hold`` seconds (0.1 s) before it may
  change again.

The zone memory reset on a change is done by the SMA kernel itself
(``sma_advance_in_zone`` sets the memory whenever the zone it is given differs from
the one stored in the SMA state), so the selector only has to choose.

State ``zs`` (``ZS_*``) and parameters ``zp`` (``ZP_*``) are plain float64 arrays;
nothing allocates per call.
"""

from __future__ import annotations

import math

import numpy as np

from sim_plant.physics.jit import kernel
from sim_plant.physics.sma import classify_zone

# selector state zs
ZS_ZONE = 0  # selected model zone 0..7
ZS_T1F = 1  # degC, low-passed T1
ZS_SIGF = 2  # MPa, low-passed sigma
ZS_DT1 = 3  # degC/s, derivative of the low-passed T1
ZS_DSIG = 4  # MPa/s, derivative of the low-passed sigma
ZS_DIR_T = 5  # -1 falling, 0 steady (initial), +1 rising
ZS_DIR_SIG = 6
ZS_HELD = 7  # s, time since the last change of zone
ZS_INIT = 8  # 0 until the first call
ZS_CHANGES = 9  # count of zone changes
ZS_CAND = 10  # last candidate zone (for diagnostics)
N_ZS = 11

# selector parameters zp
ZP_FC = 0  # Hz, low-pass cut-off (50 Hz)
ZP_HOLD = 1  # s, minimum hold of a newly selected zone (0.1 s)
ZP_DB_T = 2  # degC/s, deadband of dT1/dt
ZP_DB_SIG = 3  # MPa/s, deadband of dsigma/dt
N_ZP = 4

# Time accumulates in floats: twenty 5 ms ticks may sum to 0.0999999...; a change is
# allowed once the hold is reached to within this (far below one tick).
_HOLD_TOL = 1e-9


def default_params(
    fc_Hz: float = 50.0, hold_s: float = 0.1, deadband_T_C_per_s: float = 0.5, deadband_sigma_MPa_per_s: float = 5.0
) -> np.ndarray:
    """Selector parameter vector; raises on values outside their ranges."""
    for name, v, lo, hi in (
        ("fc_Hz", fc_Hz, 0.1, 1e4),
        ("hold_s", hold_s, 0.0, 10.0),
        ("deadband_T_C_per_s", deadband_T_C_per_s, 0.0, 1e4),
        ("deadband_sigma_MPa_per_s", deadband_sigma_MPa_per_s, 0.0, 1e5),
    ):
        if not (lo <= v <= hi):
            raise ValueError(f"zone selector {name} = {v!r}: allowed range [{lo}, {hi}]")
    zp = np.zeros(N_ZP)
    zp[ZP_FC] = fc_Hz
    zp[ZP_HOLD] = hold_s
    zp[ZP_DB_T] = deadband_T_C_per_s
    zp[ZP_DB_SIG] = deadband_sigma_MPa_per_s
    return zp


def new_state() -> np.ndarray:
    return np.zeros(N_ZS)


@kernel
def selector_reset(zs):
    for i in range(zs.shape[0]):
        zs[i] = 0.0


@kernel
def _direction(d, band, old):
    # deadband with hysteresis: inside the band the previous flag stays
    if d > band:
        return 1.0
    if d < -band:
        return -1.0
    return old


@kernel
def select_zone(T1, sigma, dt, zs, zp, p):
    """Return the model zone for the coming step from the estimated T1 (degC) and
    sigma (MPa); updates the selector state ``zs`` in place."""
    if zs[ZS_INIT] == 0.0:
        zs[ZS_INIT] = 1.0
        zs[ZS_T1F] = T1
        zs[ZS_SIGF] = sigma
        zs[ZS_DT1] = 0.0
        zs[ZS_DSIG] = 0.0
        zs[ZS_DIR_T] = 0.0
        zs[ZS_DIR_SIG] = 0.0
        z = classify_zone(T1, sigma, 0, 0, p)
        zs[ZS_ZONE] = z
        zs[ZS_CAND] = z
        zs[ZS_HELD] = zp[ZP_HOLD]  # nothing selected before: free to change
        return z
    a = 2.0 * math.pi * zp[ZP_FC] * dt
    a = a / (1.0 + a)
    T1f = zs[ZS_T1F] + a * (T1 - zs[ZS_T1F])
    sigf = zs[ZS_SIGF] + a * (sigma - zs[ZS_SIGF])
    if dt > 0.0:
        zs[ZS_DT1] = (T1f - zs[ZS_T1F]) / dt
        zs[ZS_DSIG] = (sigf - zs[ZS_SIGF]) / dt
    zs[ZS_T1F] = T1f
    zs[ZS_SIGF] = sigf
    zs[ZS_DIR_T] = _direction(zs[ZS_DT1], zp[ZP_DB_T], zs[ZS_DIR_T])
    zs[ZS_DIR_SIG] = _direction(zs[ZS_DSIG], zp[ZP_DB_SIG], zs[ZS_DIR_SIG])
    zs[ZS_HELD] += dt
    cand = classify_zone(T1, sigma, int(zs[ZS_DIR_T]), int(zs[ZS_DIR_SIG]), p)
    zs[ZS_CAND] = cand
    z = int(zs[ZS_ZONE])
    if cand != z and zs[ZS_HELD] >= zp[ZP_HOLD] - _HOLD_TOL:
        z = cand
        zs[ZS_ZONE] = z
        zs[ZS_HELD] = 0.0
        zs[ZS_CHANGES] += 1.0
    return z


@kernel
def select_sequence(T1, sigma, dt, zs, zp, p, out):
    """Run the selector over sequences (tests, offline analysis)."""
    for k in range(T1.shape[0]):
        out[k] = select_zone(T1[k], sigma[k], dt, zs, zp, p)
