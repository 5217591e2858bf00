"""wire-pulse: open-loop voltage pulse until T1 >= A_f*, then 0 V until T1 <= M_f*."""
from __future__ import annotations

import numpy as np

from ..actuator import Actuator
from ..plant import WirePlant
from .model_choice import choose_model
from .protocol import run_cycle

DEFAULT_T_MAX = 600.0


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


def wire_pulse(actuator: Actuator, voltage: float, model: str = "auto", t_max: float = DEFAULT_T_MAX,
               compare: bool = False, dt: float = 0.005, n_sheath: int = 32) -> dict:
    if not (0.0 < voltage <= 60.0):
        raise ValueError(f"voltage: must be in (0, 60] V (got {voltage})")
    if not (1.0 <= t_max <= 36000.0):
        raise ValueError(f"t_max: must be in [1, 36000] s (got {t_max})")
    choice = choose_model(actuator, model)
    result, rec = _one(actuator, choice.model, voltage, t_max, dt, n_sheath)
    result.update({"model": choice.model, "model_reason": choice.reason, "biot": choice.biot,
                   "voltage_V": voltage, "h": actuator.h, "thickness_mm": actuator.thickness_mm,
                   "A_f_star_C": actuator.A_f_star, "M_f_star_C": actuator.M_f_star})
    records = {choice.model: rec}
    if compare:
        other = "radial" if choice.model == "lumped" else "lumped"
        _, rec_o = _one(actuator, other, voltage, t_max, dt, n_sheath)
        records[other] = rec_o
        n = min(len(records["lumped"]), len(records["radial"]))
        dT1 = np.abs(records["lumped"][:n, 1] - records["radial"][:n, 1])
        dT2 = np.abs(records["lumped"][:n, 2] - records["radial"][:n, 2])
        # Over the common span of both runs (each ends when its own T1 <= M_f*).
        result["compare"] = {"T1_max_abs_C": float(dT1.max()), "T1_mean_abs_C": float(dT1.mean()),
                             "T2_mean_abs_C": float(dT2.mean()), "span_s": float(n * dt)}
    result["_records"] = records
    return result
