"""``bench loop``: the loop statistics of ``run`` on the sim rig, in real time with telemetry
and logging on, plus the fast pace's realtime factor with the lumped plant (logging on):
median of ``fast_repeats`` runs of the compiled tick, each beside a run of the same
configuration stage by stage from Python (``loop.compiled_tick = false``), interleaved so
host load hits both alike.  The factor is simulated time over the ticks' wall time
(compile and set-up excluded: warmed first, gc pass before the first tick).

Telemetry listens on a free loopback port (not 7447, so a running service is not
disturbed); the run folder goes to a temporary directory that is removed afterwards.
"""

from __future__ import annotations

import os
import socket
import sys
import tempfile

from orca_ctrl.config import config_from_dict
from orca_ctrl.loop import run_service

KEYS = (
    "ticks",
    "missed_deadlines",
    "lateness_us_p50",
    "lateness_us_p99",
    "lateness_us_max",
    "compute_us_p99",
    "published",
    "dropped_telemetry",
    "faults",
    "safe_state",
)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _get_sched():
    try:
        return os.sched_getscheduler(0), os.sched_getparam(0).sched_priority
    except (AttributeError, OSError):
        return None


def _set_sched(old) -> None:
    if old is None:
        return
    try:
        os.sched_setscheduler(0, old[0], os.sched_param(old[1]))
    except OSError:
        pass


def _median_run(runs: list[dict]) -> dict:
    """The run whose realtime factor is the median (lower middle of an even count)."""
    ordered = sorted(runs, key=lambda r: r.get("realtime_factor") or 0.0)
    return ordered[(len(ordered) - 1) // 2]


def bench_loop(
    duration_s: float = 60.0,
    json: bool = False,
    fast_duration_s: float = 600.0,
    config: dict | None = None,
    sched_fifo: int | None = 10,
    fast_repeats: int = 5,
) -> dict:
    """Run ``duration_s`` in real time (telemetry + logging on), then ``fast_duration_s`` of
    simulated time in the fast pace; return the run summary figures and ``fast_realtime_factor``.

    ``sched_fifo``: the real-time priority asked for (as ``loop.sched_fifo`` would); where it is
    not permitted the run goes on without it and ``niceties`` says why.  None: not asked.
    On a shared 2-core host it is what keeps other processes from delaying ticks by
    milliseconds (measured here: p99 6 µs with it, 2-4 ms without, under load 3).
    """
    if not (1.0 <= duration_s <= 3600.0):
        raise ValueError(f"duration_s = {duration_s}: allowed range [1, 3600] s")
    if not (1 <= fast_repeats <= 100):
        raise ValueError(f"fast_repeats = {fast_repeats}: allowed range [1, 100]")
    base: dict = {"plant": {"model": "lumped"}, "run": {"scene": "wire-track"}}
    if sched_fifo is not None:
        base["loop"] = {"sched_fifo": sched_fifo}
    if config:
        for k, v in config.items():
            base.setdefault(k, {}).update(v)
    old_switch = sys.getswitchinterval()
    old_sched = _get_sched()
    try:
        with tempfile.TemporaryDirectory(prefix="orca-bench-") as tmp:
            rt_cfg = config_from_dict(
                {
                    **base,
                    "loop": {"pace": "realtime", **base.get("loop", {})},
                    "telemetry": {"enabled": True, "listen": f"tcp/127.0.0.1:{_free_port()}"},
                    "logging": {"enabled": True, "dir": tmp},
                }
            )
            rt = run_service(rt_cfg, duration_s=duration_s, install_signals=False)
            # the service never asks for SCHED_FIFO in the fast pace (it would starve the host);
            # the bench holds it for its fast runs where permitted, so the figures measure the
            # code rather than the other processes on the host (given back in ``finally``)
            fast_sched = "not asked"
            if sched_fifo:
                try:
                    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(sched_fifo))
                    fast_sched = "ok"
                except (AttributeError, OSError) as e:
                    fast_sched = f"{type(e).__name__}: {e}"
            fast_runs: dict[bool, list] = {True: [], False: []}
            for _ in range(fast_repeats):
                # side by side, interleaved: the compiled tick and the stage-by-stage tick
                for compiled in (True, False):
                    fast_cfg = config_from_dict(
                        {
                            **base,
                            "loop": {**base.get("loop", {}), "pace": "fast", "compiled_tick": compiled},
                            "telemetry": {"enabled": False},
                            "logging": {"enabled": True, "dir": tmp},
                        }
                    )
                    fast_runs[compiled].append(run_service(fast_cfg, duration_s=fast_duration_s, install_signals=False))
            fast = _median_run(fast_runs[True])
            stages = _median_run(fast_runs[False])
    finally:
        sys.setswitchinterval(old_switch)
        _set_sched(old_sched)
    out = {k: rt.get(k) for k in KEYS}
    ticks = rt["ticks"] or 1
    out.update(
        {
            "duration_s": duration_s,
            "missed_deadline_share": rt["missed_deadlines"] / ticks,
            "stage_us_p99": rt.get("stage_us_p99"),
            "switch_interval_s": rt_cfg.loop.switch_interval_s,
            "niceties": rt.get("niceties"),
            "fast_sched_fifo": fast_sched,
            "estimator": (rt.get("estimator") or {}).get("kind"),
            "notices": rt.get("notices"),
            "fast_realtime_factor": fast.get("realtime_factor"),
            "fast_sim_s": fast.get("sim_time_s"),
            "fast_wall_s": fast.get("wall_s"),
            "fast_compute_us_p99": fast.get("compute_us_p99"),
            "fast_compute_us_p50": fast.get("compute_us_p50"),
            "fast_stage_us_p50": fast.get("stage_us_p50"),
            # all-inclusive cost of a simulated tick (loop bookkeeping and logging too)
            "fast_wall_us_per_tick": (fast["wall_s"] / fast["ticks"] * 1e6) if fast.get("ticks") else None,
            "fast_log_rows": fast.get("log_rows"),
            "fast_tick": fast.get("tick"),
            "fast_repeats": fast_repeats,
            "fast_realtime_factors": [r.get("realtime_factor") for r in fast_runs[True]],
            # the same fast run with every stage called from Python (loop.compiled_tick = false)
            "fast_stages_realtime_factor": stages.get("realtime_factor"),
            "fast_stages_realtime_factors": [r.get("realtime_factor") for r in fast_runs[False]],
            "fast_stages_wall_us_per_tick": (stages["wall_s"] / stages["ticks"] * 1e6) if stages.get("ticks") else None,
            "fast_stages_stage_us_p50": stages.get("stage_us_p50"),
            "fast_speedup_compiled_tick": (
                (fast.get("realtime_factor") or 0.0) / stages["realtime_factor"]
                if stages.get("realtime_factor")
                else None
            ),
        }
    )
    return out
