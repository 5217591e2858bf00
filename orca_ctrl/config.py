"""The service configuration: one TOML file, validated by pydantic (runtime.md "Configuration").

Owns the schema (every field with units, a description and its allowed range),
the loader that turns validation errors into messages naming field, value and
range (``orca_ctrl.validation``, the one formatter), and the dump of the resolved
configuration saved with every run.  The ``[estimator]`` and ``[controller]`` sections
are their components' own settings (``orca_ctrl.estimator_settings``,
``orca_ctrl.controller_settings``); the fields the service derives there stay unset in
the file.

Unknown keys are errors everywhere (``extra="forbid"``); nothing is clamped.
"""

from __future__ import annotations

import ipaddress
import json
import os
import stat
import tomllib
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, ValidationError, field_validator, model_validator

from orca_ctrl.controller_settings import WIRED as CONTROLLER_WIRED
from orca_ctrl.controller_settings import ControllerSettings
from orca_ctrl.estimator_settings import WIRED as ESTIMATOR_WIRED
from orca_ctrl.estimator_settings import EstimatorSettings
from orca_ctrl.validation import ConfigError, allowed_range  # noqa: F401  (re-exported)
from orca_ctrl.validation import Section as _Section
from orca_ctrl.validation import format_validation_error as _format_validation_error

SCHEMA_VERSION = 1

MAX_CONFIG_BYTES = 1 << 20  # a configuration is a few kB: anything larger is refused unread
DEFAULT_TICK_GAP_S = 0.25  # host stall limit unless safety.max_tick_gap_s is set
# the temperature limits on the estimates (max minus margin) stay above the highest ambient
# actuator.T_amb allows: at or below it a wire at rest, and its estimate, would fault
ESTIMATE_LIMIT_FLOOR_C = 60.0


# --- actuator -------------------------------------------------------------------------
class ActuatorConfig(_Section):
    """Geometry and materials of the wire actuator (physics.md reference actuator).

    Kept thin: these are passed through to ``sim_plant.actuator.Actuator`` when that
    model accepts them (see :func:`actuator_kwargs`).
    """

    length_mm: float = Field(100.0, ge=5.0, le=2000.0, description="wire length L, mm")
    diameter_mm: float = Field(0.65, ge=0.05, le=3.0, description="wire diameter d, mm")
    thickness_mm: float = Field(1.0, ge=0.1, le=30.0, description="matrix (sheath) thickness t_M, mm")
    R_c: float = Field(1.5e-3, ge=1e-6, le=0.1, description="wire/matrix contact resistance R_c, K·m²/W")
    h: float = Field(15.0, ge=1.0, le=200.0, description="convection coefficient h, W/(m²·K)")
    T_amb: float = Field(25.0, ge=-20.0, le=60.0, description="ambient temperature T_amb, °C")
    sigma_MPa: float = Field(200.0, ge=0.0, le=600.0, description="wire stress sigma, MPa")
    matrix: Literal["plain", "gnp0", "gnp2", "gnp3", "gnp5", "gnp10", "modified"] = Field(
        "plain", description="matrix material from the physics.md tables (plain Ecoflex, GNP wt%, or 'modified' k=0.65)"
    )
    k_matrix: float | None = Field(None, ge=0.05, le=5.0, description="matrix conductivity override, W/(m·K)")
    R_leads: float = Field(0.0, ge=0.0, le=5.0, description="series lead resistance, Ohm")


# --- plant (sim rig) ------------------------------------------------------------------
class MismatchConfig(_Section):
    """Parameter mismatch of the simulated plant against the filter's model: factors on the truth."""

    h_factor: float = Field(1.0, ge=0.05, le=10.0, description="plant h = factor * actuator.h, dimensionless")
    sigma_factor: float = Field(
        1.0, ge=0.0, le=3.0, description="plant sigma = factor * actuator.sigma_MPa, dimensionless"
    )
    R_c_factor: float = Field(1.0, gt=0.0, le=100.0, description="plant R_c = factor * actuator.R_c, dimensionless")


