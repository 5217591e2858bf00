"""Modified Brinson SMA model: zones, zone memory, candidates, acceptance, two-way
effect, incremental strain and electrical resistance (physics.md §1-3).

Conventions: ``s`` is the SMA state vector (``layout.S_*``), ``p`` the parameter
vector (``layout.P_*``).  Kernels update ``s`` in place and allocate nothing.
"""

from __future__ import annotations

import math

from .jit import inline_kernel, kernel
from .layout import (
    P_A_F,
    P_A_S,
    P_C_A,
    P_C_M,
    P_CHI,
    P_D_A,
    P_D_M,
    P_EPS_L,
    P_L0,
    P_M_F,
    P_M_S,
    P_NU,
    P_R1,
    P_RHO_A,
    P_RHO_M,
    P_SIG_F_CR,
    P_SIG_S_CR,
    P_SUB_DSIG,
    P_SUB_DT,
    P_THETA,
    S_EPS,
    S_M_EPS,
    S_M_SIG,
    S_M_T1,
    S_M_XI_S,
    S_M_XI_T,
    S_SIG_PREV,
    S_T1_PREV,
    S_XI_S,
    S_XI_T,
    S_XIDOT,
    S_ZONE,
    ZONE_5_COOL_LOAD,
    ZONE_5_COOL_UNLOAD,
    ZONE_5_HEAT_LOAD,
)

_TINY = 1e-12
_MAX_SUBSTEPS = 4096


@kernel
def _clamp_arg(x):
    # The cosine is periodic: a state past the end of its band must read as
    # finished, not as partly untransformed again.
    if x < 0.0:
        return 0.0
    if x > math.pi:
        return math.pi
    return x


@inline_kernel
def M_s_star_of(sigma, M_s, sigma_s_cr, C_M):
    """degC, M_s* from the three constants (for callers that carry their own copies)."""
    if sigma > sigma_s_cr:
        return M_s + (sigma - sigma_s_cr) / C_M
    return M_s


@kernel
def M_s_star(sigma, p):
    """degC, start of the martensitic transformation on cooling at ``sigma``."""
    return M_s_star_of(sigma, p[P_M_S], p[P_SIG_S_CR], p[P_C_M])


@kernel
def M_f_star(sigma, p):
    """degC, end of the martensitic transformation on cooling at ``sigma``."""
    if sigma > p[P_SIG_F_CR]:
        return p[P_M_S] + (sigma - p[P_SIG_F_CR]) / p[P_C_M]
    return p[P_M_F]


@kernel
def A_f_star(sigma, p):
    """degC, end of the austenitic transformation on heating at ``sigma``."""
    return p[P_A_F] + sigma / p[P_C_A]


@inline_kernel
def classify_zone(T1, sigma, dir_T, dir_sig, p):
    """Model zone of the sigma-T1 plane (0..7).

    ``dir_T`` / ``dir_sig`` are direction flags (+1 rising, -1 falling, 0 steady)
    that the caller has already freed from noise (deadband / hysteresis).
    """
    M_f = p[P_M_F]
    M_s = p[P_M_S]
    s_s = p[P_SIG_S_CR]
    s_f = p[P_SIG_F_CR]
    th = T1 - sigma / p[P_C_A]
    se = sigma - p[P_C_M] * (T1 - M_s)
    in1 = p[P_A_S] < th < p[P_A_F]
    in2 = T1 > M_s and s_s < se < s_f
    # Bands 1 and 2 overlap only above ~550 MPa; there the direction decides.
    if in1 and in2:
        return 1 if dir_T >= 0 else 2
    if in1:
        return 1
    if in2:
        return 2
    band = M_f < T1 < M_s  # misprint resolved: the source prints M_s < T1 < M_f
    if band and sigma < s_s:
        return 3
    if T1 <= M_f and s_s <= sigma < s_f:
        return 4
    if band and s_s <= sigma < s_f:
        cooling = dir_T < 0
        loading = dir_sig > 0
        if cooling and loading:
            return ZONE_5_COOL_LOAD
        if loading:
            return ZONE_5_HEAT_LOAD
        if cooling:
            return ZONE_5_COOL_UNLOAD
        return 0  # heating and unloading inside zone 5 transforms nothing
    return 0


@kernel
def set_memory(s):
    """Zone change: the memory takes the values of the previous step."""
    s[S_M_T1] = s[S_T1_PREV]
    s[S_M_SIG] = s[S_SIG_PREV]
    s[S_M_XI_S] = s[S_XI_S]
    s[S_M_XI_T] = s[S_XI_T]
    s[S_M_EPS] = s[S_EPS]


@kernel
def _xi_S_detwin(x_i, arg):
    # zones 2 and 4: xi_S from its memory value (arg = pi) to 1 (arg = 0)
    return 0.5 * (1.0 + x_i) + 0.5 * (1.0 - x_i) * math.cos(arg)


