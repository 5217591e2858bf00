"""One plant step (electrical -> thermal -> SMA) and whole protocols as kernels.

Plant quantities live in ``q`` (indices ``Q_*``); temperatures in ``T`` (two
nodes for the lumped model, cells for the radial one); the SMA state in ``s``.
"""

from __future__ import annotations

import numpy as np

from .electrothermal import DRIVE_CURRENT, DRIVE_VOLTAGE, filter_xidot, inline_kernel, joule, latent_source  # noqa: F401
from .holding import holding_action
from .jit import kernel
from .layout import (
    P_L0,
    P_M_F,
    P_R_LEADS,
    S_EPS,
    S_XI_S,
    S_XI_T,
)
from .sma import A_f_star, M_f_star, M_s_star, resistance, sma_advance
from .thermal import lumped_step, radial_means, radial_step

# plant quantities q
Q_T = 0  # s, plant time
Q_SIGMA = 1  # MPa, wire stress (external)
Q_H = 2  # W/(m^2 K), convection (external)
Q_V = 3  # V, supply voltage across wire (+ leads)
Q_I = 4  # A, current
Q_P = 5  # W, Joule power in the wire
Q_R_EL = 6  # Ohm, wire resistance during the step
Q_E_EL = 7  # J, electrical energy into the wire since reset
Q_E_LAT = 8  # J, latent heat source integral (negative while absorbing)
Q_E_AIR = 9  # J, heat lost to air since reset
Q_T1 = 10  # degC, wire mean temperature
Q_T2 = 11  # degC, sheath mean temperature
N_Q = 12

# DRIVE_VOLTAGE / DRIVE_CURRENT: see electrothermal
MODEL_LUMPED = 0
MODEL_RADIAL = 1


@inline_kernel
def electro_thermal_half(u, drive, dt, model, T, s, q, n_wire, faces, halves, vol, work, p):
    """The part of a step every plant shares: Joule power from the drive, latent heat,
    the thermal solve, and the bookkeeping of q.  Returns (xi before the step, new T1);
    the caller then advances the SMA at its own stress and filters dxi/dt."""
    xi = s[S_XI_S] + s[S_XI_T]
    eps = s[S_EPS]
    R = resistance(eps, xi, p)
    I, P = joule(u, drive, R, p)
    Q_lat = latent_source(s, p)
    L = p[P_L0] * (1.0 + eps)
    h = q[Q_H]
    if model == MODEL_RADIAL:
        loss = radial_step(T, P + Q_lat, xi, h, L, dt, n_wire, faces, halves, vol, work, p)
        T1, T2 = radial_means(T, n_wire, vol)
    else:
        loss = lumped_step(T, P + Q_lat, h, L, dt, p)
        T1 = T[0]
        T2 = T[1]
    q[Q_T] += dt
    q[Q_V] = I * (R + p[P_R_LEADS])
    q[Q_I] = I
    q[Q_P] = P
    q[Q_R_EL] = R
    q[Q_E_EL] += P * dt
    q[Q_E_LAT] += Q_lat * dt
    q[Q_E_AIR] += loss
    q[Q_T1] = T1
    q[Q_T2] = T2
    return xi, T1


@kernel
def plant_step(u, drive, dt, model, T, s, q, n_wire, faces, halves, vol, work, p):
    """Advance the plant by dt with supply voltage (or current) u, at the stress q[Q_SIGMA]."""
    xi, T1 = electro_thermal_half(u, drive, dt, model, T, s, q, n_wire, faces, halves, vol, work, p)
    sma_advance(T1, q[Q_SIGMA], s, p)
    filter_xidot(s, xi, s[S_XI_S] + s[S_XI_T], dt, p)


@kernel
def plant_run(u_seq, drive, dt, model, T, s, q, n_wire, faces, halves, vol, work, p, out_T1, out_T2, out_eps):
    """Step through an input sequence, recording T1, T2 and strain after each step."""
    for k in range(u_seq.shape[0]):
        plant_step(u_seq[k], drive, dt, model, T, s, q, n_wire, faces, halves, vol, work, p)
        out_T1[k] = q[Q_T1]
        out_T2[k] = q[Q_T2]
        out_eps[k] = s[S_EPS]