class PlantConfig(_Section):
    model: Literal["lumped", "radial", "auto"] = Field(
        "lumped", description="heat-transfer model of the simulated plant"
    )
    n_sheath: int = Field(32, ge=1, le=512, description="radial model: cells across the sheath, count")
    n_wire: int = Field(4, ge=1, le=64, description="radial model: cells across the wire, count")
    dt_s: float | None = Field(
        None,
        ge=1e-5,
        le=0.1,
        description="plant integration step, s, at most the loop "
        "period (the rig steps the plant to each tick's time); unset: 5 ms, or the loop "
        "period if shorter",
    )
    T0_C: float = Field(25.0, ge=-40.0, le=150.0, description="initial uniform temperature, °C")
    noise_strain_std: float = Field(
        5e-5, ge=0.0, le=0.01, description="Gaussian strain measurement noise (std), plain fraction"
    )
    noise_V_std: float = Field(
        0.0, ge=0.0, le=0.1, description="Gaussian noise on the supply's voltage readback (std), V"
    )
    noise_I_std: float = Field(
        0.0, ge=0.0, le=0.1, description="Gaussian noise on the supply's current readback (std), A"
    )
    delay_ticks: int = Field(0, ge=0, le=1000, description="measurement delay, ticks")
    seed: int = Field(0, ge=0, le=2**32 - 1, description="noise seed, integer")
    mismatch: MismatchConfig = Field(default_factory=MismatchConfig)


# --- estimator and controller: their components' own schemas, one each ---------------------
# (orca_ctrl.estimator_settings, orca_ctrl.controller_settings: every default stated there once)
EstimatorConfig = EstimatorSettings
ControllerConfig = ControllerSettings


# --- rig ------------------------------------------------------------------------------
class DaqChannel(_Section):
    # the names the hardware rig's NI-9223 load-cell reader measures (drivers.hardware_rig.daq_config_from)
    name: Literal["force", "current", "voltage"] = Field(description="quantity measured on this channel")
    physical: str = Field(min_length=1, max_length=128, description="NI-DAQmx physical channel, e.g. cDAQ1Mod1/ai0")
    scale: float = Field(
        1.0,
        gt=0.0,
        le=1e9,
        allow_inf_nan=False,
        description="engineering units per volt (N/V, A/V, V/V), finite and > 0",
    )
    offset: float = Field(0.0, ge=-1e9, le=1e9, allow_inf_nan=False, description="engineering units at 0 V, finite")


class RigConfig(_Section):
    kind: Literal["sim", "hil", "hardware"] = Field("sim", description="which rig drives the wire")
    id: str = Field(
        "sim",
        min_length=1,
        max_length=64,
        pattern=r"^[A-Za-z0-9_\-]+$",
        description="rig id, used in zenoh keys orca/<id>/... (letters, digits, _ -)",
    )
    supply_resource: str = Field(
        "ASRL/dev/ttyACM0::INSTR",
        min_length=1,
        max_length=256,
        description="VISA resource of the CPX400DP, e.g. ASRL/dev/ttyACM0::INSTR or TCPIP0::192.168.1.50::9221::SOCKET",
    )
    supply_channel: int = Field(1, ge=1, le=2, description="CPX400DP output number")
    supply_timeout_s: float = Field(0.5, gt=0.0, le=10.0, description="instrument I/O timeout, s")
    hil_port: int = Field(
        0, ge=0, le=65535, description="hil: TCP port of the virtual supply on loopback (0 = start one)"
    )
    hil_external: bool = Field(
        False,
        description="hil: reach a virtual rig served by its own process "
        "(orca-ctrl serve-virtual-rig --port rig.hil_port: the supply at that port, its "
        "sensors at the next) instead of starting one in the service",
    )
    daq_rate_hz: float = Field(100.0, gt=0.0, le=100000.0, description="DAQ sample rate, Hz")
    daq_channels: list[DaqChannel] = Field(
        default_factory=list, description="DAQ channels with scaling (each name at most once)"
    )

    @field_validator("daq_channels")
    @classmethod
    def _unique_channels(cls, v: list[DaqChannel]) -> list[DaqChannel]:
        names = [c.name for c in v]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(
                f"channel name(s) {dup} given more than once; each of force, current, voltage at most once"
            )
        return v


