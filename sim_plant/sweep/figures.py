"""Figures and the generated design summary of a sweep table.

The source's views: maps over (k_m, R_c) (R_c on a log axis) of each metric, one
panel per (t_M, h) and one PNG per remaining combination (t_H, T_0), with the
realistic contact band 1-4e-3 K m^2/W marked.  ``summary_markdown`` derives the
design lessons (which thickness, how much conductivity helps, when a better
interface hurts, where the sheath overheats) from the table itself: every number in
it is computed here, none is typed in.
"""
from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq

from .grid import REALISTIC_RC, SCENE_GRIDS

X, Y = "k_matrix", "rc"
PANEL_ROWS, PANEL_COLS = "thickness_mm", "h"
# Axis names as an engineer reads them (symbol, unit).
LABELS = {
    "k_matrix": "matrix conductivity k_m [W/(m K)]", "rc": "contact resistance R_c [K m²/W]",
    "h": "convection h [W/(m² K)]", "hold_s": "hold t_H [s]", "thickness_mm": "sheath thickness t_M [mm]",
    "t0": "start temperature T_0 [°C]", "sigma": "stress σ [MPa]", "voltage": "pulse voltage V [V]",
    "period": "period [s]",
}
SHORT = {"k_matrix": ("k_m", "W/(m K)"), "rc": ("R_c", "K m²/W"), "h": ("h", "W/(m² K)"), "hold_s": ("t_H", "s"),
         "thickness_mm": ("t_M", "mm"), "t0": ("T_0", "°C"), "sigma": ("σ", "MPa"), "voltage": ("V", "V"),
         "period": ("period", "s")}
# metric -> (physical name, unit, quantity).  Maps of one quantity share one colour range.
METRICS = {
    "activation_energy_J": ("activation energy (2 V until T1 = A_f*)", "J", "activation energy"),
    "activation_time_s": ("activation time (2 V until T1 = A_f*)", "s", "activation time"),
    "T2_after_activation_C": ("sheath mean temperature T2 at the end of activation", "°C", "sheath temperature"),
    "holding_energy_J": ("holding energy (A_H law over t_H)", "J", "holding energy"),
    "T2_after_holding_C": ("sheath mean temperature T2 at the end of the hold", "°C", "sheath temperature"),
    "deactivation_time_s": ("deactivation time (power off until T1 = M_f*)", "s", "deactivation time"),
    "T2_after_deactivation_C": ("sheath mean temperature T2 at the end of deactivation", "°C", "sheath temperature"),
    "reset_time_s": ("reset time (T1 from M_f* to M_f)", "s", "reset time"),
    "actuation_time_s": ("actuation time", "s", "actuation time"),
    "max_heating_rate_C_per_s": ("largest heating rate", "°C/s", "heating rate"),
    "energy_J": ("pulse energy", "J", "pulse energy"),
    "cooling_time_s": ("cooling time", "s", "cooling time"),
    # wire-cycles, at the periodic steady state
    "energy_per_cycle_J": ("energy per cycle at the periodic steady state", "J", "energy per cycle"),
    "max_cycle_rate_per_min": ("fastest sustainable cycle rate", "cycles/min", "cycle rate"),
    "min_period_s": ("shortest sustainable period", "s", "period"),
    "T2_max_C": ("highest sheath mean temperature T2 of the steady cycle", "°C", "sheath temperature"),
    "T2_start_C": ("sheath mean temperature T2 at the start of the steady cycle", "°C", "sheath temperature"),
    "cycles_to_steady": ("cycles to the periodic steady state", "cycles", "cycles"),
}
# the maps drawn of a wire-cycles table (the rest of its columns are in the table)
CYCLES_MAPS = ("energy_per_cycle_J", "max_cycle_rate_per_min", "min_period_s", "deactivation_time_s",
               "holding_energy_J", "T2_max_C", "T2_start_C", "cycles_to_steady")
