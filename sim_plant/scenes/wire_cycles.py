"""wire-cycles: the wire-cycle routine repeated at a period until the periodic steady state.

Each cycle: activation at 2 V until T1 >= A_f*, holding for t_H with the A_H law
(as wire-cycle), power off.  With a fixed ``period_s`` the next cycle starts at the
period whatever the wire is doing (a driver with a clock); with ``period_s = 0``
it starts the moment the deactivation ends, T1 <= M_f* (back to back: the fastest
the actuator can cycle, so that cycle's length is the shortest sustainable period).

Periodic steady state: the plant's state at the start of a cycle is the state of a
Poincare map: the thermal field and the wire's SMA state (detwinned and twinned
martensite fractions and strain; see ``cycle_state``).  The SMA model is hysteretic, so
the fractions are not a function of the temperatures, and their coupling back into the
temperatures (latent heat, resistivity) is weak: a temperature field that has settled
to ``tol_C`` can sit on a transformation that still creeps from cycle to cycle.  A
fraction counts in degC as the temperature span of the austenite transformation it
would take (A_f - A_s per unit fraction), strain as that fraction of the recoverable
strain eps_L, so one tolerance covers both.  Cycling stops when that state moves by at
most ``tol_C`` from one cycle
to the next *and* the distance still to go, extrapolated from the last two changes as
a geometric series (``d rho / (1 - rho)``, rho = ratio of successive changes), is at
most ``tol_C`` too.  The second test matters for thick sheaths, whose slow mode
shrinks by well under 1 % a cycle: a small change per cycle is not yet a steady state.

The activation end (T1 crossing A_f*) and, back to back, the deactivation end are
resolved inside the step: the crossing step is redone as two sub-steps split at the
linearly interpolated crossing.  Ending a phase on a whole step made the energy of a
cycle jump by one step's worth (P dt) as the state drifted, so the cycle map had no
fixed point to converge to.

Sustainable (``sustainable``): a period can be held when, at the periodic steady
state, every cycle finishes activation, the t_H hold and the deactivation
(T1 <= M_f*, the wire fully martensitic, its stroke complete) within the period.
Back to back it holds whenever the wire cools to M_f* at all: a cycle that does not
within ``cycle_t_max`` (an ambient above M_f*, or a sheath that cannot shed the heat)
ends the run at once with ``sustainable`` false: no period is sustainable if the
fastest one is not.  ``min_period_s`` (activation + hold +
deactivation time of the steady cycle) says how much of a fixed period is used.
Otherwise ``null`` when the cycling did not reach a steady state within its limits.
"""

from __future__ import annotations

import math

import numpy as np

from ..actuator import Actuator
from ..physics import plant_kernels as K
from ..physics.holding import holding_action
from ..physics.jit import kernel
from ..physics.layout import N_S, P_A_F, P_A_S, P_EPS_L, S_EPS, S_XI_S, S_XI_T
from ..physics.sma import A_f_star, M_f_star, M_s_star
from ..plant import WirePlant
from .model_choice import choose_model
from .protocol import K_TC, T_AH

V_ACT = 2.0
DEFAULT_TOL_C = 0.01  # degC, periodic steady state: change and distance to go per cycle
DEFAULT_MAX_CYCLES = 5000
DEFAULT_T_MAX = 36000.0  # s, simulated time of the whole run (a 15 mm sheath in still air settles over ~1e4 s)
DEFAULT_CYCLE_T_MAX = 1800.0  # s, longest a back-to-back cycle may take

# metrics of one cycle (cycle_kernel)
M_ACT_TIME = 0  # s, cycle start to T1 >= A_f* (NaN if not within the cycle)
M_ACT_ENERGY = 1  # J, electrical energy during activation
M_HOLD_ENERGY = 2  # J, electrical energy while holding
M_ENERGY = 3  # J, electrical energy of the whole cycle
M_T1_MAX = 4  # degC
M_T2_MAX = 5  # degC, highest sheath mean temperature of the cycle
M_T2_ACT = 6  # degC, T2 at the end of activation
M_DEACT_TIME = 7  # s, power off to T1 <= M_f* (NaN if not within the cycle)
M_DURATION = 8  # s, length of the cycle
M_END_PHASE = 9  # 4 = deactivation finished within the cycle
M_NREC = 10
M_AIR = 11  # J, heat lost to the air during the cycle
M_EPS_MIN = 12  # strain, shortest the wire got in the cycle (contracted)
M_EPS_MAX = 13  # strain, longest (extended)
N_M = 14