# --- safety ---------------------------------------------------------------------------
class SafetyConfig(_Section):
    max_current_A: float = Field(
        10.0,
        gt=0.0,
        le=20.0,
        description="maximum supply current (also OCP), A; a readback above it faults (the value itself is allowed)",
    )
    max_voltage_V: float = Field(
        5.0,
        gt=0.0,
        le=60.0,
        description="maximum supply voltage (also OVP), V; a readback above it faults (the value itself is allowed)",
    )
    max_T1_C: float = Field(
        120.0,
        ge=0.0,
        le=300.0,
        description="maximum TRUE wire temperature T1, °C; the check acts on the estimate, which "
        "faults strictly above max_T1_C - T1_estimate_margin_C (the value itself is allowed)",
    )
    max_T2_C: float = Field(
        90.0,
        ge=0.0,
        le=300.0,
        description="maximum TRUE matrix temperature T2, °C; the check acts on the estimate, which "
        "faults strictly above max_T2_C - T2_estimate_margin_C (the value itself is allowed)",
    )
    T1_estimate_margin_C: float = Field(
        14.0,
        ge=0.0,
        le=100.0,
        description="how far the true T1 may sit above the estimated T1, °C: the estimate faults "
        "above max_T1_C minus this; the default covers the estimator study's measured margin "
        "(docs/control.md §6.7, docs/figures/estimator.json mismatch.T1_margin_C: the largest "
        "true-above-estimate T1 under plausible model mismatch, rounded up, of both filters; the worst "
        "case a load raised mid-run, which the held sigma cannot follow, up to the output off when the "
        "innovation-mean check faults it)",
    )
    T2_estimate_margin_C: float = Field(
        10.0,
        ge=0.0,
        le=100.0,
        description="how far the true T2 may sit above the estimated T2, °C: the estimate faults "
        "above max_T2_C minus this; the default covers the estimator study's measured T2 margin "
        "(docs/figures/estimator.json mismatch.T2_margin_C, the largest true-above-estimate T2 "
        "over the same cases, rounded up)",
    )
    max_heating_s: float = Field(
        600.0, gt=0.0, le=86400.0, description="maximum continuous heating time (command above heating_threshold), s"
    )
    heating_threshold: float | None = Field(
        None,
        ge=0.0,
        le=60.0,
        description="a command above this counts as heating (for max_heating_s and the V/I reading check), V (or A "
        "in current drive); unset: for max_heating_s a quarter of the output limit (0.5 V at V_sat "
        "2 V, 1.75 A at I_max 7 A), above the level that holds a partly contracted wire (~0.2-0.4 V, "
        "~1 A at 3 %), so a held position can be served for hours; for the V/I check any command "
        "above 0",
    )
    stale_s: float = Field(0.05, gt=0.0, le=10.0, description="a sample older than this is stale (a fault), s")
    stale_ticks: int = Field(
        3,
        ge=1,
        le=1000,
        description="this many consecutive invalid, stale or implausible "
        "(V/I) samples make a fault (the last of them faults), ticks",
    )
    missed_deadline_streak: int = Field(
        20,
        ge=1,
        le=100000,
        description="this many consecutive missed deadlines make a fault (the last of them faults), ticks",
    )
    strain_min: float = Field(-0.01, ge=-1.0, le=1.0, description="lowest plausible strain reading, plain fraction")
    strain_max: float = Field(0.09, ge=-1.0, le=1.0, description="highest plausible strain reading, plain fraction")
    force_min_N: float = Field(
        -50.0, ge=-1000.0, le=1000.0, description="estimator.measurement = 'force': lowest plausible force reading, N"
    )
    force_max_N: float = Field(
        250.0, ge=-1000.0, le=1000.0, description="estimator.measurement = 'force': highest plausible force reading, N"
    )
    current_min_A: float = Field(
        0.05,
        ge=0.0,
        le=20.0,
        description="while heating the current must reach this, A: with estimator."
        "measurement = 'resistance' for a V/I reading (command above "
        "heating_threshold, unset: above 0); for every measurement the V/I "
        "plausibility check (an open wire) once the command has been above "
        "the continuous-heating threshold for two ticks",
    )
    vi_R_min_ohm: float = Field(
        0.01,
        ge=0.0,
        le=100.0,
        description="lowest plausible V/I readback resistance while the current reaches "
        "current_min_A (below: a shorted wire), Ohm; the default wire reads "
        "about 0.25-0.35 Ohm; 0 turns the short check off",
    )
    vi_window_s: float = Field(
        0.25,
        ge=0.0,
        le=10.0,
        description="an implausible V/I readback (open or shorted wire) for longer than "
        "this is a fault, s; longer than the supply's limit-status poll (0.1 s "
        "at 10 Hz) so that a protection trip, which also stops the current, is "
        "reported as the trip",
    )
    max_tick_gap_s: float | None = Field(
        None,
        gt=0.0,
        le=60.0,
        description="longest gap between two tick starts before it is a host "
        "stall (a fault: the output stood unattended), s; unset: "
        f"{DEFAULT_TICK_GAP_S} s or three loop periods, whichever "
        "is longer",
    )

    @model_validator(mode="after")
    def _ordered(self) -> "SafetyConfig":
        if self.strain_min >= self.strain_max:
            raise ValueError(f"strain_min ({self.strain_min}) must be below strain_max ({self.strain_max})")
        if self.force_min_N >= self.force_max_N:
            raise ValueError(f"force_min_N ({self.force_min_N}) must be below force_max_N ({self.force_max_N})")
        for T, hi, m in (
            ("T1", self.max_T1_C, self.T1_estimate_margin_C),
            ("T2", self.max_T2_C, self.T2_estimate_margin_C),
        ):
            if not hi - m > ESTIMATE_LIMIT_FLOOR_C:
                raise ValueError(
                    f"max_{T}_C - {T}_estimate_margin_C = {hi} - {m} = {hi - m:g} °C: the limit on the "
                    f"estimated {T} must be above {ESTIMATE_LIMIT_FLOOR_C:g} °C (the highest ambient "
                    f"actuator.T_amb allows: at or below it a wire at rest would fault); allowed range "
                    f"({ESTIMATE_LIMIT_FLOOR_C:g}, 300] °C"
                )
        return self


