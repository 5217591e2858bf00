"""Kernels of the reduced Orca gripper: the SMA wire working against its body, free
stroke, then a one-sided contact with the fixtures; the body cooled by natural
convection and radiation from its surface temperature.

Mechanics, in the wire's stress and strain (the body and fixtures referred to the
wire by the device's unknown geometry, fitted once on the plain device):

    sigma = sigma_pre + K_b (eps_pre - eps) + K_c max(0, eps_c - eps)

The first two terms are the body's spring-back (bias ``sigma_pre`` on the cold wire,
stiffness ``K_b``; both per matrix, from the material table).  While the wire is
longer than ``eps_c`` the jaws travel freely (the body is the only load); at
``eps_c`` they touch the fixtures, and the contact stiffness ``K_c`` (jaw tips,
printed fixtures, load cell) takes the rest.  The gripping force is the contact's
share, ``F = g A0 K_c max(0, eps_c - eps)``: never negative (a jaw can push on a
fixture, not pull it).

The spring is decreasing in eps and the wire's strain increasing in sigma, so the
residual ``sigma - spring(eps(sigma))`` is increasing in sigma: a bracketed solve
always finds the one balance.

Heat: the radial finite-volume model of ``thermal.py``; the outer boundary's h is
the natural-convection correlation of a horizontal cylinder (Churchill & Chu 1975)
plus linearised radiation, both at the surface temperature (``h_natural``).

Load cell (rig.md): 5 Hz RC low-pass (backward Euler), then the NI-9223's
quantisation; the release is the first instant that reading is below a threshold.

Layout: ``gp`` holds the gripper parameters (``GP_*``), ``gq`` the gripper
quantities (``GQ_*``); the SMA state ``s``, the plant quantities ``q`` (``Q_*``
of ``plant_kernels``) and the parameter vector ``p`` are the wire plant's.
"""

from __future__ import annotations

import math

from .electrothermal import DRIVE_CURRENT, filter_xidot
from .jit import kernel
from .layout import (
    N_S,
    P_CHI,
    P_EPS_L,
    P_K_MAT,
    P_R_LEADS,
    P_T_AMB,
    P_THETA,
    S_EPS,
    S_M_EPS,
    S_M_SIG,
    S_M_T1,
    S_M_XI_S,
    S_M_XI_T,
    S_XI_S,
    S_XI_T,
)
from .plant_kernels import (
    MODEL_RADIAL,
    Q_H,
    Q_SIGMA,
    Q_T,
    Q_T1,
    Q_T2,
    electro_thermal_half,
)
from .sma import M_f_star, modulus, sma_advance

# gripper parameters gp
GP_K_B = 0  # MPa per unit strain, body stiffness seen by the wire
GP_SIG_PRE = 1  # MPa, the body's bias on the cold wire
GP_EPS_PRE = 2  # strain of the cold wire under that bias
GP_G = 3  # gripping force per contact force of the wire (lever, dimensionless)
GP_A0 = 4  # m^2, wire cross-section
GP_TOL = 5  # MPa, residual tolerance of the stress solve
GP_K_C = 6  # MPa per unit strain, contact stiffness (fixtures, jaw tips) seen by the wire
GP_EPS_C = 7  # wire strain at which the jaws touch the fixtures
GP_EMISS = 8  # emissivity of the body's surface
GP_H_FIXED = 9  # W/(m^2 K): > 0 replaces the correlation (closed-form checks); 0 = correlation
GP_CELL_A = 10  # 2 pi f_c dt of the load cell's RC low-pass
GP_ADC_Q = 11  # N, one step of the force reading (0: not quantised)
GP_THRESH = 12  # N, release threshold on the reading
GP_AREA_FRAC = 13  # share of the equivalent cylinder's surface that sheds heat to the air
N_GP = 14

# gripper quantities gq
GQ_F = 0  # N, gripping force (true)
GQ_E_LEADS = 1  # J, electrical energy dissipated in the leads since reset
GQ_ITER = 2  # iterations of the last stress solve
GQ_MAX_ITER = 3  # largest iteration count since reset
GQ_RESID = 4  # MPa, residual of the last stress solve
GQ_F_CELL = 5  # N, the load cell's filtered force (before quantisation)
GQ_T_S = 6  # degC, body surface temperature (where h is evaluated)
GQ_T_CONTACT = 7  # s, first contact with the fixtures since reset (NaN before)
N_GQ = 8

