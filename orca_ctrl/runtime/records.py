"""Tick records: the column list, the ring the loop writes, the cursors that drain it,
the event bus, and ``record_row`` -- the one writer of a row, indexed from the column list.

Owned here (not by the loop) so that the run log and the telemetry read the layout
without importing the loop.
"""

from __future__ import annotations

import time
from collections import deque
from typing import Any

import numpy as np

import sim_plant  # noqa: F401  (sets numba's cache folder before numba loads)
from drivers.interface import S_I, S_V, S_VALID
from sim_plant.physics.jit import kernel

STATE_COLS = ("T1", "T2", "xi_S", "xi_T", "eps", "R_el", "sigma", "h")
# the rig's truth beyond the state (sim and hil: the plant's model zone, the electrical energy
# since start, J, the gripping force, N; drivers.interface TR_*) -- what metrics need from the truth
TRUTH_EXTRA = ("zone", "E_J", "F_N")
TRUTH_COLS = STATE_COLS + TRUTH_EXTRA
N_TRUTH = len(TRUTH_COLS)
COLUMNS = (
    ("tick", "t", "ref", "y", "u")
    + STATE_COLS
    + ("zone", "controller_zone", "V", "I", "valid", "lateness_us", "compute_us", "fault", "armed")
    + tuple("true_" + c for c in TRUTH_COLS)
)
COL = {name: i for i, name in enumerate(COLUMNS)}
N_COLS = len(COLUMNS)
N_STATE = len(STATE_COLS)
STAGES = ("read", "estimate", "control", "safety", "write", "record")

# column indices for the compiled writer (module constants: numba freezes them, and this
# file's source keys the cache, so they cannot go stale)
C_TICK, C_T, C_REF, C_Y, C_U = COL["tick"], COL["t"], COL["ref"], COL["y"], COL["u"]
C_STATE0 = COL["T1"]
C_TRUE0 = COL["true_T1"]
C_ZONE, C_CZONE, C_V, C_I, C_VALID = (COL["zone"], COL["controller_zone"], COL["V"], COL["I"], COL["valid"])
C_LATE, C_COMPUTE, C_FAULT, C_ARMED = COL["lateness_us"], COL["compute_us"], COL["fault"], COL["armed"]


@kernel
def record_row(
    buf,
    row_i,
    stat_i,
    x,
    sample,
    truth,
    lat_arr,
    stage_arr,
    tick,
    t,
    ref,
    y,
    u,
    zone,
    czone,
    late,
    fault,
    armed,
    t0,
    t1,
    t2,
    t3,
    t4,
    t5,
):  # pragma: no cover - compiled
    """One ring row (``buf[row_i]``, COLUMNS order) and the tick's statistics (index
    ``stat_i``).  ``truth``: N_TRUTH values (TRUTH_COLS).  t0..t5: clock at tick start and
    after each of the first five stages."""
    row = buf[row_i]
    row[C_TICK] = tick
    row[C_T] = t
    row[C_REF] = ref
    row[C_Y] = y
    row[C_U] = u
    for k in range(N_STATE):
        row[C_STATE0 + k] = x[k]
    for k in range(N_TRUTH):
        row[C_TRUE0 + k] = truth[k]
    row[C_ZONE] = zone
    row[C_CZONE] = czone
    row[C_V] = sample[S_V]
    row[C_I] = sample[S_I]
    row[C_VALID] = sample[S_VALID]
    row[C_LATE] = late * 1e6
    row[C_COMPUTE] = (t5 - t0) * 1e6
    row[C_FAULT] = fault
    row[C_ARMED] = armed
    lat_arr[stat_i] = late
    stage_arr[stat_i, 0] = t1 - t0
    stage_arr[stat_i, 1] = t2 - t1
    stage_arr[stat_i, 2] = t3 - t2
    stage_arr[stat_i, 3] = t4 - t3
    stage_arr[stat_i, 4] = t5 - t4


# a tick's record_row arguments after the arrays, typed as the loop passes them (for its entry point)
RECORD_SCALARS = (0, 0.0, 0.0, 0.0, 0.0, 0, 0, 0.0, 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


class RecordRing:
    """Single-producer, many-consumer ring of float64 rows; no locks.

    The loop writes row ``seq % capacity`` and then publishes ``seq + 1`` as
    ``written`` (under the GIL the order is kept).  A consumer copies rows and
    re-checks ``written`` afterwards: rows that may have been overwritten while it
    copied are dropped and counted (seqlock pattern).
    """

    def __init__(self, capacity: int):
        self.capacity = int(capacity)
        self.buf = np.full((self.capacity, N_COLS), np.nan)
        self.written = 0
        # rows up to here may already be overwritten: the compiled tick writes a whole segment
        # before ``written`` moves, and a consumer can run between the two (at the GIL hand-over
        # after the kernel returns)
        self.claimed = 0

    def slot(self) -> np.ndarray:
        return self.buf[self.written % self.capacity]

    def commit(self) -> None:
        self.written += 1

    def consumer(self, max_lag: int | None = None) -> RingCursor:
        return RingCursor(self, max_lag)

    def all_rows(self) -> np.ndarray | None:
        """Every row written, oldest first, where the ring still holds them all (a copy); else None."""
        if self.written > self.capacity:
            return None
        return self.buf[: self.written].copy()


class RingCursor:
    def __init__(self, ring: RecordRing, max_lag: int | None):
        self.ring = ring
        self.max_lag = min(int(max_lag or ring.capacity), ring.capacity)
        self.pos = ring.written
        self.dropped = 0

    def take(self, limit: int | None = None) -> np.ndarray:
        """Copy out the rows not yet taken (oldest first), dropping any beyond ``max_lag``."""
        r = self.ring
        end = r.written
        if end - self.pos > self.max_lag:
            self.dropped += end - self.max_lag - self.pos
            self.pos = end - self.max_lag
        if limit is not None and end - self.pos > limit:
            end = self.pos + limit
        n = end - self.pos
        if n <= 0:
            return r.buf[:0].copy()
        idx = np.arange(self.pos, end) % r.capacity
        rows = r.buf[idx]
        # Rows overwritten during the copy (producer lapped us) are unreliable.
        safe_from = max(r.written, r.claimed) - r.capacity
        if safe_from > self.pos:
            cut = min(safe_from - self.pos, n)
            self.dropped += cut
            rows = rows[cut:]
        self.pos = end
        return rows


class EventBus:
    """Rare events (lifecycle, faults, zone changes, commands) fanned out to consumers.

    ``emit`` appends a small dict to bounded deques (atomic under the GIL); this is
    the one place the loop allocates, and only when something happens.
    """

    def __init__(self, maxlen: int = 10000):
        self._sinks: list[deque] = []
        self.maxlen = maxlen
        self.history: deque = deque(maxlen=1000)

    def subscribe(self) -> deque:
        q: deque = deque(maxlen=self.maxlen)
        self._sinks.append(q)
        return q

    def emit(self, kind: str, t: float | None = None, **fields: Any) -> dict:
        ev = {"kind": kind, "t": t, "wall": time.time(), **fields}
        self.history.append(ev)
        for q in self._sinks:
            q.append(ev)
        return ev
