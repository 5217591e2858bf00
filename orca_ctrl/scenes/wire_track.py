"""Scene wire-track (scenes.md): closed-loop strain tracking of a square reference.

The plant (``sim_plant.plant.WirePlant``, lumped: t_M = 1 mm, the source's case, Biot
h t_M / k_m <= 0.14 over the scene's range; ``model="radial"`` makes the truth the
radial model while the filter stays lumped -- a model-mismatch test) is the truth with its own actuator
(``sigma``, ``h``); the filter starts from its own estimates (``sigma0_estimate``,
``h0_estimate``) and sees only the noisy measurement (strain, or the supply's V/I
readback for self-sensing); the controller (standard or variable PI) drives the plant
through the filter.  Metrics use the plant's true strain.

Tick order (as the loop): read the sample of the state at t -> ``estimator.update``
with the command of the last period -> ``controller.update`` with ref(t) -> plant
steps over [t, t + dt] with the new command.

Reference: ``delay`` s at ``high``, then per period ``activation`` s at ``low``
(contracted, heated) and the rest at ``high``.

Metrics per cycle and segment (heating = the low segment, cooling = the high one):
- ``rise_time_s``: reference change to the strain entering the band of +-5 % of the
  step |high - low| around the new reference and staying in it to the segment end;
  None if it is outside at the end.
- ``overshoot``: the largest excursion of the strain past the new reference, on the
  far side of the travel (below ``low`` while contracting, above ``high`` while
  extending), as a positive strain; 0 if it never passes.
- ``steady_error``: mean |ref - eps| over the last 0.5 s of the segment.
- per cycle ``energy_J`` (electrical into the wire), ``T1_max_C``, ``T2_max_C``.
Estimator errors after max(120 s, delay): mean and max |x_hat - x| of T1, T2, sigma,
h, eps and the share of ticks whose filter zone differs from the plant's.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from drivers.interface import S_I, S_STRAIN, S_T, S_V, S_VALID, new_sample
from orca_ctrl.config import allowed_range
from orca_ctrl.controllers import make_controller
from orca_ctrl.estimator import make_estimator
from orca_ctrl.interfaces import N_X, X_EPS, X_H, X_SIGMA, X_T1, X_T2
from sim_plant.actuator import Actuator
from sim_plant.plant import WirePlant

DT = 0.005
# s, the longest run: every tick is recorded (~60 float64 a tick: 4e6 ticks ~ 2 GB); 20 000 s
# is over five hours of tracking
MAX_TRACK_S = 20000.0
ERROR_AFTER_S = 120.0
BAND = 0.05
STEADY_WINDOW_S = 0.5


class TrackParams(BaseModel):
    """Scene options (cli.md wire-track; strains here in percent as on the CLI)."""
    model_config = ConfigDict(extra="forbid", frozen=True)

    controller: Literal["spi", "vpi"] = Field("spi", description="standard or variable PI")
    low: float = Field(1.0, ge=0.0, le=8.0, description="contracted reference, % strain")
    high: float = Field(3.0, ge=0.0, le=8.0, description="extended reference, % strain")
    period: float = Field(20.0, gt=0.0, le=3600.0, description="reference period, s")
    activation: float = Field(2.0, gt=0.0, le=3600.0, description="time at low per period, s")
    delay: float = Field(0.0, ge=0.0, le=3600.0, description="time at high before the first step, s")
    cycles: int = Field(3, ge=1, le=1000, description="number of periods")
    h: float = Field(15.0, ge=1.0, le=200.0, description="true convection coefficient, W/(m^2 K)")
    k_matrix: float = Field(0.28, ge=0.05, le=5.0, description="matrix conductivity, W/(m K)")
    sigma: float = Field(200.0, ge=0.0, le=600.0, description="true wire stress, MPa")
    sigma0_estimate: float | None = Field(None, ge=0.0, le=600.0, description="filter's initial sigma, MPa (None: truth)")
    h0_estimate: float | None = Field(None, gt=0.0, le=200.0, description="filter's initial h, W/(m^2 K) (None: truth)")
    noise: float = Field(5e-5, ge=0.0, le=0.01, description="strain measurement noise std, plain fraction")
    seed: int = Field(0, ge=0, le=2**32 - 1, description="noise seed")
    sensing: Literal["strain", "resistance"] = Field("strain", description="what the filter measures")
    probe_V: float = Field(0.1, ge=0.0, le=1.0, description="resistance sensing: lowest output (probe), V")
    noise_V: float = Field(1e-3, ge=0.0, le=0.1, description="resistance sensing: V readback noise std, V")
    noise_I: float = Field(1e-3, ge=0.0, le=0.1, description="resistance sensing: I readback noise std, A")
    thickness_mm: float = Field(1.0, ge=0.1, le=2.0, description="sheath thickness (lumped model: thin sheaths), mm")
    model: Literal["lumped", "radial", "auto"] = Field(
        "lumped", description="the plant's (truth's) heat-transfer model; the filter is always lumped. auto: "
        "lumped (t_M <= 2 mm, Biot <= 0.3 over the scene's range); radial: a model-mismatch test")

    @model_validator(mode="after")
    def _check(self):
        if not self.low < self.high:
            raise ValueError(f"low ({self.low} %) must be below high ({self.high} %)")
        # every segment holds at least one tick (its metrics need a sample)
        if not DT <= self.activation <= self.period - DT:
            raise ValueError(f"activation ({self.activation} s) must be in [{DT}, period - {DT}] s = "
                             f"[{DT}, {self.period - DT:.6g}] s: each segment at least one {DT * 1e3:.0f} ms tick")
        if 0.0 < self.delay < DT:
            raise ValueError(f"delay ({self.delay} s) must be 0 or at least one tick ({DT} s)")
        total = self.delay + self.cycles * self.period
        if total > MAX_TRACK_S:
            raise ValueError(f"delay + cycles x period = {total:.6g} s: allowed at most {MAX_TRACK_S:.0f} s "
                             f"({int(MAX_TRACK_S / DT)} ticks, recorded tick by tick)")
        return self


def validate_params(data: dict) -> TrackParams:
    try:
        params = TrackParams.model_validate(data)
    except ValidationError as err:
        lines = []
        for e in err.errors():
            loc = ".".join(str(p) for p in e.get("loc", ()))
            info = TrackParams.model_fields.get(loc)
            rng = allowed_range(info) if info is not None else ""
            rng = f"; allowed range {rng}" if rng and not rng.startswith("one of") else ""
            if loc:
                lines.append(f"{loc}: {e.get('msg')} (got {e.get('input')!r}){rng}")
            else:
                lines.append(f"wire-track: {e.get('msg')}")
        raise ValueError("; ".join(lines)) from None
    _check_reachable(params)
    return params


def _check_reachable(params: TrackParams) -> None:
    """Heating only shortens the wire: a reference above the cold wire's strain under the
    scene's stress cannot be reached (the strain would sit below it, reported as overshoot)."""
    act = Actuator(h=params.h, sigma=params.sigma, k_matrix=params.k_matrix, thickness_mm=params.thickness_mm)
    plant = WirePlant(act, model="lumped", dt=DT)      # its initial state is the scene's start
    plant.reset(T0=act.T_amb)
    cold = 100.0 * float(plant.eps)
    if params.high > cold + 1e-6:
        raise ValueError(f"high ({params.high} %) is above the cold wire's strain at sigma = {params.sigma} MPa "
                         f"({cold:.3f} %): heating only shortens the wire; allowed: low < high <= {cold:.3f} %")