# colours with one meaning on every figure of the study (front.py uses the same)
COLOR_BAND = "#e66100"       # realistic contact band edges
COLOR_PLATEAU = "#c2a5cf"    # the insulated-wire plateau at the highest R_c
COLOR_HOT = "#d7191c"        # overheating contour
# the field whose M_f* contour marks overheating, per scene, and the metrics it bears on
OVERHEAT_FIELD = {"wire-cycle": "T2_after_holding_C", "wire-cycles": "T2_max_C"}
NOT_AFFECTED = {"activation_energy_J", "activation_time_s", "T2_after_activation_C"}   # before the hold


UNITS = {"_J": "J", "_s": "s", "_C": "°C", "_C_per_s": "°C/s"}


def metric_label(metric: str) -> str:
    name, unit, _ = METRICS.get(metric, (metric, _unit(metric), metric))
    return f"{name} [{unit}]" if unit else name


def load(path: str | Path) -> dict[str, np.ndarray]:
    """Columns as numpy arrays; nulls of numeric columns become NaN."""
    t = pq.read_table(path)
    cols = {}
    for name in t.column_names:
        c = t.column(name)
        if c.type in ("double", "float", "int32", "int64"):
            cols[name] = np.array([np.nan if v is None else v for v in c.to_pylist()], dtype=float)
        else:
            cols[name] = np.array(c.to_pylist(), dtype=object)
    return cols


def _unit(metric: str) -> str:
    for suf in ("_C_per_s", "_J", "_s", "_C"):
        if metric.endswith(suf):
            return UNITS[suf]
    return ""


def _edges_log(v: np.ndarray) -> np.ndarray:
    lv = np.log10(v)
    mid = 0.5 * (lv[1:] + lv[:-1])
    first = lv[0] - (mid[0] - lv[0]) if len(lv) > 1 else lv[0] - 0.5
    last = lv[-1] + (lv[-1] - mid[-1]) if len(lv) > 1 else lv[-1] + 0.5
    return 10 ** np.concatenate([[first], mid, [last]])


def _edges_lin(v: np.ndarray) -> np.ndarray:
    if len(v) == 1:
        return np.array([v[0] - 0.1, v[0] + 0.1])
    mid = 0.5 * (v[1:] + v[:-1])
    return np.concatenate([[v[0] - (mid[0] - v[0])], mid, [v[-1] + (v[-1] - mid[-1])]])


def _scene(cols: dict[str, np.ndarray]) -> str:
    scenes = set(cols["scene"].tolist()) if "scene" in cols else {"wire-cycle"}
    if len(scenes) != 1:
        raise ValueError(f"table holds more than one scene: {sorted(scenes)}")
    return scenes.pop()


def _uniq(a: np.ndarray) -> np.ndarray:
    return np.unique(a[np.isfinite(a)])


def _facet_tag(file_axes: list[str], combo) -> str:
    return ", ".join(f"{SHORT[a][0]} = {v:g} {SHORT[a][1]}" + (" (back to back)" if a == "period" and v == 0 else "")
                     for a, v in zip(file_axes, combo))


def colour_ranges(tables: list[dict[str, np.ndarray]]) -> dict[str, tuple[float, float]]:
    """quantity -> (lo, hi) over every finite value of every metric of that quantity in ``tables``:
    one colour range per quantity on every panel and every figure."""
    out: dict[str, tuple[float, float]] = {}
    for cols in tables:
        for metric, (_, _, quantity) in METRICS.items():
            if metric not in cols:
                continue
            v = np.asarray(cols[metric], float)
            v = v[np.isfinite(v)]
            if metric == "holding_energy_J":
                v = v[v > 0]            # t_H = 0 holds nothing: not part of the holding-energy scale
            if v.size:
                lo, hi = out.get(quantity, (math.inf, -math.inf))
                out[quantity] = (min(lo, float(v.min())), max(hi, float(v.max())))
    return out


