"""``bench estimator`` and the estimator studies published in docs/control.md.

Every study runs through the service (``orca_ctrl.runtime.service.run_protocol``, sim rig,
fast pace): the wire-track scene (``orca_ctrl.scenes.wire_track``: the truth is the plant,
the filter sees only the noisy measurement), or a protocol of its own where it needs what the
records do not hold (:class:`Traced`: the filter's covariance and health flag every tick) or
a run longer than the ring keeps (:class:`LongRun`: errors accumulated from the streamed
records).

- ``twin``: the filter's model = the plant's, no noise, correct start: the estimate
  equals the truth to round-off (both controllers, strain and resistance sensing).
"""

from __future__ import annotations

import json
import math

import numpy as np

from drivers.interface import S_STRAIN
from orca_ctrl.ekf import K_BIAS, is_spd
from orca_ctrl.estimator import CONSISTENT_P_FLOOR, DEFAULT_P_FLOOR, PREVIOUS_STRAIN_FILTER, RADIAL_FILTER
from orca_ctrl.interfaces import STATE_NAMES, X_EPS, X_H, X_SIGMA, X_T1, X_T2
from orca_ctrl.runtime.protocol import Protocol, SquareReference
from orca_ctrl.runtime.records import C_STATE0, C_TRUE0, COL

# the default scene: the service's square reference (1-3 %, 20 s period, 2 s contracted)
SCENE = {"low": 1.0, "high": 3.0, "period": 20.0, "activation": 2.0}
# per-state floor of the relative error (state units): T1, T2, xi_S, xi_T, eps, R_el, sigma, h
_SCALE = np.array([1.0, 1.0, 1.0, 1.0, 1e-2, 0.1, 1.0, 1.0])


def _err(d: np.ndarray) -> dict:
    a = np.abs(d)
    return {"mean": float(a.mean()), "max": float(a.max())} if a.size else {"mean": None, "max": None}


def twin_case(
    controller: str, sensing: str, duration_s: float, truth: dict | None = None, plant: dict | None = None,
    **estimator_overrides,
) -> dict:  # fmt: skip
    """One noise-free run of the default scene, filter started at the truth.  ``truth``: scene
    options of another truth (its model, thickness), ``plant``: its [plant] fields (a radial
    filter's twin is the radial plant on the filter's own mesh)."""
    from orca_ctrl.scenes.wire_track import run_wire_track

    opts = dict(
        SCENE,
        **(truth or {}),
        controller=controller,
        sensing=sensing,
        cycles=max(1, round(duration_s / SCENE["period"])),
        noise=0.0,
        noise_V=0.0,
        noise_I=0.0,
    )
    run = run_wire_track(opts, estimator_overrides, plant=plant)
    d = run.x_hat - run.truth
    rel = np.abs(d) / np.maximum(np.abs(run.truth), _SCALE)
    off = np.nonzero(rel.max(axis=1) > 1e-12)[0]
    st = run.estimator_stats
    return {
        "controller": controller,
        "sensing": sensing,
        "duration_s": float(run.t[-1] + run.t[1] - run.t[0]),
        "max_rel_error": float(rel.max()),
        "max_abs_error": {STATE_NAMES[i]: float(np.abs(d[:, i]).max()) for i in range(d.shape[1])},
        "first_departure_s": float(run.t[off[0]]) if off.size else None,
        "zone_mismatch_ticks": int(np.count_nonzero(run.zone_est != run.zone_true)),
        "zone_changes": int(np.count_nonzero(np.diff(run.zone_true.astype(int)))),
        "gated": st["gated"],
        "rejected": st["rejected"],
        "diverged": st["diverged"],
        **({"wire_factors": st["wire_factors"]} if "wire_factors" in st else {}),  # a filter learning the wire
    }


def twin(duration_s: float = 3600.0) -> list[dict]:
    return [twin_case(c, s, duration_s) for c in ("spi", "vpi") for s in ("strain", "resistance")]


# --- the speed-accuracy ladder ------------------------------------------------------------
# name -> EKFSettings overrides; DEFAULT is the service's filter
# the previous default process noise (per 5 ms: T1 1e-3, T2 1e-4, xi 1e-9, eps 1e-10, R_el 1e-12,
# sigma 2e-4, h 2e-5), before the strain followed the law and sigma and h's noise was re-chosen
Q_BEFORE = (1e-3, 1e-4, 1e-9, 1e-9, 1e-10, 1e-12, 2e-4, 2e-5)
_FLOOR_071 = CONSISTENT_P_FLOOR  # the floor option, sigma sd 0.25 MPa, h sd 0.71 W/(m^2 K)
PREVIOUS = dict(PREVIOUS_STRAIN_FILTER)  # the same Q, a fixed T1 step, no floor
FLOOR_OPTION = {**PREVIOUS, "P_floor_diag": _FLOOR_071}  # that filter's floor option
# the previous default: one Q on every step, whatever the readings (the misfit's noise off with it)
ONE_Q = {"Q_diag": PREVIOUS_STRAIN_FILTER["Q_diag"]}
# that filter with h's variance floored, at the value it is lifted to, in place of the lift
H_FLOORED = {**ONE_Q, "P_floor_diag": (0.0,) * 6 + (0.0625, 0.1), "P_lift_diag": (0.0,) * 8}
BEFORE = {
    "eps_rule": "state",
    "Q_diag": Q_BEFORE,
    "P_floor_diag": (0.0,) * 8,
    "P_lift_diag": (0.0,) * 8,
    "fd_spread_T1": 0.0,
    "bias_diverge": 0.0,
}
LADDER = (
    ("source selector, strain a state (first)", {"zone_mode": "selector", **BEFORE}),
    ("own zone, strain a state (before)", BEFORE),
    ("own zone, strain from the law, fixed T1 step, no floor (previous)", PREVIOUS),
    ("own zone, strain from the law, previous with floor σ 0.25, h 0.71", FLOOR_OPTION),
    ("own zone, strain from the law, T1 step 1.25 sd, floor σ 0.25, h 0.32", H_FLOORED),
    ("own zone, strain from the law, T1 step 1.25 sd, floor σ 0.25, h lifted to 0.1, one Q (previous)", ONE_Q),
    ("own zone, strain from the law, … h lifted, Q shaped by the transformation, one Q on a misfit (default)", {}),
    ("own zone, Jacobian reused <= 4 ticks", {"jacobian_every": 4}),
    ("own zone, Jacobian reused <= 10 ticks", {"jacobian_every": 10}),
    ("own zone, FD central", {"jacobian": "central"}),
    ("own zone, unscented (UKF)", {"predict": "ukf"}),
    ("own zone, radial model 1 + 3 cells", {"thermal_model": "radial", "radial_sheath_cells": 3}),
    ("own zone, radial model 1 + 6 cells", RADIAL_FILTER),
)
DEFAULT = "own zone, strain from the law, … h lifted, Q shaped by the transformation, one Q on a misfit (default)"
# the protocols every variant runs: (name, wire-track options, errors counted from this time, s)
PROTOCOLS = (
    ("default scene, vpi", dict(SCENE, controller="vpi", cycles=30), 120.0),
    (
        "source protocol, wrong start",
        {
            "controller": "spi",
            "delay": 120.0,
            "activation": 36.0,
            "period": 120.0,
            "cycles": 3,
            "sigma0_estimate": 180.0,
            "h0_estimate": 30.0,
        },
        120.0,
    ),
    # the body the filter is for: its temperature noise stands for the lumped model's error
    # against it, which the two twin protocols above do not have (§6.7's row of the same truth)
    (
        "default scene, vpi, radial truth t_M 2 mm",
        dict(SCENE, controller="vpi", cycles=30, model="radial", thickness_mm=2.0),
        120.0,
    ),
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


# rounds of the replay per variant in the ladder's timing (the variants in turn in each)
TIMING_ROUNDS = 10


def time_variants(variants: list[dict], u_prev: np.ndarray, y: np.ndarray, rounds: int = TIMING_ROUNDS) -> list[float]:
    """Median µs of one ``estimator.update`` (the compiled kernel through its bound entry
    point, as the loop calls it) on the replay for each variant's overrides, compile excluded.
    Side by side: every variant replays once per round, in turn, and its median is over all its
    rounds' ticks, so a slow spell of the host falls on every variant alike."""
    import time

    from drivers.interface import S_VALID, new_sample
    from orca_ctrl.estimator import make_estimator

    ests = []
    for ov in variants:
        est = make_estimator(dict(ov))
        smp = new_sample()
        smp[S_VALID] = 1.0
        smp[S_STRAIN] = est.x[4]
        est.update(0.0, smp, 0.005)  # compiles and binds the entry point to this sample buffer
        ests.append((est, smp))
    pc = time.perf_counter_ns
    ticks = [np.empty(rounds * len(y)) for _ in variants]
    for r in range(rounds):
        for (est, smp), t in zip(ests, ticks):
            est.reset()
            update = est.update
            base = r * len(y)
            for i in range(len(y)):
                smp[S_STRAIN] = y[i]
                u = u_prev[i]
                t0 = pc()
                update(u, smp, 0.005)
                t[base + i] = pc() - t0
    return [float(np.median(t)) / 1000.0 for t in ticks]


def ladder(protocols=PROTOCOLS, variants=LADDER, replay_s: float = 40.0) -> dict:
    """Every variant on every protocol (errors: mean and max |x_hat - x| of T1, sigma, h
    after the protocol's start time) and its kernel time per tick, side by side."""
    import os

    from orca_ctrl.scenes.wire_track import run_wire_track

    try:
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})  # one core
    except (AttributeError, OSError):
        pass
    u_prev, y = _replay(replay_s)
    us = time_variants([ov for _, ov in variants], u_prev, y)
    rows = []
    for (name, ov), t in zip(variants, us):
        row = {
            "name": name,
            "settings": dict(ov),
            "default": name == DEFAULT,
            "us_per_tick_median": t,
            "protocols": {},
        }
        for pname, opts, t0 in protocols:
            run = run_wire_track(opts, ov)
            row["protocols"][pname] = dict(errors_after(run, t0), diverged_ticks=run.estimator_stats["diverged_ticks"])
        rows.append(row)
    return {
        "variants": rows,
        "default": DEFAULT,
        "protocols": [p[0] for p in protocols],
        "timing": (
            f"µs per tick: estimator.update (the compiled kernel through its bound entry point), median over "
            f"{TIMING_ROUNDS} rounds of a {replay_s:g} s closed-loop replay, the variants in turn in each round, one core"
        ),
    }


