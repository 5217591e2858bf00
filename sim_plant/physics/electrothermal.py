"""The glue of one step that every model shares: Joule power from the drive, the
latent-heat source, and the 5 Hz low-pass of dxi/dt.  Plant, gripper and estimator
all call these, so the electro-thermal coupling is written once.

They are inlined at numba-IR level (``jit.inline_kernel``).
"""

from __future__ import annotations

import math

from .jit import inline_kernel
from .layout import P_L_H, P_M1, P_R_LEADS, P_XIDOT_FC, S_XIDOT

DRIVE_VOLTAGE = 0
DRIVE_CURRENT = 1


@inline_kernel
def joule(u, drive, R, p):
    """(I in A, Joule power in the wire in W) for supply voltage or current ``u``;
    the leads' series resistance takes its share of a voltage drive."""
    if drive == DRIVE_VOLTAGE:
        I = u / (R + p[P_R_LEADS])
    else:
        I = u
    return I, I * I * R


@inline_kernel
def latent_source(s, p):
    """W, m1 L_h dxi/dt from the filtered rate: absorbed on heating (dxi/dt < 0)."""
    return p[P_M1] * p[P_L_H] * s[S_XIDOT]


@inline_kernel
def filter_xidot(s, xi_before, xi_after, dt, p):
    """Advance the first-order low-pass of dxi/dt (backward Euler: stable at any dt)."""
    a = 2.0 * math.pi * p[P_XIDOT_FC] * dt
    s[S_XIDOT] = (s[S_XIDOT] + a * (xi_after - xi_before) / dt) / (1.0 + a)
