"""Fault injection (``--inject KIND@SECONDS``): which kinds exist, on which rig each applies,
and the parsing of the option (docs/faults.md).

Two owners: the loop injects the faults of the host and of the service itself (a stall of
its thread, a run log that cannot be written, a diverging filter, an over-temperature
estimate, missed deadlines); the rig the faults of its instruments and sensors, through
``rig.inject(kind)``, naming what it takes in ``fault_kinds`` (``sim_plant.rig.SimRig``,
``orca_ctrl.hil.HilRig``).  A kind that does not apply to the rig is refused before the run.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

# faults the loop injects itself, whatever the rig
LOOP_FAULTS = {
    "host_stall": "the loop thread stops for 1.25 safety.max_tick_gap_s (real time: the thread "
    "sleeps; fast pace: the virtual clock jumps)",
    "log_write_failure": "the run log's ticks file fails every write from now on with ENOSPC, as on a "
    "full disk (its descriptor is pointed at /dev/full)",
    "estimator_divergence": "the filter's covariance turns indefinite (its variances negated, as after a "
    "numerical breakdown): its health flag trips",
    "overtemp": "the temperature limits see the estimate 1000 K hotter",
    "deadline": "the loop misses safety.missed_deadline_streak + 1 deadlines in a row",
}
# kinds that need the run to be recorded (a run log to fail)
NEEDS_LOG = ("log_write_failure",)
# kinds that need the filter (a covariance to corrupt)
NEEDS_EKF = ("estimator_divergence",)


@dataclass
class Injection:
    kind: str
    at_s: float
    active: bool = False


def rig_fault_kinds(rig_kind: str, external: bool = False) -> tuple[str, ...]:
    """The kinds a rig of ``rig_kind`` injects itself (``fault_kinds`` of its class); the real
    hardware and a HIL rig in another process (its instruments out of reach) inject none."""
    if rig_kind == "sim":
        from sim_plant.rig import SimRig

        return tuple(SimRig.fault_kinds)
    if rig_kind == "hil" and not external:
        from orca_ctrl.hil import HilRig

        return tuple(HilRig.fault_kinds)
    return ()


def kinds_for(rig_kind: str, external: bool = False) -> tuple[str, ...]:
    """Every kind ``--inject`` accepts on that rig: the loop's, then the rig's."""
    if rig_kind == "hardware":
        return ()
    return tuple(LOOP_FAULTS) + tuple(k for k in rig_fault_kinds(rig_kind, external) if k not in LOOP_FAULTS)


def all_kinds() -> tuple[str, ...]:
    """Every kind some rig accepts."""
    out = list(LOOP_FAULTS)
    for rig in ("sim", "hil"):
        out += [k for k in rig_fault_kinds(rig) if k not in out]
    return tuple(out)


def parse_injections(specs: list[str] | None, rig: str | None = None, external: bool = False) -> list[Injection]:
    """``KIND@SECONDS`` strings -> injections; raises ValueError naming the bad one.  With
    ``rig`` (sim | hil | hardware) a kind that does not apply to that rig is refused, naming
    the rig and the kinds it allows."""
    allowed = kinds_for(rig, external) if rig is not None else all_kinds()
    out = []
    for s in specs or []:
        kind, sep, at = s.partition("@")
        if not sep:
            raise ValueError(f"--inject {s!r}: expected KIND@SECONDS with KIND one of: {', '.join(allowed)}")
        if kind not in allowed:
            where = f" on the {rig} rig{' (external)' if external else ''}" if rig is not None else ""
            known = " (it applies to another rig)" if rig is not None and kind in all_kinds() else ""
            raise ValueError(
                f"--inject {s!r}: fault kind {kind!r} does not apply{where}{known}; "
                f"allowed{where}: {', '.join(allowed) or 'none'}"
            )
        try:
            t = float(at)
        except ValueError:
            raise ValueError(f"--inject {s!r}: SECONDS = {at!r} is not a number (allowed range [0, inf))") from None
        if not (t >= 0.0 and math.isfinite(t)):
            raise ValueError(f"--inject {s!r}: SECONDS = {t} out of range [0, inf)")
        out.append(Injection(kind, t))
    return out


def fill_disk(path) -> None:
    """Every descriptor of this process open on ``path`` pointed at /dev/full: from now on each
    write to it fails with ENOSPC from the kernel, as on a full disk (what was written before
    stays in the file)."""
    target = os.path.realpath(path)
    full = os.open("/dev/full", os.O_WRONLY)
    try:
        for fd in os.listdir("/proc/self/fd"):
            try:
                if os.readlink(f"/proc/self/fd/{fd}") == target:
                    os.dup2(full, int(fd))
            except OSError:
                continue  # a descriptor closed meanwhile
    finally:
        os.close(full)
