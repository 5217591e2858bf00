"""Real-time niceties at start (runtime.md "Loop", docs/runtime.md "Real time"): CPU
affinity, SCHED_FIFO, mlockall, nice, the GIL switch interval.  Each fails soft: the reason
is logged, published as a ``nicety_failed`` event and kept in the run summary.
"""
from __future__ import annotations

import logging
import os
import sys

log = logging.getLogger("orca_ctrl.realtime")


def apply_niceties(loop_cfg, events=None) -> dict:
    """CPU affinity, SCHED_FIFO, mlockall, gc freeze, switch interval; each fails soft.

    Call before the zenoh session opens so its threads inherit the scheduling policy.
    Returns {nicety: "ok" | reason}.
    """
    out: dict[str, str] = {}

    def note(name: str, result: str) -> None:
        out[name] = result
        if result != "ok":
            log.warning("real-time nicety %s not applied: %s", name, result)
            if events is not None:
                events.emit("nicety_failed", nicety=name, reason=result)

    sys.setswitchinterval(loop_cfg.switch_interval_s)
    out["switch_interval_s"] = "ok"
    if loop_cfg.cpu_affinity is not None:
        try:
            os.sched_setaffinity(0, set(loop_cfg.cpu_affinity))
            note("cpu_affinity", "ok")
        except (OSError, AttributeError, ValueError) as e:
            note("cpu_affinity", f"{type(e).__name__}: {e}")
    if getattr(loop_cfg, "nice", None) is not None:
        try:
            os.setpriority(os.PRIO_PROCESS, 0, loop_cfg.nice)
            note("nice", "ok")
        except (OSError, AttributeError) as e:
            note("nice", f"{type(e).__name__}: {e} (needs CAP_SYS_NICE for negative values)")
    if loop_cfg.sched_fifo is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(loop_cfg.sched_fifo))
            note("sched_fifo", "ok")
        except (OSError, AttributeError) as e:
            note("sched_fifo", f"{type(e).__name__}: {e} (needs CAP_SYS_NICE / rtprio limit)")
    if loop_cfg.mlock:
        try:
            import ctypes
            import ctypes.util

            libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
            MCL_CURRENT, MCL_FUTURE = 1, 2
            if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
                err = ctypes.get_errno()
                note("mlock", f"mlockall failed: {os.strerror(err)} (raise RLIMIT_MEMLOCK)")
            else:
                note("mlock", "ok")
        except (OSError, AttributeError) as e:
            note("mlock", f"{type(e).__name__}: {e}")
    return out


