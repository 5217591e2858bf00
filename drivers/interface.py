"""The rig interface: one narrow boundary between the loop and whatever drives the wire.

A rig bundles an actuator supply and its sensors (ros2_control's hardware
component, reduced to what a single-wire SMA rig needs).  The loop owner calls
``read`` -> (estimate, control, safety) -> ``write`` -> ``advance`` once per tick.

Threading contract: every method is called from the loop thread only, and none of
them may block on I/O.  Instrument I/O lives in the rig's own threads; ``read``
returns the newest sample they produced, ``write`` hands over a setpoint that the
I/O thread sends when the instrument is ready (older setpoints are coalesced).

To keep the hot path allocation-free, ``read`` fills a preallocated float64 array
whose slots are the ``S_*`` indices below (NaN where a rig does not measure a
quantity).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

# Sample slots -------------------------------------------------------------
S_T = 0  # s, timestamp of the measurement (loop clock)
S_VALID = 1  # 1.0 valid, 0.0 invalid (NaN, out of range, stale)
S_STRAIN = 2  # wire strain (plain fraction), if measured
S_FORCE = 3  # N, gripping force, if measured
S_V = 4  # V, supply output voltage readback
S_I = 5  # A, supply output current readback
S_AGE = 6  # s, age of the newest reading when read
N_SAMPLE = 8

DRIVE_VOLTAGE = 0
DRIVE_CURRENT = 1

# Truth slots (sim and hil rigs: the plant's true values at the instant of the last reading;
# NaN where a rig has no truth): the estimated state's eight (orca_ctrl.interfaces order),
# then the plant's model zone, the electrical energy since start and the gripping force.
TR_ZONE = 8  # plant model zone (physics.md numbering, as the estimator's)
TR_E = 9  # J, electrical energy from the supply since the rig started (leads included where modelled)
TR_F = 10  # N, true gripping force (a gripper plant; NaN for the bare wire)
N_TRUTH = 11

# The lockstep interface: a rig whose read and advance are compiled kernels (the sim rig)
# hands the compiled tick its mutable state as one float64 array of these slots.
IO_U = 0  # the output the plant sees (0 while safe)
IO_SAFE = 1  # 1.0: the rig is in the safe state
IO_ORIGIN = 2  # plant time at start, s
IO_NOISE_I = 3  # next noise draw of the current block
IO_AGE = 4  # s, age of a reading (the delay line)
IO_N_HIST = 5  # delay-line length, entries
IO_STEPS = 6  # plant steps taken in the call
IO_PERIOD = 7  # s, the loop period the plant is stepped to
# fault hooks (nonzero: on), so an injected fault runs on the compiled tick too
IO_NAN = 8  # the strain reading is NaN
IO_STALE = 9  # the reading is frozen at the last one (its age grows)
IO_RIGFAULT = 10  # the rig cannot read: the tick's fault is a rig fault (``lockstep_fault`` words it)
N_IO = 11


def new_sample() -> np.ndarray:
    """A sample buffer for ``Rig.read`` (allocate once, outside the loop)."""
    out = np.full(N_SAMPLE, np.nan)
    out[S_VALID] = 0.0
    return out


class RigFault(RuntimeError):
    """An instrument error, disconnect or invalid reply; the loop goes to the safe state."""


@runtime_checkable
class Rig(Protocol):
    """What the loop owner needs from a rig."""

    kind: str  # "sim" | "hil" | "hardware"
    drive: int  # DRIVE_VOLTAGE or DRIVE_CURRENT: the unit of ``write``

    def start(self) -> None:
        """Open instruments, program protection limits, enable the output (may block)."""

    def read(self, out: np.ndarray) -> None:
        """Fill ``out`` (see ``S_*``) with the newest sample. Never blocks."""

    def write(self, u: float) -> None:
        """Request output ``u`` (V or A per ``drive``). Never blocks."""

    def advance(self, t: float, dt: float) -> None:
        """Called once per tick after ``write``: a simulated rig steps its plant by ``dt``."""

    def safe_state(self) -> None:
        """Output off, now. Must work from any state, idempotent, never raises."""

    def stop(self) -> None:
        """Output off, release instruments. Idempotent."""

    def health(self) -> dict:
        """Counters and status for the summary and the status queryable."""


@runtime_checkable
class LockstepRig(Protocol):
    """A rig the compiled tick can step without Python in between (the sim rig).

    ``lockstep()`` returns (io, arrays, ticks available) or None when the rig cannot be
    stepped in lockstep now (not started, a fault hook set, a method wrapped); ``io``
    holds the IO_* slots, ``arrays`` the read and advance kernels' state in the order the
    compiled tick passes them; after the call ``lockstep_done(ticks)`` takes the state back.
    ``truth_view()`` is the rig's truth buffer (N_TRUTH slots), updated by every read.
    """

    def lockstep(self, binding: bool = False) -> tuple[np.ndarray, tuple, int] | None: ...

    def lockstep_done(self, ticks: int) -> None: ...

    def lockstep_fault(self) -> str:
        """What an IO_RIGFAULT tick means, as the rig's read would raise it (RigFault text)."""

    def truth_view(self) -> np.ndarray | None: ...