_MAX_ITER = 60
_BRACKET_MPA = 1e-7  # MPa, width at which a bracket around a jump of the residual is taken as found

SIGMA_SB = 5.670374419e-8  # W/(m^2 K^4), Stefan-Boltzmann (CODATA 2018)
G_ACC = 9.80665  # m/s^2
KELVIN = 273.15
P_ATM = 101325.0  # Pa
R_AIR = 287.05  # J/(kg K), dry air
CP_AIR = 1007.0  # J/(kg K), dry air near room temperature


# --- convection and radiation --------------------------------------------------------
@kernel
def air_properties(T_film_C):
    """(k W/(m K), nu m^2/s, alpha m^2/s) of dry air at 1 atm: Sutherland's laws for the
    viscosity (mu0 1.716e-5 Pa s, S 110.4 K) and the conductivity (k0 0.0241 W/(m K),
    S 194 K) about 273.15 K, ideal-gas density, constant c_p."""
    T = T_film_C + KELVIN
    r = T / KELVIN
    mu = 1.716e-5 * r * math.sqrt(r) * (KELVIN + 110.4) / (T + 110.4)
    k = 0.0241 * r * math.sqrt(r) * (KELVIN + 194.0) / (T + 194.0)
    rho = P_ATM / (R_AIR * T)
    return k, mu / rho, k / (rho * CP_AIR)


@kernel
def nusselt_churchill_chu(Ra, Pr):
    """Mean Nusselt number of a long horizontal isothermal cylinder in free convection,
    Churchill & Chu (1975), 1e-5 < Ra < 1e12:
    Nu = {0.60 + 0.387 Ra^(1/6) / [1 + (0.559/Pr)^(9/16)]^(8/27)}^2."""
    f = (1.0 + (0.559 / Pr) ** (9.0 / 16.0)) ** (8.0 / 27.0)
    a = 0.60 + 0.387 * Ra ** (1.0 / 6.0) / f
    return a * a


@kernel
def h_convection(T_s, T_amb, D):
    """W/(m^2 K), free convection of a horizontal cylinder of diameter D (m) at surface
    temperature T_s in still air at T_amb (properties at the film temperature,
    beta = 1/T_film for an ideal gas).  At T_s = T_amb the conduction limit Ra -> 0."""
    T_f = 0.5 * (T_s + T_amb)
    k, nu, alpha = air_properties(T_f)
    Ra = G_ACC * abs(T_s - T_amb) / (T_f + KELVIN) * D * D * D / (nu * alpha)
    return nusselt_churchill_chu(Ra, nu / alpha) * k / D


@kernel
def h_radiation(T_s, T_amb, emissivity):
    """W/(m^2 K), radiation to surroundings at T_amb written as a coefficient:
    eps sigma_SB (T_s^4 - T_amb^4) / (T_s - T_amb) = eps sigma_SB (T_s^2 + T_a^2)(T_s + T_a),
    exact (no linearisation error), finite at T_s = T_amb."""
    a = T_s + KELVIN
    b = T_amb + KELVIN
    return emissivity * SIGMA_SB * (a * a + b * b) * (a + b)


@kernel
def h_natural(T_s, T_amb, D, emissivity):
    """W/(m^2 K), convection + radiation at surface temperature T_s."""
    return h_convection(T_s, T_amb, D) + h_radiation(T_s, T_amb, emissivity)


@kernel
def surface_h(T, faces, halves, gp, p):
    """(h, T_s): the outer boundary's coefficient at its surface temperature, per unit
    of the equivalent cylinder's surface: the exposed share GP_AREA_FRAC of it sheds
    heat at the correlation's h, the rest (against the jaw tips, the fixtures, the
    body's other loops) none.  T_s is the outer face's temperature between the last
    cell and the air, which depends on h itself: a few fixed-point passes (h changes
    by a few % per 10 K, so they contract fast)."""
    n = T.shape[0]
    T_amb = p[P_T_AMB]
    r2 = faces[n]
    D = 2.0 * r2
    R_half = halves[0, n - 1] / (2.0 * math.pi * p[P_K_MAT])
    T_n = T[n - 1]
    f_A = gp[GP_AREA_FRAC]
    if gp[GP_H_FIXED] > 0.0:
        h = f_A * gp[GP_H_FIXED]
        R_conv = 1.0 / (2.0 * math.pi * r2 * h)
        return h, T_amb + (T_n - T_amb) * R_conv / (R_half + R_conv)
    T_s = T_n
    h = f_A * h_natural(T_s, T_amb, D, gp[GP_EMISS])
    for _k in range(3):
        R_conv = 1.0 / (2.0 * math.pi * r2 * h)
        T_s = T_amb + (T_n - T_amb) * R_conv / (R_half + R_conv)
        h = f_A * h_natural(T_s, T_amb, D, gp[GP_EMISS])
    return h, T_s


