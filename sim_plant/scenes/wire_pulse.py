"""wire-pulse: open-loop voltage pulse until T1 >= A_f*, then 0 V until T1 <= M_f*."""

from __future__ import annotations

import numpy as np

from ..actuator import Actuator
from ..plant import WirePlant
from .model_choice import choose_model
from .protocol import run_cycle

DEFAULT_T_MAX = 600.0


def _span(rec: np.ndarray, dt: float) -> float:
    """s covered by a record (its rows may be every k-th step of a long run)."""
    step = float(rec[1, 0] - rec[0, 0]) if len(rec) > 1 else dt
    return float(rec[-1, 0] + step) if len(rec) else 0.0


def _nan_to_none(x: float):
    return None if not np.isfinite(x) else float(x)


def _one(actuator: Actuator, model: str, voltage: float, t_max: float, dt: float, n_sheath: int):
    plant = WirePlant(actuator, model=model, dt=dt, n_sheath=n_sheath)
    res = run_cycle(plant, voltage, 0.0, False, t_max, V_sat=max(voltage, 1e-9))
    m = res.metrics
    out = {
        "actuation_time_s": _nan_to_none(m["activation_time_s"]),
        "max_heating_rate_C_per_s": _nan_to_none(m["max_heating_rate_C_per_s"]),
        "energy_J": _nan_to_none(m["activation_energy_J"]),
        "cooling_time_s": _nan_to_none(m["deactivation_time_s"]),
    }
    return out, res.record


# degC, the most one step may heat the cold wire at the pulse's power (adiabatic bound): the
# backward-Euler step stays stable beyond it, but not accurate -- 60 V at 0.1 s heated the
# model wire to ~7 300 degC in one step and its strain law went to -23 %
MAX_STEP_RISE_C = 25.0


def check_step(actuator: Actuator, voltage: float, dt: float) -> None:
    """Refuse a step that would heat the cold wire by more than MAX_STEP_RISE_C, naming the
    largest ``dt`` that is allowed at this voltage."""
    from ..physics.layout import P_C1, P_R_LEADS
    from ..physics.sma import resistance

    p = actuator.to_params()
    R = float(resistance(0.0, 0.0, p))  # austenitic, unstrained: the lowest, the most power
    P = voltage * voltage * R / (R + p[P_R_LEADS]) ** 2
    C1 = p[P_C1]  # J/K, m1 c1
    rise = P * dt / C1
    if rise > MAX_STEP_RISE_C:
        raise ValueError(
            f"--dt {dt} s at --voltage {voltage} V heats the wire by about {rise:.0f} °C in one "
            f"step (more than {MAX_STEP_RISE_C:.0f} °C is not resolved): allowed range "
            f"[1e-05, {MAX_STEP_RISE_C * C1 / P:.2g}] s at this voltage"
        )


def wire_pulse(
    actuator: Actuator,
    voltage: float,
    model: str = "auto",
    t_max: float = DEFAULT_T_MAX,
    compare: bool = False,
    dt: float = 0.005,
    n_sheath: int = 32,
) -> dict:
    if not (0.0 < voltage <= 60.0):
        raise ValueError(f"voltage: must be in (0, 60] V (got {voltage})")
    if not (1.0 <= t_max <= 36000.0):
        raise ValueError(f"t_max: must be in [1, 36000] s (got {t_max})")
    check_step(actuator, voltage, dt)
    choice = choose_model(actuator, model)
    result, rec = _one(actuator, choice.model, voltage, t_max, dt, n_sheath)
    result.update(
        {
            "model": choice.model,
            "model_reason": choice.reason,
            "biot": choice.biot,
            "voltage_V": voltage,
            "h": actuator.h,
            "thickness_mm": actuator.thickness_mm,
            "A_f_star_C": actuator.A_f_star,
            "M_f_star_C": actuator.M_f_star,
        }
    )
    records = {choice.model: rec}
    if compare:
        other = "radial" if choice.model == "lumped" else "lumped"
        _, rec_o = _one(actuator, other, voltage, t_max, dt, n_sheath)
        records[other] = rec_o
        n = min(len(records["lumped"]), len(records["radial"]))
        dT1 = np.abs(records["lumped"][:n, 1] - records["radial"][:n, 1])
        dT2 = np.abs(records["lumped"][:n, 2] - records["radial"][:n, 2])
        # Over the common span of both runs (each ends when its own T1 <= M_f*).
        result["compare"] = {
            "T1_max_abs_C": float(dT1.max()),
            "T1_mean_abs_C": float(dT1.mean()),
            "T2_mean_abs_C": float(dT2.mean()),
            "span_s": _span(records["lumped"][:n], dt),
        }
    result["_records"] = records
    return result
