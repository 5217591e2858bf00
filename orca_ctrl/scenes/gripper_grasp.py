"""The gripper-grasp scene (scenes.md): the Orca gripper on its rig, the source's protocol.

Protocol (rig.md): start cold at 25 degC, jaws open, the fixtures 8 mm apart;
constant current until the measured force reaches 1 N (each device's own current,
1 N in 6 s, as the source chose it; ``current_A`` / ``--current`` overrides); 6 s
holding 1 N; power off and release.

Holding controllers:
- ``p``: the source's proportional force loop, I = K_p (1 N - F_measured) with
  K_p = 60 A/N, the supply updated at 10 Hz (the service's force controller,
  ``orca_ctrl.controllers`` kind ``force``, recomputed every 20 ticks of 5 ms and
  held).  K_p is read as A/N: the loop commands the supply in current and reads
  the force in newtons; the steady error it leaves (I_hold / K_p, a few 10 mN) is
  what a P loop without bias must leave.
- ``vpi``: our filter + variable PI at 200 Hz.  The EKF (``orca_ctrl.estimator``,
  force measurement through the plant's affine force hook,
  F = g A0 (sigma - sigma_pre - K_b (eps_pre - eps))) estimates the state from the
  load cell; the force error is mapped to the strain error of the contact
  (eps = eps_c - F / (g A0 K_c), ``GripperPlant.eps_at_force``), so the
  variable PI's zone logic and gains act on the same quantity as on the wire
  (gains converted from V to A at equal Joule power, see docs/gripper.md).

Metrics (scenes.md), on the plant's true force where a plant exists (sim, HIL twin),
else on the measured force: time_to_target_s, holding_rms_error_N, energy_J (supply
energy during grasp and hold, leads included), release_time_s (power off to zero
force: the load cell's filtered, quantised reading below ``release_threshold_N``),
reset_time_s (power off to T1 <= M_f*: martensitic transformation complete;
null on hardware, where T1 is not known), peak_force_N.
"""
from __future__ import annotations

import math
import time
from typing import Any, Callable

import numpy as np

from drivers.interface import S_FORCE, S_I, S_V, S_VALID, RigFault, new_sample
from orca_ctrl.interfaces import N_X, X_EPS, X_SIGMA
from sim_plant import gripper as G

CONTROLLERS = ("p", "vpi")
MATRICES = ("plain", "gnp5")
RIGS = ("sim", "hil", "hardware")

DT = 0.005
P_EVERY = 20                 # ticks: 10 Hz supply update of the source's loop
I_MAX_A = 10.0               # A, controller saturation (CPX400DP range 20 A; the wire needs < 10 A)
# V -> A at equal Joule power per length: the reference actuator's 2 V saturation
# (100 mm, ~0.27 Ohm) gives the same W/m as about 7.8 A in the 0.65 mm wire.
A_PER_V = 3.9


