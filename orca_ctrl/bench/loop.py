"""``bench loop``: the loop statistics of ``run`` on the sim rig, in real time with telemetry
and logging on, plus the fast pace's realtime factor with the lumped plant.

Telemetry listens on a free loopback port (not 7447, so a running service is not
disturbed); the run folder goes to a temporary directory that is removed afterwards.
"""
from __future__ import annotations

import socket
import sys
import tempfile

from orca_ctrl.config import config_from_dict
from orca_ctrl.loop import run_service

KEYS = ("ticks", "missed_deadlines", "lateness_us_p50", "lateness_us_p99", "lateness_us_max", "compute_us_p99",
        "published", "dropped_telemetry", "faults", "safe_state")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def bench_loop(duration_s: float = 60.0, json: bool = False, fast_duration_s: float = 600.0,
               config: dict | None = None) -> dict:
    """Run ``duration_s`` in real time (telemetry + logging on), then ``fast_duration_s`` of
    simulated time in the fast pace; return the run summary figures and ``fast_realtime_factor``."""
    if not (1.0 <= duration_s <= 3600.0):
        raise ValueError(f"duration_s = {duration_s}: allowed range [1, 3600] s")
    base = {"plant": {"model": "lumped"}, "run": {"scene": "wire-track"}}
    if config:
        for k, v in config.items():
            base.setdefault(k, {}).update(v)
    old_switch = sys.getswitchinterval()
    try:
        with tempfile.TemporaryDirectory(prefix="orca-bench-") as tmp:
            rt_cfg = config_from_dict({**base, "loop": {"pace": "realtime", **base.get("loop", {})},
                                       "telemetry": {"enabled": True, "listen": f"tcp/127.0.0.1:{_free_port()}"},
                                       "logging": {"enabled": True, "dir": tmp}})
            rt = run_service(rt_cfg, duration_s=duration_s, install_signals=False)
            fast_cfg = config_from_dict({**base, "loop": {"pace": "fast"}, "telemetry": {"enabled": False},
                                         "logging": {"enabled": True, "dir": tmp}})
            fast = run_service(fast_cfg, duration_s=fast_duration_s, install_signals=False)
    finally:
        sys.setswitchinterval(old_switch)
    out = {k: rt.get(k) for k in KEYS}
    ticks = rt["ticks"] or 1
    out.update({
        "duration_s": duration_s,
        "missed_deadline_share": rt["missed_deadlines"] / ticks,
        "stage_us_p99": rt.get("stage_us_p99"),
        "switch_interval_s": rt_cfg.loop.switch_interval_s,
        "niceties": rt.get("niceties"),
        "estimator": (rt.get("estimator") or {}).get("kind"),
        "notices": rt.get("notices"),
        "fast_realtime_factor": fast.get("realtime_factor"),
        "fast_sim_s": fast.get("sim_time_s"),
        "fast_wall_s": fast.get("wall_s"),
        "fast_compute_us_p99": fast.get("compute_us_p99"),
        "fast_log_rows": fast.get("log_rows"),
    })
    return out
