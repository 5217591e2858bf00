"""Scene wire-track (scenes.md): closed-loop strain tracking of a square reference, as a
protocol the service loop runs.

:class:`WireTrackProtocol` is the reference (``delay`` s at ``high``, then per period
``activation`` s at ``low`` -- contracted, heated -- and the rest at ``high``) and the
metrics, computed from the tick records; it never ticks.  :func:`run_wire_track` turns the
scene's options into a service configuration (:func:`scene_config`: the true actuator
``sigma``, ``h``, ``k_matrix`` on the sim rig, strain noise and V/I readback noise,
the filter's own initial estimates) and runs the protocol through the service
(``orca_ctrl.runtime.service.run_protocol``, fast pace): the same rig, safety, compiled tick and
deadline rules as ``orca-ctrl run``.  The thermal model of the truth follows the one
rule of ``sim_plant.scenes.model_choice`` (``auto``: lumped for these sheaths); ``radial``
makes the truth radial while the filter stays lumped -- a model-mismatch test.

Metrics use the plant's true strain (the record's ``true_eps``; on a rig without a
truth, the measurement), per cycle and segment (heating = the low segment, cooling =
the high one):
- ``rise_time_s``: reference change to the strain entering the band of +-5 % of the
  step |high - low| around the new reference and staying in it to the segment end;
  None if it is outside at the end.
- ``overshoot``: the largest excursion of the strain past the new reference, on the
  far side of the travel (below ``low`` while contracting, above ``high`` while
  extending), as a positive strain; 0 if it never passes.
- ``steady_error``: mean |ref - eps| over the last 0.5 s of the segment.
- per cycle ``energy_J`` (electrical into the wire, from the record's ``true_E_J``),
  ``T1_max_C``, ``T2_max_C``.
Estimator errors after max(120 s, delay): mean and max |x_hat - x| of T1, T2, sigma,
h, eps and the share of ticks whose filter zone differs from the plant's.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from orca_ctrl.interfaces import N_X, X_EPS, X_H, X_SIGMA, X_T1, X_T2
from orca_ctrl.runtime.protocol import Protocol, SquareReference
from orca_ctrl.runtime.records import C_STATE0, C_TRUE0, COL
from orca_ctrl.validation import validated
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
    sigma0_estimate: float | None = Field(
        None, ge=0.0, le=600.0, description="filter's initial sigma, MPa (None: truth)"
    )
    h0_estimate: float | None = Field(None, gt=0.0, le=200.0, description="filter's initial h, W/(m^2 K) (None: truth)")
    noise: float = Field(5e-5, ge=0.0, le=0.01, description="strain measurement noise std, plain fraction")
    seed: int = Field(0, ge=0, le=2**32 - 1, description="noise seed")
    sensing: Literal["strain", "resistance"] = Field("strain", description="what the filter measures")
    probe_V: float = Field(0.1, ge=0.0, le=1.0, description="resistance sensing: lowest output (probe), V")
    noise_V: float = Field(1e-3, ge=0.0, le=0.1, description="resistance sensing: V readback noise std, V")
    noise_I: float = Field(1e-3, ge=0.0, le=0.1, description="resistance sensing: I readback noise std, A")
    thickness_mm: float = Field(1.0, ge=0.1, le=2.0, description="sheath thickness (lumped model: thin sheaths), mm")
    model: Literal["lumped", "radial", "auto"] = Field(
        "lumped",
        description="the plant's (truth's) heat-transfer model; the filter's is its own setting "
        "(estimator thermal_model, lumped by default). auto: "
        "the rule of sim_plant.scenes.model_choice (lumped where t_M <= 1 mm and Biot h t_M / k_m <= 0.1, so "
        "radial at h = 35 with k = 0.28); radial: a model-mismatch test",
    )

    @model_validator(mode="after")
    def _check(self):
        if not self.low < self.high:
            raise ValueError(f"low ({self.low} %) must be below high ({self.high} %)")
        # every segment holds at least one tick (its metrics need a sample)
        if not DT <= self.activation <= self.period - DT:
            raise ValueError(
                f"activation ({self.activation} s) must be in [{DT}, period - {DT}] s = "
                f"[{DT}, {self.period - DT:.6g}] s: each segment at least one {DT * 1e3:.0f} ms tick"
            )
        if 0.0 < self.delay < DT:
            raise ValueError(f"delay ({self.delay} s) must be 0 or at least one tick ({DT} s)")
        total = self.delay + self.cycles * self.period
        if total > MAX_TRACK_S:
            raise ValueError(
                f"delay + cycles x period = {total:.6g} s: allowed at most {MAX_TRACK_S:.0f} s "
                f"({int(MAX_TRACK_S / DT)} ticks, recorded tick by tick)"
            )
        return self


def validate_params(data: dict) -> TrackParams:
    params = validated(TrackParams, data, source="wire-track")
    _check_reachable(params)
    return params


def _check_reachable(params: TrackParams) -> None:
    """Heating only shortens the wire: a reference above the cold wire's strain under the
    scene's stress cannot be reached (the strain would sit below it, reported as overshoot)."""
    act = Actuator(h=params.h, sigma=params.sigma, k_matrix=params.k_matrix, thickness_mm=params.thickness_mm)
    plant = WirePlant(act, model="lumped", dt=DT)  # its initial state is the scene's start
    plant.reset(T0=act.T_amb)
    cold = 100.0 * float(plant.eps)
    if params.high > cold + 1e-6:
        raise ValueError(
            f"high ({params.high} %) is above the cold wire's strain at sigma = {params.sigma} MPa "
            f"({cold:.3f} %): heating only shortens the wire; allowed: low < high <= {cold:.3f} %"
        )


