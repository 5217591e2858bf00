"""``bench estimator`` and the estimator studies published in docs/control.md.

Every study runs the wire-track scene (``orca_ctrl.scenes.wire_track``: the truth is the
plant, the filter sees only the noisy measurement) or, where it needs the filter's
covariance every tick, the same tick order written out here with the scene's own
``build`` and ``reference``.

- ``twin``: the filter's model = the plant's, no noise, correct start: the estimate
  equals the truth to round-off (both controllers, strain and resistance sensing).
"""
from __future__ import annotations

import numpy as np

from orca_ctrl.interfaces import STATE_NAMES

# the default scene: the service's square reference (1-3 %, 20 s period, 2 s contracted)
SCENE = {"low": 1.0, "high": 3.0, "period": 20.0, "activation": 2.0}
# per-state floor of the relative error (state units): T1, T2, xi_S, xi_T, eps, R_el, sigma, h
_SCALE = np.array([1.0, 1.0, 1.0, 1.0, 1e-2, 0.1, 1.0, 1.0])


def _err(d: np.ndarray) -> dict:
    a = np.abs(d)
    return {"mean": float(a.mean()), "max": float(a.max())} if a.size else {"mean": None, "max": None}


def twin_case(controller: str, sensing: str, duration_s: float, **estimator_overrides) -> dict:
    """One noise-free run of the default scene, filter started at the truth."""
    from orca_ctrl.scenes.wire_track import run_wire_track

    opts = dict(SCENE, controller=controller, sensing=sensing, cycles=max(1, round(duration_s / SCENE["period"])),
                noise=0.0, noise_V=0.0, noise_I=0.0)
    run = run_wire_track(opts, estimator_overrides)
    d = run.x_hat - run.truth
    rel = np.abs(d) / np.maximum(np.abs(run.truth), _SCALE)
    off = np.nonzero(rel.max(axis=1) > 1e-12)[0]
    st = run.estimator_stats
    return {"controller": controller, "sensing": sensing, "duration_s": float(run.t[-1] + run.t[1] - run.t[0]),
            "max_rel_error": float(rel.max()),
            "max_abs_error": {STATE_NAMES[i]: float(np.abs(d[:, i]).max()) for i in range(d.shape[1])},
            "first_departure_s": float(run.t[off[0]]) if off.size else None,
            "zone_mismatch_ticks": int(np.count_nonzero(run.zone_est != run.zone_true)),
            "zone_changes": int(np.count_nonzero(np.diff(run.zone_true.astype(int)))),
            "gated": st["gated"], "rejected": st["rejected"], "diverged": st["diverged"]}


def twin(duration_s: float = 3600.0) -> list[dict]:
    return [twin_case(c, s, duration_s) for c in ("spi", "vpi") for s in ("strain", "resistance")]




# --- the speed-accuracy ladder ------------------------------------------------------------
# name -> EKFSettings overrides; DEFAULT is the service's filter
LADDER = (
    ("source selector (before)", {"zone_mode": "selector"}),
    ("own zone, FD forward (default)", {}),
    ("own zone, Jacobian reused <= 4 ticks", {"jacobian_every": 4}),
    ("own zone, Jacobian reused <= 10 ticks", {"jacobian_every": 10}),
    ("own zone, FD central", {"jacobian": "central"}),
    ("own zone, unscented (UKF)", {"predict": "ukf"}),
)
DEFAULT = "own zone, FD forward (default)"
# the protocols every variant runs: (name, wire-track options, errors counted from this time, s)
PROTOCOLS = (
    ("default scene, vpi", dict(SCENE, controller="vpi", cycles=30), 120.0),
    ("source protocol, wrong start", {"controller": "spi", "delay": 120.0, "activation": 36.0, "period": 120.0,
                                      "cycles": 3, "sigma0_estimate": 180.0, "h0_estimate": 30.0}, 120.0),
)


def errors_after(run, t0: float) -> dict:
    from orca_ctrl.interfaces import X_H, X_SIGMA, X_T1

    m = run.t >= t0 - 1e-9
    d = run.x_hat[m] - run.truth[m]
    return {"T1": _err(d[:, X_T1]), "sigma": _err(d[:, X_SIGMA]), "h": _err(d[:, X_H])}


