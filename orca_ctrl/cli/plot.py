"""``orca-ctrl plot LOGFILE -o PNG``: the source-style figure from a run's tick log.

Panels: reference and measured (and true) strain; tracking error; T1/T2 (estimated
and, in sim, true); electrical power V·I; model zones shaded behind every panel.
"""

from __future__ import annotations

from pathlib import Path

import typer

from orca_ctrl.cli.common import bad_input, emit


def plot_run(log_path: str | Path, out_png: str | Path) -> dict:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from orca_ctrl.interfaces import ZONE_NAMES
    from orca_ctrl.runlog import read_ticks

    tab = read_ticks(log_path)
    if tab.num_rows == 0:
        raise ValueError(f"{log_path}: the log holds no ticks")
    c = {name: tab.column(name).to_numpy(zero_copy_only=False) for name in tab.column_names}
    t = c["t"]
    fig, ax = plt.subplots(4, 1, sharex=True, figsize=(9, 9), constrained_layout=True)
    # zones shaded
    zone = c["zone"]
    cmap = plt.get_cmap("tab10")
    changes = np.flatnonzero(np.diff(zone)) + 1
    starts = np.concatenate(([0], changes))
    ends = np.concatenate((changes, [len(t) - 1]))
    seen = set()
    for a in ax:
        for s, e in zip(starts, ends):
            z = int(zone[s])
            if z < 0:
                continue
            label = f"zone {ZONE_NAMES[z] if z < len(ZONE_NAMES) else z}" if (a is ax[0] and z not in seen) else None
            if a is ax[0]:
                seen.add(z)
            a.axvspan(t[s], t[e], color=cmap(z % 10), alpha=0.08, lw=0, label=label)
    ax[0].plot(t, 100 * c["ref"], "k--", lw=1.2, label="reference")
    ax[0].plot(t, 100 * c["y"], lw=0.6, alpha=0.7, label="measured")
    if np.isfinite(c["true_eps"]).any():
        ax[0].plot(t, 100 * c["true_eps"], lw=1.0, label="true")
    ax[0].set_ylabel("strain (%)")
    ax[0].legend(loc="upper right", fontsize=7, ncol=3)
    ax[1].plot(t, 100 * (c["ref"] - c["y"]), lw=0.6)
    ax[1].axhline(0, color="k", lw=0.5)
    ax[1].set_ylabel("error (% strain)")
    ax[2].plot(t, c["T1"], label="T1 est.")
    ax[2].plot(t, c["T2"], label="T2 est.")
    if np.isfinite(c["true_T1"]).any():
        ax[2].plot(t, c["true_T1"], "--", label="T1 true")
        ax[2].plot(t, c["true_T2"], "--", label="T2 true")
    ax[2].set_ylabel("temperature (°C)")
    ax[2].legend(loc="upper right", fontsize=7, ncol=2)
    P = c["V"] * c["I"]
    ax[3].plot(t, P, lw=0.8)
    ax[3].set_ylabel("power (W)")
    ax[3].set_xlabel("time (s)")
    faults = np.flatnonzero(c["armed"] < 0.5)
    if len(faults):
        for a in ax:
            a.axvline(t[faults[0]], color="r", lw=1.0)
    fig.savefig(out_png, dpi=120)
    plt.close(fig)
    energy = float(np.nansum(P[:-1] * np.diff(t))) if len(t) > 1 else 0.0
    return {"png": str(out_png), "ticks": int(tab.num_rows), "duration_s": float(t[-1] - t[0]), "energy_J": energy}


def plot_cmd(
    logfile: str = typer.Argument(..., help="run folder or its ticks.arrows"),
    out: str = typer.Option(..., "-o", "--out", help="PNG to write"),
    as_json: bool = typer.Option(False, "--json"),
) -> None:
    """Draw reference/measurement, error, T1/T2, power and zones from a run log."""
    p = Path(logfile)
    if not p.exists():
        raise bad_input(f"LOGFILE = {logfile!r}: no such file or folder")
    try:
        res = plot_run(p, out)
    except (ValueError, OSError) as e:
        raise bad_input(str(e)) from None
    emit(res, as_json, f"wrote {res['png']} ({res['ticks']} ticks, {res['duration_s']:.1f} s)")


def register(app: typer.Typer, scene_app: typer.Typer) -> None:
    app.command("plot")(plot_cmd)
