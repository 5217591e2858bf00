"""``orca-ctrl scene wire-track``: closed-loop strain tracking (scenes.md, cli.md), a thin
command over the service path (``orca_ctrl.scenes.wire_track.run_wire_track``)."""

from __future__ import annotations

import typer

from .common import EXIT_FAULT, bad_input, emit, log


def _human(m: dict) -> str:
    def f(v, scale=1.0, fmt="{:.3f}"):
        return "  -  " if v is None else fmt.format(v * scale)

    lines = [
        f"wire-track {m['controller']} (sensing {m['sensing']}, model {m['model']})",
        "cycle  heat rise_s  over_%  steady_%   cool rise_s  over_%  steady_%   energy_J  T1max  T2max",
    ]
    for i, c in enumerate(m["cycles"], 1):
        h, k = c["heating"], c["cooling"]
        lines.append(
            f"{i:5d}  {f(h['rise_time_s']):>11}  {f(h['overshoot'], 100):>6}  {f(h['steady_error'], 100):>8}"
            f"   {f(k['rise_time_s']):>11}  {f(k['overshoot'], 100):>6}  {f(k['steady_error'], 100):>8}"
            f"   {c['energy_J']:8.2f}  {c['T1_max_C']:5.1f}  {c['T2_max_C']:5.1f}"
        )
    e = m["estimator"]
    if e.get("wrong_zone_share") is None:
        lines.append("estimator errors: none (the run ends before max(120 s, delay))")
    else:
        lines.append(
            "estimator (after max(120 s, delay)): "
            + ", ".join(
                f"{k} {f(e[k]['mean_abs'], fmt='{:.4g}')}/{f(e[k]['max_abs'], fmt='{:.4g}')}"
                for k in ("T1", "T2", "sigma", "h", "eps")
            )
            + f", wrong zone {e['wrong_zone_share']:.3f}"
        )
    lines.append(f"total energy {m['energy_J']:.2f} J")
    return "\n".join(lines)


def register(app: typer.Typer, scene_app: typer.Typer) -> None:
    @scene_app.command("wire-track")
    def wire_track_cmd(
        controller: str = typer.Option("spi", "--controller", help="spi (standard PI) | vpi (variable PI)"),
        low: float = typer.Option(1.0, "--low", help="%, contracted reference [0, 8]"),
        high: float = typer.Option(3.0, "--high", help="%, extended reference [0, 8], above --low"),
        period: float = typer.Option(20.0, "--period", help="s, reference period (0, 3600]"),
        activation: float = typer.Option(2.0, "--activation", help="s, time at --low per period (0, period)"),
        delay: float = typer.Option(0.0, "--delay", help="s, time at --high before the first step [0, 3600]"),
        cycles: int = typer.Option(3, "--cycles", help="periods [1, 1000]"),
        h: float = typer.Option(15.0, "--h", help="W/(m^2 K), true convection [1, 200]"),
        k_matrix: float = typer.Option(0.28, "--k-matrix", help="W/(m K), matrix conductivity [0.05, 5]"),
        sigma: float = typer.Option(200.0, "--sigma", help="MPa, true wire stress [0, 600]"),
        sigma0_estimate: float | None = typer.Option(
            None, "--sigma0-estimate", help="MPa, filter's initial sigma [0, 600] (default: --sigma)"
        ),
        h0_estimate: float | None = typer.Option(
            None, "--h0-estimate", help="W/(m^2 K), filter's initial h (0, 200] (default: --h)"
        ),
        noise: float = typer.Option(5e-5, "--noise", help="strain measurement noise std, plain fraction [0, 0.01]"),
        seed: int = typer.Option(0, "--seed", help="noise seed [0, 2^32-1]"),
        sensing: str = typer.Option("strain", "--sensing", help="strain | resistance (self-sensing V/I)"),
        probe_v: float = typer.Option(0.1, "--probe-V", help="V, resistance sensing: lowest output [0, 1]"),
        model: str = typer.Option(
            "lumped",
            "--model",
            help="plant model: lumped | auto (the one rule of "
            "sim_plant.scenes.model_choice: lumped where t_M <= 1 mm and Biot <= 0.1) | radial "
            "(truth radial, filter lumped: a mismatch test)",
        ),
        json: bool = typer.Option(False, "--json", help="print exactly one JSON object"),
        plot: str | None = typer.Option(
            None, "--plot", help="PNG: strain+reference, error, T1/T2, power; zones shaded"
        ),
    ):
        """Closed-loop square strain reference through the EKF (plant = truth)."""
        from orca_ctrl.scenes.wire_track import plot as plot_run
        from orca_ctrl.scenes.wire_track import run_wire_track, validate_params

        opts = {
            "controller": controller,
            "low": low,
            "high": high,
            "period": period,
            "activation": activation,
            "delay": delay,
            "cycles": cycles,
            "h": h,
            "k_matrix": k_matrix,
            "sigma": sigma,
            "sigma0_estimate": sigma0_estimate,
            "h0_estimate": h0_estimate,
            "noise": noise,
            "seed": seed,
            "sensing": sensing,
            "probe_V": probe_v,
            "model": model,
        }
        try:
            params = validate_params(opts)
        except ValueError as e:
            raise bad_input(str(e)) from None
        run = run_wire_track(params, install_signals=True)
        if plot:
            plot_run(run, plot)
            log(f"plot written to {plot}")
        # the service's faults beside the metrics: a run the safety stopped exits 1
        out = {**run.metrics, "faults": run.service.get("faults", []), "stop_reason": run.service.get("stop_reason")}
        emit(out, json, None if json else _human(run.metrics))
        if out["faults"]:
            raise typer.Exit(EXIT_FAULT)
