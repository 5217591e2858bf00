"""``orca-ctrl bench ekf|plant|tradeoff|loop``: speed and accuracy figures (medians, compile excluded)."""

from __future__ import annotations

import typer

from .common import bad_input, emit

NAMES = ("ekf", "plant", "tradeoff", "loop", "supply", "sweep", "estimator")


def register(app: typer.Typer, scene_app: typer.Typer) -> None:
    @app.command("bench")
    def bench_cmd(
        name: str = typer.Argument(..., help="ekf | plant | tradeoff | loop | supply | sweep | estimator"),
        duration: float = typer.Option(60.0, "--duration", help="s, loop benchmark length [1, 3600]"),
        thickness_mm: float = typer.Option(4.0, "--thickness-mm", help="mm, tradeoff sheath [0.1, 30]"),
        plot: str | None = typer.Option(None, "--plot", help="tradeoff, estimator: error-vs-cost PNG"),
        json: bool = typer.Option(False, "--json", help="print exactly one JSON object"),
    ):
        """Benchmarks; each quotes medians measured side by side in one run."""
        if name not in NAMES:
            raise bad_input(f"bench: NAME must be one of {', '.join(NAMES)} (got {name!r})")
        human = None
        if name == "plant":
            from orca_ctrl.bench.plant import bench_plant

            res = bench_plant()
            human = "\n".join(
                f"{r['model']:7} n_sheath={r['n_sheath']!s:>4}  {r['realtime_factor']:12.0f}x real time"
                f"  {r['us_per_step']:.3f} us/step"
                for r in res["rows"]
            )
        elif name == "tradeoff":
            from orca_ctrl.bench.tradeoff import bench_tradeoff, plot_tradeoff, table

            res = bench_tradeoff(thickness_mm=thickness_mm)
            if plot:
                plot_tradeoff(res, plot)
            human = table(res)
        elif name == "estimator":
            from orca_ctrl.bench.estimator import ladder, ladder_markdown, plot_ladder

            res = ladder()
            if plot:
                plot_ladder(res, plot)
            human = ladder_markdown(res)
        elif name == "ekf":
            from orca_ctrl.bench.ekf import bench_ekf

            res = bench_ekf()
        elif name == "loop":
            if not (1.0 <= duration <= 3600.0):
                raise bad_input(f"--duration: must be in [1, 3600] s (got {duration})")
            from orca_ctrl.bench.loop import bench_loop

            res = bench_loop(duration_s=duration)
        elif name == "supply":
            from orca_ctrl.bench.supply import bench_supply

            res = bench_supply()
        else:
            from sim_plant.sweep.bench import bench_sweep

            res = bench_sweep()
        emit(res, json, None if json else human)
