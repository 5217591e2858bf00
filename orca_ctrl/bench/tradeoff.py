"""bench tradeoff: the speed-for-accuracy ladder of the thermal models.

Every rung runs the same pulse (V for ``t_on`` s, then 0 V), and its T1 is
compared with a converged reference (radial, 8 wire + 256 sheath cells, 0.5 ms)
at the reference's sample times, after linear interpolation of the rung onto them.
"""

from __future__ import annotations

import time

import numpy as np

from sim_plant.actuator import Actuator
from sim_plant.plant import WirePlant

REF = {"model": "radial", "n_wire": 8, "n_sheath": 256, "dt": 0.0005}
RUNGS = [("lumped", 1, 0, dt) for dt in (0.005, 0.001)] + [
    ("radial", 4, n, dt) for n in (2, 4, 8, 16, 32, 64) for dt in (0.02, 0.005, 0.001)
]


def _run(act: Actuator, model: str, n_wire: int, n_sheath: int, dt: float, V: float, t_on: float, t_end: float):
    plant = WirePlant(act, model=model, dt=dt, n_wire=n_wire, n_sheath=max(n_sheath, 1))
    n = int(round(t_end / dt))
    t = (np.arange(n) + 1) * dt
    u = np.where(t <= t_on + 1e-12, V, 0.0)
    plant.warm()
    plant.reset()
    plant.run(u[:10])  # compile outside the timed region
    plant.reset()
    t0 = time.perf_counter()
    T1, _, _ = plant.run(u)
    wall = time.perf_counter() - t0
    return t, T1, wall


def bench_tradeoff(
    thickness_mm: float = 4.0,
    V: float = 2.0,
    t_on: float = 1.5,
    t_end: float = 30.0,
    h: float = 15.0,
    R_c: float = 1.5e-3,
) -> dict:
    act = Actuator(thickness_mm=thickness_mm, h=h, R_c=R_c)
    t_ref, T_ref, _ = _run(act, REF["model"], REF["n_wire"], REF["n_sheath"], REF["dt"], V, t_on, t_end)
    rows = []
    for model, n_wire, n_sheath, dt in RUNGS:
        t, T1, wall = _run(act, model, n_wire, n_sheath, dt, V, t_on, t_end)
        Ti = np.interp(t_ref, t, T1, left=act.T_amb)
        err = np.abs(Ti - T_ref)
        rows.append(
            {
                "model": model,
                "cells": (n_wire + n_sheath) if model == "radial" else 2,
                "n_sheath": n_sheath if model == "radial" else None,
                "dt_s": dt,
                "error_T1_max_C": float(err.max()),
                "error_T1_mean_C": float(err.mean()),
                "wall_s_per_sim_s": wall / t_end,
            }
        )
    return {
        "rows": rows,
        "reference": REF,
        "case": {"thickness_mm": thickness_mm, "V": V, "t_on_s": t_on, "t_end_s": t_end, "h": h, "R_c": R_c},
    }


def plot_tradeoff(result: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 5))
    for r in result["rows"]:
        mk = "s" if r["model"] == "lumped" else "o"
        ax.loglog(
            r["wall_s_per_sim_s"],
            max(r["error_T1_max_C"], 1e-6),
            mk,
            color={0.02: "C3", 0.005: "C0", 0.001: "C2"}.get(r["dt_s"], "k"),
        )
        lab = "L" if r["model"] == "lumped" else str(r["n_sheath"])
        ax.annotate(f"{lab}@{r['dt_s'] * 1e3:g}ms", (r["wall_s_per_sim_s"], max(r["error_T1_max_C"], 1e-6)), fontsize=6)
    ax.set_xlabel("wall seconds per simulated second")
    ax.set_ylabel("max |T1 - T1_ref| (°C)")
    c = result["case"]
    ax.set_title(f"speed vs accuracy, t_M = {c['thickness_mm']:g} mm, {c['V']:g} V pulse")
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def table(result: dict) -> str:
    lines = [f"{'model':7} {'cells':>5} {'dt_ms':>6} {'err_max_C':>10} {'err_mean_C':>10} {'wall/sim':>10}"]
    for r in result["rows"]:
        lines.append(
            f"{r['model']:7} {r['cells']:5d} {r['dt_s'] * 1e3:6.1f} {r['error_T1_max_C']:10.4f} "
            f"{r['error_T1_mean_C']:10.4f} {r['wall_s_per_sim_s']:10.2e}"
        )
    return "\n".join(lines)