@dataclass
class TrackRun:
    params: TrackParams
    metrics: dict
    t: np.ndarray = field(repr=False)
    ref: np.ndarray = field(repr=False)
    truth: np.ndarray = field(repr=False)  # (n, 8) plant state at t
    x_hat: np.ndarray = field(repr=False)  # (n, 8) estimate at t
    zone_true: np.ndarray = field(repr=False)
    zone_est: np.ndarray = field(repr=False)
    czone: np.ndarray = field(repr=False)
    u: np.ndarray = field(repr=False)
    power: np.ndarray = field(repr=False)  # W, Joule power of the step from t
    energy: np.ndarray = field(repr=False)  # J, electrical energy before the step from t
    estimator_stats: dict = field(default_factory=dict)
    controller_stats: dict = field(default_factory=dict)
    energy_end: float = 0.0  # J, electrical energy at the protocol's end
    strain_source: str = "plant"  # "plant": the truth; "measurement": a rig without one
    service: dict = field(default_factory=dict)  # the service's run summary (loop statistics, faults)


# the source's estimator test (scenes.md): delay 120 s, 36 s contracted at 1 %, period 120 s
# at 3 %, standard PI, the filter started at sigma 180 MPa / h 30 against the truth's 200 / 15
ESTIMATOR_TEST = {
    "controller": "spi",
    "delay": 120.0,
    "activation": 36.0,
    "period": 120.0,
    "low": 1.0,
    "high": 3.0,
    "cycles": 2,
    "sigma0_estimate": 180.0,
    "h0_estimate": 30.0,
}


