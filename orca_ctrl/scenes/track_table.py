"""The wire-track results table of issue 3 (docs/control.md), generated, never typed.

    python -m orca_ctrl.scenes.track_table [--cycles N] [--workers N] [--json FILE]
                                           [--write docs/control.md] [--bench]

Grid: h in {5, 15, 35} W/(m^2 K) x amplitude 1-3 % and 1-1.2 % x matrix k in
{0.28, 0.65} W/(m K) x standard vs variable PI x strain vs self-sensing resistance;
period 20 s, 2 s contracted, from the cold wire at 5.5 %, filter started at the truth,
strain noise 5e-5, seed 0.  ``cycles`` (default 9 = 180 s) is long enough for the
estimator errors, which scenes.md counts after the first 120 s.

Per configuration: rise times, overshoots and steady errors averaged over cycles
2..N (the first starts from the cold wire at 5.5 % and is not representative; a
never-settled segment counts in ``unsettled``), mean energy per cycle over 2..N, peak
T2 over the run, and the estimator's mean absolute errors after 120 s.
Also the source's estimator test (sigma0 180, h0 30 against 200 / 15), a model
mismatch test (the truth radial, the filter lumped), and the same truth with the filter
on the radial model (estimator ``thermal_model = "radial"``).

``--write FILE`` replaces the text between ``<!-- track-table:begin -->`` and
``<!-- track-table:end -->`` (and, with ``--bench``, between the ``bench-ekf``
markers) in FILE.
"""

from __future__ import annotations

import argparse
import itertools
import json
import re
import sys
from concurrent.futures import ProcessPoolExecutor

import numpy as np

GRID_H = (5.0, 15.0, 35.0)
GRID_AMP = ((1.0, 3.0), (1.0, 1.2))
GRID_K = (0.28, 0.65)
GRID_CTL = ("spi", "vpi")
GRID_SENSING = ("strain", "resistance")


def _mean(vals):
    vals = [v for v in vals if v is not None]
    return float(np.mean(vals)) if vals else None


def summarise(opts: dict, estimator_overrides: dict | None = None) -> dict:
    from orca_ctrl.scenes.wire_track import run_wire_track

    m = run_wire_track(opts, estimator_overrides).metrics
    cyc = m["cycles"][1:] if len(m["cycles"]) > 1 else m["cycles"]
    row = dict(opts)
    unsettled = 0
    for seg in ("heating", "cooling"):
        rises = [c[seg]["rise_time_s"] for c in cyc]
        unsettled += sum(r is None for r in rises)
        row[f"{seg}_rise_s"] = _mean(rises)
        row[f"{seg}_overshoot_pct"] = 100.0 * float(np.mean([c[seg]["overshoot"] for c in cyc]))
        row[f"{seg}_steady_pct"] = 100.0 * float(np.mean([c[seg]["steady_error"] for c in cyc]))
    row["unsettled"] = unsettled
    row["energy_J_per_cycle"] = float(np.mean([c["energy_J"] for c in cyc]))
    row["T2_peak_C"] = float(max(c["T2_max_C"] for c in m["cycles"]))
    e = m["estimator"]
    for k in ("T1", "T2", "sigma", "h", "eps"):
        row[f"est_{k}_mean"] = e[k]["mean_abs"]
        row[f"est_{k}_max"] = e[k]["max_abs"]
    row["wrong_zone_share"] = e["wrong_zone_share"]
    row["gated"] = e["stats"]["gated"]
    row["diverged_ticks"] = e["stats"]["diverged_ticks"]
    return row


def grid(cycles: int) -> list[dict]:
    out = []
    for sensing, h, (lo, hi), k, ctl in itertools.product(GRID_SENSING, GRID_H, GRID_AMP, GRID_K, GRID_CTL):
        out.append(
            {"controller": ctl, "low": lo, "high": hi, "h": h, "k_matrix": k, "sensing": sensing, "cycles": cycles}
        )
    return out


def source_test() -> list[dict]:
    base = {
        "controller": "spi",
        "delay": 120.0,
        "period": 120.0,
        "activation": 36.0,
        "low": 1.0,
        "high": 3.0,
        "cycles": 2,
        "sigma0_estimate": 180.0,
        "h0_estimate": 30.0,
    }
    return [dict(base, sensing="strain"), dict(base, sensing="resistance")]