@dataclass
class TrackRun:
    params: TrackParams
    metrics: dict
    t: np.ndarray = field(repr=False)
    ref: np.ndarray = field(repr=False)
    truth: np.ndarray = field(repr=False)       # (n, 8) plant state at t
    x_hat: np.ndarray = field(repr=False)       # (n, 8) estimate at t
    zone_true: np.ndarray = field(repr=False)
    zone_est: np.ndarray = field(repr=False)
    czone: np.ndarray = field(repr=False)
    u: np.ndarray = field(repr=False)
    power: np.ndarray = field(repr=False)       # W, Joule power of the step from t
    energy: np.ndarray = field(repr=False)      # J, electrical energy before the step from t
    estimator_stats: dict = field(default_factory=dict)
    controller_stats: dict = field(default_factory=dict)


def reference(params: TrackParams, t: np.ndarray) -> np.ndarray:
    lo, hi = params.low / 100.0, params.high / 100.0
    tc = t - params.delay
    inside = (tc >= 0.0) & (tc < params.cycles * params.period)
    low = inside & (np.fmod(np.maximum(tc, 0.0), params.period) < params.activation - 1e-9)
    return np.where(low, lo, hi)


def build(params: TrackParams, estimator_overrides: dict | None = None):
    """(plant, estimator, controller) of the scene."""
    truth = Actuator(h=params.h, sigma=params.sigma, k_matrix=params.k_matrix, thickness_mm=params.thickness_mm)
    plant = WirePlant(truth, model="radial" if params.model == "radial" else "lumped", dt=DT, drive="voltage")
    model_act = truth   # p carries neither sigma nor h: the filter's differ only in its estimates
    est_cfg = {
        "measurement": params.sensing,
        "sigma0_MPa": params.sigma if params.sigma0_estimate is None else params.sigma0_estimate,
        "h0": params.h if params.h0_estimate is None else params.h0_estimate,
        "T0_C": truth.T_amb,
        "actuator": model_act,
    }
    if params.sensing == "strain":
        est_cfg["R"] = max(params.noise, 1e-6) ** 2
    else:
        est_cfg["sigma_V"] = max(params.noise_V, 1e-5)
        est_cfg["sigma_I"] = max(params.noise_I, 1e-5)
    est_cfg.update(estimator_overrides or {})
    est = make_estimator(est_cfg)
    ctl_cfg = {"kind": params.controller}
    if params.sensing == "resistance":
        ctl_cfg["u_min"] = params.probe_V
    ctl = make_controller(ctl_cfg, actuator=model_act)
    return plant, est, ctl