def scene_config(params: TrackParams, pace: str = "fast", actuator: dict | None = None, plant: dict | None = None):
    """The service configuration of the scene: the true actuator and the sim rig's noise,
    the filter's initial estimates and measurement, the controller; no telemetry, no run
    folder (``orca-ctrl run --scene`` has both).  ``actuator``, ``plant``: fields set on top
    of the scene's (a study whose truth is another plant, e.g. another radial mesh)."""
    from orca_ctrl.config import load_config

    sensing = params.sensing
    est = {
        "measurement": sensing,
        "sigma0_MPa": params.sigma if params.sigma0_estimate is None else params.sigma0_estimate,
        "h0": params.h if params.h0_estimate is None else params.h0_estimate,
    }
    if sensing == "strain":
        est["R"] = max(params.noise, 1e-6) ** 2
    return load_config(
        None,
        {
            "actuator": {
                "h": params.h,
                "sigma_MPa": params.sigma,
                "k_matrix": params.k_matrix,
                "thickness_mm": params.thickness_mm,
                **(actuator or {}),
            },
            "plant": {
                "model": params.model,
                "dt_s": DT,
                "noise_strain_std": params.noise,
                "seed": params.seed,
                "noise_V_std": params.noise_V if sensing == "resistance" else 0.0,
                "noise_I_std": params.noise_I if sensing == "resistance" else 0.0,
                **(plant or {}),
            },
            "estimator": est,
            "controller": {"kind": params.controller, "u_min": params.probe_V if sensing == "resistance" else 0.0},
            "loop": {"rate_hz": 1.0 / DT, "pace": pace},
            "rig": {"kind": "sim"},
            "telemetry": {"enabled": False},
            "logging": {"enabled": False},
        },
    )


def estimator_settings(params: TrackParams) -> dict:
    """Filter settings the scene sets beyond the configuration: the readback noise it reads."""
    if params.sensing == "resistance":
        return {"sigma_V": max(params.noise_V, 1e-5), "sigma_I": max(params.noise_I, 1e-5)}
    return {}


class WireTrackProtocol(Protocol):
    """The scene's square reference and its metrics (module docstring)."""

    def __init__(self, params: TrackParams, estimator_test: bool = False):
        self.params = params
        self.name = "estimator-test" if estimator_test else "wire-track"
        self.estimator_test = estimator_test
        self.square = SquareReference(
            low=params.low / 100.0,
            high=params.high / 100.0,
            period_s=params.period,
            activation_s=params.activation,
            cycles=params.cycles,
            delay_s=params.delay,
        )
        self.duration_s = self.square.duration_s

    def ref(self, t: float) -> float:
        return self.square.ref(t)

    def ref_array(self, t: np.ndarray) -> np.ndarray:
        return self.square.ref_array(t)

    def config_overrides(self) -> dict:
        """The estimator test starts the filter away from the truth; wire-track needs nothing."""
        if not self.estimator_test:
            return {}
        p = self.params
        return {
            "estimator": {"sigma0_MPa": p.sigma0_estimate, "h0": p.h0_estimate},
            "controller": {"kind": p.controller},
        }

    def metrics(self, rows: np.ndarray, context: dict | None = None) -> dict:
        ctx = context or {}
        run = track_run(self.params, rows, ctx.get("estimator", {}), ctx.get("controller", {}))
        out = metrics(run, run.energy_end)
        out["scene"] = self.name
        if ctx.get("plant_model"):
            out["model"] = ctx["plant_model"]
        return out


