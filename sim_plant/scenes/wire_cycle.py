"""wire-cycle: the four-step routine of the design studies (scenes.md)."""

from __future__ import annotations

import numpy as np

from ..actuator import Actuator
from ..plant import WirePlant
from .model_choice import choose_model
from .protocol import run_cycle

T0_RESET = 25.0  # the reset step runs only when starting from 25 degC
V_ACT = 2.0
DEFAULT_T_MAX = 1800.0


def wire_cycle(
    actuator: Actuator,
    hold_s: float,
    t0: float = 25.0,
    model: str = "radial",
    dt: float = 0.005,
    n_sheath: int = 32,
    n_wire: int = 4,
    t_max: float = DEFAULT_T_MAX,
    record_every: int = 1,
) -> dict:
    if not (0.0 <= hold_s <= 600.0):
        raise ValueError(f"hold_s: must be in [0, 600] s (got {hold_s})")
    if not (-20.0 <= t0 <= 80.0):
        raise ValueError(f"t0: must be in [-20, 80] degC (got {t0})")
    choice = choose_model(actuator, model)
    if model == "radial":
        choice = type(choice)("radial", "radial: scenes.md runs wire-cycle on the radial model", choice.biot)
    plant = WirePlant(actuator, model=choice.model, dt=dt, n_sheath=n_sheath, n_wire=n_wire)
    plant.reset(T0=t0)
    do_reset = abs(t0 - T0_RESET) < 1e-9
    res = run_cycle(plant, V_ACT, hold_s, do_reset, t_max, V_sat=V_ACT, record_every=record_every)
    out = {k: (float(v) if np.isfinite(v) else None) for k, v in res.metrics.items() if k != "max_heating_rate_C_per_s"}
    if hold_s == 0.0:
        out["holding_energy_J"] = 0.0
    out.update({"model": choice.model, "model_reason": choice.reason, "finished": res.finished})
    out["_record"] = res.record
    return out
