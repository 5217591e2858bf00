"""The loop's clocks and its one deadline rule (runtime.md "Loop").

Two paces, one code path: :class:`WallClock` (``realtime``) sleeps to ``spin_s`` before the
deadline and spins; :class:`VirtualClock` (``fast``) jumps to the deadline.  The rule:
``next += period``; a tick that starts later than one period after its deadline is a
missed deadline, and the schedule skips ahead to the latest deadline not in the future
instead of bursting through the backlog (:func:`skip_ahead`).  The compiled tick runs the
ticks after the first of a segment on the virtual clock only, each on its deadline, so it
never meets a late tick.
"""

from __future__ import annotations

import time


def skip_ahead(late: float, period: float) -> int:
    """Deadlines to skip for a tick that starts ``late`` s after its deadline: 0 unless it is a
    missed deadline (later than one period), else those that passed while it was late."""
    return int(late // period) if late > period else 0


class WallClock:
    """perf_counter (monotonic); sleep until ``spin_s`` before the deadline, then spin."""

    virtual = False

    def __init__(self, spin_s: float = 1e-3):
        self.spin_s = spin_s
        self.now = time.perf_counter

    def sleep_until(self, deadline: float) -> None:
        now = time.perf_counter
        remaining = deadline - now() - self.spin_s
        if remaining > 0.0:
            time.sleep(remaining)
        while now() < deadline:
            pass

    def stall(self, seconds: float) -> None:
        """Burn wall time (deadline fault injection)."""
        end = time.perf_counter() + seconds
        while time.perf_counter() < end:
            pass


class VirtualClock:
    """The fast pace: time is whatever the loop's schedule says it is."""

    virtual = True

    def __init__(self, t0: float = 0.0):
        self.t = t0

    def now(self) -> float:
        return self.t

    def sleep_until(self, deadline: float) -> None:
        self.t = max(self.t, deadline)

    def stall(self, seconds: float) -> None:
        self.t += seconds
