"""The loop owner: one fixed-rate loop on absolute deadlines (runtime.md "Loop").

Each tick: rig.read -> estimator.update -> controller.update -> safety -> rig.write
-> rig.advance -> one row into the preallocated :class:`RecordRing`, which the
telemetry publisher and the run logger drain from their own threads (each with its
own cursor; a consumer that falls behind loses the oldest rows and counts them).
The loop never waits on them: it takes no lock and allocates nothing per tick.
Where every stage has a compiled form (the sim rig with the EKF) the tick is one
compiled kernel (``orca_ctrl.runtime.tick``), otherwise stage by stage: the same rows.

The clock object decides the pace and :func:`orca_ctrl.runtime.clocks.skip_ahead` the
deadline rule.  What to run is a protocol (``orca_ctrl.runtime.protocol``).
"""

from __future__ import annotations

import logging
import math
import signal
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

import sim_plant  # noqa: F401  (sets numba's cache folder before numba loads)
from drivers.interface import (
    N_TRUTH,
    S_AGE,
    S_I,
    S_STRAIN,
    S_T,
    S_V,
    S_VALID,
    RigFault,
    new_sample,
)
from orca_ctrl.runtime import heap
from orca_ctrl.runtime import tick as TK
from orca_ctrl.runtime.clocks import VirtualClock, WallClock, skip_ahead
from orca_ctrl.runtime.injection import (  # noqa: F401  (Injection, parse_injections: re-exported)
    LOOP_FAULTS,
    NEEDS_LOG,
    Injection,
    all_kinds,
    fill_disk,
    parse_injections,
)
from orca_ctrl.runtime.protocol import Protocol, as_protocol
from orca_ctrl.runtime.records import (
    N_COLS,
    RECORD_SCALARS,
    STAGES,
    EventBus,
    RecordRing,
    record_row,
)
from orca_ctrl.runtime.safety import F_INVALID, F_RIG, F_SIGNAL, F_STALE, FAULT_NAMES, Safety
from orca_ctrl.watchdog import from_env as sd_watchdog

# faults the loop itself detects (outside the safety checks' codes)
F_LOG_WRITE = 100
LOOP_FAULT_NAMES = {F_LOG_WRITE: "log_write_failed"}

_is_zone_event = TK.is_zone_event.py_func  # the kernel's event rule, as plain Python
_tick_period = TK.tick_period.py_func  # the kernel's period rule, as plain Python

log = logging.getLogger("orca_ctrl.runtime.loop")


# --- fault injection (orca_ctrl.runtime.injection: the kinds, per rig) ---------------------
INJECTABLE = all_kinds()  # every kind some rig accepts (parse_injections(..., rig=) narrows it)


# --- statistics ---------------------------------------------------------------------------
class LoopStats:
    """Preallocated per-tick lateness and stage timings (a ring for unbounded runs)."""

    def __init__(self, capacity: int):
        self.capacity = max(int(capacity), 16)
        # written through (np.full, not np.zeros) so that the pages are resident before the
        # first tick: zeros of this size are mapped lazily, so each new page would be faulted
        # in by the tick that first writes it -- a page fault in the hot path, and a resident
        # size that climbs for the first `capacity` ticks (up to 256 MiB for 2^22 ticks)
        self.lateness = np.full(self.capacity, 0.0)
        self.stage = np.full((self.capacity, len(STAGES)), 0.0)
        self.compute = np.full(self.capacity, 0.0)
        self.ticks = 0
        self.missed = 0
        self.skipped = 0
        self.max_lateness = 0.0

    def summary(self) -> dict:
        n = min(self.ticks, self.capacity)
        if n == 0:
            return {
                "ticks": 0,
                "missed_deadlines": 0,
                "skipped_ticks": 0,
                "lateness_us_p50": None,
                "lateness_us_p99": None,
                "lateness_us_max": None,
                "compute_us_p99": None,
                "compute_us_p50": None,
                "stage_us_p99": {s: None for s in STAGES},
                "stage_us_p50": {s: None for s in STAGES},
            }
        lat = self.lateness[:n] * 1e6
        return {
            "ticks": self.ticks,
            "missed_deadlines": self.missed,
            "skipped_ticks": self.skipped,
            "lateness_us_p50": float(np.percentile(lat, 50)),
            "lateness_us_p99": float(np.percentile(lat, 99)),
            "lateness_us_max": float(self.max_lateness * 1e6),
            "compute_us_p99": float(np.percentile(self.compute[:n] * 1e6, 99)),
            "compute_us_p50": float(np.percentile(self.compute[:n] * 1e6, 50)),
            "stage_us_p99": {s: float(np.percentile(self.stage[:n, i] * 1e6, 99)) for i, s in enumerate(STAGES)},
            # medians: what a stage costs in the fast pace's steady state (p99 is host noise)
            "stage_us_p50": {s: float(np.percentile(self.stage[:n, i] * 1e6, 50)) for i, s in enumerate(STAGES)},
        }


# --- the loop ---------------------------------------------------------------------------
@dataclass
class LoopResult:
    stats: dict
    faults: list = field(default_factory=list)
    safe_state: dict = field(default_factory=dict)
    stop_reason: str = ""