# --- loop -----------------------------------------------------------------------------
class LoopConfig(_Section):
    rate_hz: float = Field(200.0, ge=1.0, le=2000.0, description="loop rate, Hz")
    pace: Literal["realtime", "fast"] = Field(
        "realtime", description="realtime: wall clock; fast: virtual clock, no sleeping"
    )
    spin_us: float = Field(
        1000.0, ge=0.0, le=100000.0, description="sleep until this long before the deadline, then spin, µs"
    )
    switch_interval_s: float = Field(0.0005, ge=1e-5, le=0.1, description="sys.setswitchinterval (GIL hand-over), s")
    cpu_affinity: list[int] | None = Field(None, description="CPU ids to pin the process to (optional, fails soft)")
    sched_fifo: int | None = Field(
        10,
        ge=0,
        le=99,
        description="SCHED_FIFO priority asked for at start in the "
        "real-time pace (fails soft, the reason logged; docs/runtime.md); 0: not asked",
    )
    nice: int | None = Field(
        None, ge=-20, le=19, description="process nice value, e.g. -10 (optional, fails soft; ignored under SCHED_FIFO)"
    )
    gc_freeze: bool = Field(True, description="gc.freeze() and disable the cyclic GC during the run")
    mlock: bool = Field(
        True,
        description="mlockall at start in the real-time pace (fails soft, the reason logged; "
        "about 240 MB with zenoh); false: not asked",
    )
    overrun_log_s: float = Field(1.0, ge=0.0, le=3600.0, description="log overruns at most once per this interval, s")
    compiled_tick: bool = Field(
        True,
        description="run each tick as one compiled kernel where the rig, estimator, "
        "controller and safety are all compiled (the sim rig with the EKF); false: stage by "
        "stage from Python, same rows (for comparison, docs/runtime.md)",
    )
    segment_ticks: int = Field(
        1000,
        ge=1,
        le=100000,
        description="fast pace, compiled tick: most ticks per kernel "
        "call (commands and stop requests are taken between calls), ticks",
    )

    @field_validator("cpu_affinity")
    @classmethod
    def _cpus(cls, v: list[int] | None) -> list[int] | None:
        if v is not None:
            if not v:
                raise ValueError("cpu_affinity must name at least one CPU or be omitted")
            for c in v:
                if not 0 <= c <= 1023:
                    raise ValueError(f"cpu id {c} must be in [0, 1023]")
        return v