# --- load cell -------------------------------------------------------------------------
@kernel
def rc_lowpass(y, x, a):
    """One backward-Euler step of a first-order low-pass, a = 2 pi f_c dt (stable at any a)."""
    return (y + a * x) / (1.0 + a)


@kernel
def quantise(x, q):
    """The reading of an ideal ADC with step q (q <= 0: not quantised)."""
    if q <= 0.0:
        return x
    return q * math.floor(x / q + 0.5)


@kernel
def released(reading, threshold):
    """The release criterion: the reading below the threshold."""
    return reading < threshold


# --- mechanics -------------------------------------------------------------------------
@kernel
def spring_stress(eps, gp):
    """MPa, what body and (in contact) fixtures impose on the wire at strain eps."""
    sig = gp[GP_SIG_PRE] + gp[GP_K_B] * (gp[GP_EPS_PRE] - eps)
    d = gp[GP_EPS_C] - eps
    if d > 0.0:
        sig += gp[GP_K_C] * d
    return sig


@kernel
def contact_force(eps, gp):
    """N, gripping force at wire strain eps: the contact's share, >= 0."""
    d = gp[GP_EPS_C] - eps
    if d <= 0.0:
        return 0.0
    return gp[GP_G] * gp[GP_A0] * 1e6 * gp[GP_K_C] * d  # MPa * m^2 * 1e6 = N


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

    For frozen fractions eps = (sigma + B)/D (physics.md §2), and the spring is linear
    on each side of eps_c, so the balance solves in closed form: try the contact side,
    keep it if its strain is in contact, else the free side."""
    chi = p[P_CHI]
    xi = s[S_XI_S] + s[S_XI_T]
    xi_i = s[S_M_XI_S] + s[S_M_XI_T]
    D = modulus(xi, p)
    D_i = modulus(xi_i, p)
    Om = -p[P_EPS_L] * D
    Om_i = -p[P_EPS_L] * D_i
    B = (
        -s[S_M_SIG]
        + D_i * s[S_M_EPS]
        - Om * (s[S_XI_S] + chi * s[S_XI_T])
        + Om_i * (s[S_M_XI_S] + chi * s[S_M_XI_T])
        - p[P_THETA] * (T1 - s[S_M_T1])
    )
    Kb = gp[GP_K_B]
    Kc = gp[GP_K_C]
    S0 = gp[GP_SIG_PRE] + Kb * gp[GP_EPS_PRE] + Kc * gp[GP_EPS_C]
    K = Kb + Kc
    sig = (S0 - K * B / D) / (1.0 + K / D)
    if (sig + B) / D < gp[GP_EPS_C]:
        return sig
    S0 = gp[GP_SIG_PRE] + Kb * gp[GP_EPS_PRE]
    return (S0 - Kb * B / D) / (1.0 + Kb / D)


@kernel
def _residual(T1, sigma, s, s_tmp, gp, p):
    """f(sigma) = sigma - spring stress at the strain the wire takes at sigma; increasing in sigma."""
    return sigma - spring_stress(_eps_at(T1, sigma, s, s_tmp, p), gp)


@kernel
def solve_sigma(T1, s, s_tmp, gp, p):
    """Stress at the new T1 such that wire and spring agree; returns (sigma, iterations, residual).

    First guess: the closed form with the fractions of the previous step; then the
    closed form again with the fractions advanced at the guess (up to three passes),
    and if that does not converge (the fractions can react to sigma faster than the
    spring, and the kink at contact makes the fixed point hop between sides) a
    bracketed Illinois regula falsi on the residual, which is monotone in sigma.
    The wire carries no compression: a balance below zero stress means a slack
    wire, sigma = 0 (a physical limit, not a numerical clamp)."""
    tol = gp[GP_TOL]
    x0 = _closed_form(T1, s, gp, p)
    x0 = max(x0, 0.0)
    f0 = _residual(T1, x0, s, s_tmp, gp, p)
    it = 1
    if abs(f0) <= tol:
        return x0, it, f0
    x1 = x0
    f1 = f0
    for _k in range(3):
        # s_tmp holds the state advanced at x1 (left there by the last _residual)
        xn = _closed_form(T1, s_tmp, gp, p)
        xn = max(xn, 0.0)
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
        if flo >= 0.0:  # slack wire: even zero stress is above the balance
            return 0.0, it, flo
        while fhi < 0.0 and it < _MAX_ITER:
            hi = hi + step
            step *= 2.0
            fhi = _residual(T1, hi, s, s_tmp, gp, p)
            it += 1
        x0, f0, x1, f1 = lo, flo, hi, fhi
    if f0 > f1:
        x0, f0, x1, f1 = x1, f1, x0, f0
    # Illinois regula falsi on [x0 (f<0), x1 (f>0)]; the wire's strain can jump by a few
    # microstrain where a change of sigma changes the SMA zone (the memory is re-based), so
    # the residual may have no zero: when two steps in a row fail to halve the bracket the
    # rest is bisection, down to a bracket of _BRACKET_MPA, and the better end is returned.
    side = 0
    x = x1
    f = f1
    bisect = False
    w_ref = x1 - x0
    slow = 0
    while it < _MAX_ITER:
        if bisect:
            x = 0.5 * (x0 + x1)
        else:
            x = (x0 * f1 - x1 * f0) / (f1 - f0)
        f = _residual(T1, x, s, s_tmp, gp, p)
        it += 1
        if abs(f) <= tol:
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
        if x1 - x0 < _BRACKET_MPA:
            break
        if x1 - x0 > 0.5 * w_ref:
            slow += 1
            if slow >= 2:
                bisect = True
        else:
            w_ref = x1 - x0
            slow = 0
    if abs(f) > tol:
        # end on the side with the smaller residual (f0, f1 may be halved by Illinois: re-evaluate)
        fa = _residual(T1, x0, s, s_tmp, gp, p)
        fb = _residual(T1, x1, s, s_tmp, gp, p)
        it += 2
        if abs(fa) < abs(fb):
            x, f = x0, fa
        else:
            x, f = x1, fb
    return x, it, f


# --- the step and the protocols ------------------------------------------------------------
@kernel
def gripper_step(I, dt, T, s, s_tmp, q, gq, gp, n_wire, faces, halves, vol, work, p):
    """Advance the gripper by dt with the supply current I (A): h at the surface
    temperature, the shared electro-thermal half step, the wire's stress solved against
    body and fixtures, the force and the load cell's filtered reading."""
    h, T_s = surface_h(T, faces, halves, gp, p)
    q[Q_H] = h
    gq[GQ_T_S] = T_s
    xi, T1 = electro_thermal_half(I, DRIVE_CURRENT, dt, MODEL_RADIAL, T, s, q, n_wire, faces, halves, vol, work, p)
    sigma, it, res = solve_sigma(T1, s, s_tmp, gp, p)
    sma_advance(T1, sigma, s, p)
    filter_xidot(s, xi, s[S_XI_S] + s[S_XI_T], dt, p)
    q[Q_SIGMA] = sigma
    F = contact_force(s[S_EPS], gp)
    gq[GQ_F] = F
    if F > 0.0 and math.isnan(gq[GQ_T_CONTACT]):
        gq[GQ_T_CONTACT] = q[Q_T]
    gq[GQ_F_CELL] = rc_lowpass(gq[GQ_F_CELL], F, gp[GP_CELL_A])
    gq[GQ_E_LEADS] += I * I * p[P_R_LEADS] * dt
    gq[GQ_ITER] = it
    gq[GQ_MAX_ITER] = max(gq[GQ_MAX_ITER], it)
    gq[GQ_RESID] = res