class ControlLoop:
    """Owns the rig, estimator, controller and safety for one run of a protocol.

    ``protocol``: a :class:`orca_ctrl.runtime.protocol.Protocol` (or a callable t -> reference).
    A time-only protocol's ``ref(t)`` is a pure function of t (the compiled tick evaluates a
    segment's references ahead, and again after a segment ended early); a feedback protocol
    is asked each tick with the record of the tick before, one tick per compiled call, and
    may end the run.  ``ring`` receives one row per tick.
    """

    def __init__(
        self,
        rig,
        estimator,
        controller,
        safety: Safety,
        protocol: Protocol | Callable[[float], float],
        rate_hz: float = 200.0,
        pace: str = "realtime",
        spin_us: float = 1000.0,
        ring: RecordRing | None = None,
        events: EventBus | None = None,
        injections: list[Injection] | None = None,
        clock=None,
        overrun_log_s: float = 1.0,
        stats_capacity: int = 1 << 20,
        commands: deque | None = None,
        gc_freeze: bool = False,
        compiled_tick: bool = True,
        segment_ticks: int = 1000,
    ):
        if pace not in ("realtime", "fast"):
            raise ValueError(f"pace = {pace!r}: allowed one of: realtime, fast")
        self.rig = rig
        self.estimator = estimator
        self.controller = controller
        self.safety = safety
        self.protocol = as_protocol(protocol)
        self.ref_fn = self.protocol.ref
        self.feedback = bool(self.protocol.feedback)
        self.y_slot = int(self.protocol.measurement_slot)
        self.finished = False  # the protocol ended the run
        self.period = 1.0 / rate_hz
        self.pace = pace
        self.clock = clock if clock is not None else (VirtualClock() if pace == "fast" else WallClock(spin_us * 1e-6))
        self.ring = ring if ring is not None else RecordRing(4096)
        self.events = events if events is not None else EventBus()
        self.injections = injections or []
        kinds = getattr(rig, "fault_kinds", None)
        for inj in self.injections:
            # a rig that names its kinds takes only those (one without inject() gets the loop's
            # generic reading faults: nan, stale, rigfault)
            if inj.kind not in LOOP_FAULTS and kinds is not None and inj.kind not in kinds:
                raise ValueError(
                    f"--inject {inj.kind}@{inj.at_s:g}: fault kind {inj.kind!r} does not apply on "
                    f"the {getattr(rig, 'kind', type(rig).__name__)} rig; allowed: "
                    f"{', '.join(list(LOOP_FAULTS) + [k for k in kinds if k not in LOOP_FAULTS])}"
                )
        self.overrun_log_s = overrun_log_s
        self.stats = LoopStats(stats_capacity)
        self.commands = commands if commands is not None else deque(maxlen=64)
        self.gc_freeze = gc_freeze
        self._heap_settled = False  # settle_heap() ran and the cyclic GC is off until run() ends
        if segment_ticks < 1:
            raise ValueError(f"segment_ticks = {segment_ticks!r}: allowed range [1, 100000]")
        self.compiled_tick = compiled_tick
        self.segment_ticks = int(segment_ticks)
        self._ls = np.zeros(TK.N_L)  # the compiled tick's loop state (L_*)
        self._ls[TK.L_PERIOD] = self.period
        self._refs = np.zeros(self.segment_ticks)  # references of a segment's ticks
        self._ts = np.zeros(self.segment_ticks)
        self._chg = np.zeros((2 * self.segment_ticks, 5))  # a segment's zone changes (TK.C_*)
        self._tick_entry = None
        self._tick_args: tuple = ()
        self.compiled_segments = 0  # calls of the compiled tick (0: stage by stage)
        self._ref_many = None
        self.wall_s = 0.0  # wall time of the last run's ticks
        self.sample = new_sample()
        self.truth = np.full(N_TRUTH, np.nan)
        self._has_truth = hasattr(rig, "truth")
        self.stop_reason = ""
        self._stop = False
        self.ref_override: float | None = None
        self.armed = True
        self.t = 0.0
        self.u = 0.0
        self.fault_tick: int | None = None
        self.safe_tick: int | None = None
        self.faults: list[dict] = []
        self._zone = -1
        self._czone = -1
        self._T_inject = 0.0
        self._deadline_inject = 0
        self._one_tick = False  # an injection (host stall, log failure) needs this tick run alone
        self.status_snapshot: dict = {}
        self.backpressure: list = []  # lossless consumers (fast pace): objects with .cursor, .flush()
        self.t0_perf: float | None = None  # perf_counter at the first deadline (realtime pace)
        self.quiet_offset_s = 0.5e-3  # background work starts this long after a deadline

    def request_fault(self, code: int, detail: str) -> None:
        """From any thread (the run log's): a fault outside the tick's checks -- the loop takes
        the safe state before its next tick and ends the run (flags only here)."""
        if self._ext_fault is None:
            self._ext_fault = (code, detail)

    _ext_fault: tuple[int, str] | None = None
    _health0: dict = {}  # the rig's counters when the run started or was last armed

    def _finish(self) -> None:
        """The protocol ended the run (its stop condition): a normal end, not a stop request."""
        self.finished = True
        if not self.stop_reason and not self.faults:
            self.stop_reason = "protocol finished"

    # -- control from other threads / signal handlers (set flags only) --------------
    def request_stop(self, reason: str) -> None:
        if not self._stop:
            self.stop_reason = reason
            self._stop = True

    def install_signal_handlers(self) -> dict:
        """SIGINT and SIGTERM request a stop (the safe state in the next tick); returns the
        handlers they replace, for :func:`restore_signal_handlers`."""

        def handler(signum, frame):  # runs in the main thread between bytecodes
            self.request_stop(signal.Signals(signum).name)

        return {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}

    # -- warm-up ------------------------------------------------------------------------
    def warm(self) -> None:
        """Exercise every stage before the first tick (numba compile / cache load), so the
        first tick is as fast as the thousandth.

        ``warm()`` hooks of the rig, its plant, the estimator and the controller are called;
        then the estimator, controller and safety are run on deep copies (the compiled
        kernels are shared, the copies' state is thrown away).  Objects that cannot be
        copied are exercised in place and reset.  The rig is not stepped.
        """
        import copy

        for obj in (self.rig, getattr(self.rig, "plant", None), self.estimator, self.controller):
            w = getattr(obj, "warm", None) if obj is not None else None
            if callable(w):
                w()
        s = new_sample()
        s[S_VALID] = 1.0
        s[S_STRAIN] = 0.05
        s[S_T] = 0.0
        s[S_AGE] = 0.0
        s[S_V] = 0.0
        s[S_I] = 0.0
        try:
            est, ctl, saf = copy.deepcopy((self.estimator, self.controller, self.safety))
            in_place = False
        except Exception:  # noqa: BLE001 - e.g. an object holding a compiled handle
            est, ctl, saf = self.estimator, self.controller, self.safety
            in_place = True
        for k in range(3):
            est.update(0.0, s, self.period)
            ctl.update(0.03, 0.05, est.x, est.zone, self.period)
            saf.check(k * self.period, s, est.x, 0.0, 0, self.period, est)
        record_row(
            np.zeros((1, N_COLS)), 0, 0, est.x, s, self.truth, np.zeros(1), np.zeros((1, len(STAGES))), *RECORD_SCALARS
        )
        if in_place:
            self.estimator.reset()
            self.controller.reset()
            self.safety.reset()
        self._bind_compiled_tick()  # compiled (or loaded from the cache) now, run with n = 0
        self.stats.summary()  # numpy percentile path warmed too

    def settle_heap(self) -> None:
        """With ``gc_freeze``: one full collection, then the heap frozen and the cyclic GC off
        until :meth:`run` ends.  Idempotent.

        The collection holds the GIL for as long as the heap is large (0.5 s in a long-lived
        process is ordinary), so the owner calls this *before* the rig starts: an instrument
        rig's I/O threads then keep their readback fresh from the first sample to the first
        tick.  :meth:`run` calls it too, for owners that start no rig.
        """
        if not self.gc_freeze or self._heap_settled:
            return
        heap.settle()
        self._heap_settled = True

    def release_heap(self) -> None:
        """Undo :meth:`settle_heap` (the cyclic GC on, the heap unfrozen, once no other holder
        of the process's GC (:mod:`orca_ctrl.runtime.heap`) still runs).  Idempotent."""
        if self._heap_settled:
            self._heap_settled = False
            heap.release()

    # -- the compiled tick (orca_ctrl.runtime.tick) -------------------------------------------
    def _bind_compiled_tick(self) -> bool:
        """Bind ``run_ticks`` to this loop's arrays where every stage has a compiled form: the
        rig (``lockstep``, the sim rig over a WirePlant), the estimator and controller
        (``compiled_stage``) and :class:`Safety`.  Else (an instrument rig, the pass-through
        estimator, a test double) the tick runs stage by stage.  Returns whether it is bound."""
        self._tick_entry = None
        sf = self.safety
        # the compiled tick feeds the controller the strain and has no open-loop phases
        if self.y_slot != S_STRAIN or type(self.protocol).command is not Protocol.command:
            return False
        if (
            not self.compiled_tick
            or not isinstance(sf, Safety)
            or "check" in vars(sf)
            or type(sf).check is not Safety.check
        ):
            return False
        lock = getattr(self.rig, "lockstep", None)
        view = getattr(self.rig, "truth_view", None)
        e_stage = getattr(self.estimator, "compiled_stage", None)
        c_stage = getattr(self.controller, "compiled_stage", None)
        if not all(callable(f) for f in (lock, view, e_stage, c_stage)):
            return False
        rig_part, est_part, ctl_part, truth = lock(binding=True), e_stage(), c_stage(), view()
        if rig_part is None or est_part is None or ctl_part is None or truth is None:
            return False
        io, rig_arrays, _room = rig_part
        st = self.stats
        args = (
            (self.sample, truth, self.ring.buf, st.lateness, st.stage, st.compute, self._chg),
            (io, *rig_arrays),
            tuple(est_part),
            tuple(ctl_part),
            tuple(self.safety.compiled_stage(self.estimator)),
        )
        from sim_plant.physics.jit import compiled_entry

        ls = self._ls.copy()
        entry = compiled_entry(TK.run_ticks, 0, 0.0, 0, ls, self._refs, *args)
        entry(0, 0.0, 0, ls, self._refs, *args)  # n = 0: loaded and exercised, no tick run
        TK.segment_times(0, 0.0, 0.0, self.period, 0.0, self._ts)
        self._tick_entry, self._tick_args = entry, args
        return True

    def _segment_length(self, noise_room: int, slots_left: int | None) -> int:
        """Ticks for the next compiled call on the virtual clock: at most ``segment_ticks``, the
        run's remaining slots and the rig's noise block, and never more than a lossless
        consumer (the run log) can take before its queue would drop (it is drained first if full)."""
        n = min(self.segment_ticks, noise_room)
        if slots_left is not None:
            n = min(n, slots_left)
        ring = self.ring
        for c in self.backpressure:
            room = c.cursor.max_lag - 1 - (ring.written - c.cursor.pos)
            if room <= 0:
                c.flush()
                room = c.cursor.max_lag - 1 - (ring.written - c.cursor.pos)
            n = min(n, max(room, 1))
        return n

    def _before_injection(self, n: int, start: float, deadline: float, t0: float) -> int:
        """At most ``n`` ticks, none at or after the next pending injection's time (it fires
        before the tick that reaches it, as in the stage-by-stage tick)."""
        pending = [i.at_s for i in self.injections if not i.active]
        if not pending:
            return n
        ts = self._ts
        TK.segment_times(n, start, deadline, self.period, t0, ts)
        return max(1, int(np.searchsorted(ts[:n], min(pending), side="left")))

    def _put_state(self, tick: int, start: float, deadline: float, prev: float, t0: float, t: float) -> None:
        """The loop's state into the compiled tick's ``ls`` (TK.L_*)."""
        ls, safety = self._ls, self.safety
        ls[TK.L_TICK] = tick
        ls[TK.L_START] = start
        ls[TK.L_DEADLINE] = deadline
        ls[TK.L_PREV] = prev
        ls[TK.L_T0] = t0
        ls[TK.L_U] = self.u
        ls[TK.L_ARMED] = 1.0 if self.armed else 0.0
        ls[TK.L_CODE] = safety.last_code
        ls[TK.L_ZONE] = self._zone
        ls[TK.L_CZONE] = self._czone
        ls[TK.L_SAFETY_TICKS] = safety.checks
        ls[TK.L_T_OFFSET] = self._T_inject
        ls[TK.L_MAX_LATE] = self.stats.max_lateness
        ls[TK.L_RING] = self.ring.written
        ls[TK.L_T] = t

    def _take_state(self, done: int, missed_streak: int) -> tuple[int, float, float, float]:
        """Back from the compiled tick after ``done`` ticks: rig, ring, statistics, estimator
        zone, loop state; then what Python does after a tick -- word and latch a fault and go
        safe, emit zone changes (in the stage-by-stage tick's order), drain a lossless consumer
        about to drop.  Returns (next tick, next deadline, last start, last t)."""
        ls, safety, est, stats, ring = self._ls, self.safety, self.estimator, self.stats, self.ring
        self.compiled_segments += 1
        self.rig.lockstep_done(done)
        tick = int(ls[TK.L_TICK])
        stats.ticks = tick
        ring.written = int(ls[TK.L_RING])
        stats.max_lateness = float(ls[TK.L_MAX_LATE])
        t = float(ls[TK.L_T])
        self.t = t
        self.u = float(ls[TK.L_U])
        est.zone = int(ls[TK.L_ZONE])  # before the fault is worded: its stats() name the zone
        code = int(ls[TK.L_FAULT])
        rig_fault = code == F_RIG
        fault = safety.compiled_done(
            ls[TK.L_SAFETY_TICKS],
            0 if rig_fault else code,
            self.sample,
            est.x,
            float(ls[TK.L_U_CMD]),
            missed_streak,
            self._T_inject,
            est,
        )
        detail = safety.detail
        if rig_fault:
            # the rig's read failed in the last tick: worded as its Python read raises it
            fault = safety.rig_fault()
            detail = self.rig.lockstep_fault()
        go_safe = bool(fault) and self.armed
        n_chg = int(ls[TK.L_N_CHG])
        k = self._emit_changes(0, n_chg, done - 1 if go_safe else done)
        if go_safe:
            self._go_safe(tick - 1, t, fault, detail)
            self._emit_changes(k, n_chg, done)
        if self.clock.virtual:
            self._drain_lossless()
        self._zone = est.zone
        self._czone = int(ls[TK.L_CZONE])
        return tick, float(ls[TK.L_DEADLINE]), float(ls[TK.L_START]), t

    def _zone_change(self, name: str, t: float, new: int, prev: int) -> None:
        """The event for a change of the model or controller zone, where the kernel's rule
        (``tick.is_zone_event``, run here as Python) makes it one."""
        kind = TK.CHG_ZONE if name == "zone" else TK.CHG_CONTROLLER_ZONE
        if _is_zone_event(kind, new, prev):
            self.events.emit(name, t, **{name: int(new), "previous": int(prev)})

    def _drain_lossless(self) -> None:
        """Fast pace: a lossless consumer (the run log) whose queue is about to drop is drained
        here, inline; in real time its own thread drains it and the ring drops and counts."""
        ring = self.ring
        for c in self.backpressure:
            if ring.written - c.cursor.pos >= c.cursor.max_lag - 1:
                c.flush()

    def _emit_changes(self, k: int, n: int, before_j: int) -> int:
        """Emit the segment's zone events k.. (up to n, listed by the kernel) of ticks before
        ``before_j``; returns the index of the first one not emitted."""
        chg, emit = self._chg, self.events.emit
        while k < n and chg[k, TK.C_J] < before_j:
            row = chg[k]
            name = "zone" if row[TK.C_KIND] == TK.CHG_ZONE else "controller_zone"
            emit(name, float(row[TK.C_T]), **{name: int(row[TK.C_NEW]), "previous": int(row[TK.C_PREV])})
            k += 1
        return k

    def _find_ref_many(self):
        """The protocol's vectorised ``ref_array`` where ``ref_fn`` is its ``ref`` and both come
        from the same class (a subclass overriding only ``ref`` must not get its parent's
        ``ref_array``); else None (``ref_fn`` is called tick by tick)."""
        obj = getattr(self.ref_fn, "__self__", None)
        if obj is None or getattr(self.ref_fn, "__name__", "") != "ref":
            return None
        for klass in type(obj).__mro__:
            if "ref" in vars(klass):
                return obj.ref_array if "ref_array" in vars(klass) else None
        return None

    def _last_row(self) -> np.ndarray | None:
        """The record of the tick before (a view into the ring), or None before the first."""
        ring = self.ring
        return ring.buf[(ring.written - 1) % ring.capacity] if ring.written else None

    def _segment_refs(self, n: int, start: float, deadline: float, t0: float) -> None:
        """``self._refs[:n]``: the reference at each tick of the segment, as ref(t) gives it."""
        refs = self._refs
        if self.ref_override is not None:
            refs[:n] = self.ref_override
            return
        ts = self._ts
        TK.segment_times(n, start, deadline, self.period, t0, ts)
        if self.feedback:  # one tick a call: the reference of the latest record
            refs[0] = self.protocol.reference(ts[0], self._last_row())
            return
        many = self._ref_many
        if many is not None and n > 1:
            refs[:n] = many(ts[:n])
        else:
            ref_fn = self.ref_fn
            for j in range(n):
                refs[j] = ref_fn(ts[j])

    # -- commands (applied at the top of a tick) -----------------------------------------
    def _apply_commands(self, t: float) -> None:
        while self.commands:
            cmd = self.commands.popleft()
            kind = cmd.get("kind")
            if kind == "reference":
                self.ref_override = float(cmd["value"])
                self.events.emit("command_applied", t, command="reference", value=self.ref_override)
            elif kind == "arm":
                self.arm(t)
            elif kind == "stop":
                self.events.emit("command_applied", t, command="stop")
                self.request_stop("stop command")

    def arm(self, t: float) -> bool:
        arm = getattr(self.rig, "arm", None)
        if arm is None:
            self.events.emit(
                "command_rejected", t, command="arm", reason=f"rig {self.rig.kind!r} cannot be re-armed while running"
            )
            return False
        if (refusal := self.safety.rearm_refusal(self.estimator)) is not None:
            self.events.emit("command_rejected", t, command="arm", reason=refusal)
            return False
        arm()
        self._health0 = self._rig_counters()
        self.safety.clear()
        self.controller.reset()
        self.armed = True
        self.events.emit("armed", t)
        return True

    # -- fault handling ------------------------------------------------------------------
    def _rig_counters(self) -> dict:
        try:
            return {k: v for k, v in self.rig.health().items() if isinstance(v, int)}
        except Exception:  # noqa: BLE001 - a rig without a working health() has no counters
            return {}

    def _real_cause(self, code: int, detail: str) -> tuple[int, str]:
        """The fault as what caused it: a reading the rig marked invalid because an instrument
        failed (a supply timeout, a garbled reply, a lost load cell -- the ``fault`` its health
        reports) is a rig fault naming that failure; one marked invalid because it is old (a
        frozen load cell) is stale.  Called once, when the fault is first taken."""
        if code not in (F_INVALID, F_STALE):
            return code, detail
        try:
            h = self.rig.health()
        except Exception:  # noqa: BLE001 - the safe state must not wait on a broken health()
            h = {}
        for part in (h, h.get("supply"), h.get("load_cell")):
            cause = part.get("fault") if isinstance(part, dict) else None
            if cause:
                return F_RIG, f"{self.rig.kind} rig: {cause} (the reading: {detail})"
        age, stale_s = float(self.sample[S_AGE]), float(self.safety.cfg.stale_s)
        if code == F_INVALID and age > stale_s:
            return F_STALE, (
                f"sample age {age:.3f} s > stale_s {stale_s} s: the reading is frozen "
                f"(the rig marked it invalid: {detail})"
            )
        base = self._health0
        for key, what in (
            ("stale_supply", "the supply's readback stopped (no reply from the instrument)"),
            ("stale_load_cell", "the load cell's samples stopped"),
        ):
            n = h.get(key)
            if isinstance(n, int) and n > base.get(key, 0):
                return (
                    F_STALE,
                    f"{self.rig.kind} rig: {what}; {n - base.get(key, 0)} stale reads (the reading: {detail})",
                )
        return code, detail

    def _go_safe(self, tick: int, t: float, code: int, detail: str) -> None:
        self.rig.safe_state()
        self.u = 0.0
        first = self.armed
        self.armed = False
        if first:
            code, detail = self._real_cause(code, detail)
        name = FAULT_NAMES.get(code) or LOOP_FAULT_NAMES.get(code, str(code))
        if first:
            rec = {"fault": name, "t": t, "tick": tick, "detail": detail}
            self.faults.append(rec)
            if self.fault_tick is None:
                self.fault_tick = tick
                self.safe_tick = tick
            if code == F_SIGNAL:
                self.events.emit("stop_requested", t, reason=detail, tick=tick)
                log.info("stop requested (%s) at t=%.3f s; output off", detail, t)
            else:
                self.events.emit("fault", t, fault=name, detail=detail, tick=tick)
                log.error("fault %s at t=%.3f s: %s; output off", name, t, detail)
            self.events.emit("safe_state", t, tick=tick)

    def _injections(self, t: float) -> None:
        for inj in self.injections:
            if not inj.active and t >= inj.at_s:
                if inj.kind == "log_write_failure" and not self._log_recording():
                    continue  # the disk fills once the log has started: after its first batch
                inj.active = True
                self.events.emit("inject", t, fault=inj.kind)
                kind = inj.kind
                if kind == "overtemp":
                    self._T_inject = 1000.0
                elif kind == "deadline":
                    self._deadline_inject = self.safety.cfg.missed_deadline_streak + 1
                elif kind == "host_stall":
                    self._stall_host()
                elif kind == "estimator_divergence":
                    self._diverge_estimator()
                elif kind == "log_write_failure":
                    self._fail_log_writes()
                else:
                    hook = getattr(self.rig, "inject", None)
                    if hook is not None:
                        hook(kind)
                    elif kind == "rigfault":
                        self._inject_rigfault = True
                    else:
                        self._inject_sample = kind

    def _stall_host(self) -> None:
        """The loop thread stops for 1.25 times the stall limit, between the start of this tick
        and the next (the next one measures the gap): in real time it sleeps, as a stopped or
        starved process would; on the virtual clock the time jumps.  Not much longer: the rig's
        own threads keep running, and a stall past the supply's readback limit (0.5 s on the
        hil rig) would meet that check first."""
        gap = 1.25 * self.safety.max_tick_gap_s
        if self.clock.virtual:
            self.clock.stall(gap)
            self._one_tick = True  # the compiled tick would run the next ticks on their deadlines
        else:
            time.sleep(gap)

    def _diverge_estimator(self) -> None:
        """The filter's variances negated: an indefinite covariance, as a numerical breakdown
        leaves it; the estimate itself stays finite, so only the filter's health flag tells."""
        P = self.estimator.P
        idx = np.diag_indices_from(P)
        P[idx] = -np.abs(P[idx]) - 1e-12  # a zero variance turns negative too

    def _log_files(self) -> list:
        """The run's recorders (the lossless consumers with a file: the run log)."""
        return [c for c in self.backpressure if getattr(c, "path", None) is not None]

    def _log_recording(self) -> bool:
        """Whether every run log has written a batch (in real time its thread writes them; on
        the virtual clock the loop flushes one when the failure is injected)."""
        return self.clock.virtual or all(c.rows_written > 0 for c in self._log_files())

    def _fail_log_writes(self) -> None:
        """The run log's ticks file fails from now on as a full disk fails it: its descriptor is
        pointed at /dev/full, so every later write returns ENOSPC from the kernel (what it
        wrote before stays in the file).  In real time the writer thread meets it at its next
        flush (the loop thread never writes the log); on the virtual clock (the thread may not
        run again before the end) the loop flushes what it produced so far first, and again at
        the next tick, before the tick: that write fails."""
        for c in self._log_files():
            if self.clock.virtual:
                c.flush()
            fill_disk(c.path)
        if self.clock.virtual:
            self._log_flush_due = True
            self._one_tick = True  # one tick in the compiled call: the flush comes before the next

    _log_flush_due = False

    # loop time and the schedule across runs: the time origin (the first run's first deadline)
    # and the deadline of the tick after the last one run
    _t_origin: float | None = None
    _next_deadline = 0.0

    def _schedule(self, now: float) -> tuple[float, float]:
        """(time origin, first deadline) of a run starting at clock value ``now``.  Loop time,
        the tick count and the records go on from the run before: the plant, the safety
        checks and the filter all live in that one time.  On the virtual clock the schedule
        goes on too (the next deadline); on the wall clock the pause between two runs is no
        missed deadline, so the schedule starts again at ``now``."""
        if self._t_origin is None:
            self._t_origin = now
            return now, now
        if self.clock.virtual:
            return self._t_origin, self._next_deadline
        return self._t_origin, now

    _inject_rigfault = False
    _inject_sample = ""

    # -- the loop -------------------------------------------------------------------------
    def run(self, duration_s: float) -> LoopResult:
        """Run for ``duration_s`` of loop time (0: until stopped).  A later call goes on in the
        same loop time, tick count and records (:meth:`_schedule`)."""
        period = self.period
        clock = self.clock
        now = clock.now
        perf = time.perf_counter
        rig, est, ctl, safety = self.rig, self.estimator, self.controller, self.safety
        sample, ring, stats = self.sample, self.ring, self.stats
        truth = self.truth
        view = getattr(rig, "truth_view", None)
        view = view() if view is not None else None
        if view is not None:
            truth = view  # the rig updates it on every read: no per-tick copy
        copy_truth = self._has_truth and view is None
        ring_buf = ring.buf
        commands = self.commands
        ring_cap = ring.capacity
        backpressure = self.backpressure if self.clock.virtual else ()
        cap = stats.capacity
        lat_arr, comp_arr, stage_arr = stats.lateness, stats.compute, stats.stage
        # The run lasts n_slots schedule slots; skipped slots count toward it.
        n_slots = int(round(duration_s / period)) if duration_s > 0 else -1
        slot = 0
        events = self.events
        has_injections = bool(self.injections)
        last_overrun_log = -1e9
        overruns_since_log = 0
        missed_streak = 0
        # Bound once: a method lookup costs about as much as a small stage's arithmetic.
        sleep_until = clock.sleep_until
        rig_read, rig_write, rig_advance = rig.read, rig.write, rig.advance
        est_update, ctl_update, safety_check = est.update, ctl.update, safety.check
        ref_fn = self.ref_fn
        protocol, feedback, y_slot = self.protocol, self.feedback, self.y_slot
        # record_row's entry point for the estimator's state vector (the dispatcher otherwise)
        x_rec = est.x
        record = record_row
        if isinstance(x_rec, np.ndarray) and x_rec.dtype == np.float64 and x_rec.ndim == 1 and x_rec.flags.c_contiguous:
            from sim_plant.physics.jit import compiled_entry

            record = compiled_entry(
                record_row, ring_buf, 0, 0, x_rec, sample, truth, lat_arr, stage_arr, *RECORD_SCALARS
            )

        # the compiled tick, where every stage has one (bound by warm(); bound here if not warmed)
        if self.compiled_tick and self._tick_entry is None:
            self._bind_compiled_tick()
        tick_entry, tick_args = self._tick_entry, self._tick_args
        rig_lockstep = getattr(rig, "lockstep", None)
        ls, refs = self._ls, self._refs
        self._ref_many = self._find_ref_many()
        # several ticks per call only on the plain virtual clock, whose next tick starts on its
        # deadline by definition (what the kernel assumes); any other clock is asked every tick
        segmented = type(clock) is VirtualClock
        for inj in self.injections:
            if inj.kind in NEEDS_LOG and not self._log_files():
                raise ValueError(
                    f"--inject {inj.kind}@{inj.at_s:g}: the run is not recorded (logging.enabled = "
                    "false): there is no run log to fail"
                )
        self.settle_heap()
        try:
            self._health0 = self._rig_counters()
            t0, deadline = self._schedule(now())
            if not clock.virtual:
                self.t0_perf = deadline
            events.emit("started", deadline - t0, pace=self.pace, rate_hz=1.0 / period)
            wd = sd_watchdog()  # systemd's watchdog, None outside it
        except BaseException:
            self.release_heap()  # the run never began: its finally below does not run
            raise
        wall0 = perf()  # the ticks' wall time, from here (set-up such as the gc pass before is not a tick's)
        prev_start = deadline - period
        late_prev = 0.0
        tick = stats.ticks
        try:
            while not self._stop and not self.finished and slot != n_slots:
                sleep_until(deadline)
                start = now()
                t0_perf = perf()
                late = start - deadline
                skip = skip_ahead(late, period)
                if skip:
                    # Missed deadline: skip ahead to the latest deadline not in the future.
                    if n_slots > 0 and slot + skip >= n_slots:
                        skip = n_slots - 1 - slot
                    deadline += skip * period
                    slot += skip
                    stats.missed += 1
                    stats.skipped += skip
                    missed_streak += 1
                    overruns_since_log += 1
                    if start - last_overrun_log >= self.overrun_log_s:
                        log.warning(
                            "loop overrun: tick %d started %.0f µs late (%d overruns since last report)",
                            tick,
                            late * 1e6,
                            overruns_since_log,
                        )
                        last_overrun_log = start
                        overruns_since_log = 0
                else:
                    missed_streak = 0
                prev_old = prev_start
                late_old = late_prev
                # the measured period, passed to every stage (exactly ``period`` on the virtual clock)
                dt = _tick_period(start, prev_start, late, late_prev, period)
                late_prev = late
                prev_start = start
                t = start - t0
                if self._log_flush_due:
                    self._log_flush_due = False
                    for c in self._log_files():
                        c.flush()  # the failing write (an injected log failure): faults here
                if self._ext_fault is not None:
                    # a run that cannot record is a fault: output off before this tick, and the end
                    code, detail = self._ext_fault
                    self._go_safe(tick, self.t, code, detail)
                    self.finished = True
                    break
                self.t = t
                if wd is not None:
                    wd.kick()
                if has_injections:
                    self._injections(t)
                if commands:
                    self._apply_commands(t)
                if tick_entry is not None and not self._stop:
                    lk = rig_lockstep()
                    if lk is not None:
                        # the compiled tick: this tick, and on the virtual clock the next ones too
                        # (up to the next injection, which fires between calls)
                        n = (
                            self._segment_length(lk[2], n_slots - slot if n_slots > 0 else None)
                            if segmented and not feedback and not self._deadline_inject and not self._one_tick
                            else 1
                        )
                        self._one_tick = False
                        if n > 1 and has_injections:
                            n = self._before_injection(n, start, deadline, t0)
                        self._put_state(tick, start, deadline, prev_old, t0, t)
                        self._segment_refs(n, start, deadline, t0)
                        ring.claimed = ring.written + n
                        ls[TK.L_LATE_PREV] = late_old
                        done = tick_entry(n, late, missed_streak, ls, refs, *tick_args)
                        if done > 1:
                            missed_streak = 0
                        tick, deadline, prev_start, t = self._take_state(done, missed_streak)
                        late_prev = float(ls[TK.L_LATE_PREV])
                        slot += done
                        if segmented:
                            sleep_until(prev_start)  # the virtual clock at the last tick's start
                        else:
                            # one tick per call (real time): its compute includes the loop's own
                            # Python around the kernel, as the stage-by-stage tick's does
                            comp_arr[(tick - 1) % cap] = perf() - t0_perf
                        if self._deadline_inject > 0:
                            self._deadline_inject -= 1
                            clock.stall(2.5 * period)  # the next tick starts 1.5 periods late: missed
                        if feedback and protocol.finished(self._last_row()):
                            self._finish()
                        continue

                # read
                fault = 0
                detail = ""
                try:
                    if has_injections and self._inject_rigfault:
                        raise RigFault("injected rig fault")
                    rig_read(sample)
                    if has_injections and self._inject_sample:
                        if self._inject_sample == "nan":
                            sample[S_STRAIN] = math.nan
                        else:
                            sample[S_AGE] = 1e9
                except RigFault as e:
                    fault = safety.rig_fault()
                    detail = str(e)
                t1_perf = perf()
                # estimate
                est_update(self.u, sample, dt)
                x = est.x
                t2_perf = perf()
                # control
                if self.ref_override is not None:
                    ref = self.ref_override
                elif feedback:
                    ref = protocol.reference(t, self._last_row())
                else:
                    ref = ref_fn(t)
                y = sample[y_slot]
                z = est.zone
                u = protocol.command(t, sample) if feedback else math.nan
                if math.isnan(u):  # the controller decides (an open-loop phase gives u)
                    u = ctl_update(ref, y, x, z, dt)
                t3_perf = perf()
                # safety
                if not fault:
                    fault = safety_check(t, sample, x, u, missed_streak, dt, est, self._T_inject)
                    if fault:
                        detail = safety.detail
                if self._stop and self.armed:
                    fault = F_SIGNAL
                    detail = self.stop_reason
                if fault and (self.armed or fault == F_SIGNAL):
                    self._go_safe(tick, t, fault, detail)
                if not self.armed:
                    u = 0.0
                t4_perf = perf()
                # write and advance
                try:
                    rig_write(u)
                    rig_advance(t, dt)
                except RigFault as e:
                    safety.rig_fault()
                    self._go_safe(tick, t, safety.last_code, str(e))
                    u = 0.0
                self.u = u
                t5_perf = perf()
                # record (one preallocated row; consumers drain it from their threads)
                if copy_truth:
                    rig.truth(truth)
                i = tick % cap
                cz = ctl.controller_zone
                if self.armed:
                    code, armed = 0, 1.0
                else:
                    code, armed = safety.last_code, 0.0
                (record if x is x_rec else record_row)(
                    ring_buf,
                    ring.written % ring_cap,
                    i,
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
                    z,
                    cz,
                    late,
                    code,
                    armed,
                    t0_perf,
                    t1_perf,
                    t2_perf,
                    t3_perf,
                    t4_perf,
                    t5_perf,
                )
                ring.written += 1
                if backpressure:
                    self._drain_lossless()
                if z != self._zone:
                    self._zone_change("zone", t, int(z), self._zone)
                    self._zone = z
                if cz != self._czone:
                    self._zone_change("controller_zone", t, int(cz), self._czone)
                    self._czone = cz
                w6 = perf()
                comp_arr[i] = w6 - t0_perf
                stage_arr[i, 5] = w6 - t5_perf
                stats.max_lateness = max(stats.max_lateness, late)
                tick += 1
                slot += 1
                stats.ticks = tick
                if self._deadline_inject > 0:
                    self._deadline_inject -= 1
                    clock.stall(2.5 * period)  # the next tick starts 1.5 periods late: missed
                deadline += period
                if feedback and protocol.finished(self._last_row()):
                    self._finish()
        finally:
            self._next_deadline = deadline
            self.wall_s = perf() - wall0
            if self._stop and self.armed:
                # the stop request arrived after the last tick began (between two ticks, or during
                # a compiled segment): the safe state is taken, recorded and published here
                self._go_safe(tick, self.t, F_SIGNAL, self.stop_reason)
            # On exit by any path: output off.
            try:
                rig.safe_state()
            finally:
                self.release_heap()
                if self._stop and self.fault_tick is None:
                    self.safe_tick = tick
                events.emit("stopped", self.t, reason=self.stop_reason or "duration reached", ticks=tick)
                if wd is not None:
                    wd.stopping()  # an orderly stop, not a hang: systemd does not wait out the watchdog
                    wd.close()
        return self.result()

    def result(self) -> LoopResult:
        real = [f for f in self.faults if f["fault"] != FAULT_NAMES[F_SIGNAL]]
        reached = self.fault_tick is not None
        return LoopResult(
            stats=self.stats.summary(),
            faults=real,
            safe_state={
                "reached": reached,
                "ticks_after_detection": (self.safe_tick - self.fault_tick) if reached else None,
            },
            stop_reason=self.stop_reason or ("fault" if real else "duration reached"),
        )

    def quiet_wait(self, at_least_s: float, stop: threading.Event) -> bool:
        """For background threads: wait at least ``at_least_s``, waking just after a tick, when
        the loop has finished its compute and sleeps: their GIL time then never meets a tick.
        Returns stop.is_set() like Event.wait."""
        t0 = self.t0_perf
        if t0 is None:
            return stop.wait(at_least_s)
        p = self.period
        now = time.perf_counter()
        k = math.ceil((now + at_least_s - t0 - self.quiet_offset_s) / p)
        return stop.wait(max(0.0, t0 + k * p + self.quiet_offset_s - now))

    def status(self) -> dict:
        """A snapshot for the status queryable (read from another thread: plain values only)."""
        return {
            "t": self.t,
            "ticks": self.stats.ticks,
            "missed_deadlines": self.stats.missed,
            "armed": self.armed,
            "faults": list(self.faults),
            "pace": self.pace,
            "ref_override": self.ref_override,
            "stop_reason": self.stop_reason,
        }