def _grid(cols, sel, metric, rows_v, cols_v, xs, ys) -> np.ndarray:
    Z = np.full((len(rows_v), len(cols_v), len(ys), len(xs)), np.nan)
    for i, rv in enumerate(rows_v):
        for j, cv in enumerate(cols_v):
            m = sel & (cols[PANEL_ROWS] == rv) & (cols[PANEL_COLS] == cv)
            for x, y, z in zip(cols[X][m], cols[Y][m], np.asarray(cols[metric][m], float)):
                Z[i, j, np.searchsorted(ys, y), np.searchsorted(xs, x)] = z
    return Z


def map_jobs(cols: dict[str, np.ndarray], out: Path, ranges: dict[str, tuple[float, float]],
             metrics: list[str] | None = None, dpi: int = 100, prefix: str = "") -> list[dict[str, Any]]:
    """One job (a PNG) per metric and facet combination of the axes beyond the four on a map."""
    scene = _scene(cols)
    axes = list(SCENE_GRIDS[scene].axes)
    xs, ys = _uniq(cols[X]), _uniq(cols[Y])
    if len(xs) < 2 or len(ys) < 2:
        raise ValueError("figures need at least two values of k_matrix and of rc")
    rows_v, cols_v = _uniq(cols[PANEL_ROWS]), _uniq(cols[PANEL_COLS])
    file_axes = [a for a in axes if a not in (X, Y, PANEL_ROWS, PANEL_COLS) and len(_uniq(cols[a])) > 1]
    combos = [()] if not file_axes else list(np.array(np.meshgrid(*[_uniq(cols[a]) for a in file_axes],
                                                                  indexing="ij")).reshape(len(file_axes), -1).T)
    hot_field = OVERHEAT_FIELD.get(scene)
    if metrics is None:
        metrics = list(CYCLES_MAPS if scene == "wire-cycles" else SCENE_GRIDS[scene].metrics)
    jobs = []
    for metric in metrics:
        for combo in combos:
            sel = np.ones(len(cols[X]), bool)
            for a, v in zip(file_axes, combo):
                sel &= cols[a] == v
            vals = np.asarray(cols[metric][sel], float)
            fin = vals[np.isfinite(vals)]
            if fin.size == 0 or (metric == "holding_energy_J" and np.all(fin == 0)):
                continue        # nothing to show (no reset from 56 degC; no hold at t_H = 0)
            sig = _uniq(cols["sigma"][sel]) if "sigma" in cols else np.array([])
            mf_star = hot = None
            if hot_field and hot_field in cols and metric not in NOT_AFFECTED and len(sig) == 1:
                from ..actuator import Actuator
                mf_star = Actuator(sigma=float(sig[0])).M_f_star
                hot = _grid(cols, sel, hot_field, rows_v, cols_v, xs, ys)
            quantity = METRICS.get(metric, (metric, "", metric))[2]
            lo, hi = ranges.get(quantity, (float(fin.min()), float(fin.max())))
            name = prefix + metric + "".join(f"__{a}_{v:g}" for a, v in zip(file_axes, combo)) + ".png"
            jobs.append({"Z": _grid(cols, sel, metric, rows_v, cols_v, xs, ys), "hot": hot, "hot_field": hot_field,
                         "xs": xs, "ys": ys, "rows_v": rows_v, "cols_v": cols_v, "metric": metric, "lo": lo, "hi": hi,
                         "mf_star": mf_star, "tag": _facet_tag(file_axes, combo), "path": str(out / name), "dpi": dpi,
                         "plateau": metric in ("activation_energy_J", "activation_time_s") and scene == "wire-cycle",
                         "scene": scene, "facet": dict(zip(file_axes, (float(v) for v in combo)))})
    return jobs