N_REC = 11  # columns of gripper_run's record


@kernel
def gripper_run(u_seq, dt, T, s, s_tmp, q, gq, gp, n_wire, faces, halves, vol, work, p, rec):
    """Step through currents ``u_seq``; rec[k] = t, F, T1, T2, xi, sigma, eps, T_surface,
    h, F_cell (filtered), reading (filtered and quantised) after step k."""
    for k in range(u_seq.shape[0]):
        gripper_step(u_seq[k], dt, T, s, s_tmp, q, gq, gp, n_wire, faces, halves, vol, work, p)
        rec[k, 0] = q[Q_T]
        rec[k, 1] = gq[GQ_F]
        rec[k, 2] = q[Q_T1]
        rec[k, 3] = q[Q_T2]
        rec[k, 4] = s[S_XI_S] + s[S_XI_T]
        rec[k, 5] = q[Q_SIGMA]
        rec[k, 6] = s[S_EPS]
        rec[k, 7] = gq[GQ_T_S]
        rec[k, 8] = q[Q_H]
        rec[k, 9] = gq[GQ_F_CELL]
        rec[k, 10] = quantise(gq[GQ_F_CELL], gp[GP_ADC_Q])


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
    """Power off until released and the martensitic transformation is complete, or t_max.

    out[0] = time to release (the filtered, quantised reading below GP_THRESH),
    out[1] = time to T1 <= M_f*(sigma), out[2] = force at the end, out[3] = smallest
    force, out[4] = martensite fraction at the reset instant, out[5] = time the true
    force reached 0 (contact lost); NaN where not reached."""
    for i in range(out.shape[0]):
        out[i] = math.nan
    n_steps = int(t_max / dt + 0.5)
    t = 0.0
    Fmin = math.inf
    for _k in range(n_steps):
        gripper_step(0.0, dt, T, s, s_tmp, q, gq, gp, n_wire, faces, halves, vol, work, p)
        t += dt
        F = gq[GQ_F]
        Fmin = min(Fmin, F)
        if math.isnan(out[0]) and released(quantise(gq[GQ_F_CELL], gp[GP_ADC_Q]), gp[GP_THRESH]):
            out[0] = t
        if math.isnan(out[5]) and F <= 0.0:
            out[5] = t
        if math.isnan(out[1]) and q[Q_T1] <= M_f_star(q[Q_SIGMA], p):
            out[1] = t
            out[4] = s[S_XI_S] + s[S_XI_T]
        if not math.isnan(out[0]) and not math.isnan(out[1]) and not math.isnan(out[5]):
            break
    out[2] = gq[GQ_F]
    out[3] = Fmin