def _replay(seconds: float = 40.0):
    """Inputs and readings of a closed-loop run (the default scene, vpi), recorded once and
    fed to every variant's kernel for timing."""
    from orca_ctrl.scenes.wire_track import run_wire_track

    run = run_wire_track(dict(SCENE, controller="vpi", cycles=max(1, round(seconds / SCENE["period"]))))
    rng = np.random.default_rng(1)
    y = run.truth[:, 4] + rng.standard_normal(run.t.size) * 5e-5
    return np.concatenate(([0.0], run.u[:-1])), y


def time_variant(overrides: dict, u_prev: np.ndarray, y: np.ndarray) -> float:
    """Median µs of one ``estimator.update`` (the compiled kernel through its bound entry
    point, as the loop calls it) on the replay, compile excluded."""
    import time

    from drivers.interface import S_STRAIN, S_VALID, new_sample
    from orca_ctrl.estimator import make_estimator

    est = make_estimator(dict(overrides))
    smp = new_sample()
    smp[S_VALID] = 1.0
    smp[S_STRAIN] = est.x[4]
    est.update(0.0, smp, 0.005)       # compiles and binds the entry point to this sample buffer
    est.reset()
    update = est.update
    pc = time.perf_counter_ns
    t = np.empty(len(y))
    for i in range(len(y)):
        smp[S_STRAIN] = y[i]
        u = u_prev[i]
        t0 = pc()
        update(u, smp, 0.005)
        t[i] = pc() - t0
    return float(np.median(t)) / 1000.0


def ladder(protocols=PROTOCOLS, variants=LADDER, replay_s: float = 40.0) -> dict:
    """Every variant on every protocol (errors: mean and max |x_hat - x| of T1, sigma, h
    after the protocol's start time) and its kernel time per tick, side by side."""
    import os

    from orca_ctrl.scenes.wire_track import run_wire_track

    try:
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})    # one core
    except (AttributeError, OSError):
        pass
    u_prev, y = _replay(replay_s)
    rows = []
    for name, ov in variants:
        row = {"name": name, "settings": dict(ov), "default": name == DEFAULT,
               "us_per_tick_median": time_variant(ov, u_prev, y), "protocols": {}}
        for pname, opts, t0 in protocols:
            run = run_wire_track(opts, ov)
            row["protocols"][pname] = dict(errors_after(run, t0), diverged_ticks=run.estimator_stats["diverged_ticks"])
        rows.append(row)
    return {"variants": rows, "default": DEFAULT, "protocols": [p[0] for p in protocols],
            "timing": f"kernel median over a {replay_s:g} s closed-loop replay, one core"}


def plot_ladder(res: dict, path: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(res["protocols"]), figsize=(5.5 * len(res["protocols"]), 4.2))
    axes = np.atleast_1d(axes)
    for ax, pname in zip(axes, res["protocols"]):
        for r in res["variants"]:
            e = r["protocols"][pname]
            mk = "*" if r["default"] else "o"
            ax.scatter(r["us_per_tick_median"], e["sigma"]["mean"], marker=mk, s=140 if r["default"] else 50)
            ax.annotate(r["name"], (r["us_per_tick_median"], e["sigma"]["mean"]), fontsize=7,
                        xytext=(4, 3), textcoords="offset points")
        ax.set_yscale("log")
        ax.set_xlabel("µs per tick (kernel median)")
        ax.set_ylabel("mean |σ error|, MPa")
        ax.set_title(pname, fontsize=9)
        ax.grid(alpha=0.3)
    fig.suptitle("bench estimator: accuracy against cost (★ the service's default)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def ladder_markdown(res: dict) -> str:
    ps = res["protocols"]
    head = "| variant | µs/tick | " + " | ".join(f"{p}: T1 °C | σ MPa | h" for p in ps) + " |"
    lines = ["", "Errors mean / max; " + res["timing"] + ".", "", head,
             "|---|---|" + "---|---|---|" * len(ps)]
    for r in res["variants"]:
        cells = [f"**{r['name']}**" if r["default"] else r["name"], f"{r['us_per_tick_median']:.2f}"]
        for p in ps:
            e = r["protocols"][p]
            for k in ("T1", "sigma", "h"):
                cells.append(f"{e[k]['mean']:.2f} / {e[k]['max']:.2f}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