def track_run(
    params: TrackParams, rows: np.ndarray, estimator_stats: dict | None = None, controller_stats: dict | None = None
) -> TrackRun:
    """The scene's arrays from the tick records: the ticks before the protocol's end (a
    closing tick at the end, if recorded, gives the final energy)."""
    end = params.delay + params.cycles * params.period
    t_all = rows[:, COL["t"]]
    keep = t_all < end - 1e-9
    r = rows[keep]
    truth = r[:, C_TRUE0 : C_TRUE0 + N_X]
    measured = not np.isfinite(truth[:, X_EPS]).any()
    if measured:  # a rig without a truth: the metrics of the measurement
        truth = truth.copy()
        truth[:, X_EPS] = r[:, COL["y"]]
    energy_all = rows[:, COL["true_E_J"]]
    if not np.isfinite(energy_all).any():
        # no true energy: the readback's V I over each period
        p_all = np.nan_to_num(rows[:, COL["V"]] * rows[:, COL["I"]])
        energy_all = np.concatenate(([0.0], np.cumsum(p_all[1:] * np.diff(t_all))))
    energy = energy_all[keep]
    closing = np.nonzero(~keep)[0]
    energy_end = float(energy_all[closing[0]] if len(closing) else energy_all[-1])
    # W, the power of the step from each tick (the last one's is unknown without a closing tick)
    power = np.full(len(t_all), np.nan)
    if len(t_all) > 1:
        power[:-1] = np.diff(energy_all) / np.diff(t_all)
    power = power[keep]
    run = TrackRun(
        params,
        {},
        r[:, COL["t"]].copy(),
        r[:, COL["ref"]].copy(),
        truth,
        r[:, C_STATE0 : C_STATE0 + N_X].copy(),
        r[:, COL["true_zone"]].copy(),
        r[:, COL["zone"]].copy(),
        r[:, COL["controller_zone"]].copy(),
        r[:, COL["u"]].copy(),
        power,
        energy,
        estimator_stats or {},
        controller_stats or {},
    )
    run.energy_end = energy_end
    run.strain_source = "measurement" if measured else "plant"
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
    # a segment the run did not reach the end of (a shorter run, a fault) has no steady error
    steady = float(np.mean(np.abs(ref_new - es[w]))) if w.any() and ts[-1] >= t1 - 2 * DT else None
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
        if idx.size == 0 or t[idx[-1]] < ta - 1e-9:
            break  # the run ended (a fault) before this cycle's cooling segment
        cycles.append(
            {
                "heating": _segment(t, eps, lo, hi, t0, ta),
                "cooling": _segment(t, eps, hi, lo, ta, t1),
                "energy_J": float(energy[idx[-1] + 1] - energy[idx[0]]),
                "T1_max_C": float(run.truth[idx, X_T1].max()),
                "T2_max_C": float(run.truth[idx, X_T2].max()),
            }
        )
    after = t >= max(ERROR_AFTER_S, p.delay) - 1e-9
    d = run.x_hat[after] - run.truth[after]
    est = {
        name: _err(d[:, i]) for name, i in (("T1", X_T1), ("T2", X_T2), ("sigma", X_SIGMA), ("h", X_H), ("eps", X_EPS))
    }
    est["wrong_zone_share"] = float(np.mean(run.zone_est[after] != run.zone_true[after])) if after.any() else None
    est["stats"] = run.estimator_stats
    return {
        "scene": "wire-track",
        "controller": p.controller,
        "sensing": p.sensing,
        "model": "radial" if p.model == "radial" else "lumped",
        "cycles": cycles,
        "energy_J": float(energy_end),
        "estimator": est,
        "controller_stats": run.controller_stats,
    }


def run_wire_track(
    options: dict | TrackParams | None = None,
    estimator_overrides: dict | None = None,
    install_signals: bool = False,
    plant: dict | None = None,
) -> TrackRun:
    """Validate the options (ValueError naming field and range) and run the scene's protocol
    through the service on the sim rig (fast pace).  ``estimator_overrides``: EKFSettings
    fields set on top of the scene's filter; ``plant``: the ``[plant]`` section's fields on top
    of the scene's (the radial mesh of a study's truth).  The run ends one tick after the
    protocol, so the last record holds the energy at the end of the last cycle."""
    from orca_ctrl.runtime.service import run_protocol

    params = options if isinstance(options, TrackParams) else validate_params(dict(options or {}))
    cfg = scene_config(params, plant=plant)
    protocol = WireTrackProtocol(params)
    res = run_protocol(
        cfg,
        protocol,
        duration_s=protocol.duration_s + DT,
        telemetry=False,
        install_signals=install_signals,
        estimator_overrides={**estimator_settings(params), **(estimator_overrides or {})},
    )
    run = track_run(params, res.rows, res.summary.get("estimator", {}), res.summary.get("controller", {}))
    run.metrics = res.summary["metrics"]
    run.service = {k: v for k, v in res.summary.items() if k != "metrics"}
    return run


def simulate(params: TrackParams, estimator_overrides: dict | None = None) -> TrackRun:
    """The scene for validated ``params`` (through the service, as :func:`run_wire_track`)."""
    return run_wire_track(params, estimator_overrides)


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