def draw_jobs(jobs: list[dict[str, Any]], processes: int | None = None) -> list[str]:
    if processes is None:
        processes = (os.cpu_count() or 1) if len(jobs) >= 12 else 1
    if processes > 1:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor
        # spawn, not fork: the caller may hold threads (a Dask client) that fork would copy mid-state.
        with ProcessPoolExecutor(processes, mp_context=multiprocessing.get_context("spawn")) as ex:
            return list(ex.map(_draw, jobs))
    return [_draw(j) for j in jobs]


def make_figures(table: str | Path, out_dir: str | Path, dpi: int = 100,
                 metrics: list[str] | None = None, processes: int | None = None,
                 ranges: dict[str, tuple[float, float]] | None = None) -> dict[str, Any]:
    """PNG maps of every metric for every facet combination, ``summary.md`` and ``index.md``
    (and, for a wire-cycles table, ``front.png`` and ``front.md``).

    The maps are drawn in ``processes`` spawned processes (default: one per CPU for
    a dozen maps or more): matplotlib is single-threaded and a thesis grid makes 43.
    """
    cols = load(table)
    scene = _scene(cols)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    jobs = map_jobs(cols, out, ranges or colour_ranges([cols]), metrics, dpi)
    pngs = draw_jobs(jobs, processes)
    extra = {}
    if scene == "wire-cycles" and np.any(cols["period"] == 0.0):
        from . import front as F
        extra["front_png"] = F.plot_front(cols, out / "front.png")
        (out / "front.md").write_text(F.front_markdown(cols))
        extra["front_md"] = str(out / "front.md")
    summary = out / "summary.md"
    summary.write_text(summary_markdown(cols, scene))
    (out / "index.md").write_text(index_markdown({scene: jobs}, out))
    return {"dir": str(out), "pngs": len(pngs), "files": pngs, "summary": str(summary),
            "index": str(out / "index.md"), **extra}


def index_markdown(jobs_by_scene: dict[str, list[dict[str, Any]]], out: Path, intro: str = "") -> str:
    """The index page: every map, grouped by quantity, with what it shows and its facet."""
    lines = ["# Design-study maps", "",
             "Generated with the maps by `sim_plant.sweep.figures` (regenerate: see "
             "[design-study.md](../design-study.md#reproduce)). Each map is a grid of panels, rows sheath "
             "thickness t_M, columns convection h; inside a panel matrix conductivity k_m runs across and "
             "contact resistance R_c (log) up. Orange lines: the realistic contact band edges, labelled; red "
             "line: the overheating contour (sheath mean temperature T2 = M_f*) wherever it crosses the panel; "
             "the numbers in the band-edge rows are the cell values; grey: no value (never reached). One colour "
             "range per quantity on every map.", ""]
    if intro:
        lines += [intro, ""]
    for scene, jobs in jobs_by_scene.items():
        lines += [f"## {scene}", ""]
        by_metric: dict[str, list[dict]] = {}
        for j in jobs:
            by_metric.setdefault(j["metric"], []).append(j)
        for metric, js in by_metric.items():
            lines.append(f"- **{metric_label(metric)}**: " + ", ".join(
                f"[{j['tag'] or 'all'}]({Path(j['path']).relative_to(out).as_posix()})" for j in js))
        lines.append("")
    return "\n".join(lines) + "\n"


def _log_ticks(lo: float, hi: float) -> list[float]:
    """1-2-5 ticks inside [lo, hi], with the two ends, so a log colour bar has several labelled values."""
    ticks = [m * 10.0 ** e for e in range(math.floor(math.log10(lo)) - 1, math.ceil(math.log10(hi)) + 1)
             for m in (1, 2, 5) if lo <= m * 10.0 ** e <= hi]
    ends = [e for e in (lo, hi) if all(abs(math.log10(e / t)) > 0.1 for t in ticks)]
    return sorted(set([*ticks, *ends]))


