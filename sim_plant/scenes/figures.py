"""Source-style figures of open-loop runs: T1, T2, strain and power against time."""

from __future__ import annotations

import numpy as np


def plot_records(records: dict, path: str, title: str, marks: dict | None = None) -> None:
    """``records``: name -> (n, 6) array of t, T1, T2, eps, P, xi."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    for name, rec in records.items():
        if len(rec) == 0:
            continue
        t = rec[:, 0]
        ax[0].plot(t, rec[:, 1], label=f"T1 ({name})")
        ax[0].plot(t, rec[:, 2], "--", label=f"T2 ({name})")
        ax[1].plot(t, 100 * rec[:, 3], label=name)
        ax[2].plot(t, rec[:, 4], label=name)
    for label, T in (marks or {}).items():
        ax[0].axhline(T, color="grey", lw=0.7, ls=":")
        ax[0].annotate(label, (0, T), fontsize=7, color="grey")
    ax[0].set_ylabel("temperature (°C)")
    ax[1].set_ylabel("strain (%)")
    ax[2].set_ylabel("power (W)")
    ax[2].set_xlabel("time (s)")
    for a in ax:
        a.grid(alpha=0.3)
        a.legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_recovery(loops: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 5))
    for sigma, loop in loops.items():
        a = np.asarray(loop)
        ax.plot(a[:, 0], 100 * a[:, 1], label=f"{sigma:g} MPa")
    ax.set_xlabel("T1 (°C)")
    ax.set_ylabel("strain (%)")
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title("isotonic strain recovery (model)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
