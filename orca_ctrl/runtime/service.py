"""The service: the one place that turns a configuration into objects -- rig, estimator,
controller, safety, loop, run folder, telemetry -- and runs a protocol with them
(:func:`run_protocol`), tearing everything down on every path (output off, telemetry
closed, log closed, signal handlers restored).

Order: rig, estimator, controller -> warm-up -> niceties (SCHED_FIFO before any thread of
the run starts, so they inherit it) -> run folder + writer thread -> zenoh -> rig.start -> loop.
"""

from __future__ import annotations

import logging
import signal
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from orca_ctrl.config import OrcaConfig
from orca_ctrl.controller_settings import volts_per_unit
from orca_ctrl.passthrough import PassthroughEstimator, PIController
from orca_ctrl.runtime.loop import F_LOG_WRITE, LOOP_FAULT_NAMES, ControlLoop, parse_injections
from orca_ctrl.runtime.protocol import Protocol, as_protocol
from orca_ctrl.runtime.realtime import apply_niceties
from orca_ctrl.runtime.records import EventBus, RecordRing
from orca_ctrl.runtime.runlog import RunLog, make_run_dir
from orca_ctrl.runtime.safety import Safety
from sim_plant.rig import actuator_kwargs

log = logging.getLogger("orca_ctrl.service")


# --- configuration -> objects -------------------------------------------------------------
class RigUnavailable(RuntimeError):
    """The requested rig kind has no builder installed (bad configuration, exit 2)."""


def make_rig(cfg, plant_factory=None):
    """The rig ``rig.kind`` names: ``sim`` (sim_plant.rig, ``plant_factory(cfg)`` overriding the
    plant), ``hil`` (orca_ctrl.hil), ``hardware`` (drivers.hardware_rig; its drivers import
    pyvisa and nidaqmx, a missing one is a configuration error)."""
    kind = cfg.rig.kind
    if kind == "sim":
        from sim_plant.rig import make_sim_rig

        return make_sim_rig(cfg, plant_factory)
    if kind == "hil":
        from orca_ctrl.hil import make_hil_rig

        return make_hil_rig(cfg)
    try:
        from drivers.hardware_rig import make_rig as make_hardware_rig
    except ModuleNotFoundError as e:
        raise RigUnavailable(
            f"rig.kind = {kind!r}: drivers.hardware_rig needs the missing package {e.name!r}"
        ) from None
    return make_hardware_rig(cfg)


def u_limit(cfg: OrcaConfig) -> float:
    """The output limit in the output's unit: controller.V_sat, or I_max in current drive."""
    return cfg.controller.limit


def make_passthrough_estimator(cfg: OrcaConfig) -> PassthroughEstimator:
    e = cfg.estimator
    return PassthroughEstimator(T0=e.T0_C, eps0=e.eps0, sigma0=e.sigma0_MPa, h0=e.h0)


def make_pi_controller(cfg: OrcaConfig) -> PIController:
    c = cfg.controller
    # the gains and the clamp are in volts (control.md): amps per volt in current drive
    per_volt = 1.0 / volts_per_unit(cfg)
    return PIController(K_P=c.K_P * per_volt, K_I=c.K_I * per_volt, u_sat=u_limit(cfg), I_clamp=c.I_clamp * per_volt)


def make_estimator(cfg: OrcaConfig, notices: list[str] | None = None, overrides: dict | None = None):
    """The configured estimator; ``overrides``: EKFSettings fields (and ``actuator``) set on top
    of the configuration's, validated as one (a scene's own filter settings)."""
    if cfg.estimator.kind == "passthrough":
        if overrides:
            raise ValueError(f"estimator overrides {sorted(overrides)}: allowed only with estimator.kind = 'ekf'")
        return make_passthrough_estimator(cfg)
    from orca_ctrl.estimator import make_estimator as make_ekf

    est = make_ekf(cfg)
    if overrides:
        data = {**est.settings.model_dump(), **overrides}
        est = make_ekf(data, actuator=data.pop("actuator", est.actuator))
    return est


def make_controller(cfg: OrcaConfig, notices: list[str] | None = None):
    """The configured controller, with the filter's actuator (M_s, sigma_s_cr, C_M of its wire)."""
    if cfg.controller.kind == "pi":
        return make_pi_controller(cfg)
    from orca_ctrl.controllers import make_controller as make_compiled
    from sim_plant.actuator import Actuator

    return make_compiled(cfg, actuator=Actuator(**actuator_kwargs(cfg, for_plant=False)))


