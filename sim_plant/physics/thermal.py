"""Heat transfer of the sheathed wire: lumped two-node and radial finite volumes
(physics.md §4-5).  Both are backward Euler: monotone and unconditionally stable,
which the low-R_c end of the design range (1e-5 K m^2/W) needs at a 5 ms step.

Resistances scale with the current wire length L = L0 (1 + eps): that is the
source's k' = k (1+eps), h' = h (1+eps), R_c' = R_c / (1+eps) correction.
Heat capacities are mass based and do not scale.
"""

from __future__ import annotations

import math

import numpy as np

from .jit import kernel
from .layout import (
    P_C1,
    P_C2,
    P_C_MAT,
    P_C_W,
    P_DENS_MAT,
    P_DENS_W,
    P_K_A,
    P_K_M,
    P_K_MAT,
    P_L0,
    P_LN_2H,
    P_LN_H1,
    P_R1,
    P_R_C,
    P_T_AMB,
    P_T_M,
)

TWO_PI = 2.0 * math.pi


@kernel
def wire_conductivity(xi, p):
    """W/(m K), k_w = k_A + xi (k_M - k_A)."""
    return p[P_K_A] + xi * (p[P_K_M] - p[P_K_A])


@kernel
def lumped_capacities(p):
    """J/K, (m1 c1, m2 c2)."""
    return p[P_C1], p[P_C2]


@kernel
def lumped_resistances(h, L, p):
    """K/W, (R_t1 wire->matrix node, R_t2 matrix node->air) of physics.md §4."""
    r1 = p[P_R1]
    r2 = r1 + p[P_T_M]
    k_m = p[P_K_MAT]
    R_t1 = (p[P_R_C] / (TWO_PI * r1) + p[P_LN_H1] / (TWO_PI * k_m)) / L
    R_t2 = (p[P_LN_2H] / (TWO_PI * k_m) + 1.0 / (TWO_PI * r2 * h)) / L
    return R_t1, R_t2


@kernel
def lumped_step(T, Q1, h, L, dt, p):
    """Advance the two nodes T[0] = T1, T[1] = T2 by dt with heat Q1 (W) into the wire.
    Returns the heat lost to air during the step (J), evaluated implicitly so the
    discrete energy balance closes exactly."""
    C1, C2 = lumped_capacities(p)
    R_t1, R_t2 = lumped_resistances(h, L, p)
    G1 = 1.0 / R_t1
    G2 = 1.0 / R_t2
    T_amb = p[P_T_AMB]
    a11 = C1 / dt + G1
    a12 = -G1
    a22 = C2 / dt + G1 + G2
    b1 = C1 / dt * T[0] + Q1
    b2 = C2 / dt * T[1] + G2 * T_amb
    det = a11 * a22 - a12 * a12
    T1 = (b1 * a22 - a12 * b2) / det
    T2 = (a11 * b2 - a12 * b1) / det
    T[0] = T1
    T[1] = T2
    return G2 * (T2 - T_amb) * dt


def radial_mesh(p, n_wire, n_sheath):
    """Cell faces (m) and per-unit-length geometry of the radial mesh.

    Returns (r_faces, halves, vol_per_len) with n_wire cells in the wire
    (uniform in r) and n_sheath in the sheath.  Allocates: call once.
    """
    if n_wire < 1 or n_sheath < 1:
        raise ValueError(f"radial mesh: n_wire and n_sheath must be >= 1 (got {n_wire}, {n_sheath})")
    r1 = p[P_R1]
    r2 = r1 + p[P_T_M]
    faces = np.concatenate((np.linspace(0.0, r1, n_wire + 1), np.linspace(r1, r2, n_sheath + 1)[1:]))
    centers = 0.5 * (faces[:-1] + faces[1:])
    vol = math.pi * (faces[1:] ** 2 - faces[:-1] ** 2)
    # Log factors of the half-cell resistances, once per mesh (not per step):
    # halves[0, j] = ln(r_out/r_P) (outer half of cell j), halves[1, j] = ln(r_P/r_in).
    # libm's log element by element, not np.log: NumPy's own SIMD log (on CPUs with AVX-512)
    # differs from libm's in the last bit, and the filter's linearisation grows a last-bit
    # difference of the mesh into a visibly different run, so every radial figure would depend
    # on the CPU it was computed on (measured: a 60 s consistency run 1.68 against 1.65)
    halves = np.empty((2, faces.size - 1))
    halves[0] = [math.log(ro / rp) for ro, rp in zip(faces[1:], centers)]
    halves[1, 0] = 0.0  # core cell: see radial_step
    halves[1, 1:] = [math.log(rp / ri) for rp, ri in zip(centers[1:], faces[1:-1])]
    return faces, halves, vol


