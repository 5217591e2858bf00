"""bench plant: how much faster than real time each plant model runs (one core).

Each model steps the same 60 s input (2 V square wave, 50 % duty, period 20 s) in
one compiled loop; the figure is the median over repeats, compile time excluded.
"""

from __future__ import annotations

import numpy as np

from sim_plant.actuator import Actuator
from sim_plant.plant import WirePlant

from .timing import median_time

CASES = [("lumped", 0), ("radial", 2), ("radial", 8), ("radial", 32), ("radial", 64)]


def _input(dt: float, sim_s: float) -> np.ndarray:
    t = np.arange(int(sim_s / dt)) * dt
    return np.where((t % 20.0) < 2.0, 2.0, 0.0)


def bench_plant(sim_s: float = 60.0, dt: float = 0.005, repeats: int = 7) -> dict:
    u = _input(dt, sim_s)
    rows = []
    for model, n_sheath in CASES:
        plant = WirePlant(Actuator(), model=model, dt=dt, n_sheath=max(n_sheath, 1))

        def go(plant=plant):
            plant.reset()
            plant.run(u)

        wall = median_time(go, repeats=repeats)
        rows.append(
            {
                "model": model,
                "n_sheath": n_sheath if model == "radial" else None,
                "dt_s": dt,
                "realtime_factor": sim_s / wall,
                "us_per_step": wall / u.size * 1e6,
            }
        )
    by = {(r["model"], r["n_sheath"]): r["realtime_factor"] for r in rows}
    return {
        "rows": rows,
        "sim_s": sim_s,
        "lumped_realtime_factor": by[("lumped", None)],
        "radial32_realtime_factor": by[("radial", 32)],
        "targets": {"lumped_min": 20000, "radial32_min": 2000},
    }