@kernel
def _xi_T_follow(xT_i, xS_i, xS):
    # twinned martensite converted in proportion to the detwinned growth;
    # xi_S_i = 1 leaves no twinned martensite to convert (0/0 hazard)
    room = 1.0 - xS_i
    if room <= _TINY:
        return 0.0
    return xT_i / room * (1.0 - xS)


@kernel
def _arg_TM(T1, s, p):
    den = s[S_M_T1] - p[P_M_F]
    if den <= _TINY:  # T1_i = M_f (entered from below): nothing to transform
        return math.pi
    return _clamp_arg(math.pi * (T1 - p[P_M_F]) / den)


@kernel
def _arg_S(sigma, s, p):
    den = s[S_M_SIG] - p[P_SIG_F_CR]
    if den >= -_TINY:  # sigma_i = sigma_f_cr: band already finished
        return math.pi
    return _clamp_arg(math.pi * (sigma - p[P_SIG_F_CR]) / den)


@kernel
def transform(zone, T1, sigma, s, p):
    """Candidate fractions of ``zone`` from the memory, accepted only if the
    transformation goes its one way (physics.md §1).  Updates s[S_XI_S], s[S_XI_T]."""
    xS_i = s[S_M_XI_S]
    xT_i = s[S_M_XI_T]
    xS_a = s[S_XI_S]
    xT_a = s[S_XI_T]
    xS = xS_a
    xT = xT_a
    accept = False
    if zone == 1:
        xi_i = xS_i + xT_i
        if xi_i > _TINY:
            th = T1 - sigma / p[P_C_A]
            th_i = s[S_M_T1] - s[S_M_SIG] / p[P_C_A]
            den = p[P_A_F] - th_i
            arg = math.pi if th >= p[P_A_F] else 0.0
            if den > _TINY:
                arg = _clamp_arg(math.pi * (th - th_i) / den)
            xi = 0.5 * xi_i * (math.cos(arg) + 1.0)
            xS = xS_i / xi_i * xi
            xT = xT_i / xi_i * xi
            accept = xS + xT < xS_a + xT_a  # austenite grows
    elif zone == 2:
        se = sigma - p[P_C_M] * (T1 - p[P_M_S])
        se_i = s[S_M_SIG] - p[P_C_M] * (s[S_M_T1] - p[P_M_S])
        den = se_i - p[P_SIG_F_CR]
        arg = math.pi
        if den < -_TINY:
            arg = _clamp_arg(math.pi * (se - p[P_SIG_F_CR]) / den)
        xS = _xi_S_detwin(xS_i, arg)
        xT = _xi_T_follow(xT_i, xS_i, xS)
        accept = xS > xS_a
    elif zone == 3 or zone == ZONE_5_COOL_UNLOAD:
        arg = _arg_TM(T1, s, p)
        xS = xS_i
        room = 1.0 - xS_i
        xT = 0.5 * (room + xT_i) + 0.5 * (room - xT_i) * math.cos(arg)
        accept = xT > xT_a
    elif zone == 4 or zone == ZONE_5_HEAT_LOAD:
        xS = _xi_S_detwin(xS_i, _arg_S(sigma, s, p))
        xT = _xi_T_follow(xT_i, xS_i, xS)
        accept = xS > xS_a
    elif zone == ZONE_5_COOL_LOAD:
        xS = _xi_S_detwin(xS_i, _arg_S(sigma, s, p))
        room = 1.0 - xS
        xT = 0.5 * (room + xT_i) + 0.5 * (room - xT_i) * math.cos(_arg_TM(T1, s, p))
        accept = xS > xS_a
    if accept:
        # Guard the invariants 0 <= xi_S, xi_T and xi_S + xi_T <= 1 against
        # round-off and the 5' formula (whose xi_T can exceed 1 - xi_S when
        # xi_T_i > 1 - xi_S): the martensite total is capped at one.
        xS = min(max(xS, 0.0), 1.0)
        xT = min(max(xT, 0.0), 1.0 - xS)
        s[S_XI_S] = xS
        s[S_XI_T] = xT


@kernel
def modulus(xi, p):
    """MPa, D(xi) = D_A + xi (D_M - D_A)."""
    return p[P_D_A] + xi * (p[P_D_M] - p[P_D_A])


@kernel
def strain(T1, sigma, s, p):
    """Incremental constitutive law from the zone memory (physics.md §2), with the
    effective (two-way) detwinned fraction in both Omega terms so that the strain
    is continuous at every change of zone."""
    chi = p[P_CHI]
    xi = s[S_XI_S] + s[S_XI_T]
    xi_i = s[S_M_XI_S] + s[S_M_XI_T]
    D = modulus(xi, p)
    D_i = modulus(xi_i, p)
    xS_eff = s[S_XI_S] + chi * s[S_XI_T]
    xS_eff_i = s[S_M_XI_S] + chi * s[S_M_XI_T]
    Om = -p[P_EPS_L] * D
    Om_i = -p[P_EPS_L] * D_i
    return (sigma - s[S_M_SIG] + D_i * s[S_M_EPS] - Om * xS_eff + Om_i * xS_eff_i - p[P_THETA] * (T1 - s[S_M_T1])) / D