def plot_ladder(res: dict, path: str) -> None:
    """Per protocol, mean |σ error| (top) and mean |T1 error| (bottom) against µs per tick."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(res["protocols"])
    fig, axes = plt.subplots(2, n, figsize=(5.5 * n, 8.0), squeeze=False)
    for row, (key, label) in enumerate((("sigma", "mean |σ error|, MPa"), ("T1", "mean |T1 error|, °C"))):
        for ax, pname in zip(axes[row], res["protocols"]):
            colours = plt.get_cmap("tab20").colors  # one per variant (tab10 repeats after ten)
            for i, r in enumerate(res["variants"]):
                # a mean that rounds to zero (σ held where it happened to be right) on the log axis
                v = max(r["protocols"][pname][key]["mean"], 1e-3)
                ax.scatter(
                    r["us_per_tick_median"],
                    v,
                    marker="*" if r["default"] else "o",
                    s=140 if r["default"] else 50,
                    color=colours[i % len(colours)],
                )
                ax.annotate(
                    r["name"], (r["us_per_tick_median"], v), fontsize=6, xytext=(4, 3), textcoords="offset points"
                )
            ax.set_yscale("log")
            ax.set_xlabel("µs per tick (estimator.update, median)")
            ax.set_ylabel(label)
            ax.set_title(pname, fontsize=9)
            ax.grid(alpha=0.3)
    fig.suptitle("bench estimator: accuracy against cost (★ the service's default)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def ladder_markdown(res: dict) -> str:
    ps = res["protocols"]
    head = "| variant | µs/tick | " + " | ".join(f"{p}: T1 °C | σ MPa | h" for p in ps) + " |"
    lines = ["", "Errors mean / max; " + res["timing"] + ".", "", head, "|---|---|" + "---|---|---|" * len(ps)]
    for r in res["variants"]:
        cells = [f"**{r['name']}**" if r["default"] else r["name"], f"{r['us_per_tick_median']:.2f}"]
        for p in ps:
            e = r["protocols"][p]
            for k in ("T1", "sigma", "h"):
                cells.append(f"{e[k]['mean']:.2f} / {e[k]['max']:.2f}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _run_jobs(fn, jobs: list, workers: int) -> list:
    """``fn`` over ``jobs`` in order, on ``workers`` processes when more than one job and worker."""
    if workers > 1 and len(jobs) > 1:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=workers) as ex:
            return list(ex.map(fn, jobs))
    return [fn(j) for j in jobs]


# --- statistical consistency (NEES / NIS) --------------------------------------------------
# the states whose NEES is reported: T1, T2, sigma, h (the estimated physical quantities; the
# fractions, strain and R_el follow from them through the model and carry almost no process noise)
NEES_STATES = (0, 1, 6, 7)


class Traced(Protocol):
    """The wire-track reference of ``params`` (a TrackParams) with a per-tick trace the records
    do not hold: the filter's health flag and, ``with_nees``, the NEES of NEES_STATES (from the
    filter's covariance) and the NIS of each reading folded in.  Streamed one tick at a time."""

    name = "estimator-trace"
    stream_ticks = 1

    def __init__(self, params, with_nees: bool = False):
        from orca_ctrl.scenes.wire_track import WireTrackProtocol

        self.track = WireTrackProtocol(params)
        self.duration_s = self.track.duration_s
        self.with_nees = with_nees
        self.rows: list[np.ndarray] = []
        self.nees: list[float] = []
        self.nis: list[float] = []
        self.nees_each: list[np.ndarray] = []  # each state's e_i^2 / P_ii (which state makes the NEES)
        self.diverged: list[bool] = []
        self.innovation_mean: list[float] = []  # the health check's mean of nu / sqrt(S)
        self.misfit_weight: list[float] = []  # the weight the step's noise gave the misfit's (ekf.misfit_weight)
        self.wire: dict | None = None  # the learnt wire's factors and their sd at the last tick (a filter learning it)
        self._corrected = 0.0
        self._idx = np.array(NEES_STATES)

    def ref(self, t: float) -> float:
        return self.track.ref(t)

    def ref_array(self, t: np.ndarray) -> np.ndarray:
        return self.track.ref_array(t)

    def stream(self, rows: np.ndarray, estimator) -> None:
        from orca_ctrl import ekf as E

        k = estimator.k
        for row in rows:  # one row a batch (stream_ticks = 1)
            self.rows.append(row.copy())
            self.diverged.append(bool(k[E.K_DIVERGED] != 0.0))
            self.innovation_mean.append(float(k[E.K_BIAS]))
            self.misfit_weight.append(float(k[E.K_MISFIT]))
            if getattr(estimator, "learns_wire", False):
                self.wire = estimator.wire_factors()
            if self.with_nees:
                self.nis.append(float(k[E.K_NIS]) if k[E.K_CORRECTED] > self._corrected else math.nan)
                self._corrected = float(k[E.K_CORRECTED])
                e = (row[C_STATE0 : C_STATE0 + 8] - row[C_TRUE0 : C_TRUE0 + 8])[self._idx]
                P = estimator.P
                self.nees.append(float(e @ np.linalg.solve(P[np.ix_(self._idx, self._idx)], e)))
                self.nees_each.append(e * e / np.diag(P)[self._idx])


def scene_run(
    params,
    estimator_overrides: dict | None = None,
    with_nees: bool = False,
    plant_factory=None,
    actuator: dict | None = None,
) -> dict:
    """The wire-track scene of ``params`` through the service (``run_protocol``, sim rig, fast
    pace) with the per-tick trace of :class:`Traced`.  ``plant_factory(cfg)``: another truth (the
    mismatch study); ``actuator``: the configured (the filter's) actuator fields changed."""
    from orca_ctrl.runtime.service import run_protocol
    from orca_ctrl.scenes.wire_track import estimator_settings, scene_config

    cfg = scene_config(params, actuator=actuator)
    proto = Traced(params, with_nees)
    run_protocol(
        cfg,
        proto,
        duration_s=proto.duration_s,
        telemetry=False,
        install_signals=False,
        plant_factory=plant_factory,
        estimator_overrides={**estimator_settings(params), **(estimator_overrides or {})},
    )
    r = np.array(proto.rows)
    return {
        "t": r[:, COL["t"]],
        "truth": r[:, C_TRUE0 : C_TRUE0 + 8],
        "x_hat": r[:, C_STATE0 : C_STATE0 + 8],
        "nees": np.array(proto.nees) if with_nees else None,
        "nis": np.array(proto.nis) if with_nees else None,
        "nees_each": np.array(proto.nees_each) if with_nees else None,
        "diverged": np.array(proto.diverged),
        "innovation_mean": np.array(proto.innovation_mean),
        "misfit_weight": np.array(proto.misfit_weight),
        "armed": r[:, COL["armed"]],
        "I": r[:, COL["I"]],
        "wire": proto.wire,  # {parameter: (factor, sd)} at the end, a filter learning the wire
    }


def _noisy_truth(process_noise: tuple[float, ...], seed: int):
    """A plant factory: the configured lumped plant with N(0, q) on T1 and T2 at every step
    (``process_noise``: q_T1, q_T2 and, shaped as the filter's Q, q_T1, q_T2 over a step in which
    the plant's fractions move)."""

    def factory(cfg):
        from sim_plant.actuator import Actuator
        from sim_plant.noisy_plant import NoisyWirePlant
        from sim_plant.rig import actuator_kwargs, choose_model, plant_dt

        model, _why = choose_model(cfg)
        if model != "lumped":
            raise ValueError(
                f"process noise on the truth: the scene's plant is {model!r}; it exists for the lumped one"
            )
        return NoisyWirePlant(
            Actuator(**actuator_kwargs(cfg, for_plant=True)),
            q_T1=process_noise[0],
            q_T2=process_noise[1],
            q_transforming=tuple(process_noise[2:4]) if len(process_noise) == 4 else None,
            seed=10_000 + seed,
            dt=plant_dt(cfg),
            drive=cfg.controller.drive,
        )

    return factory


def consistency_run(
    options: dict,
    seed: int,
    estimator_overrides: dict | None = None,
    after_s: float = 20.0,
    process_noise: tuple[float, ...] | None = None,
    where: bool = False,
) -> dict:
    """One run of the scene with ``options`` and noise ``seed``: NEES and NIS after ``after_s``.
    ``process_noise`` (q_T1, q_T2 per plant step, the filter's 5 ms here, and optionally the two
    over a step in which the fractions move): the truth takes it (NoisyWirePlant)."""
    from orca_ctrl.scenes.wire_track import validate_params

    params = validate_params(dict(options, seed=seed))
    factory = _noisy_truth(process_noise, seed) if process_noise is not None else None
    r = scene_run(params, estimator_overrides, with_nees=True, plant_factory=factory)
    m = r["t"] >= after_s
    return {
        "t": r["t"][m],
        "nees": r["nees"][m],
        "nis": r["nis"][m],
        "nees_each": r["nees_each"][m],
        "diverged_ticks": int(r["diverged"].sum()),
        "innovation_mean_max": float(np.abs(r["innovation_mean"][m]).max()) if m.any() else 0.0,
        # the side the strain default bounds (estimator.bias_side): the largest mean above 0
        "innovation_mean_positive_max": float(max(0.0, r["innovation_mean"][m].max())) if m.any() else 0.0,
        # T1's error where it happens (t1_error_where), only when asked: the hour's ticks are many
        "where": (
            (
                (r["x_hat"][:, X_T1] - r["truth"][:, X_T1])[m],
                np.gradient(r["truth"][:, X_T1], r["t"])[m],
                r["I"][m] > OUTPUT_ON_A,
            )
            if where
            else None
        ),
    }


def chi2_band(dof: int, runs: int, q: float = 0.95) -> tuple[float, float]:
    """95 % band of the average of ``runs`` independent chi-square(dof) values."""
    from scipy.stats import chi2

    a = (1.0 - q) / 2.0
    return (float(chi2.ppf(a, dof * runs) / runs), float(chi2.ppf(1.0 - a, dof * runs) / runs))


def _consistency_job(job):
    opts, seed, ov, after, noise, where = job
    r = consistency_run(opts, seed, ov, after, noise, where)
    return (
        r["nees"],
        r["nis"],
        r["diverged_ticks"],
        r["nees_each"],
        r["innovation_mean_max"],
        r["t"],
        r["where"],
        r["innovation_mean_positive_max"],
    )


def _rms(e: np.ndarray) -> float | None:
    return float(np.sqrt(np.mean(e * e))) if e.size else None


def t1_error_where(out: list) -> dict:
    """T1's rms error over the seeds' ticks with the output off and on, and per band of the true
    T1's rate (T1_RATE_BANDS): whether the error is a transient of the operating point (a Q
    shaped by it could target it) or an offset through the cycle."""
    e = np.concatenate([o[6][0] for o in out])
    rate = np.concatenate([o[6][1] for o in out])
    on = np.concatenate([o[6][2] for o in out])
    bands = []
    for lo, hi in T1_RATE_BANDS:
        w = (rate >= lo) & (rate < hi)
        # an open end is None (JSON has no infinity)
        ends = {"from": lo if math.isfinite(lo) else None, "to": hi if math.isfinite(hi) else None}
        bands.append({**ends, "share": float(w.mean()), "rms": _rms(e[w])})
    return {"output_off": _rms(e[~on]), "output_on": _rms(e[on]), "on_share": float(on.mean()), "rate_bands": bands}


def consistency(
    options: dict,
    seeds: int,
    estimator_overrides: dict | None = None,
    after_s: float = 40.0,
    workers: int = 1,
    process_noise: tuple[float, ...] | None = None,
    windows: tuple[tuple[float, float], ...] = (),
    where: bool = False,
    first_seed: int = 0,
) -> dict:
    """Monte Carlo over ``seeds`` noise seeds from ``first_seed``: the time average of the
    ensemble-averaged NEES (NEES_STATES) and NIS, the chi-square 95 % bands of one tick's ensemble
    average, and the share of ticks whose ensemble average lies inside its band.  ``process_noise``: the truth's
    (consistency_run).  ``windows``: (from_s, to_s) spans whose ANEES, each state's e²/P and
    ANIS are also reported on their own (a state whose variance keeps falling below its error
    shows as a growing e²/P, which one mean over the run hides).  ``where``: T1's error by the
    operating point too (t1_error_where)."""
    jobs = [
        (options, s, estimator_overrides, after_s, process_noise, where) for s in range(first_seed, first_seed + seeds)
    ]
    out = _run_jobs(_consistency_job, jobs, workers)
    nees = np.array([o[0] for o in out])
    nis = np.array([o[1] for o in out])
    each = np.array([o[3] for o in out])  # (seeds, ticks, states)
    an = nees.mean(axis=0)
    # ticks without a reading folded in (gated) have no NIS: average over the seeds that have one
    have = np.sum(~np.isnan(nis), axis=0)
    ai = np.where(have > 0, np.nansum(nis, axis=0) / np.maximum(have, 1), np.nan)
    bn = chi2_band(len(NEES_STATES), seeds)
    bi = chi2_band(1, seeds)
    t = out[0][5]
    spans = []
    for a, b in windows:
        w = (t >= a) & (t < b)
        if not w.any():
            raise ValueError(f"windows: ({a}, {b}) s holds no tick of the run ({t[0]:.1f}-{t[-1]:.1f} s)")
        spans.append(
            {
                "from_s": a,
                "to_s": b,
                "anees_time_mean": float(an[w].mean()),
                "anees_each_time_mean": [float(v) for v in each[:, w].mean(axis=(0, 1))],
                "anis_time_mean": float(np.nanmean(ai[w])),
            }
        )
    return {
        "seeds": seeds,
        "nees_dof": len(NEES_STATES),
        "anees_time_mean": float(an.mean()),
        "anees_median": float(np.median(an)),
        "anees_band": bn,
        "anees_share_in_band": float(np.mean((an > bn[0]) & (an < bn[1]))),
        # each state's own normalised error (1 dof each, ideally 1): the time mean
        "anees_each_time_mean": [float(v) for v in each.mean(axis=(0, 1))],
        "anis_time_mean": float(np.nanmean(ai)),
        "anis_median": float(np.nanmedian(ai)),
        "anis_band": bi,
        "anis_share_in_band": float(np.nanmean((ai > bi[0]) & (ai < bi[1]))),
        "diverged_ticks": int(sum(o[2] for o in out)),
        # the health check's statistic (estimator.bias_diverge): its largest |mean nu / sqrt(S)|
        "innovation_mean_max": float(max(o[4] for o in out)),
        "innovation_mean_positive_max": float(max(o[7] for o in out)),
        **({"windows": spans} if windows else {}),
        **({"T1_error_where": t1_error_where(out)} if where else {}),
    }


