"""The benchmark sections of the design-study page, written from the JSON the benchmark
commands print (``python -m sim_plant.sweep.bench accuracy|grid --json-out FILE``): the
page's numbers are the command's, never typed in.

Accuracy figures are deterministic (a test recomputes the worst points); timings are
measurements of one run on a shared machine, published with the load they ran under.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

ACCURACY_FILE, GRID_FILE = "bench_accuracy.json", "bench_grid.json"
T2_KEYS = ("T2_after_activation_C_abs_C", "T2_after_holding_C_abs_C", "T2_after_deactivation_C_abs_C")
RANKED_REL = ("activation_energy_J_rel", "activation_time_s_rel", "deactivation_time_s_rel", "reset_time_s_rel")
TARGET_S = 60.0  # the full grid's wall-time target on two workers


def load_bench(folder: str | Path) -> dict[str, Any]:
    """The published benchmark JSONs in ``folder`` (each optional)."""
    out = {}
    for key, name in (("accuracy", ACCURACY_FILE), ("grid", GRID_FILE)):
        p = Path(folder) / name
        if p.exists():
            out[key] = json.loads(p.read_text())
    return out


def _pct(x: float | None) -> str:
    from .summary import g

    return "–" if x is None else g(100 * x, 2) + " %"


def _c(x: float | None) -> str:
    from .summary import g

    return "–" if x is None else g(x, 2)


def _span(v: list[float], nd: int = 3) -> str:
    from .summary import g

    lo, hi = g(min(v), nd), g(max(v), nd)
    return lo if lo == hi else f"{lo}–{hi}"


def _row(acc: dict, ns: int, dt: float) -> dict | None:
    return next((r for r in acc["rows"] if r["n_sheath"] == ns and r["dt_s"] == dt), None)


def mesh_step_markdown(acc: dict[str, Any], default: tuple[int, float], grid_runs: int) -> str:
    from .summary import g

    ref = acc["reference"]
    ref_row = _row(acc, ref["n_sheath"], ref["dt_s"])
    d = _row(acc, *default)
    lines = [
        (
            f"Command: `python -m sim_plant.sweep.bench accuracy --points {acc['points']} --seed {acc['seed']} "
            f"--json-out docs/design-study/{ACCURACY_FILE}` ({acc['points']} random grid points, each run at every "
            f"setting; the reference is {ref['n_sheath']} cells, {g(1e3 * ref['dt_s'])} ms). On the reference the "
            f"full grid ({grid_runs} runs) costs {g(ref_row['cpu_ms_per_run'])} ms of CPU per run, "
            f"{g(grid_runs * ref_row['cpu_ms_per_run'] / 1e3 / 2)} s on two idle cores."
        ),
        "",
        (
            "| n_sheath, dt | CPU per run (× ref.) | activation energy rel. median / p95 / max | activation time max | "
            "deactivation time p95 / max | reset time max | T2 metrics max abs [°C] | "
            "holding energy p95 rel. / max abs [J] |"
        ),
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in acc["rows"]:
        is_ref = (r["n_sheath"], r["dt_s"]) == (ref["n_sheath"], ref["dt_s"])
        is_def = (r["n_sheath"], r["dt_s"]) == tuple(default)
        name = f"{r['n_sheath']}, {g(1e3 * r['dt_s'])} ms" + (
            " (reference)" if is_ref else " (default)" if is_def else ""
        )
        cost = f"{g(r['cpu_ms_per_run'], 2)} ms ({g(r['speedup_vs_reference'], 2)}×)"
        if is_ref:
            cells = [name, cost] + ["–"] * 6
        else:
            ae, at, de, re_ = (r[k] for k in RANKED_REL)
            he, ha = r["holding_energy_J_rel"], r["holding_energy_J_abs_J"]
            cells = [
                name,
                cost,
                f"{_pct(ae['median'])} / {_pct(ae['p95'])} / {_pct(ae['max'])}",
                _pct(at["max"]),
                f"{_pct(de['p95'])} / {_pct(de['max'])}",
                _pct(re_["max"]),
                _c(max(r[k]["max"] for k in T2_KEYS)),
                f"{_pct(he['p95'])} / {_c(ha['max'])}",
            ]
        if is_def:
            cells = [f"**{c}**" for c in cells]
        lines.append("| " + " | ".join(cells) + " |")
    if d is not None:
        worst = max(d[k]["max"] for k in RANKED_REL)
        lines += [
            "",
            (
                f"At the default ({d['n_sheath']} cells, {g(1e3 * d['dt_s'])} ms) every energy and time but "
                f"the holding energy stays within {_pct(worst)} of the reference and the sheath temperatures within "
                f"{_c(max(d[k]['max'] for k in T2_KEYS))} °C, at {g(d['speedup_vs_reference'], 2)}× less CPU. "
                f"Holding energy: p95 {_pct(d['holding_energy_J_rel']['p95'])}, at most "
                f"{_c(d['holding_energy_J_abs_J']['max'])} J."
            ),
        ]
        fine = _row(acc, default[0], default[1] / 2)
        if fine is not None:
            lines[-1] += (
                f" At half the step ({g(1e3 * fine['dt_s'])} ms, {g(fine['speedup_vs_reference'], 2)}× less "
                f"CPU than the reference) it is p95 {_pct(fine['holding_energy_J_rel']['p95'])}, at most "
                f"{_c(fine['holding_energy_J_abs_J']['max'])} J."
            )
    return "\n".join(lines)


def grid_markdown(b: dict[str, Any]) -> str:
    from .summary import g

    lines = [
        (
            f"Command: `python -m sim_plant.sweep.bench grid --repeat {b.get('repeat', 1)} --json-out "
            f"docs/design-study/{GRID_FILE}` ({b['runs']} runs a grid, {b['n_sheath']} cells, "
            f"{g(1e3 * b['dt_s'])} ms, {b['cpus']} CPUs). Each row is one full grid from an empty table; "
            "`worker CPU` is the CPU time the workers spent in the sweep, `CPU share` that time over wall time × "
            "workers: how much of a core each worker got on the shared machine."
        ),
        "",
        (
            "| workers | sweep wall [s] | runs/s | worker CPU [s] | CPU share | cluster start [s] | compile [s] | "
            "load before |"
        ),
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in b["rows"]:
        share = r["worker_cpu_s"] / (r["wall_s"] * r["workers"]) if r["worker_cpu_s"] is not None else None
        lines.append(
            f"| {r['workers']} | {g(r['wall_s'])} | {g(r['runs_per_s'])} | {_c(r['worker_cpu_s'])} | "
            f"{_c(share)} | {_c(r['cluster_start_s'])} | {_c(r['compile_s'])} | "
            f"{_c(r['loadavg_1min_before'])} |"
        )
    walls = {
        w: [r["wall_s"] for r in b["rows"] if r["workers"] == w] for w in sorted({r["workers"] for r in b["rows"]})
    }
    cpu = [r["worker_cpu_s"] for r in b["rows"] if r["worker_cpu_s"] is not None]
    text = "; ".join(f"{_span(v)} s on {w} worker{'s' if w > 1 else ''}" for w, v in walls.items())
    worst = max(max(v) for v in walls.values())
    load = [r["loadavg_1min_before"] for r in b["rows"]]
    lines += [
        "",
        f"Full grid: {text}, {'within' if worst <= TARGET_S else 'over'} the {g(TARGET_S)} s target "
        f"(cluster start and compile apart), at a 1-minute load average of {_span(load, 2)} before the grid "
        f"on {b['cpus']} CPUs. The grid is {_span(cpu)} CPU-seconds of work "
        "whichever number of workers runs it"
        + (
            f"; best 1-worker over best 2-worker wall time: {g(b['speedup_2_over_1'], 3)}×"
            if b.get("speedup_2_over_1")
            else ""
        )
        + ".",
    ]
    return "\n".join(lines)
