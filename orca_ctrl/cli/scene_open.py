"""Open-loop scenes on the command line: wire-pulse, wire-recovery, wire-cycle, wire-cycles."""

from __future__ import annotations

import typer

from .common import bad_input, emit, validation_message


def _actuator(**kw):
    from pydantic import ValidationError

    from sim_plant.actuator import Actuator

    fields = {k: v for k, v in kw.items() if v is not None}
    try:
        return Actuator(**fields)
    except ValidationError as e:
        msg = validation_message(e, Actuator)
        # name the option the user typed, with the model's field beside it
        for field, option in _OPTION_OF.items():
            if msg.startswith(f"{field} = "):
                msg = f"{option} ({field}) = " + msg[len(field) + 3 :]
            msg = msg.replace(f"; {field} = ", f"; {option} ({field}) = ")
        raise bad_input(msg) from None


_OPTION_OF = {"R_c": "--rc", "thickness_mm": "--thickness-mm", "k_matrix": "--k-matrix", "h": "--h", "sigma": "--sigma"}


def _check_cells(n_sheath: int) -> None:
    """--n-sheath is checked whatever model the run picks (auto may pick lumped, which has none)."""
    if not 1 <= n_sheath <= 512:
        raise bad_input(f"--n-sheath = {n_sheath}: allowed range [1, 512] cells")


_MODEL = typer.Option("auto", "--model", help="thermal model: lumped | radial | auto (lumped only where valid)")
_JSON = typer.Option(False, "--json", help="print exactly one JSON object")
_PLOT = typer.Option(None, "--plot", help="write a PNG of the run")


