"""The maps of a sweep table and their index page.

The source's views: maps over (k_m, R_c) (R_c on a log axis) of each metric, one
panel per (t_M, h) and one PNG per remaining combination of the other axes (t_H, T_0
for wire-cycle; t_H for wire-cycles), with the realistic contact band's edges
labelled and their cells' values printed, the overheating contour (T2 = M_f*) on
every map it bears on, and one colour range per quantity across all maps.
``make_figures`` also writes the index, the summary (computed by ``summary``) and,
for a wire-cycles table, the energy / cycle-rate front (``front``).
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq

from .grid import REALISTIC_RC, SCENE_GRIDS
from .png import save_paletted

X, Y = "k_matrix", "rc"
PANEL_ROWS, PANEL_COLS = "thickness_mm", "h"
# Axis names as an engineer reads them (symbol, unit).
LABELS = {
    "k_matrix": "matrix conductivity k_m [W/(m K)]",
    "rc": "contact resistance R_c [K m²/W]",
    "h": "convection h [W/(m² K)]",
    "hold_s": "hold t_H [s]",
    "thickness_mm": "sheath thickness t_M [mm]",
    "t0": "start temperature T_0 [°C]",
    "sigma": "stress σ [MPa]",
    "voltage": "pulse voltage V [V]",
    "period": "period [s]",
}
SHORT = {
    "k_matrix": ("k_m", "W/(m K)"),
    "rc": ("R_c", "K m²/W"),
    "h": ("h", "W/(m² K)"),
    "hold_s": ("t_H", "s"),
    "thickness_mm": ("t_M", "mm"),
    "t0": ("T_0", "°C"),
    "sigma": ("σ", "MPa"),
    "voltage": ("V", "V"),
    "period": ("period", "s"),
}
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
CYCLES_MAPS = (
    "energy_per_cycle_J",
    "max_cycle_rate_per_min",
    "min_period_s",
    "deactivation_time_s",
    "holding_energy_J",
    "T2_max_C",
    "T2_start_C",
    "cycles_to_steady",
)
# colours with one meaning on every figure of the study (front.py uses the same)
COLOR_BAND = "#e66100"  # realistic contact band edges
COLOR_PLATEAU = "#c2a5cf"  # the insulated-wire plateau at the highest R_c
COLOR_HOT = "#d7191c"  # overheating contour
# the field whose M_f* contour marks overheating, per scene, and the metrics it bears on
OVERHEAT_FIELD = {"wire-cycle": "T2_after_holding_C", "wire-cycles": "T2_max_C"}
NOT_AFFECTED = {"activation_energy_J", "activation_time_s", "T2_after_activation_C"}  # before the hold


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
    return ", ".join(
        f"{SHORT[a][0]} = {v:g} {SHORT[a][1]}" + (" (back to back)" if a == "period" and v == 0 else "")
        for a, v in zip(file_axes, combo)
    )


SCENE_TITLES = {
    "wire-cycle": "One cycle from a uniform start (wire-cycle)",
    "wire-cycles": "The periodic steady state of repeated cycling (wire-cycles)",
    "wire-pulse": "Open-loop pulse (wire-pulse)",
}


def _scene_tag(cols, scene: str, sel) -> str:
    """What a wire-cycles map shows beyond its facet: the steady cycle and how it was timed."""
    if scene != "wire-cycles":
        return ""
    periods = _uniq(np.asarray(cols["period"], float)[sel])
    if len(periods) != 1:
        return "steady cycle, "
    return "steady cycle, " + ("back to back, " if periods[0] == 0 else f"every {periods[0]:g} s, ")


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
                v = v[v > 0]  # t_H = 0 holds nothing: not part of the holding-energy scale
            if v.size:
                lo, hi = out.get(quantity, (math.inf, -math.inf))
                out[quantity] = (min(lo, float(v.min())), max(hi, float(v.max())))
    return out


def _grid(cols, sel, metric, rows_v, cols_v, xs, ys) -> np.ndarray:
    """(panel row, panel column, R_c, k_m) array of ``metric`` over the rows ``sel``; NaN where no run."""
    Z = np.full((len(rows_v), len(cols_v), len(ys), len(xs)), np.nan)
    idx = tuple(
        np.searchsorted(v, np.asarray(cols[a], float)[sel])
        for a, v in ((PANEL_ROWS, rows_v), (PANEL_COLS, cols_v), (Y, ys), (X, xs))
    )
    Z[idx] = np.asarray(cols[metric], float)[sel]
    return Z


def map_jobs(
    cols: dict[str, np.ndarray],
    out: Path,
    ranges: dict[str, tuple[float, float]],
    metrics: list[str] | None = None,
    dpi: int = 100,
    prefix: str = "",
) -> list[dict[str, Any]]:
    """One job (a PNG) per metric and facet combination of the axes beyond the four on a map."""
    scene = _scene(cols)
    axes = list(SCENE_GRIDS[scene].axes)
    xs, ys = _uniq(cols[X]), _uniq(cols[Y])
    if len(xs) < 2 or len(ys) < 2:
        raise ValueError("figures need at least two values of k_matrix and of rc")
    rows_v, cols_v = _uniq(cols[PANEL_ROWS]), _uniq(cols[PANEL_COLS])
    file_axes = [a for a in axes if a not in (X, Y, PANEL_ROWS, PANEL_COLS) and len(_uniq(cols[a])) > 1]
    combos = (
        [()]
        if not file_axes
        else list(
            np.array(np.meshgrid(*[_uniq(cols[a]) for a in file_axes], indexing="ij")).reshape(len(file_axes), -1).T
        )
    )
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
                continue  # nothing to show (no reset from 56 degC; no hold at t_H = 0)
            sig = _uniq(cols["sigma"][sel]) if "sigma" in cols else np.array([])
            mf_star = hot = None
            if hot_field and hot_field in cols and metric not in NOT_AFFECTED and len(sig) == 1:
                from ..actuator import Actuator

                mf_star = Actuator(sigma=float(sig[0])).M_f_star
                hot = _grid(cols, sel, hot_field, rows_v, cols_v, xs, ys)
            quantity = METRICS.get(metric, (metric, "", metric))[2]
            lo, hi = ranges.get(quantity, (float(fin.min()), float(fin.max())))
            name = prefix + metric + "".join(f"__{a}_{v:g}" for a, v in zip(file_axes, combo)) + ".png"
            jobs.append(
                {
                    "Z": _grid(cols, sel, metric, rows_v, cols_v, xs, ys),
                    "hot": hot,
                    "hot_field": hot_field,
                    "xs": xs,
                    "ys": ys,
                    "rows_v": rows_v,
                    "cols_v": cols_v,
                    "metric": metric,
                    "lo": lo,
                    "hi": hi,
                    "mf_star": mf_star,
                    "tag": _scene_tag(cols, scene, sel) + _facet_tag(file_axes, combo),
                    "path": str(out / name),
                    "dpi": dpi,
                    "plateau": metric in ("activation_energy_J", "activation_time_s") and scene == "wire-cycle",
                    "scene": scene,
                    "facet": dict(zip(file_axes, (float(v) for v in combo))),
                }
            )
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


def make_figures(
    table: str | Path,
    out_dir: str | Path,
    dpi: int = 100,
    metrics: list[str] | None = None,
    processes: int | None = None,
    ranges: dict[str, tuple[float, float]] | None = None,
) -> dict[str, Any]:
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
    return {
        "dir": str(out),
        "pngs": len(pngs),
        "files": pngs,
        "summary": str(summary),
        "index": str(out / "index.md"),
        **extra,
    }


def index_markdown(jobs_by_scene: dict[str, list[dict[str, Any]]], out: Path, intro: str = "") -> str:
    """The index page: every map, grouped by quantity, with what it shows and its facet."""
    lines = [
        "# Design-study maps",
        "",
        (
            "Generated with the maps by `sim_plant.sweep.figures` (regenerate: see "
            "[design-study.md](../design-study.md#reproduce)). Each map is a grid of panels, rows sheath "
            "thickness t_M, columns convection h; inside a panel matrix conductivity k_m runs across and "
            "contact resistance R_c (log) up. Orange lines: the realistic contact band edges, labelled; red "
            "line: the overheating contour (sheath mean temperature T2 = M_f*) wherever it crosses the panel; "
            "the numbers in the band-edge rows are the cell values; grey: no value (never reached). One colour "
            "range per quantity on every map."
        ),
        "",
    ]
    if intro:
        lines += [intro, ""]
    for scene, jobs in jobs_by_scene.items():
        lines += [f"## {SCENE_TITLES.get(scene, scene)}", ""]
        by_metric: dict[str, list[dict]] = {}
        for j in jobs:
            by_metric.setdefault(j["metric"], []).append(j)
        for metric, js in by_metric.items():
            lines.append(
                f"- **{metric_label(metric)}**: "
                + ", ".join(f"[{j['tag'] or 'all'}]({Path(j['path']).relative_to(out).as_posix()})" for j in js)
            )
        lines.append("")
    return "\n".join(lines) + "\n"


def _hot_side(hot: np.ndarray, xs: np.ndarray, ys: np.ndarray, mf_star: float) -> str:
    """Where on this map's panels the overheating field reaches M_f*, read from its cells:
    toward which end of R_c and of k_m the overheating cells lie, against all cells."""
    fin = np.isfinite(hot)
    over = fin & (hot >= mf_star)
    if not over.any():
        return "no design on this map reaches it"
    if over.sum() == fin.sum():
        return "every design on this map reaches it"
    lr = np.broadcast_to(np.log10(ys)[:, None], hot.shape)  # cells (panel row, panel column, R_c, k_m)
    kx = np.broadcast_to(xs[None, :], hot.shape)
    sides = []
    for v, name in ((lr, "R_c"), (kx, "k_m")):
        d = v[over].mean() - v[fin].mean()
        if abs(d) > 1e-9 * max(1.0, abs(v[fin]).max()):
            sides.append(f"{'high' if d > 0 else 'low'}-{name}")
    return f"overheating on its {', '.join(sides)} side" if sides else "overheating where at or above it"


def colour_bar_locator():
    """1-2-5 ticks on a log colour bar (every decade: several labelled values on a bar of one
    to three decades)."""
    from matplotlib.ticker import LogLocator

    return LogLocator(subs=(1.0, 2.0, 5.0), numticks=100)


def _draw(job: dict[str, Any]) -> str:
    """One PNG: a (k_m, R_c) map per (t_M, h) panel, one colour scale per quantity."""
    import matplotlib.pyplot as plt

    fig = figure(job)
    fig.savefig(job["path"], dpi=job["dpi"])
    plt.close(fig)
    save_paletted(job["path"])
    return job["path"]


def figure(job: dict[str, Any]):
    """The matplotlib figure of one map job (``_draw`` saves it); its last axes hold the colour bar."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm, Normalize
    from matplotlib.ticker import FuncFormatter, NullLocator

    Z, xs, ys, metric, mf_star = job["Z"], job["xs"], job["ys"], job["metric"], job["mf_star"]
    rows_v, cols_v, lo, hi = job["rows_v"], job["cols_v"], job["lo"], job["hi"]
    xe, ye = _edges_lin(xs), _edges_log(ys)
    log = lo > 0 and hi / lo > 20
    norm = LogNorm(lo, hi) if log else Normalize(lo, hi if hi > lo else lo + 1)
    fig, axs = plt.subplots(
        len(rows_v),
        len(cols_v),
        figsize=(3.1 * len(cols_v) + 1.5, 2.6 * len(rows_v) + 1.0),
        squeeze=False,
        sharex=True,
        sharey=True,
    )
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
            ax.set_facecolor("0.85")  # grey = no value (never reached)
            if job["hot"] is not None:
                zh = job["hot"][i, j]
                if np.isfinite(zh).any() and np.nanmin(zh) < mf_star < np.nanmax(zh):
                    ax.contour(xs, ys, zh, levels=[mf_star], colors=COLOR_HOT, linewidths=1.6)
            # the band's edges drawn on the outer boundaries of its edge rows, so the values printed
            # in those rows stay readable; the label names the R_c of the row
            for r, side, lab in ((band_rows[0], 0, "low"), (band_rows[-1], 1, "high")) if band_rows else ():
                ax.axhline(ye[r + side], color=COLOR_BAND, lw=1.4)
                if j == len(cols_v) - 1:
                    ax.text(
                        xe[-1],
                        ys[r],
                        f" {lab} edge\n R_c {ys[r]:.0e}".replace("e-0", "e-"),
                        color=COLOR_BAND,
                        fontsize=6,
                        va="center",
                        ha="left",
                        clip_on=False,
                        linespacing=0.9,
                    )
            value_rows = list(band_rows)
            if job["plateau"]:
                ax.axhline(ye[-2], color=COLOR_PLATEAU, lw=1.6, ls="--")
                value_rows.append(len(ys) - 1)
                if j == len(cols_v) - 1:
                    ax.text(
                        xe[-1],
                        ys[-1],
                        f" plateau\n R_c {ys[-1]:.0e}".replace("e-0", "e-"),
                        color=COLOR_PLATEAU,
                        fontsize=6,
                        va="center",
                        ha="left",
                        clip_on=False,
                        linespacing=0.9,
                    )
            for r in value_rows:  # the values at the band edges (and the plateau), in the cells
                for c_, x in enumerate(xs):
                    v = z[r, c_]
                    if np.isfinite(v):
                        lum = np.dot(cmap(norm(v))[:3], (0.299, 0.587, 0.114))
                        ax.text(
                            x,
                            ys[r],
                            f"{v:.3g}",
                            fontsize=5.2,
                            ha="center",
                            va="center",
                            color="k" if lum > 0.5 else "w",
                        )
            ax.set_title(f"t_M = {rv:g} mm, h = {cv:g} W/(m² K)", fontsize=8)
            if i == len(rows_v) - 1:
                ax.set_xlabel(LABELS[X], fontsize=7)
            if j == 0:
                ax.set_ylabel(LABELS[Y], fontsize=7)
            ax.tick_params(labelsize=7)
    notes = [
        (
            f"orange: the realistic contact band R_c {REALISTIC_RC[0]:g}–{REALISTIC_RC[1]:g} K m²/W, "
            "its edge rows' values printed"
        )
    ]
    if job["hot"] is not None:
        hot_name = METRICS[job["hot_field"]][0]
        notes.append(f"red: {hot_name} = M_f* = {mf_star:.1f} °C ({_hot_side(job['hot'], xs, ys, mf_star)})")
    if job["plateau"]:
        notes.append("purple: the highest R_c row, the insulated-wire plateau (values printed)")
    title = metric_label(metric) + (f" — {job['tag']}" if job["tag"] else "")
    fig.suptitle(title + "\n" + "\n".join(notes), fontsize=8.5)
    cax = fig.add_axes([0.89, 0.15, 0.018, 0.66])
    cb = fig.colorbar(mesh, cax=cax)
    cb.set_label(metric_label(metric), fontsize=8)
    if log:
        cb.ax.yaxis.set_major_locator(colour_bar_locator())
        cb.ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:.3g}" if v < 1000 else f"{v:.0f}"))
        cb.ax.yaxis.set_minor_locator(NullLocator())
    cb.ax.tick_params(labelsize=7)
    return fig


# -- the generated summary ------------------------------------------------------------


def summary_markdown(cols: dict[str, np.ndarray], scene: str | None = None) -> str:
    """The summary of one table (``sim_plant.sweep.summary`` computes it)."""
    from . import summary as S

    scene = scene or _scene(cols)
    if scene == "wire-cycle":
        return S.summary_markdown(cols)
    if scene == "wire-cycles":
        return S.cycles_summary_markdown(cols)
    n = len(cols["run_id"])
    failed = int(sum(e is not None for e in cols["error"]))
    return (
        f"# Design summary ({scene}, {n} runs, {failed} failed)\n\n"
        "Design lessons are derived for the wire-cycle and wire-cycles scenes only.\n"
    )
