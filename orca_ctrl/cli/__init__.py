"""The one command, ``orca-ctrl`` (contract in shared/spec/cli.md).

Each sub-module owns one command (or one scene) and registers itself here, so
that commands can grow independently.  Heavy imports happen inside commands.
"""

from __future__ import annotations

import importlib

import typer

app = typer.Typer(
    add_completion=False, no_args_is_help=True, help="Model-based controller for SMA soft actuators (Orca gripper)."
)
scene_app = typer.Typer(no_args_is_help=True, help="Run one experiment (scene) and report its metrics.")
app.add_typer(scene_app, name="scene")

# Modules that register commands; a missing one (work in progress) is skipped.
_COMMAND_MODULES = [
    "orca_ctrl.cli.scene_open",  # wire-pulse, wire-recovery, wire-cycle
    "orca_ctrl.cli.scene_track",  # wire-track
    "orca_ctrl.cli.scene_grasp",  # gripper-grasp
    "orca_ctrl.cli.bench",  # bench ekf|plant|tradeoff|loop
    "orca_ctrl.cli.run",  # run
    "orca_ctrl.cli.monitor",  # monitor
    "orca_ctrl.cli.plot",  # plot
    "orca_ctrl.cli.sweep",  # sweep
    "orca_ctrl.cli.instruments",  # instruments, serve-virtual-supply
    "orca_ctrl.cli.dashboard",  # dashboard
    "orca_ctrl.cli.export",  # export
    "orca_ctrl.cli.safe_off",  # safe-off (the deadman)
    "orca_ctrl.cli.virtual_rig",  # serve-virtual-rig
]

for _name in _COMMAND_MODULES:
    try:
        _mod = importlib.import_module(_name)
    except ModuleNotFoundError as _e:
        if _e.name != _name:
            raise
        continue
    _mod.register(app, scene_app)


def main() -> None:
    app()
