"""``orca-ctrl run``: the service's main job (cli.md, runtime.md).

No options: the default scene on the sim rig, in real time, publishing over zenoh,
logging to a run folder, printing a summary.  ``--duration 0`` serves until
SIGINT/SIGTERM.  Exit 0 on success (a signal is a clean stop), 2 on bad
arguments/configuration, 1 when a fault put the rig in the safe state.
"""

from __future__ import annotations

import logging
import sys

import typer

from orca_ctrl.cli.common import EXIT_FAULT, bad_input, emit

SUMMARY_KEYS = (
    "ticks",
    "missed_deadlines",
    "lateness_us_p50",
    "lateness_us_p99",
    "lateness_us_max",
    "compute_us_p99",
    "published",
    "dropped_telemetry",
    "faults",
    "safe_state",
    "log_path",
)


def _human(s: dict) -> str:
    def f(v, fmt="{:.1f}"):
        return "null" if v is None else fmt.format(v)

    lines = [
        f"ticks {s['ticks']}  missed deadlines {s['missed_deadlines']}  "
        f"lateness p50 {f(s['lateness_us_p50'])} µs  p99 {f(s['lateness_us_p99'])} µs  max {f(s['lateness_us_max'])} µs",
        f"compute p99 {f(s['compute_us_p99'])} µs  published {s['published']}  dropped telemetry {s['dropped_telemetry']}",
        f"faults: {', '.join(x['fault'] + '@' + format(x['t'], '.3f') for x in s['faults']) or 'none'}  "
        f"safe state: {s['safe_state']}",
        f"stop: {s.get('stop_reason')}  log: {s['log_path']}",
    ]
    return "\n".join(lines)


