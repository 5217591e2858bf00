"""Real-time niceties for one run (runtime.md "Loop", docs/runtime.md "Real time"): the GIL
switch interval, CPU affinity and nice where configured, and -- by default in the real-time
pace, as ros2_control's controller manager does -- SCHED_FIFO (``loop.sched_fifo``, 0: not
asked) and mlockall (``loop.mlock``).  Each fails soft: the reason is logged, published as
a ``nicety_failed`` event and kept in the run summary.  The fast pace asks for neither: a
lockstep replay keeps no deadline, and at a real-time priority it would only starve the
host.  :func:`apply_niceties` returns a ``restore`` that gives the scheduling policy and
the locked memory back at the end of the run (the service may run inside a longer process).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import os
import sys
from collections.abc import Callable

log = logging.getLogger("orca_ctrl.realtime")

MCL_CURRENT, MCL_FUTURE = 1, 2


def _libc():
    return ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)


def apply_niceties(loop_cfg, events=None, pace: str = "realtime") -> tuple[dict, Callable[[], None]]:
    """Apply the niceties of ``loop_cfg`` for a run at ``pace``; returns ({nicety: "ok" | reason},
    restore).  Call before the zenoh session opens so its threads inherit the policy."""
    out: dict[str, str] = {}
    undo: list[Callable[[], None]] = []

    def note(name: str, result: str) -> None:
        out[name] = result
        if result != "ok" and not result.startswith("not asked"):
            log.warning("real-time nicety %s not applied: %s", name, result)
            if events is not None:
                events.emit("nicety_failed", nicety=name, reason=result)

    old_switch = sys.getswitchinterval()
    sys.setswitchinterval(loop_cfg.switch_interval_s)
    undo.append(lambda: sys.setswitchinterval(old_switch))
    out["switch_interval_s"] = "ok"
    if loop_cfg.cpu_affinity is not None:
        try:
            old_cpus = os.sched_getaffinity(0)
            os.sched_setaffinity(0, set(loop_cfg.cpu_affinity))
            undo.append(lambda: os.sched_setaffinity(0, old_cpus))
            note("cpu_affinity", "ok")
        except (OSError, AttributeError, ValueError) as e:
            note("cpu_affinity", f"{type(e).__name__}: {e}")
    if loop_cfg.nice is not None:
        try:
            old_nice = os.getpriority(os.PRIO_PROCESS, 0)
            os.setpriority(os.PRIO_PROCESS, 0, loop_cfg.nice)
            undo.append(lambda: _quiet(os.setpriority, os.PRIO_PROCESS, 0, old_nice))
            note("nice", "ok")
        except (OSError, AttributeError) as e:
            note("nice", f"{type(e).__name__}: {e} (needs CAP_SYS_NICE for negative values)")
    realtime = pace == "realtime"
    prio = loop_cfg.sched_fifo or 0
    if not prio:
        note("sched_fifo", "not asked (loop.sched_fifo = 0)")
    elif not realtime:
        note("sched_fifo", "not asked in the fast pace")
    else:
        try:
            old_policy = os.sched_getscheduler(0)
            old_param = os.sched_getparam(0)
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
            undo.append(lambda: _quiet(os.sched_setscheduler, 0, old_policy, old_param))
            note("sched_fifo", "ok")
        except (OSError, AttributeError) as e:
            note(
                "sched_fifo",
                f"{type(e).__name__}: {e} (needs CAP_SYS_NICE or an rtprio limit >= "
                f"{prio}: LimitRTPRIO= in the unit, or rtprio in limits.conf)",
            )
    if not loop_cfg.mlock:
        note("mlock", "not asked (loop.mlock = false)")
    elif not realtime:
        note("mlock", "not asked in the fast pace")
    else:
        try:
            libc = _libc()
            if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
                err = ctypes.get_errno()
                note(
                    "mlock",
                    f"mlockall failed: {os.strerror(err)} (needs CAP_IPC_LOCK or a memlock limit "
                    "above the process size, ~300 MB with zenoh: LimitMEMLOCK= in the unit)",
                )
            else:
                undo.append(lambda: libc.munlockall())
                note("mlock", "ok")
        except (OSError, AttributeError) as e:
            note("mlock", f"{type(e).__name__}: {e}")

    def restore() -> None:
        while undo:
            undo.pop()()

    return out, restore


def _quiet(fn, *args) -> None:
    try:
        fn(*args)
    except OSError:
        pass
