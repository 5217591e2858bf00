"""``run_service``: the service for a configuration, its scene's protocol found by name.

The runtime itself lives in ``orca_ctrl.runtime`` (records, clocks, the loop, the compiled
tick, the run log, the service wiring); this module resolves ``run.scene`` through
``orca_ctrl.protocols`` -- the runtime never imports the scenes, which run through it --
and names the runtime's parts for callers that import them from here.
"""

from __future__ import annotations

from collections.abc import Callable

from orca_ctrl.runtime.clocks import VirtualClock, WallClock
from orca_ctrl.runtime.loop import ControlLoop, parse_injections
from orca_ctrl.runtime.protocol import Protocol
from orca_ctrl.runtime.records import (
    COL,
    COLUMNS,
    N_COLS,
    STAGES,
    STATE_COLS,
    EventBus,
    RecordRing,
    RingCursor,
)
from orca_ctrl.runtime.service import RigStartFailed, ServiceRun, run_protocol

__all__ = [
    "COL",
    "COLUMNS",
    "N_COLS",
    "STAGES",
    "STATE_COLS",
    "ControlLoop",
    "EventBus",
    "RecordRing",
    "RigStartFailed",
    "RingCursor",
    "ServiceRun",
    "VirtualClock",
    "WallClock",
    "parse_injections",
    "run_protocol",
    "run_service",
]


def run_service(
    cfg,
    duration_s: float | None = None,
    injections: list[str] | None = None,
    telemetry: bool | None = None,
    log_dir: str | None = None,
    plant_factory=None,
    install_signals: bool = True,
    ref=None,
    state_congestion: str = "drop",
    on_ready: Callable[[dict], None] | None = None,
    protocol: Protocol | None = None,
    estimator_overrides: dict | None = None,
) -> dict:
    """Run ``protocol`` (or ``ref``, a callable t -> reference; default: the protocol of
    ``cfg.run.scene``) through the service; return the summary (cli.md keys and more)."""
    if protocol is None:
        protocol = ref
    if protocol is None:
        from orca_ctrl.protocols import make_protocol

        protocol = make_protocol(cfg.run.scene)
    return run_protocol(
        cfg,
        protocol,
        duration_s=duration_s,
        injections=injections,
        telemetry=telemetry,
        log_dir=log_dir,
        plant_factory=plant_factory,
        install_signals=install_signals,
        state_congestion=state_congestion,
        on_ready=on_ready,
        estimator_overrides=estimator_overrides,
    ).summary
