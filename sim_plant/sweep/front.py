"""The energy / cycle-rate front of a wire-cycles table.

For one duty (hold time t_H, convection h, stress), every design (k_m, R_c, t_M) cycled
back to back to its periodic steady state is a point: the highest cycle rate it can
hold (60 / shortest sustainable period) and the electrical energy each cycle then
takes.  A design is on the front when no other design cycles at least as fast for at
most the same energy, one of the two strictly.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .grid import REALISTIC_RC
from .png import save_paletted

RATE, ENERGY = "max_cycle_rate_per_min", "energy_per_cycle_J"
DUTY_AXES = ("hold_s", "h", "sigma")
DESIGN_AXES = ("k_matrix", "rc", "thickness_mm")


def pareto_front(rate: np.ndarray, energy: np.ndarray) -> np.ndarray:
    """Indices of the non-dominated points (rate up, energy down), by falling rate.

    Points with a non-finite coordinate are never on the front.  Equal points are all
    kept (neither dominates the other)."""
    rate = np.asarray(rate, float)
    energy = np.asarray(energy, float)
    ok = np.flatnonzero(np.isfinite(rate) & np.isfinite(energy))
    order = ok[np.lexsort((energy[ok], -rate[ok]))]  # fastest first, cheapest first among equals
    front: list[int] = []
    best = math.inf
    for i in order:
        if energy[i] < best:
            front.append(int(i))
            best = energy[i]
        elif front and energy[i] == best and rate[i] == rate[front[-1]]:
            front.append(int(i))  # the same point twice: not dominated
    return np.array(front, dtype=int)


def dominated_by(i: int, j: int, rate: np.ndarray, energy: np.ndarray) -> bool:
    """True when design j dominates design i."""
    return bool(rate[j] >= rate[i] and energy[j] <= energy[i] and (rate[j] > rate[i] or energy[j] < energy[i]))


def in_band(rc: np.ndarray) -> np.ndarray:
    return (rc >= REALISTIC_RC[0] * (1 - 1e-9)) & (rc <= REALISTIC_RC[1] * (1 + 1e-9))


def duties(cols: dict[str, np.ndarray]) -> list[dict[str, float]]:
    """The duties of a back-to-back table, one dict per (t_H, h, sigma) present."""
    b2b = cols["period"] == 0.0
    keys = sorted({tuple(float(cols[a][i]) for a in DUTY_AXES) for i in np.flatnonzero(b2b)})
    return [dict(zip(DUTY_AXES, k)) for k in keys]


def select(cols: dict[str, np.ndarray], duty: dict[str, float]) -> np.ndarray:
    """Rows of one duty, back to back, that reached their steady state."""
    m = (cols["period"] == 0.0) & np.array([c is True for c in cols["converged"]])
    m &= np.array([e is None for e in cols["error"]])
    for a, v in duty.items():
        m &= cols[a] == v
    return np.flatnonzero(m)


def front_rows(cols: dict[str, np.ndarray], duty: dict[str, float], band_only: bool = False) -> list[dict]:
    """The front of one duty as rows (fastest first); ``band_only``: designs in the realistic R_c band."""
    idx = select(cols, duty)
    if band_only:
        idx = idx[in_band(cols["rc"][idx])]
    f = idx[pareto_front(cols[RATE][idx], cols[ENERGY][idx])]
    keys = (*DESIGN_AXES, RATE, "min_period_s", ENERGY, "T2_max_C", "first_energy_per_cycle_J")
    return [{**{k: float(cols[k][i]) for k in keys}, "in_band": bool(in_band(cols["rc"][i : i + 1])[0])} for i in f]


def _fmt(x: float, nd: int = 3) -> str:
    return "–" if x is None or not math.isfinite(x) else f"{x:.{nd}g}"


def front_markdown(cols: dict[str, np.ndarray]) -> str:
    """One table per duty: the whole front and the front of the realistic band."""
    out = [
        "# The energy / cycle-rate front (wire-cycles, back to back, periodic steady state)",
        "",
        (
            "Generated from the wire-cycles table by `sim_plant.sweep.front`. Each design (k_m, R_c, t_M) is "
            "cycled back to back from 25 °C until its periodic steady state; its cycle rate is 60 / the "
            "shortest sustainable period (activation + hold + deactivation of the steady cycle), its energy the "
            "electrical energy of that cycle. A design is on the front when no other cycles at least as fast "
            "for at most the same energy."
        ),
        "",
    ]
    for duty in duties(cols):
        idx = select(cols, duty)
        out += [
            (
                f"## t_H = {duty['hold_s']:g} s, h = {duty['h']:g} W/(m² K), σ = {duty['sigma']:g} MPa "
                f"({len(idx)} designs)"
            ),
            "",
        ]
        for title, band in (
            ("all designs", False),
            (f"realistic contact band only (R_c {REALISTIC_RC[0]:g}–{REALISTIC_RC[1]:g} K m²/W)", True),
        ):
            rows = front_rows(cols, duty, band)
            out += [
                f"Front of {title}: {len(rows)} designs.",
                "",
                (
                    "| k_m [W/(m K)] | R_c [K m²/W] | t_M [mm] | cycle rate [1/min] | period [s] | "
                    "energy per cycle [J] | max sheath mean T2 [°C] | first cycle from 25 °C [J] |"
                ),
                "|---|---|---|---|---|---|---|---|",
            ]
            for r in rows:
                out.append(
                    f"| {r['k_matrix']:g} | {r['rc']:g} | {r['thickness_mm']:g} | {_fmt(r[RATE])} | "
                    f"{_fmt(r['min_period_s'])} | {_fmt(r[ENERGY])} | {_fmt(r['T2_max_C'])} | "
                    f"{_fmt(r['first_energy_per_cycle_J'])} |"
                )
            out.append("")
    return "\n".join(out) + "\n"


# one colour per class of design, the same on every figure of the study
COLOR_BAND = "#e66100"  # realistic contact band
COLOR_PLATEAU = "#5d3a9b"  # the highest contact resistance: the insulated-wire plateau
COLOR_OTHER = "0.6"
MARKERS = {2.0: "o", 4.0: "s", 15.0: "^"}


def plot_front(cols: dict[str, np.ndarray], path: str | Path, dpi: int = 110) -> str:
    """Energy per cycle against cycle rate, one panel per duty, the front drawn through its designs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ds = duties(cols)
    holds = sorted({d["hold_s"] for d in ds})
    hs = sorted({d["h"] for d in ds})
    fig, axs = plt.subplots(len(holds), len(hs), figsize=(5.6 * len(hs), 4.2 * len(holds) + 1.2), squeeze=False)
    for ax in axs.flat:
        ax.set_visible(False)
    rc_max = float(np.nanmax(cols["rc"]))
    for duty in ds:
        ax = axs[holds.index(duty["hold_s"]), hs.index(duty["h"])]
        ax.set_visible(True)
        idx = select(cols, duty)
        rc = cols["rc"][idx]
        for tm in np.unique(cols["thickness_mm"][idx]):
            mk = MARKERS.get(float(tm), "D")
            for cls, color, label in (
                (~in_band(rc) & (rc < rc_max), COLOR_OTHER, "other R_c"),
                (in_band(rc), COLOR_BAND, f"R_c {REALISTIC_RC[0]:g}–{REALISTIC_RC[1]:g}"),
                (rc == rc_max, COLOR_PLATEAU, f"R_c {rc_max:g} (insulated wire)"),
            ):
                m = idx[cls & (cols["thickness_mm"][idx] == tm)]
                ax.scatter(
                    cols[RATE][m],
                    cols[ENERGY][m],
                    s=22,
                    marker=mk,
                    facecolor="none" if color == COLOR_OTHER else color,
                    edgecolor=color,
                    lw=0.8,
                    label=f"t_M {tm:g} mm, {label}",
                )
        for band, style, lab in ((False, "-", "front, all designs"), (True, "--", "front, realistic band")):
            rows = front_rows(cols, duty, band)
            if rows:
                ax.plot(
                    [r[RATE] for r in rows],
                    [r[ENERGY] for r in rows],
                    style,
                    lw=1.2,
                    color="k" if not band else COLOR_BAND,
                    label=lab,
                    zorder=5,
                )
        ax.set_yscale("log")
        from matplotlib.ticker import FormatStrFormatter, LogLocator

        ax.yaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
        ax.yaxis.set_minor_locator(LogLocator(subs=(1.5, 3.0, 4.0, 6.0, 7.0, 8.0, 9.0)))
        ax.yaxis.set_major_formatter(FormatStrFormatter("%g"))
        ax.yaxis.set_minor_formatter(FormatStrFormatter(""))
        ax.set_xlabel("cycle rate, back to back at the periodic steady state [cycles/min]")
        ax.set_ylabel("electrical energy per cycle [J]")
        ax.set_title(f"hold t_H = {duty['hold_s']:g} s, convection h = {duty['h']:g} W/(m² K)", fontsize=10)
        ax.grid(alpha=0.3, which="both")
    handles, labels = next(a for a in axs.flat if a.get_visible()).get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=4, fontsize=7.5, frameon=False)
    fig.suptitle(
        "Energy per cycle against the fastest sustainable cycle rate (back to back, periodic steady state);\n"
        "each point a design (k_m, R_c, t_M); lines: the non-dominated designs",
        fontsize=11,
    )
    fig.subplots_adjust(left=0.08, right=0.98, top=0.92, bottom=0.16, wspace=0.2, hspace=0.3)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    save_paletted(str(path))
    return str(path)
