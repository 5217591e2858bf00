"""Kernels of the reduced Orca gripper: the SMA wire working against a linear spring.

The jaws are blocked by the fixtures, so the wire cannot shorten freely: it works
against the silicone body and the fixture, reduced to one linear spring in strain

    sigma = sigma_pre + K_s (eps_pre - eps),

solved together with the SMA model at every step (the strain is linear in sigma
for given fractions, the fractions depend on sigma through the zone bands).  The
gripping force is ``F = g A0 (sigma - sigma_pre)``: zero in the cold, prestrained
state, negative when cooling leaves more strain than the start (two-way effect).

Drive is current (the CPX400DP in constant current); the leads are a series
resistance that takes electrical power but heats nothing the model tracks.
Thermal: the radial finite-volume model of ``thermal.py`` (wire + body).

Layout: ``gp`` holds the spring/force parameters (``GP_*``), ``gq`` the gripper
quantities (``GQ_*``); the SMA state ``s``, the plant quantities ``q`` (``Q_*``
of ``plant_kernels``) and the parameter vector ``p`` are the wire plant's.
"""
from __future__ import annotations

import math

from .jit import kernel
from .layout import (N_S, P_R_LEADS, S_EPS, S_M_EPS, S_M_SIG, S_M_T1,
                     S_M_XI_S, S_M_XI_T, S_XI_S, S_XI_T, P_CHI, P_EPS_L, P_THETA)
from .electrothermal import DRIVE_CURRENT, filter_xidot
from .plant_kernels import (MODEL_RADIAL, electro_thermal_half, Q_SIGMA, Q_T, Q_T1, Q_T2)
from .sma import M_f_star, modulus, sma_advance

# spring / force parameters gp
GP_K_S = 0        # MPa per unit strain, spring stiffness seen by the wire
GP_SIG_PRE = 1    # MPa, bias stress of the body in the cold, prestrained state
GP_EPS_PRE = 2    # strain of the wire in that state
GP_G = 3          # force per wire force increment (lever/geometry factor, dimensionless)
GP_A0 = 4         # m^2, wire cross-section
GP_TOL = 5        # MPa, residual tolerance of the stress solve
N_GP = 6

# gripper quantities gq
GQ_F = 0          # N, gripping force (true)
GQ_E_LEADS = 1    # J, electrical energy dissipated in the leads since reset
GQ_ITER = 2       # iterations of the last stress solve
GQ_MAX_ITER = 3   # largest iteration count since reset
GQ_RESID = 4      # MPa, residual of the last stress solve
N_GQ = 5

_MAX_ITER = 30


@kernel
def _eps_at(T1, sigma, s, s_tmp, p):
    """Strain the SMA model gives at (T1, sigma) advanced from ``s`` (into ``s_tmp``)."""
    for i in range(N_S):
        s_tmp[i] = s[i]
    sma_advance(T1, sigma, s_tmp, p)
    return s_tmp[S_EPS]


@kernel
def _closed_form(T1, s, gp, p):
    """Stress of the spring/wire balance with the fractions and memory of ``s`` frozen.

    The constitutive law is eps = (sigma + B) / D for frozen fractions (physics.md §2),
    so sigma = sigma_pre + K_s (eps_pre - (sigma + B)/D) solves in closed form.
    """
    chi = p[P_CHI]
    xi = s[S_XI_S] + s[S_XI_T]
    xi_i = s[S_M_XI_S] + s[S_M_XI_T]
    D = modulus(xi, p)
    D_i = modulus(xi_i, p)
    Om = -p[P_EPS_L] * D
    Om_i = -p[P_EPS_L] * D_i
    B = (-s[S_M_SIG] + D_i * s[S_M_EPS] - Om * (s[S_XI_S] + chi * s[S_XI_T])
         + Om_i * (s[S_M_XI_S] + chi * s[S_M_XI_T]) - p[P_THETA] * (T1 - s[S_M_T1]))
    K = gp[GP_K_S]
    return (gp[GP_SIG_PRE] + K * gp[GP_EPS_PRE] - K * B / D) / (1.0 + K / D)


