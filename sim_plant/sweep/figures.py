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
LABELS = {
    "k_matrix": "k_m [W/(m K)]", "rc": "R_c [K m²/W]", "h": "h [W/(m² K)]", "hold_s": "t_H [s]",
    "thickness_mm": "t_M [mm]", "t0": "T_0 [°C]", "sigma": "σ [MPa]", "voltage": "V [V]",
}
UNITS = {"_J": "J", "_s": "s", "_C": "°C", "_C_per_s": "°C/s"}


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


def make_figures(table: str | Path, out_dir: str | Path, dpi: int = 90,
                 metrics: list[str] | None = None, processes: int | None = None) -> dict[str, Any]:
    """PNG maps of every metric for every facet combination, plus ``summary.md``.

    The maps are drawn in ``processes`` spawned processes (default: one per CPU for
    a dozen maps or more): matplotlib is single-threaded and a thesis grid makes 43.
    """
    cols = load(table)
    scene = _scene(cols)
    axes = list(SCENE_GRIDS[scene].axes)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    xs, ys = _uniq(cols[X]), _uniq(cols[Y])
    if len(xs) < 2 or len(ys) < 2:
        raise ValueError("figures need at least two values of k_matrix and of rc")
    rows_v, cols_v = _uniq(cols[PANEL_ROWS]), _uniq(cols[PANEL_COLS])
    file_axes = [a for a in axes if a not in (X, Y, PANEL_ROWS, PANEL_COLS) and len(_uniq(cols[a])) > 1]
    combos = [()] if not file_axes else list(np.array(np.meshgrid(*[_uniq(cols[a]) for a in file_axes],
                                                                  indexing="ij")).reshape(len(file_axes), -1).T)
    jobs = []
    for metric in metrics or SCENE_GRIDS[scene].metrics:
        for combo in combos:
            sel = np.ones(len(cols[X]), bool)
            for a, v in zip(file_axes, combo):
                sel &= cols[a] == v
            vals = cols[metric][sel]
            fin = vals[np.isfinite(vals)]
            if fin.size == 0 or (metric == "holding_energy_J" and np.all(fin == 0)):
                continue        # nothing to show (no reset from 56 degC; no hold at t_H = 0)
            # Sheath temperatures: a red line where T2 = M_f* (above it the sheath holds the
            # wire austenitic: overheating).
            mf_star = None
            sig = _uniq(cols["sigma"][sel]) if "sigma" in cols else np.array([])
            if metric.startswith("T2") and len(sig) == 1:
                from ..actuator import Actuator
                mf_star = Actuator(sigma=float(sig[0])).M_f_star
            Z = np.full((len(rows_v), len(cols_v), len(ys), len(xs)), np.nan)
            for i, rv in enumerate(rows_v):
                for j, cv in enumerate(cols_v):
                    m = sel & (cols[PANEL_ROWS] == rv) & (cols[PANEL_COLS] == cv)
                    for x, y, z in zip(cols[X][m], cols[Y][m], cols[metric][m]):
                        Z[i, j, np.searchsorted(ys, y), np.searchsorted(xs, x)] = z
            tag = ", ".join(f"{LABELS[a].split(' ')[0]} = {v:g}" for a, v in zip(file_axes, combo))
            name = metric + "".join(f"__{a}_{v:g}" for a, v in zip(file_axes, combo)) + ".png"
            jobs.append({"Z": Z, "xs": xs, "ys": ys, "rows_v": rows_v, "cols_v": cols_v, "metric": metric,
                         "lo": float(fin.min()), "hi": float(fin.max()), "mf_star": mf_star, "tag": tag,
                         "path": str(out / name), "dpi": dpi})
    if processes is None:
        processes = (os.cpu_count() or 1) if len(jobs) >= 12 else 1
    if processes > 1:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor
        # spawn, not fork: the caller may hold threads (a Dask client) that fork would copy mid-state.
        with ProcessPoolExecutor(processes, mp_context=multiprocessing.get_context("spawn")) as ex:
            pngs = list(ex.map(_draw, jobs))
    else:
        pngs = [_draw(j) for j in jobs]
    summary = out / "summary.md"
    summary.write_text(summary_markdown(cols, scene))
    return {"dir": str(out), "pngs": len(pngs), "files": pngs, "summary": str(summary)}


def _draw(job: dict[str, Any]) -> str:
    """One PNG: a (k_m, R_c) map per (t_M, h) panel, one colour scale for all panels."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm, Normalize

    Z, xs, ys, metric, mf_star = job["Z"], job["xs"], job["ys"], job["metric"], job["mf_star"]
    rows_v, cols_v, lo, hi = job["rows_v"], job["cols_v"], job["lo"], job["hi"]
    xe, ye = _edges_lin(xs), _edges_log(ys)
    norm = LogNorm(max(lo, 1e-9), hi) if lo > 0 and hi / lo > 20 else Normalize(lo, hi if hi > lo else lo + 1)
    fig, axs = plt.subplots(len(rows_v), len(cols_v), figsize=(2.6 * len(cols_v) + 1.2, 2.2 * len(rows_v) + 0.6),
                            squeeze=False, sharex=True, sharey=True)
    # Fixed margins: constrained_layout costs ~1 s a figure, and 40+ figures make a sweep.
    fig.subplots_adjust(left=0.09, right=0.86, bottom=0.1, top=0.88, wspace=0.08, hspace=0.3)
    mesh = None
    for i, rv in enumerate(rows_v):
        for j, cv in enumerate(cols_v):
            ax, z = axs[i, j], Z[i, j]
            mesh = ax.pcolormesh(xe, ye, np.ma.masked_invalid(z), norm=norm, cmap="viridis", shading="flat")
            if mf_star is not None and np.isfinite(z).any() and np.nanmin(z) < mf_star < np.nanmax(z):
                ax.contour(xs, ys, z, levels=[mf_star], colors="r", linewidths=1.2)
            ax.set_yscale("log")
            ax.set_facecolor("0.85")            # grey = no value (never reached)
            for b in REALISTIC_RC:
                ax.axhline(b, color="w", lw=1.0, ls="--")
            ax.set_title(f"t_M = {rv:g} mm, h = {cv:g}", fontsize=8)
            if i == len(rows_v) - 1:
                ax.set_xlabel(LABELS[X], fontsize=8)
            if j == 0:
                ax.set_ylabel(LABELS[Y], fontsize=8)
            ax.tick_params(labelsize=7)
    note = "dashed: realistic R_c 1-4e-3" + (f"; red: T2 = M_f* = {mf_star:.1f} °C" if mf_star else "")
    fig.suptitle(f"{metric} [{_unit(metric)}]  {job['tag']}   ({note})", fontsize=9)
    fig.colorbar(mesh, cax=fig.add_axes([0.88, 0.15, 0.018, 0.68]), label=f"{metric} [{_unit(metric)}]")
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