@inline_kernel
def strain_partials(T1, sigma, s, p):
    """Partial derivatives of :func:`strain` at (T1, sigma, s[S_XI_S], s[S_XI_T]) with the
    zone memory held: (d/dT1, d/dsigma, d/dxi_S, d/dxi_T).

    With Omega = -eps_L D the law reads eps = A / D + eps_L (xi_S + chi xi_T), where A holds
    everything but the current fractions' terms, so the derivatives are closed forms."""
    chi = p[P_CHI]
    D = modulus(s[S_XI_S] + s[S_XI_T], p)
    D_i = modulus(s[S_M_XI_S] + s[S_M_XI_T], p)
    xS_eff_i = s[S_M_XI_S] + chi * s[S_M_XI_T]
    A = sigma - s[S_M_SIG] + D_i * s[S_M_EPS] - p[P_EPS_L] * D_i * xS_eff_i - p[P_THETA] * (T1 - s[S_M_T1])
    dA = -A * (p[P_D_M] - p[P_D_A]) / (D * D)  # d(A / D)/dxi through D(xi)
    return -p[P_THETA] / D, 1.0 / D, dA + p[P_EPS_L], dA + p[P_EPS_L] * chi


@kernel
def resistance(eps, xi, p):
    """Ohm, wire resistance from strain and martensite fraction (physics.md §3)."""
    r1 = p[P_R1]
    A0 = math.pi * r1 * r1
    contraction = 1.0 - p[P_NU] * eps
    return p[P_L0] * (1.0 + eps) / (A0 * contraction * contraction) * (p[P_RHO_A] + xi * (p[P_RHO_M] - p[P_RHO_A]))


@inline_kernel
def _step_to(zone, T1, sigma, s, p):
    old = int(s[S_ZONE])
    if zone != old:
        if old != 0:
            # Leaving a band: evaluate the old zone once more at the new point.
            # Its clamped cosine completes a transformation whose band end was
            # stepped over (and the acceptance rule rejects it if the state left
            # by the side it came in).  The strain follows from the old memory,
            # so the new memory is consistent and the strain continuous.
            transform(old, T1, sigma, s, p)
            s[S_EPS] = strain(T1, sigma, s, p)
            s[S_T1_PREV] = T1
            s[S_SIG_PREV] = sigma
        set_memory(s)
        s[S_ZONE] = zone
    if zone != 0:
        transform(zone, T1, sigma, s, p)
    s[S_EPS] = strain(T1, sigma, s, p)
    s[S_T1_PREV] = T1
    s[S_SIG_PREV] = sigma


@kernel
def sma_advance(T1, sigma, s, p):
    """Plant update from the last (T1, sigma) to the new one.

    The path between them is cut into sub-steps no larger than P_SUB_DT / P_SUB_DSIG,
    so a step that jumps across a whole band still runs through it (the zone
    conditions are point tests and would otherwise miss the transformation).
    Direction flags come from the whole step, so they cannot chatter.
    """
    T0 = s[S_T1_PREV]
    s0 = s[S_SIG_PREV]
    dT = T1 - T0
    ds = sigma - s0
    n = 1
    if p[P_SUB_DT] > 0.0:
        n = max(n, int(math.ceil(abs(dT) / p[P_SUB_DT])))
    if p[P_SUB_DSIG] > 0.0:
        n = max(n, int(math.ceil(abs(ds) / p[P_SUB_DSIG])))
    n = min(n, _MAX_SUBSTEPS)
    dir_T = -1 if dT < 0.0 else 1
    dir_sig = 1 if ds > 0.0 else -1
    for k in range(1, n + 1):
        f = k / n
        Tk = T0 + f * dT
        sk = s0 + f * ds
        _step_to(classify_zone(Tk, sk, dir_T, dir_sig, p), Tk, sk, s, p)


@kernel
def sma_advance_in_zone(zone, T1, sigma, s, p):
    """Estimator update: the zone is chosen outside (filtered, held selector)."""
    _step_to(zone, T1, sigma, s, p)


@kernel
def sma_init(T1, sigma, xi_S, xi_T, s, p):
    """Start from a consistent state: fractions given, strain from the total law
    eps = sigma/D(xi) + eps_L xi_S_eff (Theta measured from here), memory = state."""
    s[S_XI_S] = xi_S
    s[S_XI_T] = xi_T
    xi = xi_S + xi_T
    s[S_EPS] = sigma / modulus(xi, p) + p[P_EPS_L] * (xi_S + p[P_CHI] * xi_T)
    s[S_ZONE] = classify_zone(T1, sigma, 1, -1, p)
    s[S_T1_PREV] = T1
    s[S_SIG_PREV] = sigma
    set_memory(s)
    s[S_XIDOT] = 0.0
