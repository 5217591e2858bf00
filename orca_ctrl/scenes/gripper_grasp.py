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
  F = g A0 (sigma - sigma_pre - K_b (eps_pre - eps)), ``GripperPlant.force_hook``)
  estimates the state from the load cell; the force error is mapped to the strain
  error of the contact (eps = eps_c - F / (g A0 K_c), ``GripperPlant.eps_at_force``),
  so the variable PI's zone logic and gains act on the same quantity as on the wire
  (gains converted from V to A at equal Joule power, see docs/gripper.md).

Metrics (scenes.md), on the plant's true force where a plant exists (sim, HIL twin),
else on the measured force: time_to_target_s, holding_rms_error_N, energy_J (supply
energy during grasp and hold, leads included), release_time_s (power off to zero
force: the load cell's filtered, quantised reading below ``release_threshold_N``;
on sim and HIL the plant's noise-free reading, on hardware the measured force's),
reset_time_s (power off to T1 <= M_f*: martensitic transformation complete;
null on hardware, where T1 is not known), peak_force_N.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from drivers.interface import S_FORCE
from orca_ctrl.interfaces import N_X, X_EPS, X_SIGMA
from orca_ctrl.runtime.protocol import Protocol
from orca_ctrl.runtime.records import COL
from sim_plant import gripper as G

CONTROLLERS = ("p", "vpi")
MATRICES = ("plain", "gnp5")
RIGS = ("sim", "hil", "hardware")

DT = 0.005
P_EVERY = 20  # ticks: 10 Hz supply update of the source's loop
I_MAX_A = 10.0  # A, controller saturation (CPX400DP range 20 A; the wire needs < 10 A)
# V -> A at equal Joule power per length: the reference actuator's 2 V saturation
# (100 mm, ~0.27 Ohm) gives the same W/m as about 7.8 A in the 0.65 mm wire.
A_PER_V = 3.9