def stochastic_twin(seeds: int = 10, workers: int = 1) -> list[dict]:
    """The default scene whose truth carries temperature process noise: the default filter with
    its own Q on the truth's T1 and T2 (its stochastic twin) and with a tenth of it, and the
    filter whose T1, T2 Q is that tenth on its own twin.  Rows as the consistency table's."""
    from orca_ctrl.estimator import DEFAULT_Q, DEFAULT_Q_TRANSFORMING

    q = DEFAULT_Q["strain"]
    qx = DEFAULT_Q_TRANSFORMING["strain"]
    tenth = {
        "Q_diag": (0.1 * q[0], 0.1 * q[1]) + tuple(q[2:]),
        "Q_diag_transforming": (0.1 * qx[0], 0.1 * qx[1]) + tuple(qx[2:]),
    }
    opts = dict(SCENE, controller="vpi", h=15.0, cycles=15)
    rows = (
        ("default", None, "the default's Q", 1.0),
        ("default", None, "a tenth of it", 0.1),
        ("T1's, T2's Q a tenth", tenth, "that tenth", 0.1),
    )
    return [
        {
            "scene": f"default scene, truth with {label} on T1, T2",
            "filter": name,
            "result": consistency(
                opts, seeds, ov, workers=workers, process_noise=(f * q[0], f * q[1], f * qx[0], f * qx[1])
            ),
        }
        for name, ov, label, f in rows
    ]


# The consistency against the body the filter is for, beside its twin: the default scene with
# the radial truth (the filter lumped, of the same geometry).  Whether the innovations see the
# body's error (a Q adapted to them would then tell the two truths apart) and whether T1's error
# there is a transient of the operating point or an offset through the cycle.
BODY_TRUTHS = (
    ("twin (lumped truth)", {}),
    ("radial truth, t_M 1 mm", {"model": "radial", "thickness_mm": 1.0}),
    ("radial truth, t_M 2 mm", {"model": "radial", "thickness_mm": 2.0}),
)
BODY_SEEDS = 4
OUTPUT_ON_A = 0.05  # A: the output counts as on above this current
T1_RATE_BANDS = ((-math.inf, -2.0), (-2.0, -0.5), (-0.5, 0.5), (0.5, 2.0), (2.0, math.inf))  # degC/s


# the filters run against them: the default (lumped) and the one on the radial model (its
# default mesh, 1 + 6 cells), whose own kind of truth the radial bodies are
BODY_FILTERS = (("default", None), ("radial model, 1 + 6 cells", RADIAL_FILTER))


def body_consistency(seeds: int = BODY_SEEDS, cycles: int = 15, workers: int = 1) -> list[dict]:
    """The consistency of each filter of BODY_FILTERS on the default scene against each truth of
    BODY_TRUTHS, with T1's error by the operating point.  Rows as the consistency table's."""
    opts = dict(SCENE, controller="vpi", h=15.0, cycles=cycles)
    cases = [(f"default scene, {name}", dict(opts, **o)) for name, o in BODY_TRUTHS]
    # the other two scenes of the consistency table against the radial body: a filter's Q is
    # chosen over a set of scenes of its own kind of truth
    cases += [(f"{name}, {BODY_TRUTHS[1][0]}", dict(o, cycles=cycles, **BODY_TRUTHS[1][1])) for name, o in Q_SCENES[1:]]
    return [
        {
            "scene": name,
            "filter": label,
            "result": consistency(o, seeds, ov, workers=workers, where=True),
        }
        for label, ov in BODY_FILTERS
        for name, o in cases
    ]


def body_where_markdown(res: list[dict]) -> str:
    bands = res[0]["result"]["T1_error_where"]["rate_bands"]

    def edge(v):
        return "" if v is None else f"{v:+g}"

    heads = [f"{edge(b['from'])}…{edge(b['to'])}" for b in bands]
    lines = [
        "",
        (
            "T1's rms error, °C, over the seeds' ticks after 40 s: with the output off and on, and per "
            "band of the true T1's rate, °C/s (the share of ticks in each)."
        ),
        "",
        "| filter | truth | output off | output on (share) | " + " | ".join(heads) + " |",
        "|---|---|---|---|" + "---|" * len(bands),
    ]

    def f(v):
        return "–" if v is None else f"{v:.2f}"

    for r in res:
        w = r["result"]["T1_error_where"]
        cells = [r["filter"], r["scene"], f(w["output_off"]), f"{f(w['output_on'])} ({100 * w['on_share']:.0f} %)"]
        cells += [f"{f(b['rms'])} ({100 * b['share']:.0f} %)" for b in w["rate_bands"]]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


# the scenes the consistency is shown on (strain sensing), beside the default scene
Q_SCENES = (
    ("h 15, 1-3 %, vpi (default scene)", dict(SCENE, controller="vpi", h=15.0)),
    ("h 5, 1-3 %, spi", dict(SCENE, controller="spi", h=5.0)),
    ("h 35, 1-1.2 %, k 0.65, vpi", dict(SCENE, controller="vpi", h=35.0, high=1.2, k_matrix=0.65)),
)


def _lifted_h(ov: dict, lift: float = 0.1) -> dict:
    """``ov`` with h's variance lifted back to ``lift`` after each reading in place of its floor."""
    return {**ov, "P_floor_diag": ov["P_floor_diag"][:X_H] + (0.0,), "P_lift_diag": (0.0,) * X_H + (lift,)}


# The hour of each consistency scene: a state whose variance keeps falling below an error that
# stays (an offset the noise and the kinks leave, as sigma's) has an e²/P that grows with time,
# which the table's 300 s do not show.  The first and the last 10 minutes, the default filter, the
# previous one (one Q, h lifted), that one with h floored in its place and the one with neither
# (sigma's floor only).
HOUR_SEEDS = 3
HOUR_CYCLES = 180  # 3600 s at the scenes' 20 s period
HOUR_WINDOWS = ((40.0, 640.0), (3000.0, 3600.0))
HOUR_FILTERS = (
    ("default", None),
    ("one Q, h lifted to 0.1 (the previous default)", ONE_Q),
    ("h floored at 0.1, not lifted", H_FLOORED),
    ("neither h's floor nor lift (σ's floor only)", {**H_FLOORED, "P_floor_diag": DEFAULT_P_FLOOR["strain"]}),
)


def _hour_job(job):
    name, opts, label, ov, seeds = job
    c = consistency(dict(opts, cycles=HOUR_CYCLES), seeds, ov, windows=HOUR_WINDOWS)
    return {"scene": name, "filter": label, "result": c}


def consistency_hour(seeds: int = HOUR_SEEDS, workers: int = 1) -> list[dict]:
    """The consistency of HOUR_FILTERS over the hour of every scene of Q_SCENES, per window of
    HOUR_WINDOWS (consistency's ``windows``)."""
    jobs = [(name, opts, label, ov, seeds) for label, ov in HOUR_FILTERS for name, opts in Q_SCENES]
    return _run_jobs(_hour_job, jobs, workers)