def simulate(params: TrackParams, estimator_overrides: dict | None = None) -> TrackRun:
    plant, est, ctl = build(params, estimator_overrides)
    plant.warm()
    est.warm()
    ctl.warm()
    n = int(round((params.delay + params.cycles * params.period) / DT))
    t = np.arange(n) * DT
    ref = reference(params, t)
    rng = np.random.default_rng(params.seed)
    n_eps = rng.standard_normal(n) * params.noise
    n_V = rng.standard_normal(n) * params.noise_V
    n_I = rng.standard_normal(n) * params.noise_I
    truth = np.empty((n, N_X))
    x_hat = np.empty((n, N_X))
    zone_true = np.empty(n, dtype=np.int8)
    zone_est = np.empty(n, dtype=np.int8)
    czone = np.empty(n, dtype=np.int8)
    u_rec = np.empty(n)
    power = np.empty(n)
    energy = np.empty(n)
    sample = new_sample()
    sample[S_VALID] = 1.0
    x = est.x
    u = 0.0
    for k in range(n):
        plant.truth(truth[k])
        sample[S_T] = t[k]
        sample[S_STRAIN] = truth[k, X_EPS] + n_eps[k]
        sample[S_V] = plant.V + n_V[k]
        sample[S_I] = plant.I + n_I[k]
        est.update(u, sample, DT)
        u = ctl.update(ref[k], sample[S_STRAIN], x, est.zone, DT)
        x_hat[k] = x
        zone_true[k] = plant.zone
        zone_est[k] = est.zone
        czone[k] = ctl.controller_zone
        u_rec[k] = u
        energy[k] = plant.energy_in
        plant.step(u)
        power[k] = plant.P_in
    run = TrackRun(params, {}, t, ref, truth, x_hat, zone_true, zone_est, czone, u_rec, power, energy,
                   est.stats(), ctl.stats())
    run.metrics = metrics(run, plant.energy_in)
    return run


def _segment(t, eps, ref_new, ref_old, t0, t1):
    """Metrics of the segment [t0, t1) whose reference is ref_new (came from ref_old)."""
    m = (t >= t0 - 1e-9) & (t < t1 - 1e-9)
    ts, es = t[m], eps[m]
    step = abs(ref_new - ref_old)
    band = BAND * step
    out = np.abs(es - ref_new) > band
    if out[-1]:
        rise = None
    elif not out.any():
        rise = float(ts[0] - t0)
    else:
        last = int(np.nonzero(out)[0][-1])
        rise = float(ts[last + 1] - t0)
    if ref_new < ref_old:
        over = float(max(0.0, np.max(ref_new - es)))
    else:
        over = float(max(0.0, np.max(es - ref_new)))
    w = ts >= t1 - STEADY_WINDOW_S - 1e-9
    steady = float(np.mean(np.abs(ref_new - es[w])))
    return {"rise_time_s": rise, "overshoot": over, "steady_error": steady}


def _err(a: np.ndarray) -> dict:
    if a.size == 0:
        return {"mean_abs": None, "max_abs": None}
    a = np.abs(a)
    return {"mean_abs": float(a.mean()), "max_abs": float(a.max())}


