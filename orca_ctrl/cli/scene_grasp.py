"""``orca-ctrl scene gripper-grasp``: the Orca gripper protocol (scenes.md, rig.md), a thin
command over the service path (``orca_ctrl.scenes.gripper_grasp.gripper_grasp``)."""

from __future__ import annotations

import typer

from .common import EXIT_FAULT, bad_input, emit, log


def _choice(field: str, value: str, allowed: tuple[str, ...]) -> str:
    if value not in allowed:
        raise bad_input(f"{field}: {value!r} is not allowed; allowed one of: {', '.join(allowed)}")
    return value


def register(app: typer.Typer, scene_app: typer.Typer) -> None:
    @scene_app.command("gripper-grasp")
    def gripper_grasp_cmd(
        matrix: str = typer.Option("plain", "--matrix", help="body material: plain | gnp5 (5 wt % graphene)"),
        controller: str = typer.Option(
            "p",
            "--controller",
            help="holding controller: p (source's 10 Hz P loop, K_p = 60 A/N) | "
            "vpi (our filter + variable PI at 200 Hz)",
        ),
        rig: str = typer.Option(
            "sim",
            "--rig",
            help="sim (fast, simulated plant) | hil (real driver stack "
            "against the virtual CPX400DP and load cell on loopback, real time) | hardware "
            "(the CPX400DP and NI load cell of --config's rig section, real time)",
        ),
        config: str | None = typer.Option(
            None,
            "--config",
            help="TOML configuration (hardware: rig, safety and controller.I_max; the scene drives in current)",
        ),
        k_p: float = typer.Option(60.0, "--kp", help="A/N, gain of the P loop [0, 1000]"),
        current: float | None = typer.Option(
            None,
            "--current",
            help="A, the grasp's constant current (0, 20]; default each "
            "device's own (1 N in 6 s from cold, as the source chose it)",
        ),
        release_threshold: float | None = typer.Option(
            None,
            "--release-threshold-N",
            help="N, release = the load cell's filtered, quantised reading "
            "below this (0, 1]; default one NI-9223 step (the reading "
            "shows 0)",
        ),
        t_release_max: float = typer.Option(400.0, "--t-release-max", help="s, longest wait after power off [1, 3600]"),
        noise_n: float = typer.Option(0.0, "--noise-N", help="N, load-cell noise std [0, 1] (after the 5 Hz RC)"),
        adc: bool = typer.Option(False, "--adc", help="quantise the force like the NI-9223 (16 bit, 30 mV/N: 10 mN)"),
        seed: int = typer.Option(0, "--seed", min=0, help="noise seed, integer >= 0"),
        model: str = typer.Option(
            "auto",
            "--model",
            help="auto | radial: the gripper body is modelled radially "
            "(its t_M > 1 mm puts it outside the lumped model's validity)",
        ),
        log_dir: str | None = typer.Option(
            None,
            "--log",
            help="parent folder of the run folder (written on "
            "the hil and hardware rigs by default, in runs/; on sim only with "
            "--log)",
        ),
        zenoh: bool = typer.Option(
            False,
            "--zenoh/--no-zenoh",
            help="publish telemetry over zenoh (telemetry section of --config; default off for a scene)",
        ),
        json: bool = typer.Option(False, "--json", help="print exactly one JSON object"),
        plot: str | None = typer.Option(None, "--plot", help="write a PNG of the run"),
    ):
        """Grasp to 1 N at the calibrated constant current, hold 6 s, power off and release."""
        _choice("matrix", matrix, ("plain", "gnp5"))
        _choice("controller", controller, ("p", "vpi"))
        _choice("rig", rig, ("sim", "hil", "hardware"))
        if model not in ("auto", "radial"):
            raise bad_input(
                f"model: {model!r}; allowed: auto, radial (the gripper body is thicker than the "
                "1 mm the lumped model is valid for)"
            )
        if config is not None and rig != "hardware":
            raise bad_input(f"config: --config is used with --rig hardware only (got --rig {rig})")
        if not (0.0 <= k_p <= 1000.0):
            raise bad_input(f"kp: {k_p!r} A/N is out of range; allowed range [0, 1000] A/N")
        if current is not None and not (0.0 < current <= 20.0):
            raise bad_input(f"current: {current!r} A is out of range; allowed range (0, 20] A (CPX400DP output)")
        if release_threshold is not None and not (0.0 < release_threshold <= 1.0):
            raise bad_input(f"release-threshold-N: {release_threshold!r} N is out of range; allowed range (0, 1] N")
        if not (1.0 <= t_release_max <= 3600.0):
            raise bad_input(f"t-release-max: {t_release_max!r} s is out of range; allowed range [1, 3600] s")
        if not (0.0 <= noise_n <= 1.0):
            raise bad_input(f"noise-N: {noise_n!r} N is out of range; allowed range [0, 1] N")
        from orca_ctrl.runtime.service import RigStartFailed, RigUnavailable
        from orca_ctrl.scenes.gripper_grasp import gripper_grasp, hardware_config
        from orca_ctrl.scenes.gripper_grasp import plot as plot_run

        if rig in ("hil", "hardware"):
            log(f"gripper-grasp on the {rig} rig runs in real time (grasp + hold + release: up to a few minutes)")
        try:
            cfg = hardware_config(config) if rig == "hardware" else None
            # the service path: safety, run folder, telemetry and SIGINT/SIGTERM on every rig
            res = gripper_grasp(
                matrix,
                controller,
                rig,
                K_p=k_p,
                t_release_max=t_release_max,
                noise_force_N=noise_n,
                adc=adc,
                seed=seed,
                cfg=cfg,
                logging=rig != "sim" or log_dir is not None,
                log_dir=log_dir,
                telemetry=zenoh,
                install_signals=True,
                current_A=current,
                **({} if release_threshold is None else {"release_threshold_N": release_threshold}),
            )
        except (ValueError, RigUnavailable) as e:
            raise bad_input(str(e)) from None
        except RigStartFailed as e:
            log(f"error: rig fault: {e}; output off")
            raise typer.Exit(EXIT_FAULT) from None
        if plot:
            plot_run(res, plot)
        res.pop("_records", None)
        emit(res, json)
        if res["faults"]:
            raise typer.Exit(EXIT_FAULT)