@kernel
def _residual(T1, sigma, s, s_tmp, gp, p):
    """f(sigma) = sigma - spring stress at the strain the wire takes at sigma; increasing in sigma."""
    eps = _eps_at(T1, sigma, s, s_tmp, p)
    return sigma - gp[GP_SIG_PRE] - gp[GP_K_S] * (gp[GP_EPS_PRE] - eps)


@kernel
def solve_sigma(T1, s, s_tmp, gp, p):
    """Stress at the new T1 such that wire and spring agree; returns (sigma, iterations, residual).

    First guess: the closed form with the fractions of the previous step; then the
    closed form again with the fractions advanced at the guess (the suggested 2-3
    fixed-point passes), and if that does not converge (the fractions can react to
    sigma faster than the spring, making the fixed point oscillate) a bracketed
    Illinois regula falsi on the residual, which is monotone in sigma.
    The wire carries no compression: a balance below zero stress means a slack
    wire, sigma = 0 (the one physical limit here, not a numerical clamp).
    """
    tol = gp[GP_TOL]
    x0 = _closed_form(T1, s, gp, p)
    if x0 < 0.0:
        x0 = 0.0
    f0 = _residual(T1, x0, s, s_tmp, gp, p)
    it = 1
    if abs(f0) <= tol:
        return x0, it, f0
    # fixed-point passes on the closed form with advanced fractions
    x1 = x0
    f1 = f0
    for _k in range(3):
        # s_tmp holds the state advanced at x1 (left there by the last _residual)
        xn = _closed_form(T1, s_tmp, gp, p)
        if xn < 0.0:
            xn = 0.0
        fn = _residual(T1, xn, s, s_tmp, gp, p)
        it += 1
        if abs(fn) <= tol:
            return xn, it, fn
        if fn * f1 < 0.0:
            x0, f0 = x1, f1
            x1, f1 = xn, fn
            break
        x0, f0 = x1, f1
        x1, f1 = xn, fn
    # bracket the root: f is increasing in sigma
    if f0 * f1 > 0.0:
        lo = min(x0, x1)
        hi = max(x0, x1)
        flo = _residual(T1, lo, s, s_tmp, gp, p)
        fhi = _residual(T1, hi, s, s_tmp, gp, p)
        it += 2
        step = max(1.0, hi - lo)
        while flo > 0.0 and lo > 0.0 and it < _MAX_ITER:
            lo = max(0.0, lo - step)
            step *= 2.0
            flo = _residual(T1, lo, s, s_tmp, gp, p)
            it += 1
        if flo >= 0.0:       # slack wire: even zero stress is above the balance
            return 0.0, it, flo
        while fhi < 0.0 and it < _MAX_ITER:
            hi = hi + step
            step *= 2.0
            fhi = _residual(T1, hi, s, s_tmp, gp, p)
            it += 1
        x0, f0, x1, f1 = lo, flo, hi, fhi
    if f0 > f1:
        x0, f0, x1, f1 = x1, f1, x0, f0
    # Illinois regula falsi on [x0 (f<0), x1 (f>0)]
    side = 0
    x = x1
    f = f1
    while it < _MAX_ITER:
        x = (x0 * f1 - x1 * f0) / (f1 - f0)
        f = _residual(T1, x, s, s_tmp, gp, p)
        it += 1
        if abs(f) <= tol or (x1 - x0) < 1e-9:
            break
        if f < 0.0:
            x0, f0 = x, f
            if side == -1:
                f1 *= 0.5
            side = -1
        else:
            x1, f1 = x, f
            if side == 1:
                f0 *= 0.5
            side = 1
    return x, it, f


@kernel
def gripper_step(I, dt, T, s, s_tmp, q, gq, gp, n_wire, faces, halves, vol, work, p):
    """Advance the gripper by dt with the supply current I (A): the shared
    electro-thermal half step, then the wire's stress solved against the body spring."""
    xi, T1 = electro_thermal_half(I, DRIVE_CURRENT, dt, MODEL_RADIAL, T, s, q, n_wire, faces, halves, vol,
                                  work, p)
    sigma, it, res = solve_sigma(T1, s, s_tmp, gp, p)
    sma_advance(T1, sigma, s, p)
    filter_xidot(s, xi, s[S_XI_S] + s[S_XI_T], dt, p)
    q[Q_SIGMA] = sigma
    gq[GQ_F] = gp[GP_G] * gp[GP_A0] * 1e6 * (sigma - gp[GP_SIG_PRE])   # MPa * m^2 * 1e6 = N
    gq[GQ_E_LEADS] += I * I * p[P_R_LEADS] * dt
    gq[GQ_ITER] = it
    if it > gq[GQ_MAX_ITER]:
        gq[GQ_MAX_ITER] = it
    gq[GQ_RESID] = res


