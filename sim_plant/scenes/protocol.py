"""Run the activation / hold / deactivation / reset protocol on a plant (one kernel call)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..physics import plant_kernels as K
from ..plant import WirePlant

# A_H holding law constants (control.md §3)
K_TC = 0.5
T_AH = 2.0


@dataclass
class CycleResult:
    metrics: dict
    record: np.ndarray  # (n, 6): t, T1, T2, eps, P, xi
    finished: bool


# rows of a cycle's record at most (x 6 float64: 96 MB); a longer run records every k-th step
MAX_RECORD_ROWS = 2_000_000


def run_cycle(
    plant: WirePlant,
    V_act: float,
    t_hold: float,
    do_reset: bool,
    t_max: float,
    V_sat: float = 2.0,
    record_every: int = 1,
) -> CycleResult:
    if record_every > 0:
        # the record is preallocated for t_max: 36 000 s at dt = 1e-5 s would be 161 GiB
        record_every = max(record_every, -(-int(t_max / plant.dt) // MAX_RECORD_ROWS))
    n_rec = int(t_max / plant.dt / max(record_every, 1)) + 2 if record_every > 0 else 1
    rec = np.zeros((n_rec, 6))
    m = np.empty(K.N_C)
    K.run_cycle(
        float(V_act),
        float(t_hold),
        bool(do_reset),
        float(t_max),
        K_TC,
        T_AH,
        float(V_sat),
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
        int(record_every),
        rec,
        m,
    )
    nrec = int(m[K.C_N_REC])
    metrics = {
        "activation_time_s": m[K.C_ACT_TIME],
        "max_heating_rate_C_per_s": m[K.C_MAX_RATE],
        "activation_energy_J": m[K.C_ACT_ENERGY],
        "T2_after_activation_C": m[K.C_T2_ACT],
        "holding_energy_J": m[K.C_HOLD_ENERGY],
        "T2_after_holding_C": m[K.C_T2_HOLD],
        "deactivation_time_s": m[K.C_DEACT_TIME],
        "T2_after_deactivation_C": m[K.C_T2_DEACT],
        "reset_time_s": m[K.C_RESET_TIME],
    }
    return CycleResult({k: float(v) for k, v in metrics.items()}, rec[:nrec], int(m[K.C_END_PHASE]) == 5)
