"""The compiled tick: read -> estimate -> control -> safety -> write -> record in one kernel.

The loop owner (``orca_ctrl.runtime.loop``) calls :func:`run_ticks` for a rig whose read and
advance are compiled kernels (drivers.interface ``LockstepRig``: the ``sim`` rig over a WirePlant) with the compiled
estimator, controller and safety checks -- the default service.  Both paces take it:
``realtime`` one tick per call after the wall-clock wait, ``fast`` a segment of ticks in
virtual time (no wall deadline lies between them).  Why: a tick driven stage by stage
from Python pays ~0.4 µs per compiled call (argument unboxing, ~40 ns an array) and
~0.3 µs of timer calls, which kept the fast pace near 470x real time against the
1 000x asked; the maths of a tick is ~3 µs.

The kernel calls the very kernels the per-stage tick calls (``ekf_update``,
``controller_update``, the safety ``check_kernel``, the sim rig's read and advance,
``record_row``) in the same order with the same arguments, so the two give the same
rows bit for bit (tests/test_tick_kernel.py); only the stage timings differ, taken here
from CLOCK_MONOTONIC -- the clock of ``time.perf_counter`` -- without the Python calls.

A segment ends early after a tick with a fault (the loop words it and goes safe or
records it); zone changes are listed in ``chg`` for the loop to emit as events.  The
GIL is held throughout (no ``nogil``): ring readers and the run log see the loop's
arrays only between calls (``RecordRing.claimed`` covers the rows a call wrote).
"""

from __future__ import annotations

from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

from drivers.interface import (
    IO_AGE,
    IO_N_HIST,
    IO_NAN,
    IO_NOISE_I,
    IO_ORIGIN,
    IO_PERIOD,
    IO_RIGFAULT,
    IO_SAFE,
    IO_STALE,
    IO_STEPS,
    IO_U,
    S_STRAIN,
)
from orca_ctrl.controllers import CS_CZ, controller_update
from orca_ctrl.ekf import K_DIVERGED, W_X, ekf_update
from orca_ctrl.interfaces import CZ_FC
from orca_ctrl.runtime.records import record_row
from orca_ctrl.runtime.safety import DIVERGENCE_POLL_TICKS, F_DIVERGED, F_RIG, check_kernel
from sim_plant.physics.jit import inline_kernel, kernel
from sim_plant.rig import advance_kernel, read_kernel, stale_kernel


@intrinsic
def monotonic_s(typingctx):
    """CLOCK_MONOTONIC in seconds, from compiled code (~20 ns): the clock behind
    ``time.perf_counter`` on Linux, so kernel and Python timings compare directly.
    ``clock_gettime`` is resolved by name when the code is loaded, so it caches.  Linux
    (CLOCK_MONOTONIC = 1, 64-bit timespec): the service's platform; its return code is not
    checked (it cannot fail for a valid clock id and pointer)."""

    def codegen(context, builder, sig, args):
        i32, i64, f64 = ir.IntType(32), ir.IntType(64), ir.DoubleType()
        ts_t = ir.LiteralStructType([i64, i64])  # struct timespec {tv_sec, tv_nsec}
        fn = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(i32, [i32, ts_t.as_pointer()]), "clock_gettime"
        )
        ts = cgutils.alloca_once(builder, ts_t)
        builder.call(fn, [ir.Constant(i32, 1), ts])  # CLOCK_MONOTONIC = 1
        zero = ir.Constant(i32, 0)
        sec = builder.load(builder.gep(ts, [zero, ir.Constant(i32, 0)]))
        nsec = builder.load(builder.gep(ts, [zero, ir.Constant(i32, 1)]))
        return builder.fadd(builder.sitofp(sec, f64), builder.fmul(builder.sitofp(nsec, f64), ir.Constant(f64, 1e-9)))

    return types.float64(), codegen


@kernel
def clock_now():  # pragma: no cover - compiled
    return monotonic_s()


# the loop state handed in and out (``ls``, float64)
L_TICK = 0  # ticks run so far (the next tick's number)
L_START = 1  # clock value at the start of the last tick run
L_DEADLINE = 2  # the deadline of the next tick
L_PREV = 3  # start of the tick before (the measured period is start - prev)
L_T0 = 4  # loop time origin
L_PERIOD = 5
L_U = 6  # the loop's command of the last tick (the estimator's input next tick)
L_ARMED = 7
L_CODE = 8  # safety's last fault code (recorded while disarmed)
L_FAULT = 9  # fault code found in the last tick run (0: none)
L_ZONE = 10  # model zone / controller zone of the last tick (-1: none yet)
L_CZONE = 11
L_SAFETY_TICKS = 12  # safety checks so far (the divergence poll counts them)
L_T_OFFSET = 13  # injected temperature offset for the T1/T2 checks
L_MAX_LATE = 14
L_RING = 15  # ring rows written
L_DONE = 16  # ticks run by this call
L_T = 17  # loop time of the last tick
L_U_CMD = 18  # the controller's output in the last tick (before the safe state zeroed it)
L_N_CHG = 19  # zone changes listed in chg
L_LATE_PREV = 20  # lateness of the last tick run (the next tick's period rule, :func:`tick_period`)
N_L = 21