def _draw(job: dict[str, Any]) -> str:
    """One PNG: a (k_m, R_c) map per (t_M, h) panel, one colour scale per quantity."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm, Normalize
    from matplotlib.ticker import FixedLocator, FuncFormatter

    Z, xs, ys, metric, mf_star = job["Z"], job["xs"], job["ys"], job["metric"], job["mf_star"]
    rows_v, cols_v, lo, hi = job["rows_v"], job["cols_v"], job["lo"], job["hi"]
    xe, ye = _edges_lin(xs), _edges_log(ys)
    log = lo > 0 and hi / lo > 20
    norm = LogNorm(lo, hi) if log else Normalize(lo, hi if hi > lo else lo + 1)
    fig, axs = plt.subplots(len(rows_v), len(cols_v), figsize=(3.1 * len(cols_v) + 1.5, 2.6 * len(rows_v) + 1.0),
                            squeeze=False, sharex=True, sharey=True)
    # Fixed margins: constrained_layout costs ~1 s a figure, and 40+ figures make a sweep.
    fig.subplots_adjust(left=0.1, right=0.83, bottom=0.09, top=0.84, wspace=0.08, hspace=0.32)
    cmap = plt.get_cmap("viridis")
    mesh = None
    band_rows = [i for i, y in enumerate(ys) if any(abs(y / b - 1) < 1e-9 for b in REALISTIC_RC)]
    for i, rv in enumerate(rows_v):
        for j, cv in enumerate(cols_v):
            ax, z = axs[i, j], Z[i, j]
            mesh = ax.pcolormesh(xe, ye, np.ma.masked_invalid(z), norm=norm, cmap=cmap, shading="flat")
            ax.set_yscale("log")
            ax.set_facecolor("0.85")            # grey = no value (never reached)
            if job["hot"] is not None:
                zh = job["hot"][i, j]
                if np.isfinite(zh).any() and np.nanmin(zh) < mf_star < np.nanmax(zh):
                    ax.contour(xs, ys, zh, levels=[mf_star], colors=COLOR_HOT, linewidths=1.6)
            # the band's edges drawn on the outer boundaries of its edge rows, so the values printed
            # in those rows stay readable; the label names the R_c of the row
            for r, side, lab in ((band_rows[0], 0, "low"), (band_rows[-1], 1, "high")) if band_rows else ():
                ax.axhline(ye[r + side], color=COLOR_BAND, lw=1.4)
                if j == len(cols_v) - 1:
                    ax.text(xe[-1], ys[r], f" {lab} edge\n R_c {ys[r]:.0e}".replace("e-0", "e-"), color=COLOR_BAND,
                            fontsize=6, va="center", ha="left", clip_on=False, linespacing=0.9)
            value_rows = list(band_rows)
            if job["plateau"]:
                ax.axhline(ye[-2], color=COLOR_PLATEAU, lw=1.6, ls="--")
                value_rows.append(len(ys) - 1)
                if j == len(cols_v) - 1:
                    ax.text(xe[-1], ys[-1], f" plateau\n R_c {ys[-1]:.0e}".replace("e-0", "e-"), color=COLOR_PLATEAU,
                            fontsize=6, va="center", ha="left", clip_on=False, linespacing=0.9)
            for r in value_rows:                # the values at the band edges (and the plateau), in the cells
                for c_, x in enumerate(xs):
                    v = z[r, c_]
                    if np.isfinite(v):
                        lum = np.dot(cmap(norm(v))[:3], (0.299, 0.587, 0.114))
                        ax.text(x, ys[r], f"{v:.3g}", fontsize=5.2, ha="center", va="center",
                                color="k" if lum > 0.5 else "w")
            ax.set_title(f"t_M = {rv:g} mm, h = {cv:g} W/(m² K)", fontsize=8)
            if i == len(rows_v) - 1:
                ax.set_xlabel(LABELS[X], fontsize=7)
            if j == 0:
                ax.set_ylabel(LABELS[Y], fontsize=7)
            ax.tick_params(labelsize=7)
    notes = [f"orange: the realistic contact band R_c {REALISTIC_RC[0]:g}–{REALISTIC_RC[1]:g} K m²/W, "
             "its edge rows' values printed"]
    if job["hot"] is not None:
        hot_name = METRICS[job["hot_field"]][0]
        notes.append(f"red: {hot_name} = M_f* = {mf_star:.1f} °C (overheating on its low-R_c, high-k_m side)")
    if job["plateau"]:
        notes.append("purple: the highest R_c row, the insulated-wire plateau (values printed)")
    title = metric_label(metric) + (f" — {job['tag']}" if job["tag"] else "")
    fig.suptitle(title + "\n" + "\n".join(notes), fontsize=8.5)
    cax = fig.add_axes([0.89, 0.15, 0.018, 0.66])
    cb = fig.colorbar(mesh, cax=cax)
    cb.set_label(metric_label(metric), fontsize=8)
    if log:
        cb.ax.yaxis.set_major_locator(FixedLocator(_log_ticks(lo, hi)))
        cb.ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:.3g}"))
        cb.ax.yaxis.set_minor_locator(FixedLocator([]))
    cb.ax.tick_params(labelsize=7)
    fig.savefig(job["path"], dpi=job["dpi"])
    plt.close(fig)
    return job["path"]


# -- the generated summary ------------------------------------------------------------

def _fmt(x: float, nd: int = 3) -> str:
    if x is None or not math.isfinite(x):
        return "–"
    return f"{x:.{nd}g}"


def _med(a: np.ndarray) -> float:
    a = a[np.isfinite(a)]
    return float(np.median(a)) if a.size else math.nan


def summary_markdown(cols: dict[str, np.ndarray], scene: str | None = None) -> str:
    scene = scene or _scene(cols)
    n = len(cols["run_id"])
    failed = int(sum(e is not None for e in cols["error"]))
    lines = [f"# Design summary ({scene}, {n} runs, {failed} failed)", "",
             "Generated from the sweep table by `sim_plant.sweep.figures`; every number below is "
             "computed from the table.", ""]
    if scene != "wire-cycle":
        lines.append("Design lessons are derived for the wire-cycle scene only.")
        return "\n".join(lines) + "\n"
    from ..actuator import Actuator
    sig = _uniq(cols["sigma"])
    mfs = {s: Actuator(sigma=float(s)).M_f_star for s in sig}
    ok = np.array([e is None for e in cols["error"]])
    rc, k, tm = cols["rc"], cols["k_matrix"], cols["thickness_mm"]
    band = ok & (rc >= REALISTIC_RC[0] - 1e-12) & (rc <= REALISTIC_RC[1] + 1e-12)
    cold = cols["t0"] == 25.0
    E, tact = cols["activation_energy_J"], cols["activation_time_s"]
    tde, tre = cols["deactivation_time_s"], cols["reset_time_s"]
    T2h = cols["T2_after_holding_C"]
    ks, rcs, tms = _uniq(k), _uniq(rc), _uniq(tm)

    # 1. thickness
    lines += ["## Which thickness", "",
              f"Medians over the realistic contact band (R_c {REALISTIC_RC[0]:g}–{REALISTIC_RC[1]:g}), "
              "all k_m, h, t_H; T_0 = 25 °C unless stated.", "",
              "| t_M [mm] | activation energy [J] | activation time [s] | deactivation time [s] | "
              "reset time [s] | deactivation time from 56 °C [s] | max T2 after holding [°C] |",
              "|---|---|---|---|---|---|---|"]
    best = {}
    for t in tms:
        m = band & (tm == t)
        best[t] = (_med(E[m & cold]), _med(tde[m & cold]) + _med(tre[m & cold]))
        lines.append(f"| {t:g} | {_fmt(_med(E[m & cold]))} | {_fmt(_med(tact[m & cold]))} | "
                     f"{_fmt(_med(tde[m & cold]))} | {_fmt(_med(tre[m & cold]))} | "
                     f"{_fmt(_med(tde[m & ~cold]))} | {_fmt(float(np.nanmax(T2h[m])) if m.any() else math.nan)} |")
    lines += [""]
    for what, i in (("median activation energy", 0), ("median cool-down (deactivation + reset) from 25 °C", 1)):
        v = {t: b[i] for t, b in best.items() if math.isfinite(b[i])}
        if v:
            t_best, lo, hi_ = min(v, key=v.get), min(v.values()), max(v.values())
            spread = hi_ / lo if lo > 0 else math.inf
            t_worst = max(v, key=v.get)
            lines.append(f"- {what}: lowest at t_M = {t_best:g} mm" + (
                f"; all thicknesses within {100 * (spread - 1):.1f} % (no real difference)." if spread < 1.02 else
                f"; t_M = {t_worst:g} mm takes {spread:.2g} times as much."))
    lines.append("")

    # 2. conductivity
    lines += ["## How much conductivity helps", "",
              f"Realistic band, T_0 = 25 °C: median over h and t_H at k_m = {ks[0]:g} vs {ks[-1]:g} W/(m K).", "",
              "| t_M [mm] | deactivation time [s] | reset time [s] | activation energy [J] |", "|---|---|---|---|"]
    for t in tms:
        m0 = band & cold & (tm == t) & (k == ks[0])
        m1 = band & cold & (tm == t) & (k == ks[-1])
        lines.append(f"| {t:g} | {_fmt(_med(tde[m0]))} → {_fmt(_med(tde[m1]))} | "
                     f"{_fmt(_med(tre[m0]))} → {_fmt(_med(tre[m1]))} | {_fmt(_med(E[m0]))} → {_fmt(_med(E[m1]))} |")
    lines.append("")

    # 3. when a better interface hurts
    keys = ["k_matrix", "h", "hold_s", "thickness_mm", "t0", "sigma"]
    groups: dict[tuple, dict[float, int]] = {}
    for i in np.flatnonzero(ok):
        groups.setdefault(tuple(cols[a][i] for a in keys), {})[rc[i]] = i
    ratios, hurt, n_g = [], 0, 0
    ref_rc = min(rcs, key=lambda r: abs(r - REALISTIC_RC[0]))
    for g in groups.values():
        if rcs[0] in g and ref_rc in g:
            e_lo, e_ref = E[g[rcs[0]]], E[g[ref_rc]]
            if math.isfinite(e_lo) and math.isfinite(e_ref) and e_ref > 0:
                n_g += 1
                ratios.append(e_lo / e_ref)
                hurt += e_lo > e_ref
    ratios = np.array(ratios)
    lines += ["## When a better interface hurts", "",
              f"Activation energy at the best contact (R_c = {rcs[0]:g}) against R_c = {ref_rc:g}, "
              f"same k_m, h, t_H, t_M, T_0: higher in {hurt} of {n_g} cases "
              f"({100 * hurt / max(n_g, 1):.0f} %), median ratio {_fmt(_med(ratios))}, "
              f"up to {_fmt(float(ratios.max()) if ratios.size else math.nan)}. A good interface lets the "
              "sheath soak up the heat the wire needs to reach A_f*.", ""]
    lines += [f"| t_M [mm] | k_m [W/(m K)] | E(R_c {rcs[0]:g}) / E(R_c {ref_rc:g}) | "
              f"deactivation time, R_c {rcs[0]:g} / {ref_rc:g} (T_0 = 25 °C) |", "|---|---|---|---|"]

    def ratio(metric, t, kk, t0=None):
        rr = [metric[g[rcs[0]]] / metric[g[ref_rc]] for key, g in groups.items()
              if key[3] == t and key[0] == kk and (t0 is None or key[4] == t0) and rcs[0] in g and ref_rc in g
              and metric[g[ref_rc]] > 0]
        return _med(np.array(rr, float))

    for t in tms:
        for kk in (ks[0], ks[-1]):
            lines.append(f"| {t:g} | {kk:g} | {_fmt(ratio(E, t, kk))} | {_fmt(ratio(tde, t, kk, 25.0))} |")
    lines += ["", "(medians over h, t_H and, for the energy, T_0; a deactivation ratio above 1 means the "
              "better interface also slows the cool-down: the sheath it heated holds the wire warm.)", ""]

    # 4. the high-R_c plateau
    hi = ok & (rc == rcs[-1]) & cold
    e_hi = E[hi][np.isfinite(E[hi])]
    if e_hi.size:
        lines += ["## Highest contact resistance", "",
                  f"At R_c = {rcs[-1]:g} from 25 °C the wire is nearly insulated from the sheath: activation energy "
                  f"{_fmt(float(e_hi.min()), 4)}–{_fmt(float(e_hi.max()), 4)} J over all k_m, h, t_M, t_H "
                  f"(mean {_fmt(float(e_hi.mean()))} J, coefficient of variation "
                  f"{_fmt(float(e_hi.std() / e_hi.mean()), 2)}); activation time median {_fmt(_med(tact[hi]))} s; "
                  f"deactivation time {_fmt(float(np.nanmin(tde[hi])))}–{_fmt(float(np.nanmax(tde[hi])))} s.", ""]

    # 5. overheating
    mf = np.array([mfs.get(s, math.nan) for s in cols["sigma"]])
    # Overheating: the wire heated the sheath past M_f*.  From a warm start (T_0 near or
    # above M_f*) the sheath is there already, so only runs starting below M_f* count.
    starts_cold = cols["t0"] < mf - 1.0
    hot = ok & (T2h >= mf) & starts_cold
    lines += ["## Overheating", "",
              f"A sheath that ends the hold above M_f* ({', '.join(f'{v:.1f} °C at {s:g} MPa' for s, v in mfs.items())}) "
              "cannot let the wire finish its martensitic transformation until the sheath itself has cooled.", "",
              f"Starting below M_f*: T2 after holding >= M_f* in {int(hot.sum())} of {int((ok & starts_cold).sum())} runs "
              f"({100 * hot.sum() / max(int((ok & starts_cold).sum()), 1):.1f} %); highest T2 after holding "
              f"{_fmt(float(np.nanmax(T2h[ok])))} °C.", ""]
    warm_start = ok & ~starts_cold
    if warm_start.any():
        lines += [f"Warm starts (T_0 = {', '.join(f'{v:g}' for v in _uniq(cols['t0'][warm_start]))} °C, within 1 °C "
                  "of M_f* or above) begin with the sheath already at the transformation: median deactivation time "
                  f"{_fmt(_med(tde[warm_start]))} s (range {_fmt(float(np.nanmin(tde[warm_start])))}–"
                  f"{_fmt(float(np.nanmax(tde[warm_start])))} s) against {_fmt(_med(tde[ok & starts_cold]))} s "
                  "from a cold start.", ""]
    if hot.any():
        lines += ["| T_0 [°C] | t_M [mm] | runs with T2 >= M_f* | their R_c range | their k_m range | "
                  "median deactivation time, hot / others [s] |", "|---|---|---|---|---|---|"]
        for t0 in _uniq(cols["t0"][starts_cold]):
            for t in tms:
                m = hot & (cols["t0"] == t0) & (tm == t)
                o = ok & ~hot & (cols["t0"] == t0) & (tm == t)
                if m.any():
                    lines.append(f"| {t0:g} | {t:g} | {int(m.sum())} | {rc[m].min():g}–{rc[m].max():g} | "
                                 f"{k[m].min():g}–{k[m].max():g} | {_fmt(_med(tde[m]))} / {_fmt(_med(tde[o]))} |")
        lines.append("")
    unfinished = ok & ~np.array([bool(f) for f in cols.get("finished", np.ones(n, bool))])
    if unfinished.any():
        lines += [f"{int(unfinished.sum())} runs did not finish the protocol within the time limit "
                  "(their missing metrics are null).", ""]
    return "\n".join(lines) + "\n"