@kernel
def _snapshot(T, s, q, T_b, s_b, q_b):
    T_b[:] = T
    s_b[:] = s
    q_b[:] = q


@kernel
def _restore(T, s, q, T_b, s_b, q_b):
    T[:] = T_b
    s[:] = s_b
    q[:] = q_b


@kernel
def _sub_step(u, h, model, T, s, q, n_wire, faces, halves, vol, work, p):
    """A step of length h (a part of a step: a phase boundary inside it)."""
    if h > 0.0:
        K.plant_step(u, K.DRIVE_VOLTAGE, h, model, T, s, q, n_wire, faces, halves, vol, work, p)


@kernel
def cycle_kernel(
    V_act,
    t_hold,
    n_period,
    n_max,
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
    T_b,
    s_b,
    q_b,
    rec_every,
    rec,
    m,
):
    """One cycle from the present state.  ``n_period`` > 0: exactly that many steps
    (fixed period); 0: until T1 <= M_f* after the hold (back to back), at most
    ``n_max`` steps.  Phases: 1 activation, 2 hold, 3 power off until T1 <= M_f*,
    4 power off to the period's end.  ``rec`` (k, 6): t, T1, T2, eps, P, xi.

    Each loop pass covers [t, t + dt]; a phase that ends inside it ends there (the
    crossing of a threshold by linear interpolation of T1 over the step, the hold's
    end exactly), and the rest of the interval runs at the next phase's input."""
    for i in range(N_M):
        m[i] = np.nan
    sigma = q[K.Q_SIGMA]
    Af = A_f_star(sigma, p)
    Mf_s = M_f_star(sigma, p)
    Mth = M_s_star(sigma, p) + T_AH
    E0 = q[K.Q_E_EL]
    air0 = q[K.Q_E_AIR]
    E_phase = E0
    T1_max = q[K.Q_T1]
    T2_max = q[K.Q_T2]
    eps_min = s[S_EPS]
    eps_max = s[S_EPS]
    t = 0.0
    t_act = 0.0
    t_off = 0.0
    phase = 1
    if q[K.Q_T1] >= Af:  # still hot from the last cycle: nothing to activate
        m[M_ACT_TIME] = 0.0
        m[M_ACT_ENERGY] = 0.0
        m[M_T2_ACT] = q[K.Q_T2]
        phase = 2 if t_hold > 0.0 else 3
        if phase == 3:
            m[M_HOLD_ENERGY] = 0.0
    nrec = 0
    n_steps = n_period if n_period > 0 else n_max
    k = 0
    done = False
    while k < n_steps and not done:
        T1_old = q[K.Q_T1]
        t_next = t + dt
        if phase == 1:
            _snapshot(T, s, q, T_b, s_b, q_b)
            K.plant_step(V_act, K.DRIVE_VOLTAGE, dt, model, T, s, q, n_wire, faces, halves, vol, work, p)
            T1 = q[K.Q_T1]
            if T1 >= Af:
                f = (Af - T1_old) / (T1 - T1_old) if T1 > T1_old else 1.0
                f = min(max(f, 1e-3), 1.0)
                _restore(T, s, q, T_b, s_b, q_b)
                _sub_step(V_act, f * dt, model, T, s, q, n_wire, faces, halves, vol, work, p)
                t_act = t + f * dt
                m[M_ACT_TIME] = t_act
                m[M_ACT_ENERGY] = q[K.Q_E_EL] - E0
                m[M_T2_ACT] = q[K.Q_T2]
                E_phase = q[K.Q_E_EL]
                if t_hold > 0.0:
                    phase = 2
                    u_b = holding_action(q[K.Q_T1] - Mth, K_TC, V_sat)[1]
                else:
                    phase = 3
                    m[M_HOLD_ENERGY] = 0.0
                    t_off = t_act
                    u_b = 0.0
                _sub_step(u_b, (1.0 - f) * dt, model, T, s, q, n_wire, faces, halves, vol, work, p)
        elif phase == 2:
            u = holding_action(T1_old - Mth, K_TC, V_sat)[1]
            t_end = t_act + t_hold
            if t_next >= t_end:
                h1 = t_end - t
                _sub_step(u, h1, model, T, s, q, n_wire, faces, halves, vol, work, p)
                m[M_HOLD_ENERGY] = q[K.Q_E_EL] - E_phase
                phase = 3
                t_off = t_end
                _sub_step(0.0, dt - h1, model, T, s, q, n_wire, faces, halves, vol, work, p)
            else:
                K.plant_step(u, K.DRIVE_VOLTAGE, dt, model, T, s, q, n_wire, faces, halves, vol, work, p)
        elif phase == 3:
            if n_period == 0:
                _snapshot(T, s, q, T_b, s_b, q_b)
            K.plant_step(0.0, K.DRIVE_VOLTAGE, dt, model, T, s, q, n_wire, faces, halves, vol, work, p)
            T1 = q[K.Q_T1]
            if T1 <= Mf_s:
                f = (T1_old - Mf_s) / (T1_old - T1) if T1 < T1_old else 1.0
                f = min(max(f, 1e-3), 1.0)
                m[M_DEACT_TIME] = t + f * dt - t_off
                phase = 4
                if n_period == 0:  # back to back: the cycle ends at the crossing
                    _restore(T, s, q, T_b, s_b, q_b)
                    _sub_step(0.0, f * dt, model, T, s, q, n_wire, faces, halves, vol, work, p)
                    t_next = t + f * dt
                    done = True
        else:
            K.plant_step(0.0, K.DRIVE_VOLTAGE, dt, model, T, s, q, n_wire, faces, halves, vol, work, p)
        k += 1
        t = t_next
        T1_max = max(T1_max, q[K.Q_T1])
        T2_max = max(T2_max, q[K.Q_T2])
        eps_min = min(eps_min, s[S_EPS])
        eps_max = max(eps_max, s[S_EPS])
        if rec_every > 0 and k % rec_every == 0 and nrec < rec.shape[0]:
            rec[nrec, 0] = t
            rec[nrec, 1] = q[K.Q_T1]
            rec[nrec, 2] = q[K.Q_T2]
            rec[nrec, 3] = s[S_EPS]
            rec[nrec, 4] = q[K.Q_P]
            rec[nrec, 5] = s[S_XI_S] + s[S_XI_T]
            nrec += 1
    if phase == 2:
        m[M_HOLD_ENERGY] = q[K.Q_E_EL] - E_phase
    elif phase == 1:
        m[M_ACT_ENERGY] = q[K.Q_E_EL] - E0
    m[M_ENERGY] = q[K.Q_E_EL] - E0
    m[M_AIR] = q[K.Q_E_AIR] - air0
    m[M_EPS_MIN] = eps_min
    m[M_EPS_MAX] = eps_max
    m[M_T1_MAX] = T1_max
    m[M_T2_MAX] = T2_max
    m[M_DURATION] = t
    m[M_END_PHASE] = phase
    m[M_NREC] = nrec