def run_cmd(
    ctx: typer.Context,
    config: str | None = typer.Option(None, "--config", help="TOML configuration file"),
    rig: str | None = typer.Option(None, "--rig", help="sim | hil | hardware (overrides rig.kind)"),
    scene: str | None = typer.Option(
        None, "--scene", help="protocol to run: wire-track (default), wire-track-small, estimator-test, hold"
    ),
    duration: float | None = typer.Option(None, "--duration", help="s; 0 = serve until SIGINT/SIGTERM"),
    pace: str | None = typer.Option(None, "--pace", help="realtime | fast"),
    no_zenoh: bool = typer.Option(False, "--no-zenoh", help="no telemetry/commands"),
    log_dir: str | None = typer.Option(None, "--log", help="parent folder of the run folder (default runs/)"),
    inject: list[str] | None = typer.Option(
        None,
        "--inject",
        help="KIND@SECONDS, a fault at that loop time (docs/faults.md). Any rig: host_stall, "
        "log_write_failure, estimator_divergence, overtemp, deadline. sim: reading_nan, reading_spike, "
        "reading_stale, open_wire, shorted_wire, rigfault. hil: supply_timeout, supply_garbage, "
        "supply_disconnect, supply_trip, supply_trip_ovp, open_wire, shorted_wire, loadcell_stale, "
        "reading_nan, reading_spike, rigfault",
    ),
    listen: str | None = typer.Option(None, "--listen", help="zenoh listen endpoint (default tcp/127.0.0.1:7447)"),
    commands: bool = typer.Option(False, "--commands", help="accept zenoh commands (telemetry.commands_enabled)"),
    as_json: bool = typer.Option(False, "--json", help="print exactly one JSON object"),
    current: float | None = typer.Option(
        None,
        "--current",
        help="gripper-grasp: A, the grasp's constant current (0, 20]; default the device's own (1 N in 6 s)",
    ),
    release_threshold: float | None = typer.Option(
        None, "--release-threshold-N", help="gripper-grasp: N, release = the load cell's reading below this (0, 1]"
    ),
) -> None:
    """Run the controller service on a rig (default: the simulated rig, real time, ~60 s)."""
    logging.basicConfig(level=logging.INFO, stream=sys.stderr, format="%(levelname)s %(name)s: %(message)s")
    if ctx.args:
        # cli.md writes `--inject FAULT@SECONDS ...`: values after one --inject are accepted
        # too; anything else left over is an error, never silently ignored.
        stray = [a for a in ctx.args if "@" not in a or a.startswith("-")]
        if stray or not inject:
            raise bad_input(
                f"unexpected argument(s) {' '.join(ctx.args)!r}: allowed extra values are FAULT@SECONDS after --inject"
            )
        inject = list(inject) + list(ctx.args)
    from orca_ctrl.config import ConfigError, load_config
    from orca_ctrl.runtime.loop import parse_injections
    from orca_ctrl.runtime.service import RigUnavailable

    overrides: dict = {}
    if rig is not None:
        if rig not in ("sim", "hil", "hardware"):
            raise bad_input(f"--rig = {rig!r}: allowed one of: sim, hil, hardware")
        overrides.setdefault("rig", {})["kind"] = rig
    if pace is not None:
        if pace not in ("realtime", "fast"):
            raise bad_input(f"--pace = {pace!r}: allowed one of: realtime, fast")
        overrides.setdefault("loop", {})["pace"] = pace
    if scene is not None:
        overrides.setdefault("run", {})["scene"] = scene
    if duration is not None:
        if not (duration >= 0.0 and duration <= 1e7):
            raise bad_input(f"--duration = {duration!r}: allowed range [0, 1e7] s (0 = until stopped)")
        overrides.setdefault("run", {})["duration_s"] = duration
    if listen is not None:
        overrides.setdefault("telemetry", {})["listen"] = listen
    if commands:
        overrides.setdefault("telemetry", {})["commands_enabled"] = True
    from orca_ctrl.protocols import make_protocol

    try:
        cfg = load_config(config, overrides)
        scene_options = {
            k: v for k, v in (("current_A", current), ("release_threshold_N", release_threshold)) if v is not None
        }
        if scene_options and cfg.run.scene != "gripper-grasp":
            raise bad_input(
                f"--current / --release-threshold-N: options of scene gripper-grasp only "
                f"(got scene = {cfg.run.scene!r})"
            )
        protocol = make_protocol(cfg.run.scene, **scene_options)
        needs = protocol.config_overrides()
        if needs:
            # what the protocol needs (the estimator test's initial filter), under the options typed
            cfg = load_config(config, _merged(needs, overrides))
    except ConfigError as e:
        raise bad_input(str(e)) from None
    except ValueError as e:
        raise bad_input(str(e)) from None
    if cfg.logging.enabled:
        from orca_ctrl.config import check_log_dir

        try:
            check_log_dir(log_dir or cfg.logging.dir)
        except ConfigError as e:
            raise bad_input(str(e)) from None
    if rig is not None and "id" not in cfg.rig.model_fields_set:
        cfg.rig.id = rig  # keys orca/<kind>/... unless the file names the rig
    if inject and cfg.rig.kind == "hardware":
        raise bad_input("--inject is for the sim and hil rigs only (rig.kind = 'hardware')")
    try:
        injections = parse_injections(inject, rig=cfg.rig.kind, external=cfg.rig.hil_external)
    except ValueError as e:
        raise bad_input(str(e)) from None
    from orca_ctrl.runtime.injection import NEEDS_EKF, NEEDS_LOG

    for i in injections:
        if i.kind in NEEDS_LOG and not cfg.logging.enabled:
            raise bad_input(f"--inject {i.kind}@{i.at_s:g}: needs the run log (logging.enabled = true)")
        if i.kind in NEEDS_EKF and cfg.estimator.kind != "ekf":
            raise bad_input(f"--inject {i.kind}@{i.at_s:g}: needs estimator.kind = 'ekf' (got {cfg.estimator.kind!r})")
    if cfg.loop.pace == "fast" and cfg.rig.kind != "sim":
        # a virtual clock against instruments (or a wall-clock twin) would drive them unsynchronised
        raise bad_input(f"loop.pace = 'fast': allowed only with rig.kind = 'sim' (got rig.kind = {cfg.rig.kind!r})")

    from orca_ctrl.loop import run_service
    from orca_ctrl.runtime.service import RigStartFailed

    try:
        summary = run_service(
            cfg,
            duration_s=cfg.run.duration_s,
            injections=inject,
            telemetry=False if no_zenoh else None,
            log_dir=log_dir,
            protocol=protocol,
        )
    except RigUnavailable as e:
        raise bad_input(str(e)) from None
    except RigStartFailed as e:
        print(f"error: {e}; output off", file=sys.stderr)
        raise typer.Exit(EXIT_FAULT) from None
    # --json: exactly the cli.md keys; the full summary is in the run folder (summary.json).
    out = {k: summary.get(k) for k in SUMMARY_KEYS}
    # the protocol's metrics beside the service summary (null where the run kept no records)
    out["scene"] = summary.get("scene")
    out["metrics"] = summary.get("metrics")
    rig_block = summary.get("rig") or {}
    if rig_block.get("kind", "sim") != "sim":
        # instrument rigs: kind, supply_idn, supply_commands, supply_errors
        out["rig"] = rig_block
    emit(out, as_json, None if as_json else _human({**summary, **out}))
    if summary.get("faults"):
        raise typer.Exit(EXIT_FAULT)


def _merged(base: dict, top: dict) -> dict:
    """``top`` over ``base``, section by section (nested dicts of a configuration)."""
    out = dict(base)
    for k, v in top.items():
        out[k] = _merged(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def register(app: typer.Typer, scene_app: typer.Typer) -> None:
    app.command("run", context_settings={"allow_extra_args": True})(run_cmd)