# --- telemetry ------------------------------------------------------------------------
class TelemetryConfig(_Section):
    enabled: bool = Field(True, description="publish over zenoh")
    zenoh_config: str | None = Field(None, description="zenoh JSON5 config file; overrides every session setting below")
    listen: str = Field(
        "tcp/127.0.0.1:7447", min_length=3, max_length=256, description="zenoh listen endpoint (peer mode)"
    )
    decimation: int = Field(1, ge=1, le=10000, description="publish every n-th tick's state, ticks")
    queue_size: int = Field(1024, ge=8, le=1_000_000, description="bounded publish queue (drop oldest), records")
    commands_enabled: bool = Field(False, description="accept cmd/reference, cmd/arm, cmd/stop")
    ref_min: float = Field(0.0, ge=0.0, le=0.1, description="lowest strain reference a command may set, plain fraction")
    ref_max: float = Field(
        0.06, ge=0.0, le=0.1, description="highest strain reference a command may set, plain fraction"
    )


# --- logging --------------------------------------------------------------------------
class LoggingConfig(_Section):
    enabled: bool = Field(True, description="write a run folder")
    dir: str = Field("runs", min_length=1, description="parent folder of run folders")
    flush_s: float = Field(
        0.5, gt=0.0, le=1.0, description="per-tick log flush interval (at most this is lost on a kill), s"
    )
    queue_size: int = Field(4096, ge=16, le=10_000_000, description="bounded log queue, records")


# --- run ------------------------------------------------------------------------------
class RunConfig(_Section):
    scene: str = Field("wire-track", min_length=1, description="protocol (reference) to run")
    duration_s: float | None = Field(
        None, ge=0.0, le=1e7, description="run length, s (None: the protocol's, 0: until stopped)"
    )