def mismatch_test(cycles: int) -> list[dict]:
    """The truth radial (t_M = 1 mm, 4 + 32 cells), the filter lumped: model mismatch."""
    return [
        {
            "controller": ctl,
            "low": 1.0,
            "high": 3.0,
            "h": 15.0,
            "k_matrix": 0.28,
            "sensing": sensing,
            "cycles": cycles,
            "model": "radial",
        }
        for sensing in GRID_SENSING
        for ctl in GRID_CTL
    ]


def _summarise_job(job: tuple[dict, dict | None]) -> dict:
    return summarise(*job)


def _f(v, fmt="{:.2f}"):
    return "–" if v is None else fmt.format(v)


def _rows_md(rows: list[dict], lines: list[str], with_sensing: bool = False) -> None:
    lines.append(
        ("| sensing " if with_sensing else "")
        + "| h | ref % | k | ctl | rise heat s | rise cool s | over heat % | over cool % | steady heat % "
        "| steady cool % | E/cycle J | peak T2 °C | err T1 °C | err T2 °C | err σ MPa | err h | err ε % | wrong zone |"
    )
    lines.append(
        ("|---" if with_sensing else "") + "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
    )
    for r in rows:
        uns = f" ({r['unsettled']} unsettled)" if r["unsettled"] else ""
        lines.append(
            (f"| {r['sensing']} " if with_sensing else "")
            + f"| {r['h']:g} | {r['low']:g}–{r['high']:g} | {r['k_matrix']:g} | {r['controller']}{uns} "
            f"| {_f(r['heating_rise_s'])} | {_f(r['cooling_rise_s'])} "
            f"| {_f(r['heating_overshoot_pct'], '{:.3f}')} | {_f(r['cooling_overshoot_pct'], '{:.3f}')} "
            f"| {_f(r['heating_steady_pct'], '{:.3f}')} | {_f(r['cooling_steady_pct'], '{:.3f}')} "
            f"| {r['energy_J_per_cycle']:.2f} | {r['T2_peak_C']:.1f} "
            f"| {_f(r['est_T1_mean'])} | {_f(r['est_T2_mean'])} | {_f(r['est_sigma_mean'])} | {_f(r['est_h_mean'])} "
            f"| {_f(None if r['est_eps_mean'] is None else 100 * r['est_eps_mean'], '{:.4f}')} "
            f"| {_f(r['wrong_zone_share'], '{:.3f}')} |"
        )


def markdown(
    rows: list[dict], src: list[dict], mism: list[dict] | None = None, radial: list[dict] | None = None
) -> str:
    lines = []
    for sensing in GRID_SENSING:
        lines.append(
            f"\n**Measurement: {sensing}**"
            + (" (self-sensing V/I, 0.1 V probe floor)" if sensing == "resistance" else "")
            + "\n"
        )
        _rows_md([r for r in rows if r["sensing"] == sensing], lines)
    lines.append(
        "\n**The source's estimator test** (delay 120 s, 36 s at 1 %, period 120 s at 3 %, standard PI, "
        "filter started at σ 180 MPa / h 30 against 200 / 15; errors after 120 s: mean / max)\n"
    )
    lines.append("| measurement | T1 °C | T2 °C | σ MPa | h W/(m²K) | ε % | wrong zone |")
    lines.append("|---|---|---|---|---|---|---|")
    for r in src:
        lines.append(
            f"| {r['sensing']} | {_f(r['est_T1_mean'])} / {_f(r['est_T1_max'])} "
            f"| {_f(r['est_T2_mean'])} / {_f(r['est_T2_max'])} "
            f"| {_f(r['est_sigma_mean'])} / {_f(r['est_sigma_max'])} "
            f"| {_f(r['est_h_mean'])} / {_f(r['est_h_max'])} "
            f"| {_f(100 * r['est_eps_mean'], '{:.4f}')} / {_f(100 * r['est_eps_max'], '{:.3f}')} "
            f"| {_f(r['wrong_zone_share'], '{:.3f}')} |"
        )
    if mism:
        lines.append("\n**Model mismatch**: the truth radial (4 + 32 cells), the filter lumped (h = 15, 1–3 %)\n")
        _rows_md(mism, lines, with_sensing=True)
    if radial:
        lines.append(
            "\n**The radial filter on the radial truth**: the same truth, the filter on the radial model "
            "(1 + 6 cells; h = 15, 1–3 %)\n"
        )
        _rows_md(radial, lines, with_sensing=True)
    return "\n".join(lines) + "\n"


