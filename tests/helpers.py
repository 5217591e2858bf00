"""Helpers shared by the service, rig and deadman tests: the CLI as a subprocess, a free
loopback port, waiting on a condition while watching a child process, and the safety
limits a real-time test runs under on a loaded host."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]

# Real-time tests that are not about timing run under these: a host that pauses the test's
# process for a few hundred milliseconds (a loaded 2-core CI machine) is then no fault, and
# the first fault is the one the test caused.  The timing limits themselves are tested on
# the scripted clock (tests/clocks.py), where a pause is exact.
GENEROUS_SAFETY = {"max_tick_gap_s": 5.0, "stale_s": 1.0, "missed_deadline_streak": 100000}


def generous_safety_toml() -> str:
    """The ``[safety]`` table of GENEROUS_SAFETY, for a configuration file."""
    return "[safety]\n" + "".join(f"{k} = {v}\n" for k, v in GENEROUS_SAFETY.items())


def env() -> dict:
    return {**os.environ, "PYTHONPATH": str(ROOT)}


def cli(*args: str, timeout: float = 120, **kw: Any) -> subprocess.CompletedProcess:
    """``orca-ctrl ARGS`` of this tree, run to completion (text output captured)."""
    return subprocess.run(
        [sys.executable, "-m", "orca_ctrl", *args],
        cwd=ROOT,
        env=env(),
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
        **kw,
    )


def cli_popen(*args: str, **kw: Any) -> subprocess.Popen:
    """``orca-ctrl ARGS`` of this tree, started (text mode)."""
    return subprocess.Popen([sys.executable, "-m", "orca_ctrl", *args], cwd=ROOT, env=env(), text=True, **kw)


def free_port() -> int:
    """A loopback TCP port free now (for a zenoh endpoint: zenoh cannot report the port it bound)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def stderr_of(proc: subprocess.Popen, limit: int = 3000) -> str:
    try:
        _, err = proc.communicate(timeout=5)
    except (subprocess.TimeoutExpired, ValueError):
        return "<stderr unavailable>"
    return (err or "")[-limit:]


def wait_until(
    pred: Callable[[], Any], timeout_s: float, *, procs: tuple = (), what: str = "condition", poll_s: float = 0.05
) -> Any:
    """``pred()``'s first truthy value within ``timeout_s``; fails at once, with its stderr,
    when one of ``procs`` exits first, and with ``what`` at the deadline."""
    t_end = time.monotonic() + timeout_s
    while True:
        v = pred()
        if v:
            return v
        for p in procs:
            if p.poll() is not None:
                raise AssertionError(
                    f"{what}: process {p.args[3:5]} exited with {p.returncode} first; stderr:\n{stderr_of(p)}"
                )
        if time.monotonic() >= t_end:
            raise AssertionError(f"{what}: not within {timeout_s} s")
        time.sleep(poll_s)


def readline_within(stream, timeout_s: float, proc: subprocess.Popen | None = None) -> str:
    """One line from a child's pipe within ``timeout_s`` (a thread reads it: a pipe has no timeout)."""
    import threading

    box: dict = {}
    th = threading.Thread(target=lambda: box.setdefault("line", stream.readline()), daemon=True)
    th.start()
    th.join(timeout_s)
    line = box.get("line")
    if not line:
        extra = (
            f"; exit {proc.poll()}, stderr:\n{stderr_of(proc)}" if proc is not None and proc.poll() is not None else ""
        )
        raise AssertionError(f"no line within {timeout_s} s{extra}")
    return line


def wire_track_through_service(cycles: int, plant_factory, estimator: dict | None = None):
    """The estimator study's default scene (variable PI) for ``cycles`` periods through the
    service (sim rig, fast pace), the truth from ``plant_factory``, the scene's estimator
    settings with ``estimator`` over them: the run (``summary``, ``rows``)."""
    from orca_ctrl.bench.estimator import SCENE
    from orca_ctrl.runtime.service import run_protocol
    from orca_ctrl.scenes.wire_track import TrackParams, WireTrackProtocol, estimator_settings, scene_config

    params = TrackParams(**dict(SCENE, controller="vpi", cycles=cycles))
    proto = WireTrackProtocol(params)
    return run_protocol(
        scene_config(params),
        proto,
        duration_s=proto.duration_s,
        telemetry=False,
        install_signals=False,
        plant_factory=plant_factory,
        estimator_overrides={**estimator_settings(params), **(estimator or {})},
    )