class OrcaConfig(_Section):
    schema_version: int = Field(SCHEMA_VERSION, ge=1, le=SCHEMA_VERSION, description="configuration schema version")
    actuator: ActuatorConfig = Field(default_factory=ActuatorConfig)
    plant: PlantConfig = Field(default_factory=PlantConfig)
    estimator: EstimatorSettings = Field(default_factory=EstimatorSettings)
    controller: ControllerSettings = Field(default_factory=ControllerSettings)
    rig: RigConfig = Field(default_factory=RigConfig)
    safety: SafetyConfig = Field(default_factory=SafetyConfig)
    loop: LoopConfig = Field(default_factory=LoopConfig)
    telemetry: TelemetryConfig = Field(default_factory=TelemetryConfig)
    logging: LoggingConfig = Field(default_factory=LoggingConfig)
    run: RunConfig = Field(default_factory=RunConfig)

    @model_validator(mode="after")
    def _limits_consistent(self) -> "OrcaConfig":
        c, s = self.controller, self.safety
        _not_in_file("estimator", self.estimator, ESTIMATOR_WIRED)
        _not_in_file("controller", c, CONTROLLER_WIRED)
        if c.kind == "force":
            raise ValueError(
                "controller.kind = 'force': allowed one of: 'spi', 'vpi', 'pi' (the force controller is "
                "the gripper scene's own)"
            )
        if c.drive == "voltage" and c.V_sat > s.max_voltage_V:
            raise ValueError(
                f"controller.V_sat = {c.V_sat} V must not exceed safety.max_voltage_V = {s.max_voltage_V} V"
            )
        if c.drive == "current" and c.I_max > s.max_current_A:
            raise ValueError(
                f"controller.I_max = {c.I_max} A must not exceed safety.max_current_A = {s.max_current_A} A"
            )
        _check_actuator(self)
        if self.rig.kind == "hil" and self.rig.supply_channel != 1:
            # the virtual supply drives the twin from output 1 (output 2 is open circuit), and
            # safe-off switches rig.supply_channel: any other channel would leave them apart
            raise ValueError(
                f"rig.supply_channel = {self.rig.supply_channel} with rig.kind = 'hil': allowed "
                "one of: 1 (the virtual supply's twin is on output 1)"
            )
        if self.rig.kind == "sim":
            period = 1.0 / self.loop.rate_hz
            if self.estimator.kind == "ekf" and self.estimator.measurement == "force":
                raise ValueError(
                    "estimator.measurement = 'force' needs a load cell: allowed with rig.kind = "
                    "'hardware' (the sim rig measures strain and the supply's V/I: 'strain' or "
                    "'resistance')"
                )
            if self.plant.dt_s is not None and self.plant.dt_s > period * (1.0 + 1e-9):
                # a plant step longer than the tick leaves ticks with no new reading (the same
                # sample time: stale) and the supply readback at its old value
                raise ValueError(
                    f"plant.dt_s = {self.plant.dt_s} s is longer than the loop period "
                    f"{period} s (loop.rate_hz = {self.loop.rate_hz}): allowed range "
                    f"[1e-05, {period}] s, the plant steps at least once a tick"
                )
            # the sim rig's readings are delay_ticks loop periods old: beyond stale_s every one
            # of them is stale and the run faults on its first ticks
            age = self.plant.delay_ticks * period
            if age > s.stale_s:
                most = int(s.stale_s / period + 1e-9)
                while most > 0 and most * period > s.stale_s:  # the same test as the safety kernel's
                    most -= 1
                raise ValueError(
                    f"plant.delay_ticks = {self.plant.delay_ticks} makes every reading "
                    f"{age * 1e3:.0f} ms old, beyond safety.stale_s = {s.stale_s} s at "
                    f"loop.rate_hz = {self.loop.rate_hz}: allowed range [0, {most}] ticks "
                    f"(or raise safety.stale_s)"
                )
        gap = s.max_tick_gap_s
        if gap is not None and gap <= 1.5 / self.loop.rate_hz:
            raise ValueError(
                f"safety.max_tick_gap_s = {gap} s is not above one and a half loop periods at "
                f"loop.rate_hz = {self.loop.rate_hz} (a tick one period late is a missed "
                f"deadline, not a stall): allowed range ({1.5 / self.loop.rate_hz:g}, 60] s"
            )
        t = self.telemetry
        if t.commands_enabled and t.zenoh_config is None and not is_loopback_endpoint(t.listen):
            raise ValueError(
                f"telemetry.commands_enabled = true with telemetry.listen = {t.listen!r}: commands "
                "from beyond this machine need access control; allowed: a loopback listen endpoint "
                "(tcp/127.0.0.1:PORT, tcp/[::1]:PORT, tcp/localhost:PORT), or a telemetry.zenoh_config "
                "file with access_control (deploy/zenoh-remote.json5)"
            )
        if self.rig.hil_external and self.rig.hil_port == 0:
            raise ValueError(
                "rig.hil_external = true needs the virtual rig's port: rig.hil_port allowed range "
                "[1, 65534] (the port given to orca-ctrl serve-virtual-rig --port)"
            )
        if self.telemetry.ref_min >= self.telemetry.ref_max:
            raise ValueError(
                f"telemetry.ref_min ({self.telemetry.ref_min}) must be below ref_max ({self.telemetry.ref_max})"
            )
        return self