def _check(name: str, value: str, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ValueError(f"{name}: {value!r}; allowed one of {', '.join(allowed)}")


class _ForceTruth:
    """What only a plant knows (sim plant or HIL twin): true force, T1, M_f*, energy."""

    def __init__(self, plant: G.GripperPlant):
        self.plant = plant

    F = property(lambda self: self.plant.F)
    reading = property(lambda self: self.plant.reading)      # filtered, quantised (rig.md), noise free
    reset_done = property(lambda self: self.plant.T1 <= self.plant.M_f_star)
    energy = property(lambda self: self.plant.energy_supply)


def make_p_controller(K_p: float = G.K_P_A_PER_N, I_max: float = I_MAX_A):
    from orca_ctrl.controllers import make_controller
    return make_controller({"kind": "force", "K_p_force": K_p, "u0_force": 0.0, "u_sat": I_max,
                            "force_every": P_EVERY})


class VPIForce:
    """Filter + variable PI on force (200 Hz).  ``update(F_ref, sample, u_prev, dt)``."""

    def __init__(self, device: G.GripperDevice, plant_for_params: G.GripperPlant, I_max: float = I_MAX_A):
        from orca_ctrl.controllers import VPI_GAINS, make_controller
        from orca_ctrl.estimator import EKFSettings, make_estimator
        from orca_ctrl.interfaces import CONTROLLER_ZONE_NAMES

        d = device
        self.plant = plant_for_params        # the force map: F(sigma, eps), eps(F), eps(sigma)
        self.gA = plant_for_params.gA        # N per MPa
        self.sigma_pre = d.sigma_pre_MPa
        mp = plant_for_params.force_hook()
        Q = list((1e-3, 1e-4, 1e-8, 1e-8, 1e-10, 1e-12, 2e-3, 2e-4))
        Q[X_SIGMA] = 1.0       # MPa^2 per step: the spring moves sigma by ~15 MPa/s while grasping
        Q[7] = 0.0             # h: known from the calibration
        st = EKFSettings(measurement="force", drive="current", Q_diag=tuple(Q), R=1e-4, T0_C=d.T_amb,
                         sigma0_MPa=self.sigma_pre, h0=d.h, xi_S0=0.0, xi_T0=1.0,
                         measurement_params=tuple(mp), y_min=-5.0, y_max=5.0)
        self.est = make_estimator(st, actuator=plant_for_params.actuator)
        self.est_mp = mp
        gains = {CONTROLLER_ZONE_NAMES[cz]: (kp * A_PER_V, ki * A_PER_V) for cz, (kp, ki) in VPI_GAINS.items()}
        self.ctrl = make_controller({"kind": "vpi", "u_sat": I_max, "I_clamp": 0.6 * A_PER_V, "gains": gains,
                                     "K_TC": 0.5 * A_PER_V}, actuator=plant_for_params.actuator)
        self.x = np.zeros(N_X)

    def eps_of_force(self, F: float) -> float:
        """Wire strain at gripping force F (in contact with the fixtures)."""
        return self.plant.eps_at_force(F)

    def observe(self, u_prev: float, sample: np.ndarray, dt: float) -> None:
        self.est.update(u_prev, sample, dt)

    def command(self, F_ref: float, dt: float) -> float:
        x = self.x
        x[:] = self.est.x
        # feedback: the strain the contact implies at the filtered force estimate
        x[X_EPS] = self.plant.eps_at_force(self.force_estimate())
        return float(self.ctrl.update(self.eps_of_force(F_ref), math.nan, x, self.est.zone, dt))

    def warm(self) -> None:
        self.est.warm()
        self.ctrl.warm()

    def force_estimate(self) -> float:
        mp = self.est_mp
        return mp[0] + sum(mp[1 + j] * self.est.x[j] for j in range(N_X))


def run_protocol(rig: Any, I_const: float, controller: str, device: G.GripperDevice, *,
                 truth: _ForceTruth | None = None, pace: str = "fast", dt: float = DT, K_p: float = G.K_P_A_PER_N,
                 F_ref: float = G.F_TARGET_N, hold_s: float = G.HOLD_S, t_grasp_max: float = 60.0,
                 t_release_max: float = 400.0, record_every: int = 4,
                 params_plant: G.GripperPlant | None = None, on_tick: Callable | None = None,
                 max_invalid_ticks: int = 10, I_max: float = I_MAX_A,
                 release_threshold_N: float = G.RELEASE_THRESHOLD_N) -> dict:
    """The protocol on any ``drivers.interface.Rig`` in current drive (sim fast, HIL realtime).

    The loop owner calls read -> control -> write -> advance every ``dt``; in
    ``realtime`` it sleeps to absolute deadlines (the HIL twin steps itself)."""
    _check("controller", controller, CONTROLLERS)
    _check("pace", pace, ("fast", "realtime"))
    sample = new_sample()
    vpi = VPIForce(device, params_plant or G.GripperPlant(device), I_max=I_max) if controller == "vpi" else None
    pc = make_p_controller(K_p, I_max) if controller == "p" else None
    x_dummy = np.zeros(N_X)
    rec = []
    phase = 1
    k = 0
    t = 0.0
    u = 0.0
    t_target = t_switch = t_off = None
    t_release = t_reset = None
    E_meas = 0.0
    E_at_off = None
    err2 = 0.0
    n_err = 0
    peak = -math.inf
    F_min_after = math.inf
    invalid = 0
    # compile (or load) every kernel before the first tick: a compile stall inside the
    # real-time loop would hold the rig at its last output for seconds (runtime.md)
    (vpi if vpi is not None else pc).warm()
    rig.start()
    E0 = truth.energy if truth is not None else 0.0
    missed = 0
    t_start = next_t = time.monotonic()
    t_prev = 0.0
    dt_tick = dt
    try:
        while True:
            if pace == "realtime":
                # absolute deadlines; a tick later than one period skips ahead (no burst)
                next_t += dt
                now = time.monotonic()
                if now < next_t:
                    time.sleep(next_t - now)
                elif now - next_t > dt:
                    missed += 1
                    next_t = now
                t = time.monotonic() - t_start
                dt_tick = t - t_prev if k else dt
                t_prev = t
            rig.read(sample)
            if sample[S_VALID] != 1.0:
                # stale or invalid: a short streak is tolerated (the controller holds its
                # last output), a longer one is a fault (runtime.md: stale is a fault)
                invalid += 1
                if invalid > max_invalid_ticks:
                    raise RigFault(f"{getattr(rig, 'kind', 'rig')} rig: {invalid} consecutive invalid samples "
                                   f"at t = {t:.3f} s")
            else:
                invalid = 0
            Fm = float(sample[S_FORCE])
            F = truth.F if truth is not None else Fm
            if math.isfinite(sample[S_V]) and math.isfinite(sample[S_I]):
                E_meas += sample[S_V] * sample[S_I] * dt
            if vpi is not None:
                vpi.observe(u, sample, dt_tick)
            peak = max(peak, F)
            if phase == 1:
                if t_target is None and F >= F_ref:
                    t_target = t
                if Fm >= F_ref:
                    phase, t_switch = 2, t
                elif t >= t_grasp_max:
                    break
            if phase == 2:
                if t - t_switch >= hold_s - 0.5 * dt:
                    phase, t_off = 3, t
                    E_at_off = (truth.energy - E0) if truth is not None else E_meas
                else:
                    err2 += (F - F_ref) ** 2
                    n_err += 1
            if phase == 3:
                F_min_after = min(F_min_after, F)
                ts = t - t_off
                if t_release is None and G.is_released(truth.reading if truth is not None else G.reading_of(Fm),
                                                       release_threshold_N):
                    t_release = ts
                if t_reset is None and truth is not None and truth.reset_done:
                    t_reset = ts
                if (t_release is not None and (t_reset is not None or truth is None)) or ts >= t_release_max:
                    break
            if phase == 1:
                u = I_const
            elif phase == 2:
                if pc is not None:
                    u = float(pc.update(F_ref, Fm, x_dummy, 0, dt_tick))
                else:
                    u = vpi.command(F_ref, dt_tick)
            else:
                u = 0.0
            rig.write(u)
            rig.advance(t, dt)
            if k % record_every == 0:
                rec.append((t, F, Fm, u, sample[S_V], sample[S_I],
                            vpi.force_estimate() if vpi is not None else math.nan))
            if on_tick is not None:
                on_tick(t, phase)
            k += 1
            if pace == "fast":
                t = k * dt
    finally:
        rig.safe_state()
        rig.stop()
    return {
        "time_to_target_s": t_target,
        "switch_time_s": t_switch,
        "holding_rms_error_N": math.sqrt(err2 / n_err) if n_err else None,
        "energy_J": E_at_off,
        "release_time_s": t_release,
        "reset_time_s": t_reset,
        "peak_force_N": peak if math.isfinite(peak) else None,
        "min_force_after_release_N": F_min_after if math.isfinite(F_min_after) else None,
        "estimator": vpi.est.stats() if vpi is not None else None,
        "controller_stats": (vpi.ctrl.stats() if vpi is not None else pc.stats()),
        "rig_health": rig.health(),
        "ticks": k, "missed_deadlines": missed,
        "_records": np.array(rec),
    }


def hardware_config(cfg: Any = None, I_cal: float | None = None) -> Any:
    """The service configuration for the scene on the hardware rig (``rig.kind = 'hardware'``).

    ``cfg``: an ``OrcaConfig``, a TOML path or None (defaults).  The protocol commands the
    supply in current, so ``controller.drive`` is set to ``current``; ``controller.I_max``
    (the command range, A) is the file's if it sets one, else the scene's ``I_MAX_A`` capped
    at ``safety.max_current_A``, and must reach the calibrated constant current.
    Raises ValueError (a ConfigError) naming the field and its allowed range."""
    from orca_ctrl.config import ConfigError, OrcaConfig, config_from_dict, load_config

    if cfg is None or isinstance(cfg, (str, bytes)) or hasattr(cfg, "__fspath__"):
        cfg = load_config(cfg)
    if not isinstance(cfg, OrcaConfig):
        raise TypeError(f"cfg: an OrcaConfig or a TOML path (got {type(cfg).__name__})")
    data = cfg.model_dump()
    ctl = data["controller"]
    ctl["drive"] = "current"
    if "I_max" not in cfg.controller.model_fields_set:
        ctl["I_max"] = min(I_MAX_A, cfg.safety.max_current_A)
    data["rig"]["kind"] = "hardware"
    out = config_from_dict(data, "gripper-grasp (hardware)")
    if I_cal is not None and not out.controller.I_max >= I_cal:
        raise ConfigError(f"controller.I_max = {out.controller.I_max} A: the grasp's constant current is "
                          f"{I_cal:.4f} A; allowed range [{I_cal:.4f}, {out.safety.max_current_A}] A "
                          f"(up to safety.max_current_A)")
    return out


def gripper_grasp(matrix: str = "plain", controller: str = "p", rig: str = "sim", *,
                  K_p: float = G.K_P_A_PER_N, t_release_max: float = 400.0, device: G.GripperDevice | None = None,
                  hil_options: dict | None = None, noise_force_N: float = 0.0, adc: bool = False,
                  seed: int = 0, cfg: Any = None, daq: Any = None, hold_s: float = G.HOLD_S,
                  t_grasp_max: float = 60.0, current_A: float | None = None,
                  release_threshold_N: float = G.RELEASE_THRESHOLD_N) -> dict:
    """Run the scene; returns the metrics (and ``_records`` for the plot).

    ``current_A``: the grasp's constant current; default each device's own (1 N in 6 s,
    as the source chose it).  ``release_threshold_N``: release is the load cell's
    filtered, quantised reading below it (default one ADC step: the reading shows 0).

    ``rig="hardware"``: ``drivers.hardware_rig.make_rig`` on ``hardware_config(cfg)`` (the
    CPX400DP at ``rig.supply_resource``, the NI load cell of ``rig.daq_*``, or ``daq``: any
    load-cell source with the reader's interface), real time; the metrics are then on the
    measured force and ``reset_time_s`` is null (T1 is not measured)."""
    _check("matrix", matrix, MATRICES)
    _check("controller", controller, CONTROLLERS)
    _check("rig", rig, RIGS)
    if not (0.0 <= K_p <= 1000.0):
        raise ValueError(f"K_p: {K_p!r} A/N; allowed range [0, 1000] A/N")
    if not (0.0 < hold_s <= 3600.0):
        raise ValueError(f"hold_s: {hold_s!r} s; allowed range (0, 3600] s")
    if not (0.0 < t_grasp_max <= 3600.0):
        raise ValueError(f"t_grasp_max: {t_grasp_max!r} s; allowed range (0, 3600] s")
    if current_A is not None and not (0.0 < current_A <= 20.0):
        raise ValueError(f"current_A: {current_A!r} A; allowed range (0, 20] A (CPX400DP output)")
    if not (0.0 < release_threshold_N <= 1.0):
        raise ValueError(f"release_threshold_N: {release_threshold_N!r} N; allowed range (0, 1] N")
    base = device or G.GripperDevice()
    dev = base.with_matrix(matrix)
    I_cal = G.device_current(dev) if current_A is None else float(current_A)
    t0 = time.perf_counter()
    proto = dict(K_p=K_p, t_release_max=t_release_max, hold_s=hold_s, t_grasp_max=t_grasp_max,
                 release_threshold_N=release_threshold_N)
    if rig == "sim":
        plant = G.GripperPlant(dev)
        sim = G.GripperSimRig(plant, noise_force_N=noise_force_N, adc_quantum_N=G.ADC_QUANTUM_N if adc else 0.0,
                              seed=seed)
        r = run_protocol(sim, I_cal, controller, dev, truth=_ForceTruth(plant), **proto)
        rig_block = {"kind": "sim"}
    elif rig == "hil":
        from orca_ctrl.hil import build_hil_rig
        plant = G.GripperPlant(dev)
        hil = build_hil_rig(plant=plant, **{"noise_force_N": noise_force_N, **(hil_options or {})})
        r = run_protocol(hil, I_cal, controller, dev, truth=_ForceTruth(plant), pace="realtime", **proto)
        h = r["rig_health"]
        rig_block = {k: h.get(k) for k in ("kind", "supply_idn", "supply_commands", "supply_errors", "twin",
                                           "invalid_reads", "stale_supply", "stale_load_cell")}
    else:
        from drivers.hardware_rig import make_rig
        hcfg = hardware_config(cfg, I_cal)
        hw = make_rig(hcfg, daq=daq)
        r = run_protocol(hw, I_cal, controller, dev, truth=None, pace="realtime",
                         I_max=float(hcfg.controller.I_max), **proto)
        h = r["rig_health"]
        rig_block = {k: h.get(k) for k in ("kind", "supply_idn", "supply_commands", "supply_errors",
                                           "invalid_reads", "stale_supply", "stale_load_cell",
                                           "output_off_confirmed")}
        rig_block["resource"] = hcfg.rig.supply_resource
    mf = G.max_force(dev)
    out = {
        "matrix": matrix, "controller": controller, "rig": rig_block,
        "current_A": I_cal,
        "current_note": (f"the {matrix} device's own current: 1 N in 6 s from cold, as the source chose it"
                         if current_A is None else "set by --current"),
        "release_threshold_N": release_threshold_N,
        "release_on": "load-cell reading (5 Hz RC, NI-9223 quantised) below release_threshold_N",
        "time_to_target_s": r["time_to_target_s"],
        "holding_rms_error_N": r["holding_rms_error_N"],
        "energy_J": r["energy_J"],
        "release_time_s": r["release_time_s"],
        "reset_time_s": r["reset_time_s"],
        "peak_force_N": r["peak_force_N"],
        "max_force_N": mf["max_force_N"],
        "min_force_after_release_N": r["min_force_after_release_N"],
        "metrics_on": "measured force (load cell)" if rig == "hardware" else "true force (plant)",
        "load_cell": {"noise_N": noise_force_N, "adc_quantum_N": G.ADC_QUANTUM_N if adc else 0.0,
                      "lowpass_Hz": G.LOAD_CELL_FC_HZ},
        "K_p_A_per_N": K_p if controller == "p" else None,
        "supply_update_hz": 1.0 / (P_EVERY * DT) if controller == "p" else 1.0 / DT,
        "controller_stats": r["controller_stats"],
        "estimator": r["estimator"],
        "model": "radial",
        "model_reason": (f"body {dev.body_thickness_mm:.2f} mm thick: physics.md admits the lumped model "
                         "for 1 mm sheaths only"),
        "ticks": r["ticks"], "missed_deadlines": r["missed_deadlines"],
        "wall_s": time.perf_counter() - t0,
        "_records": r["_records"],
    }
    return out


RECORD_COLUMNS = ("t", "F", "F_measured", "u", "V", "I", "F_estimate")


def plot(res: dict, path: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rec = res["_records"]
    fig, ax = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    ax[0].plot(rec[:, 0], rec[:, 1], label="F (true)")
    ax[0].plot(rec[:, 0], rec[:, 2], label="F (load cell)", alpha=0.7)
    if np.isfinite(rec[:, 6]).any():
        ax[0].plot(rec[:, 0], rec[:, 6], label="F (filter)", alpha=0.7)
    ax[0].axhline(1.0, color="k", lw=0.5)
    ax[0].set_ylabel("force, N")
    ax[0].legend()
    ax[1].plot(rec[:, 0], rec[:, 3], label="I command")
    ax[1].set_ylabel("current, A")
    ax[1].set_xlabel("t, s")
    fig.suptitle(f"gripper-grasp {res['matrix']} / {res['controller']} ({res['rig']['kind']})")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


# --- the results of docs/gripper.md, generated ------------------------------------------
BEGIN, END = "<!-- BEGIN GENERATED: python -m orca_ctrl.scenes.gripper_grasp --write-docs -->", "<!-- END GENERATED -->"


def _f(v, nd=2):
    return "—" if v is None else f"{v:.{nd}f}"


def results_markdown(sensitivity: bool = True, hil: bool = False) -> str:
    """The tables of docs/gripper.md: the model's (``sim_plant.gripper_calibration.report_markdown``),
    then both devices x both controllers through the scene's rig loop (sim rig, fast pace)."""
    from sim_plant import gripper_calibration as C

    lines = [C.report_markdown(sensitivity_rows=sensitivity), ""]
    lines += ["### Both devices x both controllers (the scene: sim rig, each device at its own current)", "",
              "Metrics on the plant's true force; release on the load-cell reading (one ADC step).", "",
              "| device | controller | current, A | time to 1 N, s | holding RMS error, N | energy (grasp+hold), J "
              "| release, s | reset (T1 <= M_f*), s | peak force, N |",
              "|---|---|---|---|---|---|---|---|---|"]
    for m in MATRICES:
        for c in CONTROLLERS:
            r = gripper_grasp(m, c)
            lines.append(f"| {m} | {c} | {r['current_A']:.3f} | {_f(r['time_to_target_s'], 3)} | "
                         f"{_f(r['holding_rms_error_N'], 4)} | {_f(r['energy_J'])} | {_f(r['release_time_s'])} | "
                         f"{_f(r['reset_time_s'])} | {_f(r['peak_force_N'], 3)} |")
    lines += ["", "With a realistic force channel for the controllers (5 mN noise after the 5 Hz RC, NI-9223 "
              "quantisation 10.2 mN, seed 0; `--noise-N 0.005 --adc`):", "",
              "| device | controller | time to 1 N, s | holding RMS error, N | energy, J | release, s | reset, s |",
              "|---|---|---|---|---|---|---|"]
    for m in MATRICES:
        for c in CONTROLLERS:
            r = gripper_grasp(m, c, noise_force_N=0.005, adc=True)
            lines.append(f"| {m} | {c} | {_f(r['time_to_target_s'], 3)} | {_f(r['holding_rms_error_N'], 4)} | "
                         f"{_f(r['energy_J'])} | {_f(r['release_time_s'])} | {_f(r['reset_time_s'])} |")
    lines.append("")
    if hil:
        lines += ["### The same protocol on the HIL rig (real time, real driver stack, plain device)", "",
                  "| rig | controller | time to 1 N, s | holding RMS error, N | energy, J | release, s | reset, s "
                  "| supply commands | supply errors | missed deadlines / ticks |", "|---|---|---|---|---|---|---|---|---|---|"]
        for c in CONTROLLERS:
            for rig_kind in ("sim", "hil"):
                r = gripper_grasp("plain", c, rig_kind)
                rb = r["rig"]
                lines.append(f"| {rig_kind} | {c} | {_f(r['time_to_target_s'], 3)} | {_f(r['holding_rms_error_N'], 4)} | "
                             f"{_f(r['energy_J'])} | {_f(r['release_time_s'])} | {_f(r['reset_time_s'])} | "
                             f"{rb.get('supply_commands', '—')} | {rb.get('supply_errors', '—')} | "
                             f"{r['missed_deadlines']} / {r['ticks']} |")
        lines += ["", "What remains between HIL and sim: the supply's 1 mA set-point resolution and the driver's "
                  "latency between a set point and the output; twin and loop both keep the wall clock (absolute "
                  "deadlines).", ""]
    return "\n".join(lines)


def write_docs(path: str, sensitivity: bool = True, hil: bool = False) -> None:
    """Replace the generated block of ``path`` (between BEGIN and END) with fresh numbers."""
    from pathlib import Path

    p = Path(path)
    text = p.read_text()
    if BEGIN not in text or END not in text:
        raise ValueError(f"{path}: no generated block ({BEGIN!r} ... {END!r})")
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    p.write_text(head + BEGIN + "\n\n" + results_markdown(sensitivity, hil) + "\n" + END + tail)


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(prog="python -m orca_ctrl.scenes.gripper_grasp")
    ap.add_argument("--write-docs", metavar="MD", default=None, help="rewrite the generated block of this file")
    ap.add_argument("--no-sensitivity", action="store_true")
    ap.add_argument("--hil", action="store_true", help="also run the plain/P protocol on the HIL rig (real time)")
    a = ap.parse_args()
    if a.write_docs:
        write_docs(a.write_docs, not a.no_sensitivity, a.hil)
    else:
        print(results_markdown(not a.no_sensitivity, a.hil))