def consistency_hour_markdown(res: list[dict]) -> str:
    lines = [
        "",
        (
            "| filter | scene | seeds | window s | ANEES (4 dof) time mean | its band "
            "| each state's e²/P, T1 / T2 / σ / h | ANIS time mean | largest mean ν/√S, the hour |"
        ),
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in res:
        c = r["result"]
        for w in c["windows"]:
            lines.append(
                f"| {r['filter']} | {r['scene']} | {c['seeds']} | {w['from_s']:.0f}–{w['to_s']:.0f} "
                f"| {w['anees_time_mean']:.2f} | {c['anees_band'][0]:.2f}–{c['anees_band'][1]:.2f} "
                f"| {' / '.join(f'{v:.2f}' for v in w['anees_each_time_mean'])} | {w['anis_time_mean']:.2f} "
                f"| {c['innovation_mean_max']:.2f} |"
            )
    return "\n".join(lines) + "\n"


# The candidates Q, the variance floor and T1's Jacobian step were chosen from (each an
# [estimator] override): with the fixed T1 step, the previous Q, its sigma, h walk scaled down and
# removed, variance floors on the constants sigma and h (labelled by their standard deviation)
# and, with the lower floors, cooler temperatures (a smaller Q_T); then T1's step in its
# standard deviations (ekf.fd_columns), with and without a floor on sigma, and cooler
# temperatures with it
_Q0 = PREVIOUS_STRAIN_FILTER["Q_diag"]  # the strain default's one Q, then and now (a test checks it)
_Q1 = _Q0[:1] + (1e-5,) + _Q0[2:]  # T2's Q a tenth


def _floor(s2: float, h2: float) -> tuple[float, ...]:
    return (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, s2, h2)


def _spread(k: float, q: tuple, floor: tuple) -> dict:
    # every setting the candidates differ in, pinned, and the innovation-mean bound off (a fault
    # would end a candidate's hour): no candidate moves with the default
    return {"Q_diag": q, "P_floor_diag": floor, "P_lift_diag": (0.0,) * 8, "fd_spread_T1": k, "bias_diverge": 0.0}


def _fixed(q: tuple, floor: tuple) -> dict:
    return _spread(0.0, q, floor)


def _misfit(ov: dict, mean: tuple[float, float] = (0.1, 0.2), release_s: float = 600.0) -> dict:
    """``ov`` with its noise moved to the one Q where the readings' running mean misfit passes ``mean``."""
    return {**ov, "Q_misfit_diag": _Q0, "Q_misfit_mean": mean, "Q_misfit_release_s": release_s}


MISFIT_CANDIDATE = "… h lifted to 0.1, Q_T x 1, 0.3; x 0.1, 0.03 transforming; one Q on a misfit 0.1–0.2, held 600 s"


def _shaped(still: tuple[float, float], transforming: tuple[float, float]) -> dict:
    """The default's step and floors with T1's and T2's Q scaled from _Q0's: ``still`` while the
    fractions are still, ``transforming`` over a step in which they move."""
    return {
        **_spread(1.25, (_Q0[0] * still[0], _Q0[1] * still[1]) + _Q0[2:], _floor(0.0625, 0.1)),
        "Q_diag_transforming": (_Q0[0] * transforming[0], _Q0[1] * transforming[1]) + _Q0[2:],
    }


Q_CANDIDATES = (
    ("previous Q (σ, h walk)", _fixed(Q_BEFORE, _floor(0, 0))),
    ("σ, h walk x 0.05", _fixed(_Q0[:6] + (1e-5, 1e-6), _floor(0, 0))),
    ("σ, h constants, no floor", _fixed(_Q0, _floor(0, 0))),
    ("floor σ 0.17, h 0.5", _fixed(_Q0, _floor(0.03, 0.25))),
    ("floor σ 0.25, h 0.5", _fixed(_Q0, _floor(0.0625, 0.25))),
    ("floor σ 0.25, h 0.71", _fixed(_Q0, _floor(0.0625, 0.5))),
    ("floor σ 0.25, h 0.32", _fixed(_Q0, _floor(0.0625, 0.1))),
    ("floor σ 0.14, h 0.32, Q_T x 0.5", _fixed((5e-4, 5e-5) + _Q0[2:], _floor(0.02, 0.1))),
    ("floor σ 0.14, h 0.32, Q_T x 0.3", _fixed((3e-4, 3e-5) + _Q0[2:], _floor(0.02, 0.1))),
    ("T1 step 1.25 sd, no floor", _spread(1.25, _Q0, _floor(0, 0))),
    ("T1 step 1 sd, floor σ 0.25", _spread(1.0, _Q0, _floor(0.0625, 0))),
    ("T1 step 1.25 sd, floor σ 0.25", _spread(1.25, _Q0, _floor(0.0625, 0))),
    ("T1 step 1.5 sd, floor σ 0.25", _spread(1.5, _Q0, _floor(0.0625, 0))),
    ("T1 step 1.25 sd, floor σ 0.25, Q_T2 x 0.1", _spread(1.25, _Q1, _floor(0.0625, 0))),
    ("T1 step 1.5 sd, floor σ 0.25, h 0.22, Q_T2 x 0.1", _spread(1.5, _Q1, _floor(0.0625, 0.05))),
    ("T1 step 1 sd, floor σ 0.25, Q_T x 0.3, 0.1", _spread(1.0, (3e-4, 1e-5) + _Q0[2:], _floor(0.0625, 0))),
    ("T1 step 1.25 sd, floor σ 0.25, h 0.32", _spread(1.25, _Q0, _floor(0.0625, 0.1))),
    (
        "T1 step 1.25 sd, floor σ 0.25, h 0.32, Q_T x 0.3, 0.1",
        _spread(1.25, (3e-4, 1e-5) + _Q0[2:], _floor(0.0625, 0.1)),
    ),
    ("… h 0.32, Q_T x 0.5, 0.15", _shaped((0.5, 0.15), (0.5, 0.15))),
    ("… h 0.32, Q_T x 1, 0.3; x 0.1, 0.03 transforming", _shaped((1.0, 0.3), (0.1, 0.03))),
    ("… h lifted to 0.1 (not floored)", _lifted_h(_spread(1.25, _Q0, _floor(0.0625, 0.1)))),
    ("… h lifted to 0.1, Q_T x 1, 0.3; x 0.1, 0.03 transforming", _lifted_h(_shaped((1.0, 0.3), (0.1, 0.03)))),
    (MISFIT_CANDIDATE, _misfit(_lifted_h(_shaped((1.0, 0.3), (0.1, 0.03))))),
    ("… h 0.32, Q_T x 0.5, 0.15; x 0.1, 0.03 transforming", _shaped((0.5, 0.15), (0.1, 0.03))),
    # the two that lost wrong starts with h floored, lifted: what the twin's band costs off the twin
    ("… h lifted to 0.1, Q_T x 0.5, 0.15; x 0.1, 0.03 transforming", _lifted_h(_shaped((0.5, 0.15), (0.1, 0.03)))),
    ("… h lifted to 0.1, Q_T x 0.5, 0.15; x 0.05, 0.015 transforming", _lifted_h(_shaped((0.5, 0.15), (0.05, 0.015)))),
    # the 1.5 sd step with h lifted, and with half the temperatures' Q where the fractions move
    ("T1 step 1.5 sd, floor σ 0.25, h lifted to 0.1", _lifted_h(_spread(1.5, _Q0, _floor(0.0625, 0.1)))),
    (
        "T1 step 1.5 sd, floor σ 0.25, h lifted to 0.1; Q_T x 0.5 transforming",
        _lifted_h(
            {
                **_spread(1.5, _Q0, _floor(0.0625, 0.1)),
                "Q_diag_transforming": (_Q0[0] * 0.5, _Q0[1] * 0.5) + _Q0[2:],
            }
        ),
    ),
)
# the radial body the candidates are also run against (MISMATCH's row): the lumped model's error
# that the temperatures' process noise stands for
Q_RADIAL = "radial truth, t_M 2 mm"
Q_GUARD = "T1 step 1.25 sd, floor σ 0.25, h 0.32"  # the candidate the fast check runs (fast_check)
Q_NEES_SEEDS = 4  # per scene, in the study (the consistency table above: 10 on the default scene)


def _q_job(job):
    from orca_ctrl.scenes.wire_track import run_wire_track

    label, ov, seeds = job
    hour = []
    for seed in seeds:
        r = long_run(1.0, seed=seed, chunk_s=600.0, estimator=ov)
        hour.append(
            {
                "seed": seed,
                "sigma_first_10min": r["per_hour"][0]["sigma"]["mean"],
                "sigma_last_10min": r["per_hour"][-1]["sigma"]["mean"],
                "T1_last_10min": r["per_hour"][-1]["T1"]["mean"],
                "T1_max_after_10min": max(h["T1"]["max"] for h in r["per_hour"][1:]),
            }
        )
    rad = run_wire_track({"controller": "spi", "cycles": 2, "model": "radial"}, ov)
    c = rad.metrics["cycles"][-1]
    every = [_wrong_job((pn, po, s0, h0), ov) for pn, po in WRONG_PROTOCOLS for s0 in WRONG_SIGMA0 for h0 in WRONG_H0]
    wrong = [w for w in every if (w["sigma0"], w["h0"]) == (180.0, 30.0)]  # one per protocol, in order
    src = run_wire_track(dict(WRONG_PROTOCOLS[0][1], cycles=2, sigma0_estimate=180.0, h0_estimate=30.0), ov)
    anees = [consistency(dict(opts, cycles=15), Q_NEES_SEEDS, ov) for _, opts in Q_SCENES]
    (case,) = [c for c in MISMATCH if c[0] == Q_RADIAL]
    body = _mismatch_job((*case, dict(SCENE, controller="vpi", cycles=15), ov))
    return {
        "label": label,
        "overrides": {k: list(v) if isinstance(v, tuple) else v for k, v in ov.items()},
        "hour": hour,
        "sigma_last_10min_max": max(h["sigma_last_10min"] for h in hour),
        "radial_hold_error": max(c["heating"]["steady_error"], c["cooling"]["steady_error"]),
        "radial_eps_error": float(np.mean(np.abs(rad.x_hat[:, X_EPS] - rad.truth[:, X_EPS]))),
        "wrong_start_180_30_converge_s": [w["converge_s"] for w in wrong],
        "wrong_starts_converged": sum(w["converge_s"] is not None for w in every),
        # converged is within CONV_H; an h held near that edge by its floor (its variance there
        # before its error) passes it and is over-confident for good: the worst h at the end
        "wrong_starts_h_last_120s_max": max(w["last_120s"]["h"]["mean"] for w in every),
        "wrong_starts": len(every),
        "source_test_sigma_mean": errors_after(src, 120.0)["sigma"]["mean"],
        "anees_time_mean": [a["anees_time_mean"] for a in anees],
        "anees_band": [a["anees_band"] for a in anees],
        "anis_time_mean": [a["anis_time_mean"] for a in anees],
        "radial_T1_mean": body["T1"]["mean"],
        "radial_sigma_mean": body["sigma"]["mean"],
    }


def q_study(seeds=(1, 2, 3), workers: int = 1) -> list[dict]:
    """Every candidate of Q_CANDIDATES: the correct-start hour of the default service over
    ``seeds`` (mean |sigma error| in its first and last 10 minutes), the radial-truth 2-cycle
    hold error (mismatch absorbed early), the convergence from sigma0 180 / h0 30 on both
    protocols, every wrong start's convergence and its h error at the end, the source's test, the
    ANEES, ANIS on every scene of Q_SCENES and the errors against the radial body of MISMATCH's
    row Q_RADIAL (the default scene, after 120 s)."""
    jobs = [(label, ov, tuple(seeds)) for label, ov in Q_CANDIDATES]
    return _run_jobs(_q_job, jobs, workers)


def _is_default(ov: dict) -> bool:
    """A candidate's settings are the strain default's (a lift it does not list: none)."""
    from orca_ctrl.estimator import (
        DEFAULT_FD_SPREAD,
        DEFAULT_P_FLOOR,
        DEFAULT_P_LIFT,
        DEFAULT_Q,
        DEFAULT_Q_MISFIT,
        DEFAULT_Q_MISFIT_MEAN,
        DEFAULT_Q_MISFIT_RELEASE_S,
        DEFAULT_Q_TRANSFORMING,
    )

    ov = {"P_lift_diag": (0.0,) * 8, "Q_misfit_mean": (0.0, 0.0), "Q_misfit_release_s": 0.0, **ov}
    return bool(
        np.allclose(ov["Q_misfit_mean"], DEFAULT_Q_MISFIT_MEAN["strain"])
        and np.isclose(ov["Q_misfit_release_s"], DEFAULT_Q_MISFIT_RELEASE_S["strain"])
        and np.allclose(ov.get("Q_misfit_diag", ov["Q_diag"]), DEFAULT_Q_MISFIT["strain"])
        and np.allclose(ov["Q_diag"], DEFAULT_Q["strain"])
        and np.allclose(ov.get("Q_diag_transforming", ov["Q_diag"]), DEFAULT_Q_TRANSFORMING["strain"])
        and np.allclose(ov["P_floor_diag"], DEFAULT_P_FLOOR["strain"])
        and np.isclose(ov["fd_spread_T1"], DEFAULT_FD_SPREAD["strain"])
        and np.allclose(ov["P_lift_diag"], DEFAULT_P_LIFT["strain"])
    )


def q_markdown(rows: list[dict]) -> str:
    lines = [
        "",
        (
            "| candidate | hour: mean abs σ error, first → last 10 min, per seed, MPa "
            "| hour: max abs T1 error after 10 min, per seed, °C | radial 2-cycle hold error % "
            "| σ0 180 / h0 30 converged after s (source, default scene) | wrong starts converged "
            "| wrong starts: worst mean abs h error, last 120 s "
            "| source test σ error MPa "
            f"| ANEES time mean per scene ({Q_NEES_SEEDS} seeds; band) "
            "| radial truth t_M 2 mm: mean abs T1 °C / σ MPa error | |"
        ),
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        t1 = ", ".join(f"{h['T1_max_after_10min']:.1f}" for h in r["hour"])
        hr = ", ".join(f"{h['sigma_first_10min']:.1f} → {h['sigma_last_10min']:.1f}" for h in r["hour"])
        cv = ", ".join("never" if v is None else f"{v:.0f}" for v in r["wrong_start_180_30_converge_s"])
        an = ", ".join(
            f"**{a:.1f}**" if b[0] < a < b[1] else f"{a:.1f}" for a, b in zip(r["anees_time_mean"], r["anees_band"])
        )
        # a candidate whose published overrides list no lift or bound ran with none
        ov = {"P_lift_diag": (0.0,) * 8, "bias_diverge": 0.0, **r["overrides"]}
        chosen = ""
        same = {k: np.allclose(ov[k], v) for k, v in PREVIOUS.items()}
        if _is_default(ov):
            chosen = "**default**"
        elif all(same.values()):
            chosen = "previous default"
        elif same["Q_diag"] and same["fd_spread_T1"] and np.allclose(ov["P_floor_diag"], CONSISTENT_P_FLOOR):
            chosen = "previous floor option"
        ws = f"{r['wrong_starts_converged']} of {r['wrong_starts']}"
        lines.append(
            f"| {r['label']} | {hr} | {t1} | {100 * r['radial_hold_error']:.3f} | {cv} | {ws} "
            f"| {r['wrong_starts_h_last_120s_max']:.2f} "
            f"| {r['source_test_sigma_mean']:.2f} | {an} ({r['anees_band'][0][0]:.2f}–{r['anees_band'][0][1]:.2f}) "
            f"| {r['radial_T1_mean']:.2f} / {r['radial_sigma_mean']:.2f} | {chosen} |"
        )
    return "\n".join(lines) + "\n"


def consistency_markdown(res: list[dict]) -> str:
    lines = [
        "",
        (
            "| filter | scene | seeds | ANEES (4 dof) time mean / median | its band | ticks in band "
            "| each state's e²/P, T1 / T2 / σ / h | ANIS time mean / median | its band | ticks in band "
            "| largest mean ν/√S |"
        ),
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in res:
        c = r["result"]
        lines.append(
            f"| {r.get('filter', 'default')} | {r['scene']} | {c['seeds']} "
            f"| {c['anees_time_mean']:.2f} / {c['anees_median']:.2f} "
            f"| {c['anees_band'][0]:.2f}–{c['anees_band'][1]:.2f} | {100 * c['anees_share_in_band']:.0f} % "
            f"| {' / '.join(f'{v:.2f}' for v in c['anees_each_time_mean'])} "
            f"| {c['anis_time_mean']:.2f} / {c['anis_median']:.2f} | {c['anis_band'][0]:.2f}–{c['anis_band'][1]:.2f} "
            f"| {100 * c['anis_share_in_band']:.0f} % | {c.get('innovation_mean_max', math.nan):.2f} |"
        )
    return "\n".join(lines) + "\n"


# --- convergence from wrong starts ----------------------------------------------------------
WRONG_SIGMA0 = (150.0, 180.0, 220.0, 250.0)
WRONG_H0 = (5.0, 30.0, 45.0)
# converged: from this time on |sigma error| <= 5 MPa and |h error| <= 1.5 W/(m^2 K) (10 % of the true 15)
CONV_SIGMA = 5.0
CONV_H = 1.5
WRONG_PROTOCOLS = (
    ("source protocol", {"controller": "spi", "delay": 120.0, "activation": 36.0, "period": 120.0, "cycles": 3}),
    ("default scene", dict(SCENE, controller="vpi", cycles=30)),
)


def converge_time(run) -> float | None:
    from orca_ctrl.interfaces import X_H, X_SIGMA

    d = run.x_hat - run.truth
    bad = (np.abs(d[:, X_SIGMA]) > CONV_SIGMA) | (np.abs(d[:, X_H]) > CONV_H)
    if bad[-1]:
        return None
    i = np.nonzero(bad)[0]
    return 0.0 if i.size == 0 else float(run.t[i[-1] + 1])


def _wrong_job(job, estimator_overrides: dict | None = None):
    from orca_ctrl.scenes.wire_track import run_wire_track

    pname, opts, s0, h0 = job
    run = run_wire_track(dict(opts, sigma0_estimate=s0, h0_estimate=h0), estimator_overrides)
    tc = converge_time(run)
    row = {
        "protocol": pname,
        "sigma0": s0,
        "h0": h0,
        "converge_s": tc,
        "diverged_ticks": run.estimator_stats["diverged_ticks"],
    }
    row["after"] = errors_after(run, tc) if tc is not None else None
    row["last_120s"] = errors_after(run, float(run.t[-1]) - 120.0)
    return row


def wrong_starts(workers: int = 1, protocols=WRONG_PROTOCOLS, sigma0=WRONG_SIGMA0, h0=WRONG_H0) -> list[dict]:
    """Every (sigma0, h0) on every protocol: the time to converge and the errors afterwards."""
    jobs = [(pn, po, s, h) for pn, po in protocols for s in sigma0 for h in h0]
    return _run_jobs(_wrong_job, jobs, workers)


def wrong_start_markdown(rows: list[dict]) -> str:
    lines = [
        "",
        (
            "| protocol | σ0 MPa | h0 | converged after s | T1 °C after | σ MPa after | h after "
            "| σ MPa, last 120 s | diverged ticks |"
        ),
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        a = r["after"]
        cells = [
            r["protocol"],
            f"{r['sigma0']:g}",
            f"{r['h0']:g}",
            "never" if r["converge_s"] is None else f"{r['converge_s']:.1f}",
        ]
        if a is None:
            cells += ["–", "–", "–"]
        else:
            cells += [f"{a[k]['mean']:.2f} / {a[k]['max']:.2f}" for k in ("T1", "sigma", "h")]
        e = r["last_120s"]["sigma"]
        cells.append(f"{e['mean']:.2f} / {e['max']:.2f}")
        cells.append(str(r["diverged_ticks"]))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


# --- long runs --------------------------------------------------------------------------------
class LongRun(Protocol):
    """The default service's square reference (1-3 %, 20 s, 2 s contracted) for ``hours`` of
    simulated time, its errors accumulated online (the run outlasts the ring): per chunk of
    ``chunk_s`` the sum and max |x_hat - x| of T1, sigma, h, the estimate of each tick against
    the plant at the sample it corrected with (the record's state and truth columns); NaN ticks;
    P checked symmetric positive definite and the health option's mean of nu / sqrt(S) read
    after every batch of ``stream_ticks`` ticks (a 5-s mean read every second)."""

    name = "estimator-long-run"
    stream_ticks = 200

    def __init__(self, hours: float, chunk_s: float, period_s: float):
        self.square = SquareReference(
            low=0.01, high=0.03, period_s=20.0, activation_s=2.0, cycles=max(1, round(hours * 3600.0 / 20.0))
        )
        self.duration_s = self.square.duration_s
        self.chunk_ticks = round(chunk_s / period_s)
        self.n_chunks = max(1, round(self.duration_s / chunk_s))
        self.sum = np.zeros((self.n_chunks, 3))
        self.max = np.zeros((self.n_chunks, 3))
        self.count = np.zeros(self.n_chunks)
        self.nan_ticks = 0
        self.spd_checks = 0
        self.spd_failures = 0
        self.innovation_mean_max = 0.0
        self.innovation_mean_positive_max = 0.0
        self._scratch = np.zeros((8, 8))
        self._cols = [C_STATE0 + i for i in (X_T1, X_SIGMA, X_H)]
        self._true = [C_TRUE0 + i for i in (X_T1, X_SIGMA, X_H)]

    def ref(self, t: float) -> float:
        return self.square.ref(t)

    def ref_array(self, t: np.ndarray) -> np.ndarray:
        return self.square.ref_array(t)

    def stream(self, rows: np.ndarray, estimator) -> None:
        chunk = np.minimum(rows[:, COL["tick"]].astype(np.int64) // self.chunk_ticks, self.n_chunks - 1)
        e = np.abs(rows[:, self._cols] - rows[:, self._true])
        self.nan_ticks += int(np.count_nonzero(~np.isfinite(e).all(axis=1)))
        np.add.at(self.sum, chunk, e)
        np.maximum.at(self.max, chunk, e)
        np.add.at(self.count, chunk, 1.0)
        self.spd_checks += 1
        if not is_spd(estimator.compiled_stage()[0], self._scratch):
            self.spd_failures += 1
        mean = float(estimator.k[K_BIAS])
        self.innovation_mean_max = max(self.innovation_mean_max, abs(mean))
        self.innovation_mean_positive_max = max(self.innovation_mean_positive_max, mean)


def long_run(
    hours: float, seed: int = 0, chunk_s: float = 3600.0, estimator: dict | None = None, plant: dict | None = None
) -> dict:
    """:class:`LongRun` through the service (``run_protocol``, sim rig, fast pace, the default
    configuration with the variable PI and strain noise seed ``seed``; ``plant``: [plant] fields on
    top, another truth).  Per chunk: mean and max |error| of T1, sigma, h; over the run: NaN
    ticks, the SPD checks, the health flag's diverged ticks, the largest |mean nu / sqrt(S)| read."""
    from orca_ctrl.config import config_from_dict
    from orca_ctrl.runtime.service import run_protocol

    data = {
        "controller": {"kind": "vpi"},
        "loop": {"pace": "fast"},
        "plant": {"seed": seed, **(plant or {})},
        "telemetry": {"enabled": False},
        "logging": {"enabled": False},
        "rig": {"kind": "sim"},
    }
    if estimator:
        data["estimator"] = dict(estimator)
    cfg = config_from_dict(data)
    proto = LongRun(hours, chunk_s, 1.0 / cfg.loop.rate_hz)
    res = run_protocol(cfg, proto, duration_s=proto.duration_s, telemetry=False, install_signals=False)
    st = res.summary["estimator"]
    rows = [
        {
            "hour": i + 1,
            **{
                name: {"mean": float(proto.sum[i, j] / proto.count[i]), "max": float(proto.max[i, j])}
                for j, name in enumerate(("T1", "sigma", "h"))
            },
        }
        for i in range(proto.n_chunks)
    ]
    return {
        "hours": hours,
        "chunk_s": chunk_s,
        "per_hour": rows,
        "nan_ticks": proto.nan_ticks,
        "spd_checks": proto.spd_checks,
        "spd_failures": proto.spd_failures,
        "diverged_ticks": st["diverged_ticks"],
        "gated": st["gated"],
        "reacquired": st["reacquired"],
        "innovation_mean_max": proto.innovation_mean_max,
        "innovation_mean_positive_max": proto.innovation_mean_positive_max,
        "drift": drift(rows),
    }


# no drift: the last hour's mean |error| within the first hour's (x DRIFT_FACTOR plus a floor
# below which an error is noise), and the least-squares slope of the hourly means, over the run,
# smaller than that same allowance
DRIFT_FACTOR = 1.5
DRIFT_FLOOR = {"T1": 0.1, "sigma": 0.5, "h": 0.1}


def drift(rows: list[dict]) -> dict:
    out = {}
    hrs = np.array([r["hour"] for r in rows], dtype=float)
    for k, floor in DRIFT_FLOOR.items():
        means = np.array([r[k]["mean"] for r in rows])
        allow = DRIFT_FACTOR * means[0] + floor
        slope = float(np.polyfit(hrs, means, 1)[0]) if len(rows) > 2 else 0.0
        out[k] = {
            "first_hour_mean": float(means[0]),
            "last_hour_mean": float(means[-1]),
            "allowed": float(allow),
            "slope_per_hour": slope,
            "slope_over_run": slope * (len(rows) - 1),
            "ok": bool(means[-1] <= allow and abs(slope) * (len(rows) - 1) <= allow),
        }
    return out


# The radial filter against its own kind of truth for hours: the default service with the radial
# plant (the [plant] default mesh, 4 + 32 cells, t_M 1 mm) and the filter on the radial model
LONG_BODY_PLANT = {"model": "radial"}
LONG_BODY_LABEL = "the radial filter (1 + 6 cells) against the radial truth, t_M 1 mm"


def long_body(long_hours=(1.0, 24.0)) -> list[dict]:
    return [
        dict(
            long_run(h, chunk_s=600.0 if h <= 1.0 else 3600.0, estimator=RADIAL_FILTER, plant=LONG_BODY_PLANT),
            label=LONG_BODY_LABEL,
        )
        for h in long_hours
    ]


# --- model mismatch and the temperature margin -------------------------------------------------
# (name, truth model, truth Actuator changes, truth wire (SMAParams) factors, the true stress's
# factor from LOAD_CHANGE_AT_S on or None); the filter keeps the nominal lumped model of the same
# geometry and starts at the nominal sigma and h
# mid-hold of the seventh period: the filter has learnt sigma, the errors are counted (120 s on)
LOAD_CHANGE_AT_S = 130.0
MISMATCH = (
    ("none (twin, with noise)", "lumped", {}, {}, None),
    ("radial truth, t_M 1 mm", "radial", {}, {}, None),
    ("radial truth, t_M 2 mm", "radial", {"thickness_mm": 2.0}, {}, None),
    ("radial truth, t_M 4 mm", "radial", {"thickness_mm": 4.0}, {}, None),
    ("true h x0.5", "lumped", {"h": 7.5}, {}, None),
    ("true h x2", "lumped", {"h": 30.0}, {}, None),
    ("C_A +10 %", "lumped", {}, {"C_A": 1.1}, None),
    ("C_A -10 %", "lumped", {}, {"C_A": 0.9}, None),
    ("C_M +10 %", "lumped", {}, {"C_M": 1.1}, None),
    ("C_M -10 %", "lumped", {}, {"C_M": 0.9}, None),
    ("eps_L +10 %", "lumped", {}, {"eps_L": 1.1}, None),
    ("eps_L -10 %", "lumped", {}, {"eps_L": 0.9}, None),
    ("resistivities +10 %", "lumped", {}, {"rho_A": 1.1, "rho_M": 1.1}, None),
    ("resistivities -10 %", "lumped", {}, {"rho_A": 0.9, "rho_M": 0.9}, None),
    ("load +15 % at 130 s", "lumped", {}, {}, 1.15),
    ("load -15 % at 130 s", "lumped", {}, {}, 0.85),
    ("load +30 % at 130 s", "lumped", {}, {}, 1.3),
    ("load -30 % at 130 s", "lumped", {}, {}, 0.7),
    # past it the estimate's error up to the output off no longer grows (by hand, +45 % to +100 %):
    # the readings are followed at the gate's bounded rate and the check trips at the same tick
    ("load +60 % at 130 s", "lumped", {}, {}, 1.6),
)
# T1 error beyond this without the health flag set is a silent divergence
SILENT_T1_C = 10.0


def _mismatch_job(job):
    from orca_ctrl.scenes.wire_track import DT, TrackParams
    from sim_plant.actuator import Actuator, SMAParams
    from sim_plant.load_change import LoadChangePlant
    from sim_plant.plant import WirePlant

    # (name, truth model, actuator changes, wire factors, load factor, scene options[, estimator overrides])
    name, model, act_changes, wire_factors, load, opts, *overrides = job
    params = TrackParams(**opts)
    nominal = Actuator()
    wire = SMAParams(**{k: getattr(nominal.wire, k) * f for k, f in wire_factors.items()})
    truth_act = Actuator(**dict(act_changes, wire=wire.model_dump() if wire_factors else nominal.wire.model_dump()))
    # the filter: the nominal actuator of the same geometry (the scene's h and sigma)
    r = scene_run(
        params,
        overrides[0] if overrides else None,
        plant_factory=lambda cfg: (
            WirePlant(truth_act, model=model, dt=DT)
            if load is None
            else LoadChangePlant(
                truth_act, model=model, dt=DT, sigma_after=load * truth_act.sigma, at_s=LOAD_CHANGE_AT_S
            )
        ),
        actuator={"thickness_mm": truth_act.thickness_mm},
    )
    d = r["x_hat"] - r["truth"]
    under = r["truth"][:, X_T1] - r["x_hat"][:, X_T1]  # > 0: the wire hotter than the filter says
    under_T2 = r["truth"][:, X_T2] - r["x_hat"][:, X_T2]  # > 0: the matrix hotter than the filter says
    big = np.abs(d[:, X_T1]) > SILENT_T1_C
    first_big = int(np.argmax(big)) if big.any() else None
    first_flag = int(np.argmax(r["diverged"])) if r["diverged"].any() else None
    silent = first_big is not None and (first_flag is None or first_flag > first_big)
    # the errors while the output may heat on the estimate: from 120 s on, up to the tick the
    # service turned it off after the health flag (safety polls the flag every few ticks; off and
    # kept off from then, nothing heats the wire on a stale estimate)
    m = r["t"] >= 120.0 - 1e-9
    live = len(m)
    if first_flag is not None:
        off = np.flatnonzero(r["armed"][first_flag:] == 0.0)
        live = first_flag + (int(off[0]) if off.size else len(m) - first_flag)
        m[live:] = False
    return {
        "case": name,
        "T1": _err(d[m, X_T1]),
        "sigma": _err(d[m, X_SIGMA]),
        "h": _err(d[m, X_H]),
        "T1_under_max": float(under[m].max()) if m.any() else None,
        "T2_under_max": float(under_T2[m].max()) if m.any() else None,
        "true_T1_max": float(r["truth"][:, X_T1].max()),
        "diverged_ticks": int(r["diverged"].sum()),
        "flagged_s": float(r["t"][first_flag]) if first_flag is not None else None,
        # the largest |mean nu / sqrt(S)| from the start while the output may heat: the check's statistic
        "innovation_mean_max": float(np.abs(r["innovation_mean"][:live]).max()) if live > 0 else None,
        "innovation_mean_positive_max": float(max(0.0, r["innovation_mean"][:live].max())) if live > 0 else None,
        "silent_divergence": bool(silent),
        # a filter learning the wire: its factors (C_A's, the resistivities') and their sd at the end
        **({"wire_factors_end": {k: list(v) for k, v in r["wire"].items()}} if r["wire"] else {}),
    }


# The same cases for the radial filter (1 + 6 cells): its truth is the radial plant (4 + 32 cells)
# of each case's geometry, t_M 1 mm where the case does not set it, so the first row is its
# nearest twin (another mesh) and the rest are the parameter mismatches on top of the body
MISMATCH_RADIAL = tuple(
    ("none (radial truth t_M 1 mm, with noise)" if name.startswith("none") else name, "radial", act, wire, load)
    for name, _, act, wire, load in MISMATCH
    if name != "radial truth, t_M 1 mm"
)


def mismatch_radial(workers: int = 1) -> dict:
    """:func:`mismatch` for the radial filter over MISMATCH_RADIAL: its errors and temperature
    margins (a rig running it must keep margins at or above these too)."""
    return mismatch(workers, MISMATCH_RADIAL, estimator=RADIAL_FILTER)


# The same cases read by self-sensing (the wire's resistance V/I, the lumped filter): the
# resistivities are then the sensor's calibration as well as the heat's source.
SELF_SENSING = dict(SCENE, controller="vpi", cycles=15, sensing="resistance")


def mismatch_self_sensing(workers: int = 1) -> dict:
    """:func:`mismatch` read by self-sensing (SELF_SENSING): its errors and temperature margins."""
    return mismatch(workers, options=SELF_SENSING)


def mismatch(workers: int = 1, cases=MISMATCH, options: dict | None = None, estimator: dict | None = None) -> dict:
    """Every mismatch case on the default scene (vpi, strain sensing, 300 s; errors after 120 s).
    The temperature margin is the largest amount by which the true T1 exceeded the estimate in any
    case, rounded up to the next degree: the service's T1 limit acts on the estimate, so it must sit
    that far below the highest true T1 the wire may see."""
    opts = dict(SCENE, controller="vpi", cycles=15) if options is None else options
    jobs = [(*case, opts, *((estimator,) if estimator else ())) for case in cases]
    rows = _run_jobs(_mismatch_job, jobs, workers)
    worst = max((r["T1_under_max"] for r in rows if r["T1_under_max"] is not None), default=math.inf)
    worst_T2 = max((r["T2_under_max"] for r in rows if r["T2_under_max"] is not None), default=math.inf)
    return {
        "rows": rows,
        "T1_margin_C": float(math.ceil(worst)),
        "worst_T1_under_C": worst,
        "T2_margin_C": float(math.ceil(worst_T2)),
        "worst_T2_under_C": worst_T2,
        "silent_divergences": sum(r["silent_divergence"] for r in rows),
    }


def mismatch_markdown(res: dict, whose: str | None = None, margins_note: str | None = None) -> str:
    lines = [
        "",
        (
            "| truth differs by | T1 °C | σ MPa | h | true T1 above estimate, max °C "
            "| true T2 above estimate, max °C | largest mean ν/√S, size / above 0 | health flag at, s | diverged ticks "
            "| T1 error past 10 °C before the flag |"
        ),
        "|---|---|---|---|---|---|---|---|---|---|",
    ]

    def num(v):
        return "—" if v is None else f"{v:.2f}"

    for r in res["rows"]:
        errs = (
            "—" if r[k]["mean"] is None else f"{r[k]['mean']:.2f} / {r[k]['max']:.2f}" for k in ("T1", "sigma", "h")
        )
        lines.append(
            f"| {r['case']} | "
            + " | ".join(errs)
            + f" | {num(r.get('T1_under_max'))} | {num(r.get('T2_under_max'))} | {num(r.get('innovation_mean_max'))} / "
            + f"{num(r.get('innovation_mean_positive_max'))} "
            + f"| {num(r.get('flagged_s'))} "
            + f"| {r['diverged_ticks']} | {'yes' if r['silent_divergence'] else 'no'} |"
        )
    if whose is None:
        lead = "Temperature margins"
        use = (
            ", applied by the safety check as `safety.T1_estimate_margin_C` and `safety.T2_estimate_margin_C` "
            "(an estimate faults above its maximum less the margin; the defaults must stay at or above these figures)"
        )
    else:
        lead = f"{whose[0].upper()}{whose[1:]} temperature margins"
        use = margins_note or (
            "; the defaults of `safety.T1_estimate_margin_C` and `safety.T2_estimate_margin_C` must stay at or "
            "above these figures too"
        )
    lines.append(
        f"\n{lead} (the largest true-above-estimate temperature, rounded up): **T1 {res['T1_margin_C']:.0f} °C**, "
        f"**T2 {res.get('T2_margin_C', math.nan):.0f} °C**{use}.\n"
    )
    return "\n".join(lines) + "\n"


# --- the Q candidates on a rig whose parameters are off --------------------------------------
# The Q study runs its candidates on their twin and on one radial body.  A Q that trusts the model
# more (less temperature noise, above all where the fractions move) meets the twin's NEES band,
# while a rig's wire differs from its nominal parameters by a few per cent: each candidate over
# every constant mismatch of MISMATCH (the truth's parameters; the load changes are the bias
# check's own rows), run as the service runs it (the strain's innovation-mean check at its
# default), beside the default scene's ANEES over the consistency table's seeds and as many more.
Q_MISMATCH_CANDIDATES = (
    "T1 step 1.25 sd, floor σ 0.25, h 0.32",
    "T1 step 1.5 sd, floor σ 0.25",
    "T1 step 1.25 sd, floor σ 0.25, Q_T2 x 0.1",
    "T1 step 1.5 sd, floor σ 0.25, h 0.22, Q_T2 x 0.1",
    "T1 step 1.25 sd, floor σ 0.25, h 0.32, Q_T x 0.3, 0.1",
    "… h 0.32, Q_T x 0.5, 0.15",
    "… h 0.32, Q_T x 1, 0.3; x 0.1, 0.03 transforming",
    "… h lifted to 0.1 (not floored)",
    "… h lifted to 0.1, Q_T x 1, 0.3; x 0.1, 0.03 transforming",
    MISFIT_CANDIDATE,
    "… h 0.32, Q_T x 0.5, 0.15; x 0.1, 0.03 transforming",
    "… h lifted to 0.1, Q_T x 0.5, 0.15; x 0.1, 0.03 transforming",
    "… h lifted to 0.1, Q_T x 0.5, 0.15; x 0.05, 0.015 transforming",
    "T1 step 1.5 sd, floor σ 0.25, h lifted to 0.1",
    "T1 step 1.5 sd, floor σ 0.25, h lifted to 0.1; Q_T x 0.5 transforming",
)
Q_MISMATCH_CASES = tuple(c for c in MISMATCH if c[4] is None and c[0] != MISMATCH[0][0])


def _as_served(ov: dict) -> dict:
    """A candidate with the innovation-mean check the service runs on strain."""
    from orca_ctrl.estimator import DEFAULT_BIAS_DIVERGE, DEFAULT_BIAS_SIDE

    return {**ov, "bias_diverge": DEFAULT_BIAS_DIVERGE["strain"], "bias_side": DEFAULT_BIAS_SIDE["strain"]}


def q_mismatch(seeds: int = 10, workers: int = 1) -> list[dict]:
    """Each candidate of Q_MISMATCH_CANDIDATES over Q_MISMATCH_CASES on the default scene (vpi,
    300 s, errors after 120 s) and its ANEES there over ``seeds``: which mismatches its health
    flag trips on (the service then turns the output off), which it lets pass 10 degC silently."""
    cand = dict(Q_CANDIDATES)
    return off_nominal({lab: _as_served(cand[lab]) for lab in Q_MISMATCH_CANDIDATES}, seeds, workers)


def off_nominal(served: dict[str, dict], seeds: int = 10, workers: int = 1) -> list[dict]:
    """Each filter of ``served`` (label -> EKFSettings overrides, as the service runs it) over
    Q_MISMATCH_CASES on the default scene and its ANEES there over two sets of ``seeds``."""
    opts = dict(SCENE, controller="vpi", cycles=15)
    jobs = [(*case, opts, served[lab]) for lab in served for case in Q_MISMATCH_CASES]
    rows = _run_jobs(_mismatch_job, jobs, workers)
    n = len(Q_MISMATCH_CASES)
    out = []
    for i, label in enumerate(served):
        mine = rows[i * n : (i + 1) * n]
        # the consistency table's seeds and as many others: a few seeds' transients carry the mean
        c, c2 = (
            consistency(dict(Q_SCENES[0][1], cycles=15), seeds, served[label], workers=workers, first_seed=f)
            for f in (0, seeds)
        )
        flags = [r["flagged_s"] for r in mine if r["flagged_s"] is not None]
        under = [r["T1_under_max"] for r in mine if r["T1_under_max"] is not None]
        out.append(
            {
                "label": label,
                "default_scene": {
                    k: c[k]
                    for k in ("seeds", "anees_time_mean", "anees_band", "anees_each_time_mean", "anis_time_mean")
                },
                "default_scene_other_seeds": {
                    k: c2[k] for k in ("seeds", "anees_time_mean", "anees_each_time_mean", "anis_time_mean")
                },
                "cases": n,
                "flagged": [r["case"] for r in mine if r["flagged_s"] is not None],
                "first_flag_s": min(flags) if flags else None,
                "silent": [r["case"] for r in mine if r["silent_divergence"]],
                "T1_under_max": max(under) if under else None,
                "innovation_mean_positive_max": max(r["innovation_mean_positive_max"] or 0.0 for r in mine),
                "rows": mine,
            }
        )
    return out


def q_mismatch_markdown(rows: list[dict], is_default=None) -> str:
    """The off-nominal table; ``is_default(label)`` marks the default's row (unset: the Q candidate
    whose settings are the default's)."""
    if is_default is None:
        cand = dict(Q_CANDIDATES)

        def is_default(label):
            return _is_default(cand[label])

    lines = [
        "",
        (
            "| candidate | default scene: ANEES time mean (seeds; band) / each state's e²/P, T1 / T2 / σ / h "
            "| the same, the next seeds "
            "| constant mismatches flagged, of all (the service turns the output off) | first flag at, s "
            "| T1 error past 10 °C before the flag | true T1 above estimate, max °C, unflagged runs "
            "| largest mean ν/√S above 0 |"
        ),
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        c, c2 = r["default_scene"], r["default_scene_other_seeds"]
        lo, hi = c["anees_band"]
        a = f"{c['anees_time_mean']:.2f}"
        a = f"**{a}**" if lo < c["anees_time_mean"] < hi else a
        each = " / ".join(f"{v:.2f}" for v in c["anees_each_time_mean"])
        a2 = f"{c2['anees_time_mean']:.2f}"
        a2 = f"**{a2}**" if lo < c2["anees_time_mean"] < hi else a2
        each2 = " / ".join(f"{v:.2f}" for v in c2["anees_each_time_mean"])
        seeds2 = f"{c['seeds']}–{c['seeds'] + c2['seeds'] - 1}"
        flagged = f"{len(r['flagged'])} of {r['cases']}" + (f" ({', '.join(r['flagged'])})" if r["flagged"] else "")
        silent = ", ".join(r["silent"]) or "none"
        first = "—" if r["first_flag_s"] is None else f"{r['first_flag_s']:.1f}"
        under = "—" if r["T1_under_max"] is None else f"{r['T1_under_max']:.2f}"
        label = r["label"] + (" (**default**)" if is_default(r["label"]) else "")
        lines.append(
            f"| {label} | {a} ({c['seeds']}; {lo:.2f}–{hi:.2f}) / {each} | {a2} (seeds {seeds2}) / {each2} "
            f"| {flagged} | {first} | {silent} "
            f"| {under} | {r['innovation_mean_positive_max']:.2f} |"
        )
    return "\n".join(lines) + "\n"


# --- the wire learnt ------------------------------------------------------------------------------
# The filter's temperature noise covers, among the rest, a transformation whose model is a few per
# cent off; a filter that learns the wire's C_A and resistivities (estimator.learn_wire_sd, states of
# their own) could take that up instead.  Each variant over the off-nominal wires and the default
# scene's two seed sets, as the Q candidates are (off_nominal), with one Q (the previous default's,
# the filter they were measured against): whether the learnt factors let the filter be consistent
# on its twin without tripping on a wire 10 % off.
WIRE_LEARNT_CANDIDATES = (
    ("not learnt (one Q, the previous default)", {}),
    ("C_A and resistivities, sd 0.05", {"learn_wire_sd": {"C_A": 0.05, "resistivities": 0.05}}),
    (
        "… lifted to sd 0.01",
        {
            "learn_wire_sd": {"C_A": 0.05, "resistivities": 0.05},
            "learn_wire_lift_sd": {"C_A": 0.01, "resistivities": 0.01},
        },
    ),
    (
        "… floored at sd 0.01",
        {
            "learn_wire_sd": {"C_A": 0.05, "resistivities": 0.05},
            "learn_wire_floor_sd": {"C_A": 0.01, "resistivities": 0.01},
        },
    ),
    (
        "… floored at sd 0.02",
        {
            "learn_wire_sd": {"C_A": 0.05, "resistivities": 0.05},
            "learn_wire_floor_sd": {"C_A": 0.02, "resistivities": 0.02},
        },
    ),
    (
        "resistivities only, sd 0.05, floored at 0.01",
        {"learn_wire_sd": {"resistivities": 0.05}, "learn_wire_floor_sd": {"resistivities": 0.01}},
    ),
    ("C_A only, sd 0.05, floored at 0.02", {"learn_wire_sd": {"C_A": 0.05}, "learn_wire_floor_sd": {"C_A": 0.02}}),
    ("C_A only, sd 0.03, floored at 0.015", {"learn_wire_sd": {"C_A": 0.03}, "learn_wire_floor_sd": {"C_A": 0.015}}),
    ("C_A only, sd 0.03, floored at 0.02", {"learn_wire_sd": {"C_A": 0.03}, "learn_wire_floor_sd": {"C_A": 0.02}}),
    ("C_A only, sd 0.02, floored at 0.01", {"learn_wire_sd": {"C_A": 0.02}, "learn_wire_floor_sd": {"C_A": 0.01}}),
)
# and with the shaped Q that meets the twin's band and trips on C_A and the resistivities 10 % off
# (the off-nominal table's "… h lifted to 0.1, Q_T x 1, 0.3; x 0.1, 0.03 transforming"): the case
# the learnt wire was to cure
WIRE_LEARNT_SHAPED = "… h lifted to 0.1, Q_T x 1, 0.3; x 0.1, 0.03 transforming"


def wire_learnt(seeds: int = 10, workers: int = 1) -> list[dict]:
    """:func:`off_nominal` over :func:`wire_learnt_candidates` (one Q with the wire learnt),
    each run's learnt factors at its end kept in its rows."""
    return off_nominal({lab: _as_served(ov) for lab, ov in wire_learnt_candidates()}, seeds, workers)


def wire_learnt_candidates() -> tuple[tuple[str, dict], ...]:
    """WIRE_LEARNT_CANDIDATES and the shaped Q of WIRE_LEARNT_SHAPED with the wire learnt."""
    shaped = dict(Q_CANDIDATES)[WIRE_LEARNT_SHAPED]
    both = {"learn_wire_sd": {"C_A": 0.05, "resistivities": 0.05}}
    floored = {**both, "learn_wire_floor_sd": {"C_A": 0.02, "resistivities": 0.02}}
    return tuple((label, {**ONE_Q, **ov}) for label, ov in WIRE_LEARNT_CANDIDATES) + (
        ("shaped Q (x 0.1, 0.03 transforming), C_A and resistivities sd 0.05", {**shaped, **both}),
        ("… floored at sd 0.02 (shaped Q)", {**shaped, **floored}),
    )


def wire_learnt_markdown(rows: list[dict]) -> str:
    cand = dict(wire_learnt_candidates())
    # every filter here keeps one Q (the default's shaping and misfit off): none is the default
    table = q_mismatch_markdown(rows, is_default=lambda label: False)
    # where each learning filter ends on the wires whose parameter it learns, 10 % off
    lines = [
        "",
        "| filter | C_A +10 %: C_A factor (sd) | C_A -10 % | resistivities +10 %: their factor (sd) "
        "| resistivities -10 % |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        if "learn_wire_sd" not in cand[r["label"]]:
            continue
        by_case = {x["case"]: x.get("wire_factors_end", {}) for x in r["rows"]}

        def end(case, name, by_case=by_case):
            f = by_case[case].get(name)
            return "—" if f is None else f"{f[0]:.3f} ({f[1]:.3f})"

        lines.append(
            f"| {r['label']} | {end('C_A +10 %', 'C_A')} | {end('C_A -10 %', 'C_A')} "
            f"| {end('resistivities +10 %', 'resistivities')} | {end('resistivities -10 %', 'resistivities')} |"
        )
    return table + "\n".join(lines) + "\n"


# --- published figures ------------------------------------------------------------------------
def twin_markdown(rows: list[dict]) -> str:
    lines = [
        "",
        (
            "| controller | sensing | simulated s | largest relative error (any state, any tick) | max abs T1 error °C "
            "| ticks in another zone | zone changes | gated |"
        ),
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['controller']} | {r['sensing']} | {r['duration_s']:.0f} | {r['max_rel_error']:.1e} "
            f"| {r['max_abs_error']['T1']:.1e} | {r['zone_mismatch_ticks']} | {r['zone_changes']} | {r['gated']} |"
        )
    return "\n".join(lines) + "\n"


def long_markdown(runs: list[dict]) -> str:
    lines = []
    for r in runs:
        first, last = r["per_hour"][0], r["per_hour"][-1]
        q = f", {r['label']}" if "label" in r else ", the default filter"
        lines.append(
            f"\n**{r['hours']:g} h**{q} ({len(r['per_hour'])} chunks of {r['chunk_s']:g} s): NaN ticks {r['nan_ticks']}, "
            f"P symmetric positive definite at {r['spd_checks'] - r['spd_failures']} of {r['spd_checks']} checks, "
            f"diverged ticks {r['diverged_ticks']}, gated {r['gated']}, re-acquired {r['reacquired']}, "
            f"largest mean ν/√S {r['innovation_mean_max']:.2f} in size, "
            f"{r.get('innovation_mean_positive_max', math.nan):+.2f} above 0 (read every second).\n"
        )
        lines.append(
            "| | first chunk mean / max | last chunk mean / max | allowed (last mean) | slope over the run | no drift |"
        )
        lines.append("|---|---|---|---|---|---|")
        for k, unit in (("T1", "°C"), ("sigma", "MPa"), ("h", "W/(m²K)")):
            d = r["drift"][k]
            lines.append(
                f"| {k} {unit} | {first[k]['mean']:.2f} / {first[k]['max']:.2f} | {last[k]['mean']:.2f} / "
                f"{last[k]['max']:.2f} | {d['allowed']:.2f} | {d['slope_over_run']:+.2f} | {'yes' if d['ok'] else 'NO'} |"
            )
    return "\n".join(lines) + "\n"


def _guard_parts(estimator_overrides: dict | None = None) -> dict:
    """The fast check's short runs of the wrong start, the hour, the radial body and the
    consistency, with ``estimator_overrides`` (None: the default filter)."""
    wrong = _wrong_job(
        (
            "source protocol",
            {"controller": "spi", "delay": 10.0, "activation": 5.0, "period": 20.0, "cycles": 1},
            180.0,
            30.0,
        ),
        estimator_overrides,
    )
    body = (
        "radial truth, t_M 2 mm",
        "radial",
        {"thickness_mm": 2.0},
        {},
        None,
        dict(SCENE, controller="vpi", cycles=7),
    )
    return {
        "wrong_start_30s": {"converge_s": wrong["converge_s"], "last": wrong["last_120s"]},
        "long_60s": long_run(60.0 / 3600.0, chunk_s=60.0, estimator=estimator_overrides)["per_hour"],
        "mismatch_radial_140s": _mismatch_job((*body, estimator_overrides)),
        "consistency_1_seed_60s": consistency(dict(SCENE, controller="vpi", cycles=3), 1, estimator_overrides),
    }


# the wire-learning filter the fast check runs (both factors: every path of the learnt wire)
WIRE_GUARD = "… floored at sd 0.02"


def fast_check() -> dict:
    """Deterministic figures the docs test recomputes (seconds): a short run of every study's code
    path.  Published beside the tables, so a change of the code that moves the published numbers
    moves these too."""
    from orca_ctrl.estimator import DEFAULT_Q, DEFAULT_Q_TRANSFORMING
    from orca_ctrl.scenes.track_table import summarise
    from orca_ctrl.scenes.wire_track import run_wire_track

    run = run_wire_track(dict(SCENE, controller="vpi", cycles=2))
    row = summarise(
        {"controller": "vpi", "low": 1.0, "high": 3.0, "h": 15.0, "k_matrix": 0.28, "sensing": "strain", "cycles": 2}
    )
    (rise,) = [c for c in MISMATCH if c[0] == "load +30 % at 130 s"]
    load = _mismatch_job((*rise, dict(SCENE, controller="vpi", cycles=7)))
    q, qx = DEFAULT_Q["strain"], DEFAULT_Q_TRANSFORMING["strain"]
    noisy = consistency(dict(SCENE, controller="vpi", cycles=3), 1, process_noise=(q[0], q[1], qx[0], qx[1]))
    body = consistency(dict(SCENE, controller="vpi", cycles=3, **BODY_TRUTHS[2][1]), 1, where=True)
    body_radial = consistency(dict(SCENE, controller="vpi", cycles=3, **BODY_TRUTHS[2][1]), 1, RADIAL_FILTER)
    long_radial = long_run(60.0 / 3600.0, chunk_s=60.0, estimator=RADIAL_FILTER, plant=LONG_BODY_PLANT)
    (rad_c_m,) = [c for c in MISMATCH_RADIAL if c[0] == "C_M -10 %"]
    mis_radial = _mismatch_job((*rad_c_m, dict(SCENE, controller="vpi", cycles=7), RADIAL_FILTER))
    (c_a_low,) = [c for c in MISMATCH if c[0] == "C_A -10 %"]
    learnt = _as_served(dict(WIRE_LEARNT_CANDIDATES)[WIRE_GUARD])
    wire = _mismatch_job((*c_a_low, dict(SCENE, controller="vpi", cycles=7), learnt))
    # the Q study runs its candidates only, each with every setting it differs in pinned: one of
    # them through the study's paths guards it, where the default's parts move with the default
    return {
        # six minutes: h's variance reaches its lift (a minute's parts end before it)
        "long_360s": long_run(0.1, chunk_s=360.0)["per_hour"],
        "q_candidate_60s": {"candidate": Q_GUARD, **_guard_parts(dict(Q_CANDIDATES)[Q_GUARD])},
        **_guard_parts(),
        "stochastic_twin_1_seed_60s": noisy,
        "body_1_seed_60s": body,
        "body_radial_filter_1_seed_60s": body_radial,
        "long_body_60s": long_radial["per_hour"],
        "mismatch_radial_filter_c_m_140s": mis_radial,
        "mismatch_load_rise_140s": load,
        "wire_learnt_c_a_low_140s": {"candidate": WIRE_GUARD, **wire},
        "default_scene_40s": errors_after(run, 0.0),
        "twin_20s": twin_case("vpi", "strain", 20.0)["max_rel_error"],
        "track_row_2_cycles": {k: v for k, v in row.items() if isinstance(v, (int, float)) or v is None},
    }


SECTIONS = (
    "estimator-twin",
    "estimator-ladder",
    "estimator-consistency",
    "estimator-stochastic-twin",
    "estimator-consistency-hour",
    "estimator-consistency-body",
    "estimator-q",
    "estimator-q-mismatch",
    "estimator-wrong-start",
    "estimator-long",
    "estimator-long-body",
    "estimator-mismatch",
    "estimator-mismatch-radial",
    "estimator-mismatch-self-sensing",
    "estimator-wire-learnt",
)


def render(res: dict) -> dict:
    """Markdown of every section from the results JSON (the docs test renders the same)."""
    return {
        "estimator-twin": twin_markdown(res["twin"]),
        "estimator-ladder": ladder_markdown(res["ladder"]),
        "estimator-consistency": consistency_markdown(res["consistency"]),
        "estimator-stochastic-twin": consistency_markdown(res["stochastic_twin"]),
        "estimator-consistency-hour": consistency_hour_markdown(res["consistency_hour"]),
        "estimator-consistency-body": consistency_markdown(res["body"]) + body_where_markdown(res["body"]),
        "estimator-q": q_markdown(res["q"]),
        "estimator-q-mismatch": q_mismatch_markdown(res["q_mismatch"]),
        "estimator-wire-learnt": wire_learnt_markdown(res["wire_learnt"]),
        "estimator-wrong-start": wrong_start_markdown(res["wrong_starts"]),
        "estimator-long": long_markdown(res["long"]),
        "estimator-long-body": long_markdown(res["long_body"]),
        "estimator-mismatch": mismatch_markdown(res["mismatch"]),
        "estimator-mismatch-radial": mismatch_markdown(res["mismatch_radial"], "the radial filter's"),
        "estimator-mismatch-self-sensing": mismatch_markdown(
            res["mismatch_self_sensing"],
            "self-sensing's",
            "; a self-sensing rig sets `safety.T1_estimate_margin_C` and `safety.T2_estimate_margin_C` at or "
            "above these figures (deploy/OPERATOR.md)",
        ),
    }


def _same(a, b) -> bool:
    """Equal as published (through JSON), floats to 1e-9 relative."""
    a, b = json.loads(json.dumps(a)), json.loads(json.dumps(b))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, float) or isinstance(b, float):
        return a is not None and b is not None and math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)
    return a == b


def _kept(new, published) -> bool:
    """``new`` gives every value of ``published`` (_same); a key ``new`` adds to a dict, also in
    a list's dicts, is no move."""
    if isinstance(new, dict) and isinstance(published, dict):
        return published.keys() <= new.keys() and all(_kept(new[k], v) for k, v in published.items())
    if isinstance(new, list) and isinstance(published, list):
        return len(new) == len(published) and all(_kept(a, b) for a, b in zip(new, published))
    return _same(new, published)


# the studies a fast-check part is a short run of (the Q study's part: one of its candidates through
# the consistency, a wrong start, the hour and the radial body); a part not named here guards every
# study
FAST_CHECK_STUDIES = {
    "twin_20s": {"twin"},
    "wrong_start_30s": {"wrong_starts"},
    "long_60s": {"long"},
    "mismatch_radial_140s": {"mismatch", "q_mismatch", "mismatch_self_sensing", "wire_learnt"},
    "mismatch_load_rise_140s": {"mismatch", "q_mismatch", "mismatch_self_sensing", "wire_learnt"},
    "consistency_1_seed_60s": {"consistency", "consistency_hour", "wire_learnt"},
    "wire_learnt_c_a_low_140s": {"wire_learnt"},
    "q_candidate_60s": {"q", "q_mismatch"},
    "stochastic_twin_1_seed_60s": {"stochastic_twin"},
    "body_1_seed_60s": {"body"},
    "body_radial_filter_1_seed_60s": {"body", "ladder"},
    "long_body_60s": {"long_body"},
    "mismatch_radial_filter_c_m_140s": {"mismatch_radial"},
}

STUDIES = (
    "fast_check",
    "twin",
    "ladder",
    "consistency",
    "stochastic_twin",
    "consistency_hour",
    "body",
    "q",
    "q_mismatch",
    "wrong_starts",
    "long",
    "long_body",
    "mismatch",
    "mismatch_radial",
    "mismatch_self_sensing",
    "wire_learnt",
)


def run_all(
    workers: int = 2, seeds: int = 10, long_hours=(1.0, 24.0), only: tuple[str, ...] | None = None, base=None
) -> dict:
    """Every study of STUDIES, or those in ``only`` with the others' results kept from ``base``
    (a published JSON: one study rerun without the hour of the rest)."""
    for name in only or ():
        if name not in STUDIES:
            raise ValueError(f"study {name!r}: allowed one of: {', '.join(STUDIES)}")
    res = dict(base or {})

    def want(name: str) -> bool:
        return only is None or name in only

    if want("fast_check"):
        res["fast_check"] = fast_check()
    if want("twin"):
        res["twin"] = twin(3600.0)
    if want("ladder"):
        res["ladder"] = ladder()
    if want("consistency"):
        res["consistency"] = [
            {
                "scene": name,
                "filter": label,
                "result": consistency(dict(opts, cycles=15), seeds if i == 0 else 4, ov, workers=workers),
            }
            for label, ov in (
                ("default", None),
                ("one Q (the previous default)", ONE_Q),
                ("previous: fixed T1 step, no floor", PREVIOUS),
            )
            for i, (name, opts) in enumerate(Q_SCENES)
        ]
    if want("stochastic_twin"):
        res["stochastic_twin"] = stochastic_twin(seeds, workers=workers)
    if want("consistency_hour"):
        res["consistency_hour"] = consistency_hour(workers=workers)
    if want("body"):
        res["body"] = body_consistency(workers=workers)
    if want("q"):
        res["q"] = q_study(workers=workers)
    if want("q_mismatch"):
        res["q_mismatch"] = q_mismatch(seeds, workers=workers)
    if want("wrong_starts"):
        res["wrong_starts"] = wrong_starts(workers=workers)
    if want("long"):
        # the hour in 10-minute chunks (drift within it), the day in hours, the day once more with
        # another noise seed, and the day with the filter before (strain a state, the previous Q)
        res["long"] = [long_run(h, chunk_s=600.0 if h <= 1.0 else 3600.0) for h in long_hours]
        res["long"].append(dict(long_run(max(long_hours), seed=1), label="noise seed 1"))
        res["long"].append(
            dict(long_run(max(long_hours), estimator=BEFORE), label="before: strain a state, previous Q")
        )
        res["long"].append(
            dict(long_run(max(long_hours), estimator=PREVIOUS), label="previous: fixed T1 step, no floor")
        )
    if want("long_body"):
        res["long_body"] = long_body(long_hours)
    if want("mismatch"):
        res["mismatch"] = mismatch(workers=workers)
    if want("mismatch_radial"):
        res["mismatch_radial"] = mismatch_radial(workers=workers)
    if want("mismatch_self_sensing"):
        res["mismatch_self_sensing"] = mismatch_self_sensing(workers=workers)
    if want("wire_learnt"):
        res["wire_learnt"] = wire_learnt(seeds, workers=workers)
    return res


def main(argv: list[str] | None = None) -> int:
    """python -m orca_ctrl.bench.estimator [--write docs/control.md] [--json docs/figures/estimator.json]
    [--plot docs/figures/estimator_ladder.png] [--workers N]: every estimator study, its tables
    written between the <!-- estimator-*:begin/end --> markers."""
    import argparse
    import sys

    from orca_ctrl.scenes.track_table import _replace

    ap = argparse.ArgumentParser(description="estimator studies (docs/control.md)")
    ap.add_argument("--write", default=None)
    ap.add_argument("--json", default=None)
    ap.add_argument("--plot", default=None)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument(
        "--track-table",
        default=None,
        metavar="JSON",
        help="also regenerate the controller tables and bench ekf (orca_ctrl.scenes.track_table) into "
        "--write, their rows into JSON",
    )
    ap.add_argument(
        "--from-json",
        default=None,
        metavar="JSON",
        help="render the sections from this published JSON instead of running the studies "
        "(after a change of the tables' wording only); with --only, the results kept",
    )
    ap.add_argument(
        "--only",
        default=None,
        metavar="STUDY[,STUDY]",
        help=f"with --from-json: rerun these studies ({', '.join(STUDIES)}), the others' results kept from that JSON",
    )
    a = ap.parse_args(argv)
    if not 1 <= a.workers <= 64:
        print(f"error: --workers must be in [1, 64] (got {a.workers})", file=sys.stderr)
        return 2
    only = tuple(v.strip() for v in a.only.split(",") if v.strip()) if a.only is not None else None
    if only is not None:
        bad = [v for v in only if v not in STUDIES]
        if bad or not only:
            print(f"error: --only {a.only!r}: allowed a comma list of: {', '.join(STUDIES)}", file=sys.stderr)
            return 2
        if not a.from_json:
            print("error: --only needs --from-json (the results of the studies not rerun)", file=sys.stderr)
            return 2
        if not a.json:
            print("error: --only needs --json (the merged results the tables are rendered from)", file=sys.stderr)
            return 2
    base = None
    if a.from_json:
        with open(a.from_json) as fh:
            base = json.load(fh)
        missing = [s for s in STUDIES if s not in base and (only is None or s not in only)]
        if missing:
            print(f"error: --from-json {a.from_json}: no results of {', '.join(missing)} (rerun them)", file=sys.stderr)
            return 2
    if only is not None and "fast_check" in only:
        # the fast check guards the studies kept: a part it had that moved means the code no
        # longer gives them (a new part, or a new figure in a part, is only added); a part whose
        # studies are all rerun here guards nothing kept.  It takes seconds, so it runs first:
        # a refusal costs no study's run
        checked = fast_check()
        moved = [
            k
            for k, v in base["fast_check"].items()
            if not _kept(checked.get(k), v) and not FAST_CHECK_STUDIES.get(k, {None}) <= set(only)
        ]
        if moved:
            print(
                f"error: --only: the fast check moved ({', '.join(moved)}): the kept studies are no longer "
                "what the code gives; rerun them all (no --only)",
                file=sys.stderr,
            )
            return 1
        base = dict(base, fast_check=checked)
        only = tuple(v for v in only if v != "fast_check")
    res = base if only is None and base is not None else run_all(workers=a.workers, only=only, base=base)
    md = render(res)
    for name in SECTIONS:
        print(md[name])
    if a.json and (not a.from_json or only is not None):
        with open(a.json, "w") as fh:
            json.dump(res, fh, indent=1)
    if a.plot:
        plot_ladder(res["ladder"], a.plot)
    if a.write:
        with open(a.write) as fh:
            text = fh.read()
        for name in SECTIONS:
            text = _replace(text, name, md[name])
        with open(a.write, "w") as fh:
            fh.write(text)
    if a.track_table:
        from orca_ctrl.scenes import track_table

        args = ["--workers", str(a.workers), "--json", a.track_table, "--bench"]
        return track_table.main(args + (["--write", a.write] if a.write else []))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