@kernel
def radial_step(T, Q_wire, xi, h, L, dt, n_wire, faces, halves, vol, work, p):
    """Advance the radial temperatures T (n cells) by dt with Q_wire (W) spread
    uniformly over the wire.  ``work`` is scratch of shape (4, n).
    Returns the heat lost to air (J), implicit like the solve.

    Face resistances per unit length are series half-cells in log form,
    ln(r_f/r_P)/(2 pi k); the core cell uses 1/(8 pi k), the exact mean-to-surface
    resistance of a uniformly heated solid cylinder (ln(r_f/0) is undefined).
    R_c is a series term on the interface face: no node sits on the interface and
    nothing divides by R_c, so R_c -> 0 is harmless.
    """
    n = T.shape[0]
    k_w = wire_conductivity(xi, p)
    k_m = p[P_K_MAT]
    r1 = p[P_R1]
    T_amb = p[P_T_AMB]
    L0 = p[P_L0]
    a = work[0]
    b = work[1]
    c = work[2]
    d = work[3]
    V_w = math.pi * r1 * r1
    rc_w = p[P_DENS_W] * p[P_C_W]
    rc_m = p[P_DENS_MAT] * p[P_C_MAT]
    G_prev = 0.0
    G_out = 0.0
    for j in range(n):
        in_wire = j < n_wire
        k_P = k_w if in_wire else k_m
        C = (rc_w if in_wire else rc_m) * vol[j] * L0 / dt
        if j < n - 1:
            k_E = k_w if j + 1 < n_wire else k_m
            if j == 0:
                R_P = 1.0 / (4.0 * TWO_PI * k_P)
            else:
                R_P = halves[0, j] / (TWO_PI * k_P)
            R_E = halves[1, j + 1] / (TWO_PI * k_E)
            R = R_P + R_E
            if j == n_wire - 1:
                R += p[P_R_C] / (TWO_PI * r1)
            G_next = L / R
        else:
            r2 = faces[n]
            R = halves[0, j] / (TWO_PI * k_m) + 1.0 / (TWO_PI * r2 * h)
            G_out = L / R
            G_next = G_out
        a[j] = -G_prev
        c[j] = -G_next if j < n - 1 else 0.0
        b[j] = C + G_prev + G_next
        d[j] = C * T[j]
        if in_wire:
            d[j] += Q_wire * vol[j] / V_w
        if j == n - 1:
            d[j] += G_out * T_amb
        G_prev = G_next
    # Thomas algorithm; the matrix is diagonally dominant (C/dt > 0), so no pivoting.
    for j in range(1, n):
        m = a[j] / b[j - 1]
        b[j] -= m * c[j - 1]
        d[j] -= m * d[j - 1]
    T[n - 1] = d[n - 1] / b[n - 1]
    for j in range(n - 2, -1, -1):
        T[j] = (d[j] - c[j] * T[j + 1]) / b[j]
    return G_out * (T[n - 1] - T_amb) * dt


@kernel
def radial_means(T, n_wire, vol):
    """Volume means (T1 over the wire cells, T2 over the sheath cells)."""
    s1 = 0.0
    v1 = 0.0
    s2 = 0.0
    v2 = 0.0
    for j in range(T.shape[0]):
        if j < n_wire:
            s1 += T[j] * vol[j]
            v1 += vol[j]
        else:
            s2 += T[j] * vol[j]
            v2 += vol[j]
    return s1 / v1, s2 / v2