def metrics(run: TrackRun, energy_end: float) -> dict:
    p = run.params
    t, eps = run.t, run.truth[:, X_EPS]
    lo, hi = p.low / 100.0, p.high / 100.0
    energy = np.append(run.energy, energy_end)
    cycles = []
    for c in range(p.cycles):
        t0 = p.delay + c * p.period
        ta = t0 + p.activation
        t1 = t0 + p.period
        m = (t >= t0 - 1e-9) & (t < t1 - 1e-9)
        idx = np.nonzero(m)[0]
        cycles.append({
            "heating": _segment(t, eps, lo, hi, t0, ta),
            "cooling": _segment(t, eps, hi, lo, ta, t1),
            "energy_J": float(energy[idx[-1] + 1] - energy[idx[0]]),
            "T1_max_C": float(run.truth[idx, X_T1].max()),
            "T2_max_C": float(run.truth[idx, X_T2].max()),
        })
    after = t >= max(ERROR_AFTER_S, p.delay) - 1e-9
    d = run.x_hat[after] - run.truth[after]
    est = {name: _err(d[:, i]) for name, i in (("T1", X_T1), ("T2", X_T2), ("sigma", X_SIGMA), ("h", X_H),
                                               ("eps", X_EPS))}
    est["wrong_zone_share"] = (float(np.mean(run.zone_est[after] != run.zone_true[after]))
                               if after.any() else None)
    est["stats"] = run.estimator_stats
    return {"scene": "wire-track", "controller": p.controller, "sensing": p.sensing,
            "model": "radial" if p.model == "radial" else "lumped",
            "cycles": cycles, "energy_J": float(energy_end), "estimator": est,
            "controller_stats": run.controller_stats}


def run_wire_track(options: dict | TrackParams | None = None, estimator_overrides: dict | None = None) -> TrackRun:
    """Validate the options (ValueError naming field and range) and run the scene."""
    params = options if isinstance(options, TrackParams) else validate_params(dict(options or {}))
    return simulate(params, estimator_overrides)


def plot(run: TrackRun, path: str) -> None:
    """The source's four panels -- strain and reference, error, T1/T2, power -- with the
    controller zones shaded."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from orca_ctrl.interfaces import CONTROLLER_ZONE_NAMES

    t = run.t
    eps = run.truth[:, X_EPS] * 100.0
    fig, ax = plt.subplots(4, 1, sharex=True, figsize=(10, 10))
    colors = plt.get_cmap("tab10")
    cz = run.czone.astype(int)
    edges = np.nonzero(np.diff(cz))[0] + 1
    starts = np.concatenate(([0], edges))
    ends = np.concatenate((edges, [len(cz)]))
    seen = set()
    for a in ax:
        for s0, s1 in zip(starts, ends):
            z = cz[s0]
            label = CONTROLLER_ZONE_NAMES[z] if (a is ax[0] and z not in seen) else None
            if a is ax[0]:
                seen.add(z)
            a.axvspan(t[s0], t[min(s1, len(t) - 1)], color=colors(z), alpha=0.12, lw=0, label=label)
    ax[0].plot(t, run.ref * 100.0, "k--", lw=1, label="reference")
    ax[0].plot(t, eps, "C0", lw=1.2, label="strain (plant)")
    ax[0].plot(t, run.x_hat[:, X_EPS] * 100.0, "C1", lw=0.8, label="strain (filter)")
    ax[0].set_ylabel("strain, %")
    ax[0].legend(loc="upper right", fontsize=7, ncol=4)
    ax[1].plot(t, (run.ref - run.truth[:, X_EPS]) * 100.0, "C3", lw=1)
    ax[1].set_ylabel("error, %")
    ax[2].plot(t, run.truth[:, X_T1], "C3", lw=1, label="T1")
    ax[2].plot(t, run.truth[:, X_T2], "C2", lw=1, label="T2")
    ax[2].plot(t, run.x_hat[:, X_T1], "C3:", lw=0.8, label="T1 (filter)")
    ax[2].plot(t, run.x_hat[:, X_T2], "C2:", lw=0.8, label="T2 (filter)")
    ax[2].set_ylabel("temperature, °C")
    ax[2].legend(loc="upper right", fontsize=7, ncol=4)
    ax[3].plot(t, run.power, "C4", lw=1)
    ax[3].set_ylabel("power, W")
    ax[3].set_xlabel("time, s")
    p = run.params
    fig.suptitle(f"wire-track {p.controller} {p.low}-{p.high} %, h={p.h}, k={p.k_matrix}, sensing={p.sensing}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