def _not_in_file(section: str, settings: Any, wired: dict[str, str]) -> None:
    """The fields the service sets (``wired``) stay unset in the configuration: the component
    follows the rest of the configuration there, so a value given in the file would never apply."""
    for name, source in wired.items():
        value = getattr(settings, name)
        if value is not None:
            raise ValueError(
                f"{section}.{name} = {value!r}: set by the service from {source}; allowed: unset "
                "(not a configuration key)"
            )


def is_loopback_endpoint(endpoint: str) -> bool:
    """A zenoh endpoint ``proto/host:port`` on a loopback address (127.0.0.0/8, ::1, localhost)."""
    _, _, addr = endpoint.partition("/")
    host = addr.rsplit(":", 1)[0] if ":" in addr else addr
    host = host.strip("[]").split("#")[0]
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _check_actuator(cfg: "OrcaConfig") -> None:
    """The plant's own Actuator model must accept the section (true and estimator's view)."""
    try:
        from sim_plant.actuator import Actuator
        from sim_plant.rig import actuator_kwargs
    except ImportError:
        return
    for for_plant in (True, False):
        try:
            Actuator(**actuator_kwargs(cfg, for_plant=for_plant))
        except ValidationError as e:
            what = "actuator (with plant.mismatch applied)" if for_plant else "actuator"
            msgs = _format_validation_error(e, model=Actuator)
            raise ValueError(f"{what} rejected by the actuator model: {msgs}") from None


def format_validation_error(err: ValidationError, source: str = "", model: Any = None, prefix: str = "") -> str:
    """The one formatter (:func:`orca_ctrl.validation.format_validation_error`), with the
    configuration (OrcaConfig) as the model unless another is named."""
    return _format_validation_error(err, source, model=model if model is not None else OrcaConfig, prefix=prefix)


def config_from_dict(data: dict, source: str = "") -> OrcaConfig:
    try:
        return OrcaConfig.model_validate(data)
    except ValidationError as err:
        raise ConfigError(format_validation_error(err, source)) from None


def load_config(path: str | Path | None = None, overrides: dict | None = None) -> OrcaConfig:
    """Load and validate a TOML file (None: all defaults), with optional nested overrides."""
    data: dict = {}
    source = ""
    if path is not None:
        source = str(path)
        data = parse_toml(read_config_text(path), source)
    if overrides:
        data = _merge(data, overrides)
    return config_from_dict(data, source)


def read_config_text(path: str | Path) -> str:
    """The text of a configuration file: a regular file of at most MAX_CONFIG_BYTES, UTF-8.

    Read with a bound (``--config /dev/zero`` would otherwise never end), never a
    directory or a device; every refusal is a ConfigError naming the file."""
    p = Path(path)
    try:
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK)
    except FileNotFoundError:
        raise ConfigError(f"{p}: configuration file not found") from None
    except IsADirectoryError:
        raise ConfigError(f"{p}: is a directory; --config names a TOML file") from None
    except OSError as e:
        raise ConfigError(f"{p}: cannot open the configuration file: {e.strerror}") from None
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise ConfigError(f"{p}: is a directory; --config names a TOML file")
        if not stat.S_ISREG(st.st_mode):
            raise ConfigError(f"{p}: not a regular file (a device, pipe or socket); --config names a TOML file")
        with os.fdopen(fd, "rb", closefd=True) as fh:
            fd = -1
            raw = fh.read(MAX_CONFIG_BYTES + 1)
    except OSError as e:
        raise ConfigError(f"{p}: cannot read the configuration file: {e.strerror}") from None
    finally:
        if fd >= 0:
            os.close(fd)
    if len(raw) > MAX_CONFIG_BYTES:
        raise ConfigError(f"{p}: larger than {MAX_CONFIG_BYTES} bytes; allowed size [0, {MAX_CONFIG_BYTES}] bytes")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ConfigError(
            f"{p}: not a text (UTF-8) file: byte {raw[e.start]:#04x} at offset {e.start}; "
            "a TOML configuration is UTF-8 text"
        ) from None