@kernel
def gripper_run(u_seq, dt, T, s, s_tmp, q, gq, gp, n_wire, faces, halves, vol, work, p, rec):
    """Step through currents ``u_seq``; rec[k] = t, F, T1, T2, xi, sigma, eps, T_surface after step k."""
    n = T.shape[0]
    for k in range(u_seq.shape[0]):
        gripper_step(u_seq[k], dt, T, s, s_tmp, q, gq, gp, n_wire, faces, halves, vol, work, p)
        rec[k, 0] = q[Q_T]
        rec[k, 1] = gq[GQ_F]
        rec[k, 2] = q[Q_T1]
        rec[k, 3] = q[Q_T2]
        rec[k, 4] = s[S_XI_S] + s[S_XI_T]
        rec[k, 5] = q[Q_SIGMA]
        rec[k, 6] = s[S_EPS]
        rec[k, 7] = T[n - 1]


@kernel
def run_to_force(I, F_target, t_max, dt, T, s, s_tmp, q, gq, gp, n_wire, faces, halves, vol, work, p):
    """Constant current I until the force reaches F_target; returns the time (NaN if not by t_max)."""
    n_steps = int(t_max / dt + 0.5)
    t = 0.0
    for _k in range(n_steps):
        gripper_step(I, dt, T, s, s_tmp, q, gq, gp, n_wire, faces, halves, vol, work, p)
        t += dt
        if gq[GQ_F] >= F_target:
            return t
    return math.nan


@kernel
def run_release(t_max, dt, T, s, s_tmp, q, gq, gp, n_wire, faces, halves, vol, work, p, out):
    """Power off until the martensitic transformation is complete (T1 <= M_f*(sigma)) or t_max.

    out[0] = time to zero force (first F <= 0), out[1] = time to T1 <= M_f*(sigma),
    out[2] = force at the end, out[3] = smallest force, out[4] = martensite fraction
    at the reset instant; NaN where not reached."""
    for i in range(out.shape[0]):
        out[i] = math.nan
    n_steps = int(t_max / dt + 0.5)
    t = 0.0
    Fmin = math.inf
    for _k in range(n_steps):
        gripper_step(0.0, dt, T, s, s_tmp, q, gq, gp, n_wire, faces, halves, vol, work, p)
        t += dt
        F = gq[GQ_F]
        if F < Fmin:
            Fmin = F
        if math.isnan(out[0]) and F <= 0.0:
            out[0] = t
        if math.isnan(out[1]) and q[Q_T1] <= M_f_star(q[Q_SIGMA], p):
            out[1] = t
            out[4] = s[S_XI_S] + s[S_XI_T]
        if not math.isnan(out[0]) and not math.isnan(out[1]):
            break
    out[2] = gq[GQ_F]
    out[3] = Fmin


@kernel
def quasi_static(T_seq, s, s_tmp, gp, p, out):
    """Blocked force along an imposed wire-temperature path (no thermal model): the
    spring measurements of rig.md (thermal cycles at a few degC/min are quasi-static
    for a wire whose response time is milliseconds).  out[k] = F, sigma, xi, eps."""
    for k in range(T_seq.shape[0]):
        sigma, _it, _res = solve_sigma(T_seq[k], s, s_tmp, gp, p)
        sma_advance(T_seq[k], sigma, s, p)
        out[k, 0] = gp[GP_G] * gp[GP_A0] * 1e6 * (sigma - gp[GP_SIG_PRE])
        out[k, 1] = sigma
        out[k, 2] = s[S_XI_S] + s[S_XI_T]
        out[k, 3] = s[S_EPS]