# a zone change (rows of chg)
C_J, C_T, C_KIND, C_NEW, C_PREV = range(5)
CHG_ZONE = 0
CHG_CONTROLLER_ZONE = 1


@inline_kernel
def is_zone_event(kind, new, prev):
    """Whether a zone change is an event (one rule for both ticks; the loop calls ``py_func``).
    Not a zone's first value; not F_H <-> F_C, the sign of the error under the same gains
    (every few ticks near a held reference, ~26 a second): the row carries it."""
    if prev < 0:
        return False
    return not (kind == CHG_CONTROLLER_ZONE and new <= CZ_FC and prev <= CZ_FC)


@inline_kernel
def tick_period(start, prev, late, late_prev, period):
    """s, the period a tick passes to every stage (one rule for both ticks; the loop calls
    ``py_func``): the measured ``start - prev``, except that a tick on its deadline after a
    tick on its deadline (the virtual clock's ticks) is exactly one ``period`` after it.  The
    difference of two accumulated start times carries their round-off (~1e-16 relative),
    which the plant, stepping its own fixed step, does not have: a filter told that period
    leaves its own model where the transformation amplifies the difference."""
    if late == 0.0 and late_prev == 0.0:
        return period
    return start - prev


@inline_kernel
def _list_change(chg, n_chg, j, t, kind, new, prev):  # pragma: no cover - compiled
    """Row ``n_chg`` of ``chg``: a zone change at tick ``j`` of the segment; returns the count."""
    chg[n_chg, C_J] = j
    chg[n_chg, C_T] = t
    chg[n_chg, C_KIND] = kind
    chg[n_chg, C_NEW] = new
    chg[n_chg, C_PREV] = prev
    return n_chg + 1