# --- one run ---------------------------------------------------------------------------------
class RigStartFailed(RuntimeError):
    """The rig could not be started (instrument missing, driver runtime absent...): exit 1."""


@dataclass
class ServiceRun:
    """One run of the service: the summary (cli.md keys and more) and, where the ring held
    the whole run, every tick record (COLUMNS rows) the protocol's metrics came from."""

    summary: dict
    rows: np.ndarray | None = None


# most ticks a run keeps whole for its protocol's metrics (20 000 s at 200 Hz, ~1.1 GB)
MAX_RECORDED_TICKS = 4_000_002


def run_protocol(
    cfg,
    protocol,
    duration_s: float | None = None,
    injections: list[str] | None = None,
    telemetry: bool | None = None,
    log_dir: str | None = None,
    plant_factory=None,
    install_signals: bool = True,
    state_congestion: str = "drop",
    on_ready: Callable[[dict], None] | None = None,
    estimator_overrides: dict | None = None,
) -> ServiceRun:
    """Build everything from ``cfg``, run ``protocol`` (a Protocol, or a callable t -> reference), tear down;
    return the summary, with the protocol's metrics under ``metrics``, and the tick records.

    Order: rig, estimator, controller -> warm-up -> niceties -> run folder + writer thread ->
    zenoh -> rig.start -> loop.  Teardown on every path: output off, telemetry closed, log closed, signal handlers back.
    """
    from orca_ctrl.config import to_json, to_toml

    inj = parse_injections(injections)
    events = EventBus()
    log_events = events.subscribe() if cfg.logging.enabled else None
    tel_events = None
    notices: list[str] = []

    protocol = as_protocol(protocol)
    if duration_s is None:
        duration_s = cfg.run.duration_s if cfg.run.duration_s is not None else protocol.duration_s
    rig = protocol.build_rig(cfg) or make_rig(cfg, plant_factory)
    est = make_estimator(cfg, notices, overrides={**protocol.estimator_overrides(cfg), **(estimator_overrides or {})})
    ctl = protocol.build_controller(cfg, est) or make_controller(cfg, notices)
    for i in inj:
        if duration_s > 0 and i.at_s >= duration_s:
            notices.append(f"--inject {i.kind}@{i.at_s:g}: after the run's end ({duration_s:g} s); it will not fire")
            log.warning(notices[-1])
    for n in notices:
        events.emit("notice", 0.0, message=n)
    safety = Safety(
        cfg.safety, drive_current=cfg.controller.drive == "current", u_max=u_limit(cfg), period_s=1.0 / cfg.loop.rate_hz
    )
    rate = cfg.loop.rate_hz
    capacity = max(cfg.telemetry.queue_size, cfg.logging.queue_size, 256)
    # the whole run in the ring where the protocol computes metrics from it (no copy in the loop)
    run_ticks = int(round(duration_s * rate)) + 2 if duration_s > 0 else 0
    keep_all = type(protocol).metrics is not Protocol.metrics and 0 < run_ticks <= MAX_RECORDED_TICKS
    if type(protocol).metrics is not Protocol.metrics and not keep_all:
        notices.append(
            f"protocol {protocol.name!r}: no metrics for a run of {duration_s:g} s "
            f"(they are computed for runs of at most {MAX_RECORDED_TICKS - 2} ticks)"
        )
    ring = RecordRing(max(capacity, run_ticks) if keep_all else capacity)
    commands: deque = deque(maxlen=64)
    stats_cap = int(duration_s * rate) + 16 if duration_s > 0 else 1 << 20
    loop = ControlLoop(
        rig,
        est,
        ctl,
        safety,
        protocol,
        rate_hz=rate,
        pace=cfg.loop.pace,
        spin_us=cfg.loop.spin_us,
        ring=ring,
        events=events,
        injections=inj,
        overrun_log_s=cfg.loop.overrun_log_s,
        stats_capacity=min(stats_cap, 1 << 22),
        commands=commands,
        gc_freeze=cfg.loop.gc_freeze,
        compiled_tick=cfg.loop.compiled_tick,
        segment_ticks=cfg.loop.segment_ticks,
    )
    loop.warm()
    stream = None
    if protocol.stream_ticks > 0:
        if cfg.loop.pace != "fast":
            raise ValueError(
                f"protocol {protocol.name!r} streams its metrics: loop.pace must be 'fast' (got {cfg.loop.pace!r})"
            )
        stream = _ProtocolStream(protocol, ring, est)
        loop.backpressure.append(stream)

    runlog = None
    tel = None
    log_path = None
    use_tel = cfg.telemetry.enabled if telemetry is None else telemetry
    cfg_json = to_json(cfg)
    summary: dict = {}
    rows = None
    previous_handlers: dict = {}
    # before any thread of the run starts (run log, zenoh, the rig's I/O): they inherit the policy
    niceties, restore_niceties = apply_niceties(cfg.loop, events, cfg.loop.pace)
    try:
        if cfg.logging.enabled:
            run_dir = make_run_dir(log_dir or cfg.logging.dir, cfg.rig.id)
            runlog = RunLog(
                run_dir,
                ring,
                log_events,
                flush_s=cfg.logging.flush_s,
                queue_size=cfg.logging.queue_size,
                waiter=loop.quiet_wait,
            )
            runlog.write_static(to_toml(cfg), cfg_json, {"niceties": niceties})
            runlog.on_failure = lambda detail: loop.request_fault(F_LOG_WRITE, f"run log: cannot record ({detail})")
            runlog.start()
            loop.backpressure.append(runlog)
            log_path = str(run_dir.resolve())
        if use_tel:
            from orca_ctrl.runtime.telemetry import Telemetry

            tel_events = events.subscribe()
            tel = Telemetry(
                cfg.telemetry,
                cfg.rig.id,
                ring,
                tel_events,
                commands,
                loop.status,
                cfg_json,
                with_truth=rig.kind in ("sim", "hil"),
                state_congestion=state_congestion,
                waiter=loop.quiet_wait,
                emit=events.emit,
            )
            try:
                tel.open()
            except Exception as e:  # zenoh.ZError: port in use, bad endpoint, bad config file
                where = (
                    f"telemetry.zenoh_config = {cfg.telemetry.zenoh_config!r}"
                    if cfg.telemetry.zenoh_config
                    else f"telemetry.listen = {cfg.telemetry.listen!r}"
                )
                raise RigUnavailable(
                    f"{where}: cannot open the zenoh session ({e}); "
                    "is another service listening there? (or run with --no-zenoh)"
                ) from None
            tel.start()
        if install_signals and threading.current_thread() is threading.main_thread():
            previous_handlers = loop.install_signal_handlers()
        # the GC pass holds the GIL: it runs before the rig's threads start keeping its samples fresh
        loop.settle_heap()
        try:
            rig.start()
        except Exception as e:
            raise RigStartFailed(
                f"rig.kind = {cfg.rig.kind!r}: could not start the rig: {type(e).__name__}: {e}"
            ) from e
        if on_ready is not None:
            on_ready({"log_path": log_path})
        wall0 = time.perf_counter()
        result = loop.run(duration_s)
        if stream is not None:
            stream.flush()  # the rows after the last batch
        run_wall_s = time.perf_counter() - wall0
        wall_s = loop.wall_s
        summary = {
            "ticks": result.stats["ticks"],
            "missed_deadlines": result.stats["missed_deadlines"],
            "lateness_us_p50": result.stats["lateness_us_p50"],
            "lateness_us_p99": result.stats["lateness_us_p99"],
            "lateness_us_max": result.stats["lateness_us_max"],
            "compute_us_p99": result.stats["compute_us_p99"],
            "published": 0,
            "dropped_telemetry": 0,
            "faults": result.faults,
            "safe_state": result.safe_state,
            "log_path": log_path,
            "stage_us_p99": result.stats["stage_us_p99"],
            "compute_us_p50": result.stats["compute_us_p50"],
            "stage_us_p50": result.stats["stage_us_p50"],
            "skipped_ticks": result.stats["skipped_ticks"],
            "stop_reason": result.stop_reason,
            "pace": cfg.loop.pace,
            "duration_s": duration_s,
            "sim_time_s": loop.t + loop.period if result.stats["ticks"] else 0.0,
            "wall_s": wall_s,  # the ticks (first to last)
            "run_wall_s": run_wall_s,  # loop.run with its set-up and teardown (the gc pass came before the rig started)
            "realtime_factor": ((loop.t + loop.period) / wall_s) if wall_s > 0 and result.stats["ticks"] else None,
            "notices": notices,
            "niceties": niceties,
            "scene": protocol.name,
            "estimator": est.stats() if hasattr(est, "stats") else {},
            "controller": ctl.stats() if hasattr(ctl, "stats") else {},
            # the tick ran as one compiled kernel (orca_ctrl.runtime.tick) or stage by stage
            "tick": "compiled" if loop.compiled_segments else "stages",
        }
        if keep_all:
            rows = ring.all_rows()
            context = {
                "estimator": summary["estimator"],
                "controller": summary["controller"],
                "plant_model": getattr(rig, "model_choice", None),
            }
            summary["metrics"] = protocol.metrics(rows, context) if rows is not None and len(rows) else None
    finally:
        try:
            rig.safe_state()
            rig.stop()
            if summary.get("ticks") is not None:
                # after stop: an instrument rig's health then confirms the output is off
                summary["rig"] = rig.health()
        finally:
            loop.release_heap()  # also when the rig never started (run() releases it otherwise)
            for sig, h in previous_handlers.items():
                signal.signal(sig, h)
            restore_niceties()
            if runlog is not None and summary.get("ticks") is not None:
                # the rows still queued and the ticks file's close: a failure here is the run's
                # fault, published (telemetry still open) and in the summary
                runlog.close_ticks()
                _late_log_fault(loop, runlog, summary)
            if tel is not None:
                tel.close()
                summary["published"] = tel.published
                summary["dropped_telemetry"] = tel.dropped
                summary["commands"] = {"accepted": tel.accepted, "rejected": tel.rejected}
            if runlog is not None:
                ran = summary.get("ticks") is not None
                runlog.close_events()
                if ran:
                    _late_log_fault(loop, runlog, summary)  # the last events failed
                runlog.close(summary if ran else None)
                if ran:
                    _late_log_fault(loop, runlog, summary)  # summary.json itself (the printed summary has it)
    return ServiceRun(summary, rows)