# -- the periodic steady state ---------------------------------------------------------


class SteadyStateDetector:
    """Decides when the cycle-start states have settled (see the module docstring).

    ``update(x)`` takes the state at the start of a cycle and returns True once the
    last change and the extrapolated distance still to go are both <= ``tol``."""

    def __init__(self, tol: float):
        if not tol > 0.0:
            raise ValueError(f"tol_C: must be > 0 degC (got {tol})")
        self.tol = tol
        self.prev: np.ndarray | None = None
        self.d_prev = math.nan
        self.change = math.nan  # last change of the state, degC
        self.to_go = math.nan  # extrapolated distance to the steady state, degC

    def update(self, x: np.ndarray) -> bool:
        x = np.array(x, dtype=float)
        if self.prev is None:
            self.prev = x
            return False
        d = float(np.max(np.abs(x - self.prev)))
        self.prev = x
        rho = d / self.d_prev if self.d_prev > 0.0 else math.nan
        self.d_prev = d
        self.change = d
        if d == 0.0:
            self.to_go = 0.0
        elif math.isfinite(rho) and rho < 1.0:
            self.to_go = d * rho / (1.0 - rho)
        else:
            self.to_go = math.inf  # not yet contracting (or the first change): keep cycling
        return d <= self.tol and self.to_go <= self.tol