@kernel
def run_ticks(n, first_late, first_missed, ls, refs, rec, rig, est, ctl, saf):  # pragma: no cover - compiled
    """Run up to ``n`` ticks from the loop state ``ls`` (L_*); returns the ticks run.

    The state comes as a few tuples of arrays, one per owner: ``rec`` the loop's (sample,
    truth, ring rows, lateness, stage and compute statistics, zone changes), ``rig`` the
    lockstep rig's (drivers.interface IO_* slots, then the read and advance kernels'
    state), ``est`` the filter's ``ekf_update`` arrays, ``ctl`` the controller's (cp, cs),
    ``saf`` the safety limits and state (lim, st).

    The first tick starts at ls[L_START] with lateness ``first_late`` and missed-deadline
    streak ``first_missed`` (the loop's wall or virtual clock decided them); later ticks
    start on their deadline (virtual time).  ``refs[j]``: the reference of tick j.
    ``chg`` (2 n, 5): the zone changes that are events (:func:`is_zone_event`, the rule the
    stage-by-stage tick applies too), one row each (C_*: tick of the segment, t, which zone,
    new, previous); ls[L_N_CHG] counts them.
    """
    sample, truth, ring, lat_arr, stage_arr, comp_arr, chg = rec
    io, rs, drive, plant_dt, model, T, s, q, n_wire, faces, halves, vol, work, pp = rig
    W, S, p, c, k, zs, zp = est
    cp, cs = ctl
    lim, st = saf
    n_chg = 0
    x = W[W_X]
    period = ls[L_PERIOD]
    t0 = ls[L_T0]
    start = ls[L_START]
    deadline = ls[L_DEADLINE]
    prev = ls[L_PREV]
    u_prev = ls[L_U]
    armed = ls[L_ARMED]
    code = ls[L_CODE]
    tick = int(ls[L_TICK])
    zone_prev = int(ls[L_ZONE])
    cz_prev = int(ls[L_CZONE])
    safety_ticks = int(ls[L_SAFETY_TICKS])
    t_offset = ls[L_T_OFFSET]
    written = int(ls[L_RING])
    ring_cap = ring.shape[0]
    stat_cap = lat_arr.shape[0]
    max_late = ls[L_MAX_LATE]
    late = first_late
    missed = first_missed
    noise_i = int(io[IO_NOISE_I])
    n_hist = int(io[IO_N_HIST])
    done = 0
    fault = 0
    t = ls[L_T]
    u_cmd = ls[L_U_CMD]
    late_prev = ls[L_LATE_PREV]
    for j in range(n):
        if j > 0:
            if deadline > start:  # the virtual clock jumps to the deadline
                start = deadline
            late = start - deadline
            missed = 0
        w0 = monotonic_s()
        dt = tick_period(start, prev, late, late_prev, period)
        late_prev = late
        prev = start
        t = start - t0
        # read (the rig's fault hooks as its Python read applies them: a rig fault reads nothing)
        rigfault = io[IO_RIGFAULT] != 0.0
        if rigfault:
            pass
        elif io[IO_STALE] != 0.0:
            stale_kernel(sample, rs, q, io[IO_ORIGIN])
        else:
            read_kernel(sample, s, q, rs, noise_i, io[IO_NAN] != 0.0, io[IO_AGE], n_hist)
            noise_i += 1
        w1 = monotonic_s()
        # estimate
        zone = ekf_update(u_prev, dt, sample, W, S, p, c, k, zs, zp)
        w2 = monotonic_s()
        # control
        ref = refs[j]
        y = sample[S_STRAIN]
        u = controller_update(ref, y, x, zone, dt, cp, cs)
        u_cmd = u
        w3 = monotonic_s()
        # safety (Safety.check: the kernel, then the divergence flag every few ticks)
        if rigfault:
            fault = F_RIG  # no reading to check (the Python tick skips the checks too)
        else:
            safety_ticks += 1
            fault = check_kernel(sample, x, u, missed, dt, t_offset, lim, st)
            if fault == 0 and safety_ticks % DIVERGENCE_POLL_TICKS == 0 and k[K_DIVERGED] != 0.0:
                fault = F_DIVERGED
        if fault != 0:
            code = fault
            if armed != 0.0:
                armed = 0.0  # the safe state, this tick: output off before the write
                io[IO_SAFE] = 1.0
                io[IO_U] = 0.0
        if armed == 0.0:
            u = 0.0
        w4 = monotonic_s()
        # write and advance
        io[IO_U] = 0.0 if io[IO_SAFE] != 0.0 else u
        io[IO_STEPS] += advance_kernel(
            io[IO_U],
            t,
            io[IO_ORIGIN],
            io[IO_PERIOD],
            rs,
            drive,
            plant_dt,
            model,
            T,
            s,
            q,
            n_wire,
            faces,
            halves,
            vol,
            work,
            pp,
        )
        u_prev = u
        w5 = monotonic_s()
        # record
        cz = int(cs[CS_CZ])
        i = tick % stat_cap
        record_row(
            ring,
            written % ring_cap,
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
            zone,
            cz,
            late,
            code if armed == 0.0 else 0.0,
            armed,
            w0,
            w1,
            w2,
            w3,
            w4,
            w5,
        )
        written += 1
        max_late = max(max_late, late)
        w6 = monotonic_s()
        comp_arr[i] = w6 - w0
        stage_arr[i, 5] = w6 - w5
        tick += 1
        deadline += period
        done += 1
        if zone != zone_prev:
            if is_zone_event(CHG_ZONE, zone, zone_prev):
                n_chg = _list_change(chg, n_chg, j, t, CHG_ZONE, zone, zone_prev)
            zone_prev = zone
        if cz != cz_prev:
            if is_zone_event(CHG_CONTROLLER_ZONE, cz, cz_prev):
                n_chg = _list_change(chg, n_chg, j, t, CHG_CONTROLLER_ZONE, cz, cz_prev)
            cz_prev = cz
        if fault != 0:
            break
    ls[L_TICK] = tick
    ls[L_START] = start
    ls[L_DEADLINE] = deadline
    ls[L_PREV] = prev
    ls[L_U] = u_prev
    ls[L_ARMED] = armed
    ls[L_CODE] = code
    ls[L_FAULT] = fault
    ls[L_ZONE] = zone_prev
    ls[L_CZONE] = cz_prev
    ls[L_SAFETY_TICKS] = safety_ticks
    ls[L_MAX_LATE] = max_late
    ls[L_RING] = written
    ls[L_DONE] = done
    ls[L_T] = t
    ls[L_U_CMD] = u_cmd
    ls[L_N_CHG] = n_chg
    ls[L_LATE_PREV] = late_prev
    io[IO_NOISE_I] = noise_i
    return done


@kernel
def segment_times(n, start, deadline, period, t0, out):  # pragma: no cover - compiled
    """The loop times of the next ``n`` ticks as :func:`run_ticks` will compute them
    (the first at ``start``, the others on their deadlines), for the reference."""
    for j in range(n):
        if j > 0 and deadline > start:
            start = deadline
        out[j] = start - t0
        deadline += period
