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
S_T = 0          # s, timestamp of the measurement (loop clock)
S_VALID = 1      # 1.0 valid, 0.0 invalid (NaN, out of range, stale)
S_STRAIN = 2     # wire strain (plain fraction), if measured
S_FORCE = 3      # N, gripping force, if measured
S_V = 4          # V, supply output voltage readback
S_I = 5          # A, supply output current readback
S_AGE = 6        # s, age of the newest reading when read
N_SAMPLE = 8

DRIVE_VOLTAGE = 0
DRIVE_CURRENT = 1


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

    kind: str      # "sim" | "hil" | "hardware"
    drive: int     # DRIVE_VOLTAGE or DRIVE_CURRENT: the unit of ``write``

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
