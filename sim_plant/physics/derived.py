"""Derived parameters, computed once per parameter vector so kernels don't
recompute logarithms and masses every step."""

from __future__ import annotations

import math

import numpy as np

from . import layout as L


def fill(p: np.ndarray) -> np.ndarray:
    """Fill the derived slots of ``p`` in place (and return it)."""
    r1 = p[L.P_R1]
    t_M = p[L.P_T_M]
    r2 = r1 + t_M
    r_h = r1 + 0.5 * t_M
    L0 = p[L.P_L0]
    p[L.P_M1] = p[L.P_DENS_W] * math.pi * r1 * r1 * L0
    p[L.P_C1] = p[L.P_M1] * p[L.P_C_W]
    p[L.P_C2] = p[L.P_DENS_MAT] * math.pi * (r2 * r2 - r1 * r1) * L0 * p[L.P_C_MAT]
    p[L.P_LN_H1] = math.log(r_h / r1)
    p[L.P_LN_2H] = math.log(r2 / r_h)
    return p