def bench_markdown(b: dict) -> str:
    return (
        "\n| figure | value |\n|---|---|\n"
        f"| orca tick (estimator + zone logic + controller in the loop's compiled tick, the default service), median | {b['orca_tick_us_median']:.2f} µs |\n"
        f"| orca tick, p99 | {b['orca_tick_us_p99']:.2f} µs |\n"
        f"| orca tick through the Python wrappers (the stage-by-stage tick of the hardware rigs), median / p99 | "
        f"{b['orca_tick_wrapped_us_median']:.2f} / {b['orca_tick_wrapped_us_p99']:.2f} µs |\n"
        f"| EKF kernel alone, median | {b['ekf_step_us_median']:.2f} µs |\n"
        f"| FilterPy ExtendedKalmanFilter, same model and maths, median | {b['filterpy_step_us_median']:.1f} µs |\n"
        f"| speed-up (FilterPy / orca tick; / the wrapped tick) | {b['speedup']:.1f}×; {b['speedup_wrapped']:.1f}× |\n"
        f"| Jacobian, forward differences (6 extra f: R_el's and eps's columns are zero), median | {b['jacobian_forward_us_median']:.2f} µs |\n"
        f"| Jacobian, central differences (12 extra f), median | {b['jacobian_central_us_median']:.2f} µs |\n"
        f"| forward vs central (steps/10), relative Frobenius error: median / p95 / max | "
        f"{b['jacobian_rel_err_median']:.1e} / {b['jacobian_rel_err_p95']:.1e} / {b['jacobian_rel_err_max']:.1e} |\n"
    )


def _replace(text: str, name: str, body: str) -> str:
    pat = re.compile(rf"(<!-- {name}:begin -->\n).*?(<!-- {name}:end -->)", re.DOTALL)
    if not pat.search(text):
        raise SystemExit(f"markers <!-- {name}:begin/end --> not found")
    return pat.sub(lambda m: m.group(1) + body + m.group(2), text)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=9, help="periods per run [2, 100] (default 9 = 180 s)")
    ap.add_argument("--workers", type=int, default=2, help="processes [1, 64]")
    ap.add_argument("--json", default=None, help="also write the rows as JSON here")
    ap.add_argument("--write", default=None, help="replace the marked sections of this Markdown file")
    ap.add_argument("--bench", action="store_true", help="also run bench ekf (alone, after the grid)")
    a = ap.parse_args(argv)
    if not 2 <= a.cycles <= 100:
        print(f"error: --cycles must be in [2, 100] (got {a.cycles})", file=sys.stderr)
        return 2
    if not 1 <= a.workers <= 64:
        print(f"error: --workers must be in [1, 64] (got {a.workers})", file=sys.stderr)
        return 2
    g, mm, st = grid(a.cycles), mismatch_test(a.cycles), source_test()
    from orca_ctrl.estimator import RADIAL_FILTER  # the radial-truth rows' second filter

    jobs = [(o, None) for o in g + mm + st] + [(o, RADIAL_FILTER) for o in mm]
    with ProcessPoolExecutor(max_workers=a.workers) as ex:
        out = list(ex.map(_summarise_job, jobs))
    n1, n2, n3 = len(g), len(g) + len(mm), len(g) + len(mm) + len(st)
    rows, mism, src, radial = out[:n1], out[n1:n2], out[n2:n3], out[n3:]
    md = markdown(rows, src, mism, radial)
    print(md)
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"rows": rows, "mismatch": mism, "source_test": src, "radial_filter": radial}, fh, indent=1)
    bench_md = None
    if a.bench:
        from orca_ctrl.bench.ekf import bench_ekf

        b = bench_ekf()
        bench_md = bench_markdown(b)
        print(bench_md)
    if a.write:
        with open(a.write) as fh:
            text = fh.read()
        text = _replace(text, "track-table", md)
        if bench_md:
            text = _replace(text, "bench-ekf", bench_md)
        with open(a.write, "w") as fh:
            fh.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