MAX_NESTING = 16  # tables and arrays deep: the schema uses 3


def parse_toml(text: str, source: str = "") -> dict:
    """TOML text -> dict; syntax errors, and nesting beyond MAX_NESTING, as ConfigError."""
    prefix = f"{source}: " if source else ""
    depth = _bracket_depth(text)
    if depth > MAX_NESTING:
        raise ConfigError(f"{prefix}arrays or inline tables nested {depth} deep; allowed range [0, {MAX_NESTING}]")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{prefix}not valid TOML: {err}") from None
    except RecursionError:
        raise ConfigError(f"{prefix}nested too deeply; allowed range [0, {MAX_NESTING}]") from None


def _bracket_depth(text: str) -> int:
    """Deepest nesting of [ and { outside strings and comments (an upper bound of TOML's)."""
    depth = most = 0
    quote = ""
    i, n = 0, len(text)
    while i < n:
        ch = text[i]
        if quote:
            if ch == "\\" and quote == '"':
                i += 2
                continue
            if ch == quote:
                quote = ""
            elif ch == "\n":
                quote = ""  # a basic string ends at the line (multi-line ones rarely nest)
        elif ch in "\"'":
            quote = ch
        elif ch == "#":
            j = text.find("\n", i)
            i = n if j < 0 else j
            continue
        elif ch in "[{":
            depth += 1
            most = max(most, depth)
        elif ch in "]}":
            depth = max(0, depth - 1)
        i += 1
    return most


def check_log_dir(path: str | Path) -> str:
    """The run folders' parent (``--log`` / logging.dir), checked before a run starts: an
    existing directory, or one that can be created, writable, outside /proc, /sys and
    /dev.  Returns the absolute path; raises ConfigError naming the field."""
    p = Path(path).expanduser()
    a = Path(os.path.abspath(p))
    if a.parts[1:2] and a.parts[1] in ("proc", "sys", "dev"):
        raise ConfigError(
            f"logging.dir (--log) = {str(path)!r}: under /{a.parts[1]}, not a place for run "
            "folders; allowed: a writable directory (or one that can be created)"
        )
    probe = a
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        what = "is a file" if probe == a else f"has a file in its path ({probe})"
        raise ConfigError(
            f"logging.dir (--log) = {str(path)!r}: {what}; allowed: a writable directory (or one that can be created)"
        )
    if not os.access(probe, os.W_OK | os.X_OK):
        raise ConfigError(
            f"logging.dir (--log) = {str(path)!r}: {probe} is not writable by this user; "
            "allowed: a writable directory (or one that can be created)"
        )
    return str(a)


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = v
    return out


def to_json(cfg: OrcaConfig) -> str:
    return json.dumps(cfg.model_dump(mode="json"), indent=2)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a JSON string is a valid TOML basic string
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {v!r} as TOML")


def to_toml(cfg: OrcaConfig) -> str:
    """The resolved configuration as TOML (None values omitted: they mean 'not set')."""
    data = cfg.model_dump(mode="json")
    out: list[str] = []

    def section(prefix: str, d: dict) -> None:
        scalars = {
            k: v
            for k, v in d.items()
            if not isinstance(v, dict) and v is not None and not (isinstance(v, list) and v and isinstance(v[0], dict))
        }
        tables = {k: v for k, v in d.items() if isinstance(v, dict)}
        arrays = {k: v for k, v in d.items() if isinstance(v, list) and v and isinstance(v[0], dict)}
        if prefix:
            out.append(f"[{prefix}]")
        for k, v in scalars.items():
            out.append(f"{k} = {_toml_value(v)}")
        out.append("")
        for k, v in tables.items():
            section(f"{prefix}.{k}" if prefix else k, v)
        for k, rows in arrays.items():
            for row in rows:
                out.append(f"[[{prefix}.{k}]]" if prefix else f"[[{k}]]")
                for rk, rv in row.items():
                    if rv is not None:
                        out.append(f"{rk} = {_toml_value(rv)}")
                out.append("")

    section("", data)
    return "\n".join(out).strip() + "\n"