def register(app: typer.Typer, scene_app: typer.Typer) -> None:
    @scene_app.command("wire-pulse")
    def wire_pulse_cmd(
        voltage: float = typer.Option(2.0, "--voltage", help="V, pulse voltage (0, 60]"),
        h: float = typer.Option(15.0, "--h", help="W/(m^2 K), convection [1, 200]"),
        thickness_mm: float = typer.Option(1.0, "--thickness-mm", help="mm, sheath thickness [0.1, 30]"),
        rc: float = typer.Option(1.5e-3, "--rc", help="K m^2/W, contact resistance [1e-6, 0.1]"),
        k_matrix: float | None = typer.Option(None, "--k-matrix", help="W/(m K), matrix conductivity [0.05, 5]"),
        sigma: float = typer.Option(200.0, "--sigma", help="MPa, wire stress [0, 600]"),
        t_max: float = typer.Option(600.0, "--t-max", help="s, time limit [1, 36000]"),
        compare: bool = typer.Option(False, "--compare", help="also run the other model and compare"),
        n_sheath: int = typer.Option(32, "--n-sheath", help="radial sheath cells [1, 512]"),
        dt: float = typer.Option(0.005, "--dt", help="s, step [1e-5, 0.1]"),
        model: str = _MODEL,
        json: bool = _JSON,
        plot: str | None = _PLOT,
    ):
        """Open-loop voltage pulse until T1 >= A_f*, then 0 V until T1 <= M_f*."""
        from sim_plant.scenes.wire_pulse import wire_pulse

        _check_cells(n_sheath)
        act = _actuator(h=h, thickness_mm=thickness_mm, R_c=rc, k_matrix=k_matrix, sigma=sigma)
        try:
            res = wire_pulse(act, voltage, model=model, t_max=t_max, compare=compare, dt=dt, n_sheath=n_sheath)
        except ValueError as e:
            raise bad_input(str(e)) from None
        records = res.pop("_records")
        if plot:
            from sim_plant.scenes.figures import plot_records

            plot_records(
                records,
                plot,
                f"wire-pulse {voltage:g} V, h = {h:g}, t_M = {thickness_mm:g} mm",
                {"A_f*": act.A_f_star, "M_f*": act.M_f_star},
            )
        emit(res, json)

    @scene_app.command("wire-recovery")
    def wire_recovery_cmd(
        sigma: list[float] = typer.Option(
            [200.0],
            "--sigma",
            help="MPa, constant stress [0, 600]; repeat for several loops (scenes.md: 50, 100, 125, 150, 200, 300)",
        ),
        rate: float = typer.Option(10.0, "--rate-C-per-min", help="degC/min, ramp rate [0.1, 1000]"),
        model: str = typer.Option("auto", "--model", help="auto only: T1 is imposed, no thermal model runs"),
        json: bool = _JSON,
        plot: str | None = _PLOT,
    ):
        """Isotonic strain recovery: T1 ramps 20 -> 100 -> 20 degC at constant stress.

        JSON, one shape whatever the number of stresses: the first stress's ``loop`` and
        ``unrecovered_strain`` (cli.md) at the top level, every stress under ``runs``."""
        from sim_plant.actuator import Actuator
        from sim_plant.scenes.wire_recovery import wire_recovery

        if model != "auto":
            raise bad_input(f"--model = {model!r}: wire-recovery imposes T1 (no thermal model); allowed: auto")
        try:
            runs = [wire_recovery(Actuator(), s, rate) for s in sigma]
        except ValueError as e:
            raise bad_input(str(e)) from None
        if plot:
            from sim_plant.scenes.figures import plot_recovery

            plot_recovery({r["sigma_MPa"]: r["loop"] for r in runs}, plot)
        res = {
            **runs[0],
            "model": "none",
            "model_reason": "T1 is imposed: the scene needs no thermal model",
            "runs": runs,
        }
        emit(res, json)

    @scene_app.command("wire-cycle")
    def wire_cycle_cmd(
        k_matrix: float = typer.Option(0.28, "--k-matrix", help="W/(m K), matrix conductivity [0.05, 5]"),
        rc: float = typer.Option(1.5e-3, "--rc", help="K m^2/W, contact resistance [1e-6, 0.1]"),
        h: float = typer.Option(15.0, "--h", help="W/(m^2 K), convection [1, 200]"),
        hold_s: float = typer.Option(6.0, "--hold-s", help="s, holding time [0, 600]"),
        thickness_mm: float = typer.Option(4.0, "--thickness-mm", help="mm, sheath thickness [0.1, 30]"),
        t0: float = typer.Option(25.0, "--t0", help="degC, initial uniform temperature [-20, 80]"),
        n_sheath: int = typer.Option(32, "--n-sheath", help="radial sheath cells [1, 512]"),
        dt: float = typer.Option(0.005, "--dt", help="s, step [1e-5, 0.1]"),
        model: str = typer.Option(
            "radial",
            "--model",
            help="lumped | radial | auto (default radial: scenes.md runs wire-cycle on the radial model)",
        ),
        json: bool = _JSON,
        plot: str | None = _PLOT,
    ):
        """Activation (2 V) -> holding (A_H law) -> deactivation -> reset, on the radial model."""
        from sim_plant.scenes.wire_cycle import wire_cycle

        _check_cells(n_sheath)
        act = _actuator(h=h, thickness_mm=thickness_mm, R_c=rc, k_matrix=k_matrix)
        try:
            res = wire_cycle(act, hold_s, t0=t0, model=model, dt=dt, n_sheath=n_sheath)
        except ValueError as e:
            raise bad_input(str(e)) from None
        rec = res.pop("_record")
        if plot:
            from sim_plant.scenes.figures import plot_records

            plot_records(
                {res["model"]: rec},
                plot,
                f"wire-cycle t_H = {hold_s:g} s, t_M = {thickness_mm:g} mm",
                {"A_f*": act.A_f_star, "M_s*+T_AH": act.M_s_star + 2.0, "M_f*": act.M_f_star},
            )
        emit(res, json)

    @scene_app.command("wire-cycles")
    def wire_cycles_cmd(
        period: str = typer.Option(
            ...,
            "--period",
            help="s, cycle period [0.1, 3600], or 'min' (or 0): back to back, "
            "each cycle starting when the last deactivation ends",
        ),
        hold_s: float = typer.Option(6.0, "--hold-s", help="s, holding time t_H [0, 600]"),
        k_matrix: float = typer.Option(0.28, "--k-matrix", help="W/(m K), matrix conductivity [0.05, 5]"),
        rc: float = typer.Option(1.5e-3, "--rc", help="K m^2/W, contact resistance [1e-6, 0.1]"),
        h: float = typer.Option(15.0, "--h", help="W/(m^2 K), convection [1, 200]"),
        thickness_mm: float = typer.Option(4.0, "--thickness-mm", help="mm, sheath thickness [0.1, 30]"),
        t0: float | None = typer.Option(
            None, "--t0", help="degC, uniform start [-20, 80] (default T_amb; the steady state does not depend on it)"
        ),
        tol_C: float = typer.Option(
            0.01,
            "--tol-C",
            help="degC, periodic steady state: cycle-to-cycle change of the "
            "temperature field and extrapolated distance to go (0, 10]",
        ),
        max_cycles: int = typer.Option(5000, "--max-cycles", help="cycles at most [1, 100000]"),
        t_max: float = typer.Option(36000.0, "--t-max", help="s, simulated time at most [1, 360000]"),
        per_cycle: bool = typer.Option(True, "--per-cycle/--steady-only", help="report every cycle (JSON 'cycles')"),
        n_sheath: int = typer.Option(32, "--n-sheath", help="radial sheath cells [1, 512]"),
        dt: float = typer.Option(0.005, "--dt", help="s, step [1e-5, 0.1]"),
        model: str = typer.Option("radial", "--model", help="lumped | radial | auto (default radial, as wire-cycle)"),
        json: bool = _JSON,
        plot: str | None = _PLOT,
    ):
        """The wire-cycle routine repeated at a period until the periodic steady state.

        Reports the steady cycle (energy_per_cycle_J, T2_max_C, deactivation_time_s, ...),
        cycles_to_steady, sustainable (the deactivation finishes within the period at the
        steady state), min_period_s, the first cycle and every cycle."""
        from sim_plant.scenes.wire_cycles import wire_cycles

        if period.strip().lower() == "min":
            period_s = 0.0
        else:
            try:
                period_s = float(period)
            except ValueError:
                raise bad_input(
                    f"--period = {period!r}: a number of seconds in [0.1, 3600], or 'min' (back to back)"
                ) from None
        if not (period_s == 0.0 or 0.1 <= period_s <= 3600.0):
            raise bad_input(f"--period = {period!r}: allowed range [0.1, 3600] s, or 'min' / 0 (back to back)")
        if not (0.0 < tol_C <= 10.0):
            raise bad_input(f"--tol-C = {tol_C}: allowed range (0, 10] degC")
        if not (1 <= max_cycles <= 100_000):
            raise bad_input(f"--max-cycles = {max_cycles}: allowed range [1, 100000]")
        _check_cells(n_sheath)
        act = _actuator(h=h, thickness_mm=thickness_mm, R_c=rc, k_matrix=k_matrix)
        rec_every = max(1, round(0.05 / dt)) if plot else 0
        try:
            res = wire_cycles(
                act,
                hold_s,
                period_s,
                t0=t0,
                model=model,
                dt=dt,
                n_sheath=n_sheath,
                tol_C=tol_C,
                max_cycles=max_cycles,
                t_max=t_max,
                per_cycle=per_cycle,
                record_every=rec_every,
            )
        except ValueError as e:
            msg = str(e)
            for field, option in (
                ("period_s", "--period"),
                ("hold_s", "--hold-s"),
                ("t0", "--t0"),
                ("t_max", "--t-max"),
                ("dt", "--dt"),
                ("tol_C", "--tol-C"),
                ("max_cycles", "--max-cycles"),
            ):
                if msg.startswith(field + ":"):
                    msg = f"{option} ({field}):" + msg[len(field) + 1 :]
            raise bad_input(msg) from None
        rec = res.pop("_record", None)
        if plot and rec is not None:
            from sim_plant.scenes.figures import plot_records

            mode = "back to back" if period_s == 0.0 else f"period {period_s:g} s"
            plot_records(
                {res["model"]: rec},
                plot,
                f"wire-cycles {mode}, t_H = {hold_s:g} s, t_M = {thickness_mm:g} mm",
                {"A_f*": act.A_f_star, "M_f*": act.M_f_star},
            )
        emit(res, json)