def cycle_state(plant: WirePlant) -> np.ndarray:
    """The state the steady-state detector compares from cycle to cycle, in degC: the
    temperature field, then the martensite fractions and the strain in the degC of the
    transformation they stand for (see the module docstring)."""
    p, s = plant.p, plant.s
    span = p[P_A_F] - p[P_A_S]  # degC per unit of transformed fraction
    sma = [s[S_XI_S] * span, s[S_XI_T] * span]
    if p[P_EPS_L] > 0.0:
        sma.append(s[S_EPS] / p[P_EPS_L] * span)
    return np.concatenate([plant.T, sma])


def _nan_none(x: float):
    return float(x) if math.isfinite(x) else None


def _cycle_row(m: np.ndarray, T1_start: float, T2_start: float) -> dict:
    done = int(m[M_END_PHASE]) == 4
    return {
        "energy_per_cycle_J": _nan_none(m[M_ENERGY]),
        "activation_energy_J": _nan_none(m[M_ACT_ENERGY]),
        "holding_energy_J": _nan_none(m[M_HOLD_ENERGY]),
        "activation_time_s": _nan_none(m[M_ACT_TIME]),
        "deactivation_time_s": _nan_none(m[M_DEACT_TIME]),
        "T2_max_C": _nan_none(m[M_T2_MAX]),
        "T1_max_C": _nan_none(m[M_T1_MAX]),
        "T2_after_activation_C": _nan_none(m[M_T2_ACT]),
        "heat_to_air_J": _nan_none(m[M_AIR]),
        "stroke": float(m[M_EPS_MAX] - m[M_EPS_MIN]),  # strain the wire travels in the cycle
        "T1_start_C": float(T1_start),
        "T2_start_C": float(T2_start),
        "period_s": float(m[M_DURATION]),
        "completed": done,
    }