def _check(name: str, value: str, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ValueError(f"{name}: {value!r}; allowed one of {', '.join(allowed)}")


def make_p_controller(K_p: float = G.K_P_A_PER_N, I_max: float = I_MAX_A):
    from orca_ctrl.controllers import make_controller

    return make_controller({"kind": "force", "K_p_force": K_p, "u0_force": 0.0, "u_sat": I_max, "force_every": P_EVERY})


def _check_current(current_A: float | None) -> None:
    if current_A is not None and not (0.0 < current_A <= 20.0):  # also rejects NaN
        raise ValueError(f"current_A: {current_A!r} A; allowed range (0, 20] A (CPX400DP output)")


def _check_threshold(release_threshold_N: float) -> None:
    if not (0.0 < release_threshold_N <= 1.0):
        raise ValueError(f"release_threshold_N: {release_threshold_N!r} N; allowed range (0, 1] N")


def force_estimator_settings(device: G.GripperDevice, plant_for_params: G.GripperPlant) -> dict:
    """The filter on force: EKF settings (``orca_ctrl.estimator.EKFSettings`` fields) with the
    plant's affine force hook (``GripperPlant.force_hook``), and the plant's actuator."""
    d = device
    Q = [1e-3, 1e-4, 1e-8, 1e-8, 1e-10, 1e-12, 2e-3, 2e-4]
    Q[X_SIGMA] = 1.0  # MPa^2 per step: the spring moves sigma by ~15 MPa/s while grasping
    Q[7] = 0.0  # h: from the correlation, not estimated
    return {
        "measurement": "force",
        "drive": "current",
        "Q_diag": tuple(Q),
        "R": 1e-4,
        "T0_C": d.T_amb,
        "sigma0_MPa": d.sigma_pre_MPa,
        "h0": d.h,
        "xi_S0": 0.0,
        "xi_T0": 1.0,
        "measurement_params": tuple(plant_for_params.force_hook()),
        "y_min": -5.0,
        "y_max": 5.0,
        "actuator": plant_for_params.actuator,
    }


class SpringForceVPI:
    """Variable PI on force (200 Hz), a Controller: the force error mapped to the strain error
    of the contact (eps = eps_c - F / (g A0 K_c), ``GripperPlant.eps_at_force``), so the
    variable PI's zone logic and gains act on the same quantity as on the wire (gains
    converted from V to A at equal Joule power, docs/gripper.md); the force it feeds back
    is the filter's, through the same force hook the filter measures with.
    ``update(F_ref, F_measured, x_hat, zone, dt)``."""

    def __init__(self, device: G.GripperDevice, plant_for_params: G.GripperPlant, I_max: float = I_MAX_A):
        from orca_ctrl.controllers import VPI_GAINS, make_controller
        from orca_ctrl.interfaces import CONTROLLER_ZONE_NAMES

        self.plant = plant_for_params  # the force map: F(x), eps(F)
        self.mp = np.array(plant_for_params.force_hook())
        gains = {CONTROLLER_ZONE_NAMES[cz]: (kp * A_PER_V, ki * A_PER_V) for cz, (kp, ki) in VPI_GAINS.items()}
        self.ctrl = make_controller(
            {"kind": "vpi", "u_sat": I_max, "I_clamp": 0.6 * A_PER_V, "gains": gains, "K_TC": 0.5 * A_PER_V},
            actuator=plant_for_params.actuator,
        )
        self.x = np.zeros(N_X)

    @property
    def controller_zone(self) -> int:
        return self.ctrl.controller_zone

    def eps_of_force(self, F: float) -> float:
        """Wire strain at gripping force F (in contact with the fixtures)."""
        return self.plant.eps_at_force(F)

    def force_of_state(self, x: np.ndarray) -> float:
        """N, the force hook at state ``x`` (the filter's force estimate)."""
        mp = self.mp
        return float(mp[0] + np.dot(mp[1:], x[:N_X]))

    def reset(self) -> None:
        self.ctrl.reset()

    def update(self, F_ref: float, y: float, x_hat: np.ndarray, zone: int, dt: float) -> float:
        x = self.x
        x[:] = x_hat
        # feedback: the strain the contact implies at the filter's force estimate
        x[X_EPS] = self.plant.eps_at_force(self.force_of_state(x_hat))
        return float(self.ctrl.update(self.eps_of_force(F_ref), math.nan, x, zone, dt))

    def warm(self) -> None:
        self.ctrl.warm()

    def stats(self) -> dict:
        return self.ctrl.stats()


class GripperGraspProtocol(Protocol):
    """The source's grasp (module docstring) as a protocol: constant current until the measured
    force reaches ``F_ref``, ``hold_s`` of the holding controller, power off until released
    (the load cell's reading below ``release_threshold_N``) and (where a plant exists) the
    martensitic transformation complete.

    ``current_A``: the constant current, default the device's own (``G.device_current``).
    The release reading is the plant's noise-free filtered, quantised reading (sim, HIL),
    taken at each tick's reading; on hardware the measured force through ``G.reading_of``.
    ``finished`` and ``metrics`` apply the same rule (:meth:`_released`)."""

    name = "gripper-grasp"
    feedback = True
    measurement_slot = S_FORCE

    def __init__(
        self,
        matrix: str = "plain",
        controller: str = "p",
        *,
        K_p: float = G.K_P_A_PER_N,
        F_ref: float = G.F_TARGET_N,
        hold_s: float = G.HOLD_S,
        t_grasp_max: float = 60.0,
        t_release_max: float = 400.0,
        noise_force_N: float = 0.0,
        adc: bool = False,
        seed: int = 0,
        device: G.GripperDevice | None = None,
        hil_options: dict | None = None,
        daq: Any = None,
        current_A: float | None = None,
        release_threshold_N: float = G.RELEASE_THRESHOLD_N,
    ):
        _check("matrix", matrix, MATRICES)
        _check("controller", controller, CONTROLLERS)
        if not (0.0 <= K_p <= 1000.0):
            raise ValueError(f"K_p: {K_p!r} A/N; allowed range [0, 1000] A/N")
        if not (0.0 < hold_s <= 3600.0):
            raise ValueError(f"hold_s: {hold_s!r} s; allowed range (0, 3600] s")
        if not (0.0 < t_grasp_max <= 3600.0):
            raise ValueError(f"t_grasp_max: {t_grasp_max!r} s; allowed range (0, 3600] s")
        if not (0.0 < t_release_max <= 3600.0):
            raise ValueError(f"t_release_max: {t_release_max!r} s; allowed range (0, 3600] s")
        _check_current(current_A)
        _check_threshold(release_threshold_N)
        self.matrix, self.controller = matrix, controller
        self.K_p, self.F_ref, self.hold_s = K_p, F_ref, hold_s
        self.t_grasp_max, self.t_release_max = t_grasp_max, t_release_max
        self.noise_force_N, self.adc, self.seed = noise_force_N, adc, seed
        self.hil_options = dict(hil_options or {})
        self.daq = daq
        self.release_threshold_N = float(release_threshold_N)
        base = device or G.GripperDevice()
        self.device = base.with_matrix(matrix)
        self.current_set = current_A is not None
        # the device's own current (1 N in 6 s from cold, as the source chose it) unless set
        self.I_const = float(current_A) if current_A is not None else G.device_current(self.device)
        # the model's parameters (M_f*, the filter's actuator and force hook)
        self.params_plant = self._new_plant()
        self.plant = None  # the simulated plant (sim, hil), made by build_rig
        # an upper bound: the stop condition ends the run
        self.duration_s = t_grasp_max + hold_s + t_release_max + 1.0
        self._start()

    def _new_plant(self) -> G.GripperPlant:
        return G.GripperPlant(self.device, release_threshold_N=self.release_threshold_N)

    def _start(self) -> None:
        """The per-run state (phases, the release readings taken tick by tick)."""
        self.phase = 1
        self.t_switch = self.t_off = None
        self.t_release = None
        self._reset_done = False
        self._readings: list[float] = []

    # -- what the protocol needs ---------------------------------------------------------------
    def config_overrides(self) -> dict:
        return {"controller": {"drive": "current", "I_max": I_MAX_A}}

    def build_rig(self, cfg):
        from sim_plant.rig import PlantTruthRig

        self._start()
        kind = cfg.rig.kind
        if kind == "sim":
            self.plant = self._new_plant()
            rig = G.GripperSimRig(
                self.plant,
                noise_force_N=self.noise_force_N,
                adc_quantum_N=G.ADC_QUANTUM_N if self.adc else 0.0,
                seed=self.seed,
            )
            return PlantTruthRig(rig, self.plant)
        if kind == "hil":
            from orca_ctrl.hil import build_hil_rig

            self.plant = self._new_plant()
            # the virtual instruments' own protection (OCP 11 A above the 10 A command range)
            hil = build_hil_rig(plant=self.plant, **{"noise_force_N": self.noise_force_N, **self.hil_options})
            return PlantTruthRig(hil, self.plant)
        self.plant = None
        if self.daq is not None:
            from drivers.hardware_rig import make_rig

            return make_rig(cfg, daq=self.daq)
        return None

    def estimator_overrides(self, cfg) -> dict:
        return force_estimator_settings(self.device, self.params_plant)

    def build_controller(self, cfg, estimator):
        I_max = float(cfg.controller.I_max)
        if self.controller == "p":
            return make_p_controller(self.K_p, I_max)
        return SpringForceVPI(self.device, self.params_plant, I_max=I_max)

    # -- the phases ----------------------------------------------------------------------------
    def reference(self, t: float, row) -> float:
        return self.F_ref

    def command(self, t: float, sample: np.ndarray) -> float:
        # the release reading of this tick, at the instant of its reading (the plant's noise-free
        # filtered, quantised force; none on hardware, where the record's measured force is used)
        if self.plant is not None:
            self._readings.append(self.plant.reading)
        if self.phase == 1:
            if sample[S_FORCE] >= self.F_ref:  # the measured force, as the source's rig switched
                self.phase, self.t_switch = 2, t
            else:
                return self.I_const
        if self.phase == 2:
            if t - self.t_switch < self.hold_s - 0.5 * DT:
                return math.nan  # the holding controller
            self.phase, self.t_off = 3, t
        return 0.0

    def _release_readings(self, rows: np.ndarray, first: int = 0) -> np.ndarray:
        """N, the release reading of rows[first:] (tick by tick): the plant's noise-free reading
        where a plant exists, else the measured force through ``G.reading_of``."""
        n = len(rows)
        if self.plant is not None:
            out = np.full(n - first, np.nan)
            got = np.asarray(self._readings[first:n], dtype=float)
            out[: got.size] = got
            return out
        return np.array([G.reading_of(y) for y in rows[first:, COL["y"]]])

    def _released(self, reading: float) -> bool:
        """The release rule, one reading (``G.is_released``: below ``release_threshold_N``)."""
        return math.isfinite(reading) and G.is_released(reading, self.release_threshold_N)

    def finished(self, row: np.ndarray) -> bool:
        t = row[COL["t"]]
        if row[COL["armed"]] == 0.0:
            return True  # a fault put the rig in the safe state: the grasp cannot go on
        if self.phase == 1:
            return t >= self.t_grasp_max
        if self.phase != 3:
            return False
        ts = t - self.t_off
        if self.t_release is None:
            reading = self._readings[-1] if self.plant is not None and self._readings else G.reading_of(row[COL["y"]])
            if self._released(reading):
                self.t_release = ts
        has_truth = math.isfinite(row[COL["true_T1"]])
        if has_truth and not self._reset_done:
            self._reset_done = bool(_reset(row[None, :], self.params_plant.p)[0])
        return (self.t_release is not None and (self._reset_done or not has_truth)) or ts >= self.t_release_max

    # -- metrics (from the tick records) ----------------------------------------------------------
    def metrics(self, rows: np.ndarray, context: dict | None = None) -> dict:
        t = rows[:, COL["t"]]
        F = _force(rows)
        has_truth = bool(np.isfinite(rows[:, COL["true_F_N"]]).any())
        hit = np.nonzero(F >= self.F_ref)[0]
        out = {
            "time_to_target_s": float(t[hit[0]]) if hit.size else None,
            "switch_time_s": self.t_switch,
            "holding_rms_error_N": None,
            "energy_J": None,
            "release_time_s": None,
            "reset_time_s": None,
            "contact_lost_s": None,
            "peak_force_N": float(np.max(F)) if F.size else None,
            "min_force_after_release_N": None,
            "current_A": self.I_const,
            "release_threshold_N": self.release_threshold_N,
            "metrics_on": "true force (plant)" if has_truth else "measured force (load cell)",
        }
        if self.t_switch is not None:
            hold = (t >= self.t_switch - 1e-9) & (t < (self.t_off if self.t_off is not None else np.inf) - 1e-9)
            if hold.any():
                out["holding_rms_error_N"] = float(np.sqrt(np.mean((F[hold] - self.F_ref) ** 2)))
        if self.t_off is not None:
            k_off = int(np.searchsorted(t, self.t_off - 1e-9))
            E = _supply_energy(rows)
            out["energy_J"] = float(E[k_off] - E[0])
            after = slice(k_off, None)
            F_rel, t_rel = F[after], t[after] - self.t_off
            out["min_force_after_release_N"] = float(F_rel.min())
            readings = self._release_readings(rows, k_off)
            rel = np.nonzero([self._released(r) for r in readings])[0]
            out["release_time_s"] = float(t_rel[rel[0]]) if rel.size else None
            if has_truth:
                lost = np.nonzero(F_rel <= 0.0)[0]
                out["contact_lost_s"] = float(t_rel[lost[0]]) if lost.size else None
                done = np.nonzero(_reset(rows[after], self.params_plant.p))[0]
                out["reset_time_s"] = float(t_rel[done[0]]) if done.size else None
        return out

    def records(self, rows: np.ndarray, every: int = 4) -> np.ndarray:
        """Every ``every``-th tick as RECORD_COLUMNS (the plot's data)."""
        return np.column_stack(
            [
                rows[:, COL["t"]],
                _force(rows),
                rows[:, COL["y"]],
                rows[:, COL["u"]],
                rows[:, COL["V"]],
                rows[:, COL["I"]],
                self._force_estimate(rows),
            ]
        )[::every]

    def _force_estimate(self, rows: np.ndarray) -> np.ndarray:
        """N, the filter's force (the plant's force hook on the recorded estimate; vpi only)."""
        if self.controller != "vpi":
            return np.full(len(rows), np.nan)
        mp = np.array(self.params_plant.force_hook())
        x = rows[:, COL["T1"] : COL["T1"] + N_X]
        return mp[0] + x @ mp[1:]


def _force(rows: np.ndarray) -> np.ndarray:
    """N: the plant's true force where the rig has a plant, else the measured force."""
    F = rows[:, COL["true_F_N"]]
    return F if np.isfinite(F).all() else rows[:, COL["y"]]


def _supply_energy(rows: np.ndarray) -> np.ndarray:
    """J since the first tick: the plant's supply energy, else the readback's V I over each period
    (the tick's reading counts its period, as the source's LabVIEW integration did).  A tick that
    started after its deadline skipped the deadlines it missed (clocks.skip_ahead); the output
    held its set point through them, so its reading counts every period since the previous record."""
    E = rows[:, COL["true_E_J"]]
    if np.isfinite(E).all():
        return E
    P = np.nan_to_num(rows[:, COL["V"]] * rows[:, COL["I"]])
    periods = np.ones(len(rows))
    if len(rows) > 1:
        periods[1:] = np.maximum(np.rint(np.diff(rows[:, COL["t"]]) / DT), 1.0)
    return np.cumsum(P * periods * DT)


def _reset(rows: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Whether the martensitic transformation is complete at each row (true T1 <= M_f* at the
    true stress)."""
    from sim_plant.physics.sma import M_f_star

    T1, sig = rows[:, COL["true_T1"]], rows[:, COL["true_sigma"]]
    return np.array([math.isfinite(a) and a <= M_f_star(b, p) for a, b in zip(T1, sig)], dtype=bool)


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
        raise ConfigError(
            f"controller.I_max = {out.controller.I_max} A: the grasp's constant current is "
            f"{I_cal:.4f} A; allowed range [{I_cal:.4f}, {out.safety.max_current_A}] A "
            f"(up to safety.max_current_A)"
        )
    return out


def scene_config(
    rig: str,
    cfg: Any = None,
    I_cal: float | None = None,
    logging: bool = False,
    telemetry: bool = False,
    log_dir: str | None = None,
) -> Any:
    """The service configuration of the scene: current drive with the scene's command range,
    200 Hz, fast pace on the sim rig and real time otherwise; the hardware rig from ``cfg``
    (:func:`hardware_config`)."""
    from orca_ctrl.config import config_from_dict

    if rig == "hardware":
        base = hardware_config(cfg, I_cal)
    else:
        from orca_ctrl.config import load_config

        base = load_config(None, {"rig": {"kind": rig}, "controller": {"drive": "current", "I_max": I_MAX_A}})
    data = base.model_dump()
    data["loop"]["rate_hz"] = 1.0 / DT
    data["loop"]["pace"] = "fast" if rig == "sim" else "realtime"
    data["telemetry"]["enabled"] = telemetry
    data["logging"]["enabled"] = logging
    if log_dir is not None:
        data["logging"]["dir"] = log_dir
    return config_from_dict(data, f"gripper-grasp ({rig})")


def gripper_grasp(
    matrix: str = "plain",
    controller: str = "p",
    rig: str = "sim",
    *,
    K_p: float = G.K_P_A_PER_N,
    t_release_max: float = 400.0,
    device: G.GripperDevice | None = None,
    hil_options: dict | None = None,
    noise_force_N: float = 0.0,
    adc: bool = False,
    seed: int = 0,
    cfg: Any = None,
    daq: Any = None,
    hold_s: float = G.HOLD_S,
    t_grasp_max: float = 60.0,
    logging: bool = False,
    telemetry: bool = False,
    log_dir: str | None = None,
    install_signals: bool = False,
    current_A: float | None = None,
    release_threshold_N: float = G.RELEASE_THRESHOLD_N,
    protocol: GripperGraspProtocol | None = None,
) -> dict:
    """Run the scene's protocol through the service (safety, run folder where ``logging``,
    telemetry where ``telemetry``, SIGINT/SIGTERM with ``install_signals``); returns the
    metrics (and ``_records`` for the plot) beside the service's ``faults``/``safe_state``.

    ``current_A``: the grasp's constant current, (0, 20] A; default each device's own (1 N
    in 6 s from cold, as the source chose it).  ``release_threshold_N``, (0, 1] N: release
    is the load cell's filtered, quantised reading below it (default one ADC step: the
    reading shows 0).

    ``rig="hardware"``: ``drivers.hardware_rig.make_rig`` on ``hardware_config(cfg)`` (the
    CPX400DP at ``rig.supply_resource``, the NI load cell of ``rig.daq_*``, or ``daq``: any
    load-cell source with the reader's interface), real time; the metrics are then on the
    measured force and ``reset_time_s`` is null (T1 is not measured)."""
    from orca_ctrl.runtime.service import run_protocol

    _check("rig", rig, RIGS)
    proto = protocol or GripperGraspProtocol(
        matrix,
        controller,
        K_p=K_p,
        hold_s=hold_s,
        t_grasp_max=t_grasp_max,
        t_release_max=t_release_max,
        noise_force_N=noise_force_N,
        adc=adc,
        seed=seed,
        device=device,
        hil_options=hil_options,
        daq=daq,
        current_A=current_A,
        release_threshold_N=release_threshold_N,
    )
    scfg = scene_config(rig, cfg, proto.I_const, logging=logging, telemetry=telemetry, log_dir=log_dir)
    t0 = time.perf_counter()
    res = run_protocol(scfg, proto, install_signals=install_signals)
    s, m = res.summary, res.summary.get("metrics") or {}
    h = s.get("rig") or {}
    if rig == "sim":
        rig_block = {"kind": "sim"}
    else:
        keys = (
            "kind",
            "supply_idn",
            "supply_commands",
            "supply_errors",
            "invalid_reads",
            "stale_supply",
            "stale_load_cell",
        ) + (("twin",) if rig == "hil" else ("output_off_confirmed",))
        rig_block = {k: h.get(k) for k in keys}
        if rig == "hardware":
            rig_block["resource"] = scfg.rig.supply_resource
    dev = proto.device
    mf = G.max_force(dev)
    return {
        "matrix": proto.matrix,
        "controller": proto.controller,
        "rig": rig_block,
        "current_A": proto.I_const,
        "current_note": (
            "set by --current"
            if proto.current_set
            else f"the {proto.matrix} device's own current: 1 N in 6 s from cold, as the source chose it"
        ),
        "release_threshold_N": proto.release_threshold_N,
        "release_on": (
            "measured force (load cell), NI-9223 quantised, below release_threshold_N"
            if rig == "hardware"
            else "load-cell reading (5 Hz RC, NI-9223 quantised) below release_threshold_N"
        ),
        "time_to_target_s": m.get("time_to_target_s"),
        "holding_rms_error_N": m.get("holding_rms_error_N"),
        "energy_J": m.get("energy_J"),
        "release_time_s": m.get("release_time_s"),
        "reset_time_s": m.get("reset_time_s"),
        "contact_lost_s": m.get("contact_lost_s"),
        "peak_force_N": m.get("peak_force_N"),
        "max_force_N": mf["max_force_N"],
        "min_force_after_release_N": m.get("min_force_after_release_N"),
        "metrics_on": m.get("metrics_on", "measured force (load cell)" if rig == "hardware" else "true force (plant)"),
        "load_cell": {
            "noise_N": noise_force_N,
            "adc_quantum_N": G.ADC_QUANTUM_N if adc else 0.0,
            "lowpass_Hz": G.LOAD_CELL_FC_HZ,
        },
        "K_p_A_per_N": proto.K_p if proto.controller == "p" else None,
        "supply_update_hz": 1.0 / (P_EVERY * DT) if proto.controller == "p" else 1.0 / DT,
        "controller_stats": s.get("controller"),
        "estimator": s.get("estimator"),
        "model": "radial",
        "model_reason": (
            f"body {dev.body_thickness_mm:.2f} mm thick: physics.md admits the lumped model for 1 mm sheaths only"
        ),
        "ticks": s.get("ticks"),
        "missed_deadlines": s.get("missed_deadlines"),
        "faults": s.get("faults", []),
        "safe_state": s.get("safe_state"),
        "stop_reason": s.get("stop_reason"),
        "log_path": s.get("log_path"),
        "wall_s": time.perf_counter() - t0,
        "_records": proto.records(res.rows) if res.rows is not None else np.zeros((0, len(RECORD_COLUMNS))),
    }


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
    then both devices x both controllers through the service path (sim rig, fast pace)."""
    from sim_plant import gripper_calibration as C

    lines = [C.report_markdown(sensitivity_rows=sensitivity), ""]
    lines += [
        "### Both devices x both controllers (the scene: sim rig, each device at its own current)",
        "",
        "Metrics on the plant's true force; release on the load-cell reading (one ADC step).",
        "",
        (
            "| device | controller | current, A | time to 1 N, s | holding RMS error, N | energy (grasp+hold), J "
            "| release, s | reset (T1 <= M_f*), s | peak force, N |"
        ),
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for m in MATRICES:
        for c in CONTROLLERS:
            r = gripper_grasp(m, c)
            lines.append(
                f"| {m} | {c} | {r['current_A']:.3f} | {_f(r['time_to_target_s'], 3)} | "
                f"{_f(r['holding_rms_error_N'], 4)} | {_f(r['energy_J'])} | {_f(r['release_time_s'])} | "
                f"{_f(r['reset_time_s'])} | {_f(r['peak_force_N'], 3)} |"
            )
    lines += [
        "",
        (
            "With a realistic force channel for the controllers (5 mN noise after the 5 Hz RC, NI-9223 "
            "quantisation 10.2 mN, seed 0; `--noise-N 0.005 --adc`):"
        ),
        "",
        "| device | controller | time to 1 N, s | holding RMS error, N | energy, J | release, s | reset, s |",
        "|---|---|---|---|---|---|---|",
    ]
    for m in MATRICES:
        for c in CONTROLLERS:
            r = gripper_grasp(m, c, noise_force_N=0.005, adc=True)
            lines.append(
                f"| {m} | {c} | {_f(r['time_to_target_s'], 3)} | {_f(r['holding_rms_error_N'], 4)} | "
                f"{_f(r['energy_J'])} | {_f(r['release_time_s'])} | {_f(r['reset_time_s'])} |"
            )
    lines.append("")
    if hil:
        lines += [
            "### The same protocol on the HIL rig (real time, real driver stack, plain device)",
            "",
            (
                "| rig | controller | time to 1 N, s | holding RMS error, N | energy, J | release, s | reset, s "
                "| supply commands | supply errors | missed deadlines / ticks |"
            ),
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for c in CONTROLLERS:
            for rig_kind in ("sim", "hil"):
                r = gripper_grasp("plain", c, rig_kind)
                rb = r["rig"]
                lines.append(
                    f"| {rig_kind} | {c} | {_f(r['time_to_target_s'], 3)} | {_f(r['holding_rms_error_N'], 4)} | "
                    f"{_f(r['energy_J'])} | {_f(r['release_time_s'])} | {_f(r['reset_time_s'])} | "
                    f"{rb.get('supply_commands', '—')} | {rb.get('supply_errors', '—')} | "
                    f"{r['missed_deadlines']} / {r['ticks']} |"
                )
        lines += [
            "",
            (
                "What remains between HIL and sim: the supply's 1 mA set-point resolution and the driver's "
                "latency between a set point and the output; twin and loop both keep the wall clock (absolute "
                "deadlines)."
            ),
            "",
        ]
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