@kernel
def quasi_static(T_seq, s, s_tmp, gp, p, out):
    """Force along an imposed wire-temperature path (no thermal model): thermal cycles at a
    few degC/min are quasi-static for a wire whose response time is milliseconds.
    out[k] = F, sigma, xi, eps."""
    for k in range(T_seq.shape[0]):
        sigma, _it, _res = solve_sigma(T_seq[k], s, s_tmp, gp, p)
        sma_advance(T_seq[k], sigma, s, p)
        out[k, 0] = contact_force(s[S_EPS], gp)
        out[k, 1] = sigma
        out[k, 2] = s[S_XI_S] + s[S_XI_T]
        out[k, 3] = s[S_EPS]


# --- the body's material law (set-up, plain Python) -------------------------------------
def mooney_rivlin_from_table(E: float, sigma_100: float) -> tuple[float, float]:
    """(C10, C01) MPa of the incompressible Mooney-Rivlin solid through the two measured
    figures of a matrix: Young's modulus E = 6 (C10 + C01) and the nominal stress at
    100 % uniaxial strain, 2 (C10 + C01/2)(2 - 1/4) = 3.5 C10 + 1.75 C01."""
    s = E / 6.0
    C10 = (sigma_100 - 1.75 * s) / 1.75
    return C10, s - C10


def mooney_rivlin_stress(e: float, C10: float, C01: float) -> float:
    """MPa, nominal uniaxial stress at engineering strain e: 2 (C10 + C01/l)(l - 1/l^2), l = 1 + e."""
    lam = 1.0 + e
    return 2.0 * (C10 + C01 / lam) * (lam - 1.0 / (lam * lam))


def mooney_rivlin_tangent(e: float, C10: float, C01: float) -> float:
    """MPa, d(stress)/d(strain) of ``mooney_rivlin_stress``."""
    lam = 1.0 + e
    return 2.0 * (-C01 / (lam * lam) * (lam - 1.0 / (lam * lam)) + (C10 + C01 / lam) * (1.0 + 2.0 / lam**3))