def wire_cycles(
    actuator: Actuator,
    hold_s: float,
    period_s: float,
    t0: float | None = None,
    model: str = "radial",
    dt: float = 0.005,
    n_sheath: int = 32,
    n_wire: int = 4,
    tol_C: float = DEFAULT_TOL_C,
    max_cycles: int = DEFAULT_MAX_CYCLES,
    t_max: float = DEFAULT_T_MAX,
    cycle_t_max: float = DEFAULT_CYCLE_T_MAX,
    per_cycle: bool = True,
    record_every: int = 0,
) -> dict:
    """Cycle until the periodic steady state (or a limit); see the module docstring.

    ``period_s`` 0 = back to back, else the fixed period (s).  ``t0``: uniform start
    temperature (default T_amb; the steady state does not depend on it, the number of
    cycles to reach it does).  Returns the steady (last) cycle's metrics at the top
    level, ``cycles`` (one row per cycle, with ``per_cycle``), ``first`` (the first
    cycle), ``cycles_to_steady``, ``converged``, ``sustainable``, ``min_period_s``,
    ``max_cycle_rate_per_min`` (back to back only)."""
    if not (0.0 <= hold_s <= 600.0):
        raise ValueError(f"hold_s: must be in [0, 600] s (got {hold_s})")
    if not (period_s == 0.0 or 0.1 <= period_s <= 3600.0):
        raise ValueError(f"period_s: must be 0 (back to back) or in [0.1, 3600] s (got {period_s})")
    if period_s and period_s < 10 * dt:
        raise ValueError(
            f"period_s: {period_s} s is shorter than 10 steps of {dt} s; allowed range "
            f"[{10 * dt:g}, 3600] s at this step"
        )
    if t0 is not None and not (-20.0 <= t0 <= 80.0):
        raise ValueError(f"t0: must be in [-20, 80] degC (got {t0})")
    if not (0.0 < tol_C <= 10.0):
        raise ValueError(f"tol_C: must be in (0, 10] degC (got {tol_C})")
    if not (1 <= max_cycles <= 100_000):
        raise ValueError(f"max_cycles: must be in [1, 100000] (got {max_cycles})")
    if not (1.0 <= t_max <= 360_000.0):
        raise ValueError(f"t_max: must be in [1, 360000] s (got {t_max})")
    choice = choose_model(actuator, model)
    if model == "radial":
        choice = type(choice)(
            "radial", "radial: wire-cycles runs the wire-cycle routine on the radial model (scenes.md)", choice.biot
        )
    plant = WirePlant(actuator, model=choice.model, dt=dt, n_sheath=n_sheath, n_wire=n_wire)
    plant.reset(T0=t0)
    n = plant.T.size
    T_b, s_b, q_b = np.empty(n), np.empty(N_S), np.empty(K.N_Q)
    m = np.empty(N_M)
    n_period = round(period_s / dt) if period_s else 0
    n_max = int(cycle_t_max / dt)
    rec_rows = (n_period or n_max) // record_every + 2 if record_every > 0 else 1
    rec = np.zeros((rec_rows, 6))
    det = SteadyStateDetector(tol_C)
    det.update(cycle_state(plant))
    rows, records = [], []
    t_sim = 0.0
    converged = False
    stalled = False  # back to back, a cycle that never cooled to M_f*
    while len(rows) < max_cycles and t_sim < t_max:
        T1s, T2s = plant.T1, plant.T2
        cycle_kernel(
            V_ACT,
            float(hold_s),
            n_period,
            n_max,
            K_TC,
            T_AH,
            V_ACT,
            plant.dt,
            plant.model_code,
            plant.T,
            plant.s,
            plant.q,
            plant.n_wire,
            plant.faces,
            plant.halves,
            plant.vol,
            plant.work,
            plant.p,
            T_b,
            s_b,
            q_b,
            int(record_every),
            rec,
            m,
        )
        row = _cycle_row(m, T1s, T2s)
        if record_every > 0:
            r = rec[: int(m[M_NREC])].copy()
            r[:, 0] += t_sim
            records.append(r)
        t_sim += row["period_s"]
        rows.append(row)
        if not row["completed"] and period_s == 0.0:
            stalled = True  # the wire did not cool to M_f* within cycle_t_max
            break
        if det.update(cycle_state(plant)):
            converged = True
            break
    steady = rows[-1]
    out = {k: steady[k] for k in steady}
    out.update(
        {
            "cycles_to_steady": len(rows) if converged else None,
            "cycles_run": len(rows),
            "converged": converged,
            "sustainable": False if stalled else (bool(steady["completed"]) if converged else None),
            "min_period_s": (
                steady["activation_time_s"] + hold_s + steady["deactivation_time_s"]
                if steady["completed"] and steady["activation_time_s"] is not None
                else None
            ),
            "period_mode": "back-to-back" if period_s == 0.0 else "fixed",
            "period_requested_s": float(period_s) if period_s else None,
            "hold_s": float(hold_s),
            "state_change_C": _nan_none(det.change),
            "state_to_go_C": _nan_none(det.to_go),
            "tol_C": tol_C,
            "simulated_s": t_sim,
            "first": rows[0],
            "model": choice.model,
            "model_reason": choice.reason,
            "A_f_star_C": actuator.A_f_star,
            "M_f_star_C": actuator.M_f_star,
        }
    )
    mp = out["min_period_s"]
    out["max_cycle_rate_per_min"] = 60.0 / mp if (period_s == 0.0 and converged and mp) else None
    if per_cycle:
        out["cycles"] = rows
    if record_every > 0:
        out["_record"] = np.concatenate(records) if records else np.zeros((0, 6))
    return out
