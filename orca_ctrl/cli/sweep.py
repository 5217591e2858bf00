"""``orca-ctrl sweep``: a design grid on Dask into one resumable Parquet table.

The work is in ``sim_plant.sweep``; this module validates the options (exit 2 with
the field and its range), runs the sweep and prints the summary.
"""

from __future__ import annotations

import re
from pathlib import Path

import typer

from .common import EXIT_FAULT, bad_input, emit, log

_ADDRESS = re.compile(r"^(tcp|tls|ucx|inproc)://[^\s/]+(:\d+)?$|^[A-Za-z0-9_.\-\[\]:]+:\d+$")


def _check(name: str, value, lo, hi, unit: str = "") -> None:
    if value is not None and not (lo <= value <= hi):
        raise bad_input(f"{name}: {value!r} is outside the allowed range [{lo:g}, {hi:g}]{' ' + unit if unit else ''}")


def register(app: typer.Typer, scene_app: typer.Typer) -> None:
    @app.command("sweep")
    def sweep_cmd(
        out: Path = typer.Option(..., "--out", help="Parquet table to write (resumes from it and from <out>.parts/)"),
        grid: str = typer.Option(
            "thesis",
            "--grid",
            help="'thesis' (scenes.md, 6048 wire-cycle runs), 'cycles' (1344 "
            "wire-cycles runs: the energy / cycle-rate front) or a TOML grid file",
        ),
        model: str = typer.Option("radial", "--model", help="thermal model: radial | lumped | auto"),
        scheduler: str | None = typer.Option(
            None, "--scheduler", help="address of a running Dask scheduler (tcp://host:port)"
        ),
        workers: int | None = typer.Option(
            None, "--workers", help="local cluster: worker processes, 1 thread each [1, 256] (default: CPU count)"
        ),
        n_sheath: int | None = typer.Option(
            None, "--n-sheath", help="radial sheath cells (uniform) [1, 512], default 32"
        ),
        dt: float | None = typer.Option(None, "--dt", help="s, step [1e-5, 0.1], default 0.02"),
        t_max: float | None = typer.Option(
            None,
            "--t-max",
            help="s, time limit of one run [1, 36000] "
            "(default 1800; wire-cycles: simulated time of the whole cycling "
            "[1, 360000], default 36000)",
        ),
        tol_C: float = typer.Option(0.01, "--tol-C", help="degC, wire-cycles: periodic steady state tolerance (0, 10]"),
        figures: Path | None = typer.Option(None, "--figures", help="folder for the (k_m, R_c) maps and summary.md"),
        limit: int | None = typer.Option(None, "--limit", help="run only the first N points of the grid [1, 10^7]"),
        batch_size: int | None = typer.Option(
            None, "--batch-size", help="runs per Dask task [1, 10000] (default: ~24 tasks per worker)"
        ),
        retry_failed: bool = typer.Option(False, "--retry-failed", help="rerun rows that recorded an error"),
        progress: bool = typer.Option(True, "--progress/--no-progress", help="progress bar on stderr"),
        json: bool = typer.Option(False, "--json", help="print exactly one JSON object"),
    ):
        """Run a design grid (wire-cycle on the radial model by default) and write one Parquet table."""
        from sim_plant.sweep import grid as G
        from sim_plant.sweep.runner import (
            DEFAULT_DT,
            DEFAULT_N_SHEATH,
            DEFAULT_T_MAX,
            DEFAULT_T_MAX_CYCLES,
            Settings,
            TableConflict,
            run_sweep,
        )

        if model not in ("radial", "lumped", "auto"):
            raise bad_input(f"model: must be one of radial, lumped, auto (got {model!r})")
        _check("workers", workers, 1, 256)
        _check("n_sheath", n_sheath, 1, 512, "cells")
        _check("dt", dt, 1e-5, 0.1, "s")
        if not (0.0 < tol_C <= 10.0):
            raise bad_input(f"tol_C: {tol_C!r} is outside the allowed range (0, 10] degC")
        _check("limit", limit, 1, 10**7, "runs")
        _check("batch_size", batch_size, 1, 10000, "runs")
        if scheduler is not None and workers is not None:
            raise bad_input("workers: --workers starts a local cluster; it cannot be combined with --scheduler")
        if scheduler is not None and not _ADDRESS.match(scheduler):
            raise bad_input(f"scheduler: expected an address such as tcp://127.0.0.1:8786 (got {scheduler!r})")
        if out.exists() and out.is_dir():
            raise bad_input(f"out: {out} is a directory; expected a .parquet file")
        if grid in G.BUILTIN_GRIDS:
            g = G.BUILTIN_GRIDS[grid]()
        else:
            try:
                g = G.load_grid(grid)
            except G.GridError as e:
                raise bad_input(str(e)) from None
        grid_points = g.points()
        points = grid_points[: limit or None]
        cycles = g.scene == "wire-cycles"
        _check("t_max", t_max, 1.0, 360000.0 if cycles else 36000.0, "s")
        if t_max is None:
            t_max = DEFAULT_T_MAX_CYCLES if cycles else DEFAULT_T_MAX
        settings = Settings(
            scene=g.scene,
            model=model,
            n_sheath=n_sheath or DEFAULT_N_SHEATH,
            dt=dt or DEFAULT_DT,
            t_max=t_max,
            tol_C=tol_C,
        )
        try:
            res = run_sweep(
                points,
                settings,
                out,
                workers=workers,
                scheduler=scheduler,
                batch_size=batch_size,
                retry_failed=retry_failed,
                progress=progress,
                grid_points=grid_points,
            )
        except TableConflict as e:
            raise bad_input(str(e)) from None
        except (OSError, TimeoutError) as e:
            log(f"error: sweep failed: {type(e).__name__}: {e}")
            raise typer.Exit(EXIT_FAULT) from None
        summary = res.summary()
        summary.update(
            {
                "grid": grid,
                "scene": g.scene,
                "points": len(points),
                "grid_points": len(grid_points),
                "model": model,
                "n_sheath": settings.n_sheath,
                "dt_s": settings.dt,
            }
        )
        if figures is not None:
            from sim_plant.sweep.figures import make_figures

            try:
                f = make_figures(res.out, figures)
            except ValueError as e:  # too few axis values to draw a map: the table is still good
                log(f"figures: skipped ({e})")
                f = {"dir": str(figures), "pngs": 0, "summary": None, "skipped": str(e)}
            summary["figures"] = {k: v for k, v in f.items() if k != "files"}
        human = (
            f"{summary['rows']} rows ({summary['failed']} failed, {summary['skipped']} already done) -> {summary['out']}\n"
            f"sweep {summary['wall_s']:.2f} s"
            + (f", {summary['runs_per_s']:.0f} runs/s" if summary["runs_per_s"] else "")
            + f"; cluster start {summary['cluster_start_s']:.2f} s, compile {summary['compile_s']:.2f} s"
        )
        emit(summary, json, human)