def _late_log_fault(loop: ControlLoop, runlog: RunLog, summary: dict) -> None:
    """A run-log failure the loop did not take (found after its last tick: at the log's close,
    or in the writer's flush after the last tick began) is the run's fault all the same.  The
    output has been off since the loop's exit (and the rig's stop), so the safe state was
    reached with no tick after the detection."""
    name = LOOP_FAULT_NAMES[F_LOG_WRITE]
    if runlog.failed is None or any(f["fault"] == name for f in summary["faults"]):
        return
    tick = summary["ticks"]
    detail = f"run log: cannot record ({runlog.failed})"
    rec = {"fault": name, "t": loop.t, "tick": tick, "detail": detail}
    loop.faults.append(rec)
    summary["faults"] = [*summary["faults"], rec]
    if not summary["safe_state"].get("reached"):
        summary["safe_state"] = {"reached": True, "ticks_after_detection": 0}
    loop.events.emit("fault", loop.t, fault=name, detail=detail, tick=tick)
    loop.events.emit("safe_state", loop.t, tick=tick)
    log.error("fault %s after the last tick: %s; output off since the loop's exit", name, detail)


class _ProtocolStream:
    """A protocol's streaming metrics as a lossless consumer of the ring: on the fast pace the
    loop drains it inline before the ring could lap it, every ``protocol.stream_ticks`` ticks."""

    def __init__(self, protocol, ring, estimator):
        if protocol.stream_ticks + 1 > ring.capacity:
            raise ValueError(
                f"protocol {protocol.name!r}: stream_ticks = {protocol.stream_ticks}: allowed range "
                f"[1, {ring.capacity - 1}] (the ring's capacity)"
            )
        self.protocol = protocol
        self.estimator = estimator
        self.cursor = ring.consumer(max_lag=protocol.stream_ticks + 1)

    def flush(self) -> None:
        rows = self.cursor.take()
        if self.cursor.dropped:
            raise RuntimeError(
                f"protocol {self.protocol.name!r}: {self.cursor.dropped} tick records lost "
                "before its streamed metrics saw them"
            )
        if len(rows):
            self.protocol.stream(rows, self.estimator)