# metrics of run_cycle
C_ACT_TIME = 0  # s, activation (pulse) start to T1 >= A_f*; NaN if never
C_MAX_RATE = 1  # degC/s, largest heating rate during activation
C_ACT_ENERGY = 2  # J, electrical energy during activation
C_T2_ACT = 3  # degC, T2 at the end of activation
C_HOLD_ENERGY = 4  # J, electrical energy while holding
C_T2_HOLD = 5  # degC, T2 at the end of holding
C_DEACT_TIME = 6  # s, power off to T1 <= M_f*; NaN if never
C_T2_DEACT = 7  # degC, T2 at the end of deactivation
C_RESET_TIME = 8  # s, end of deactivation to T1 <= M_f; NaN if never / not run
C_N_REC = 9  # recorded samples
C_END_PHASE = 10  # phase reached (1..4, 5 = done)
N_C = 11


@kernel
def run_cycle(
    V_act,
    t_hold,
    do_reset,
    t_max,
    K_TC,
    T_AH,
    V_sat,
    dt,
    model,
    T,
    s,
    q,
    n_wire,
    faces,
    halves,
    vol,
    work,
    p,
    rec_every,
    rec,
    metrics,
):
    """The wire-cycle routine (scenes.md) and, with t_hold = 0 and no reset, the
    wire-pulse protocol.  Phases: 1 activation at V_act until T1 >= A_f*;
    2 holding for t_hold with the A_H law V = K_TC / (T1 - (M_s* + T_AH)),
    saturated at V_sat (and V_sat at or below the threshold, where the law is
    singular or negative: never let go of the position); 3 power off until
    T1 <= M_f*; 4 (do_reset) until T1 <= M_f.  Each phase ends by t_max (total).
    ``rec`` (k, 6) receives t, T1, T2, eps, P, xi every rec_every steps."""
    for i in range(N_C):
        metrics[i] = np.nan
    sigma = q[Q_SIGMA]
    Af = A_f_star(sigma, p)
    Mf_s = M_f_star(sigma, p)
    Mth = M_s_star(sigma, p) + T_AH
    Mf = p[P_M_F]
    phase = 1
    t = 0.0
    t_phase = 0.0
    E0 = q[Q_E_EL]
    max_rate = 0.0
    nrec = 0
    k = 0
    n_steps = int(t_max / dt + 0.5)
    if t_hold <= 0.0 and q[Q_T1] >= Af:
        phase = 3
    while k < n_steps and phase < 5:
        T1_old = q[Q_T1]
        if phase == 1:
            u = V_act
        elif phase == 2:
            _, u = holding_action(T1_old - Mth, K_TC, V_sat)
        else:
            u = 0.0
        plant_step(u, DRIVE_VOLTAGE, dt, model, T, s, q, n_wire, faces, halves, vol, work, p)
        k += 1
        t += dt
        t_phase += dt
        T1 = q[Q_T1]
        if phase == 1:
            rate = (T1 - T1_old) / dt
            if rate > max_rate:
                max_rate = rate
        if rec_every > 0 and k % rec_every == 0 and nrec < rec.shape[0]:
            rec[nrec, 0] = t
            rec[nrec, 1] = T1
            rec[nrec, 2] = q[Q_T2]
            rec[nrec, 3] = s[S_EPS]
            rec[nrec, 4] = q[Q_P]
            rec[nrec, 5] = s[S_XI_S] + s[S_XI_T]
            nrec += 1
        if phase == 1 and T1 >= Af:
            metrics[C_ACT_TIME] = t_phase
            metrics[C_MAX_RATE] = max_rate
            metrics[C_ACT_ENERGY] = q[Q_E_EL] - E0
            metrics[C_T2_ACT] = q[Q_T2]
            E0 = q[Q_E_EL]
            t_phase = 0.0
            phase = 2 if t_hold > 0.0 else 3
            if phase == 3:
                metrics[C_HOLD_ENERGY] = 0.0
                metrics[C_T2_HOLD] = q[Q_T2]
        elif phase == 2 and t_phase >= t_hold - 0.5 * dt:
            metrics[C_HOLD_ENERGY] = q[Q_E_EL] - E0
            metrics[C_T2_HOLD] = q[Q_T2]
            t_phase = 0.0
            phase = 3
        elif phase == 3 and T1 <= Mf_s:
            metrics[C_DEACT_TIME] = t_phase
            metrics[C_T2_DEACT] = q[Q_T2]
            t_phase = 0.0
            phase = 4 if do_reset else 5
        elif phase == 4 and T1 <= Mf:
            metrics[C_RESET_TIME] = t_phase
            phase = 5
    if phase == 1:
        metrics[C_MAX_RATE] = max_rate
        metrics[C_ACT_ENERGY] = q[Q_E_EL] - E0
    metrics[C_N_REC] = nrec
    metrics[C_END_PHASE] = phase
