"""``orca-ctrl export RUN_DIR --mcap OUT.mcap``: a run folder as MCAP (orca_ctrl.mcap_export).

Foxglove, PlotJuggler (MCAP plugin) and the ``mcap`` CLI open the file: JSON messages
with JSON schemas on ``/orca/<rig>/state``, ``/event``, ``/config``, ``/summary``.
"""

from __future__ import annotations

from pathlib import Path

import typer

from orca_ctrl.cli.common import bad_input, emit


def export_cmd(
    run_dir: str = typer.Argument(..., metavar="RUN_DIR", help="a run folder (runs/<stamp>-<rig>/)"),
    mcap: str = typer.Option(..., "--mcap", help="MCAP file to write"),
    compression: str = typer.Option("zstd", "--compression", help="zstd | lz4 | none"),
    as_json: bool = typer.Option(False, "--json", help="print exactly one JSON object"),
) -> None:
    """Write a run's ticks, events and configuration as MCAP (JSON with JSON schemas)."""
    from orca_ctrl.mcap_export import ExportError, export_run

    if not mcap.endswith(".mcap"):
        raise bad_input(f"--mcap = {mcap!r}: allowed a file name ending in .mcap")
    if compression not in ("zstd", "lz4", "none"):
        raise bad_input(f"--compression = {compression!r}: allowed one of zstd, lz4, none")
    if Path(mcap).is_dir():
        raise bad_input(f"--mcap = {mcap!r}: is a folder, allowed a file name ending in .mcap")
    try:
        res = export_run(run_dir, mcap, compression=compression)
    except ExportError as e:
        raise bad_input(str(e)) from None
    human = (
        f"{res['mcap']}: {res['ticks']} ticks, {res['events']} events, "
        f"{sum(res['messages'].values())} messages, {res['bytes']} bytes ({res['compression']})"
    )
    emit(res, as_json, None if as_json else human)


def register(app: typer.Typer, scene_app: typer.Typer) -> None:
    app.command("export")(export_cmd)
