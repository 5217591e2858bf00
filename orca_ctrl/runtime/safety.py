"""Safety limits checked every tick (runtime.md "Safety").

Owns the limit checks only; the loop owner acts on a non-zero fault code by calling
``rig.safe_state()`` in the same tick and latching the fault until re-armed.
Checks: sample validity/NaN/out-of-range and staleness (after ``stale_ticks``
consecutive bad samples; per-tick checks in one njit kernel, limits as an array), voltage/current readback and command above the maxima,
estimated T1/T2 above the maxima less their estimate margins, continuous heating too long, estimator
divergence (its ``stats()`` flag, polled at a low rate), missed-deadline streak, a
host stall (a gap between two tick starts above ``max_tick_gap_s``: the output was
left as it was for that long), the supply's V/I readback implausible whatever the
measurement (an open wire draws no current while heating, a short reads a resistance
below ``vi_R_min_ohm``), rig faults (RigFault raised by the rig) and SIGINT/SIGTERM
(flagged by the loop).

Temperatures: ``max_T1_C``/``max_T2_C`` bound the TRUE wire/matrix temperature, but no rig
measures either (the sim rig's truth stays the plant's) -- the check sees the estimate (the
EKF's; the pass-through estimator holds its configured initial temperature, so there it judges
only that, and the heating-time and supply limits are what stop a hot wire).  The estimate may sit below the truth (docs/control.md §6.7), so it faults
strictly above ``max_T1_C - T1_estimate_margin_C`` (likewise T2), a limit computed once.

Boundaries: a maximum is exceeded strictly above its value (``max_T1_C - T1_estimate_margin_C``
itself is allowed), a minimum strictly below it; a streak limit (``stale_ticks``,
``missed_deadline_streak``) faults when the streak reaches it.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

import sim_plant  # noqa: F401  (sets numba's cache folder before numba loads)
from drivers.interface import S_AGE, S_FORCE, S_I, S_STRAIN, S_T, S_V, S_VALID
from orca_ctrl.interfaces import X_T1, X_T2

F_NONE = 0
F_INVALID = 1
F_STALE = 2
F_OVERCURRENT = 3
F_OVERVOLTAGE = 4
F_OVERTEMP_T1 = 5
F_OVERTEMP_T2 = 6
F_HEATING_TIME = 7
F_DIVERGED = 8
F_DEADLINE = 9
F_RIG = 10
F_SIGNAL = 11
F_HOST_STALL = 12
F_VI = 13

FAULT_NAMES = {
    F_INVALID: "invalid_reading",
    F_STALE: "stale",
    F_OVERCURRENT: "overcurrent",
    F_OVERVOLTAGE: "overvoltage",
    F_OVERTEMP_T1: "overtemp_T1",
    F_OVERTEMP_T2: "overtemp_T2",
    F_HEATING_TIME: "heating_time",
    F_DIVERGED: "estimator_diverged",
    F_DEADLINE: "deadline_streak",
    F_RIG: "rig_fault",
    F_SIGNAL: "signal",
    F_HOST_STALL: "host_stall",
    F_VI: "implausible_vi",
}

DIVERGENCE_POLL_TICKS = 20  # stats() builds a dict: poll it ten times a second, not every tick

# which reading the validity check judges: the one the estimator uses (estimator.measurement)
MEASUREMENTS = ("strain", "resistance", "force")
M_STRAIN, M_RESISTANCE, M_FORCE = range(3)


def measurement_of(estimator) -> str | None:
    """The measurement an estimator reads (``settings.measurement`` or ``measurement``), or None."""
    st = getattr(estimator, "settings", None)
    m = getattr(st, "measurement", None) or getattr(estimator, "measurement", None)
    return m if m in MEASUREMENTS else None


class Safety:
    def __init__(
        self,
        cfg,
        drive_current: bool = False,
        u_max: float | None = None,
        measurement: str | None = None,
        period_s: float | None = None,
    ):
        """``cfg``: a SafetyConfig.  ``u_max``: largest command allowed (V or A).
        ``period_s``: the loop period; with ``max_tick_gap_s`` unset the stall limit is
        ``config.DEFAULT_TICK_GAP_S`` or ``TICK_GAP_PERIODS`` periods, whichever is longer.

        ``measurement`` (strain | resistance | force): the reading the validity check
        judges -- strain: S_STRAIN finite and in [strain_min, strain_max]; force: S_FORCE
        finite and in [force_min_N, force_max_N]; resistance: S_V and S_I finite and, while
        heating (command above heating_threshold), S_I >= current_min_A.  None: taken from
        the estimator handed to ``check`` (the measurement it actually uses), strain if it
        names none."""
        if measurement is not None and measurement not in MEASUREMENTS:
            raise ValueError(f"measurement = {measurement!r}: allowed one of {', '.join(MEASUREMENTS)}")
        self.cfg = cfg
        self.measurement_fixed = measurement
        self.measurement = measurement or "strain"
        self._meas_est = None
        self.drive_current = drive_current
        self.u_max = u_max if u_max is not None else (cfg.max_current_A if drive_current else cfg.max_voltage_V)
        thr = cfg.heating_threshold
        # unset: a quarter of the output limit -- above what holds a partly contracted wire, so
        # a held position is not "continuous heating" (config.SafetyConfig.heating_threshold)
        self.heating_threshold = float(thr) if thr is not None else 0.25 * self.u_max
        self.max_tick_gap_s = tick_gap_limit(cfg, period_s)
        self._entry = None  # check_kernel's entry point, bound to one (sample, x) pair
        self._entry_sample = self._entry_x = None
        self.reset()

    def reset(self) -> None:
        c = self.cfg
        # the V/I reading check of the resistance measurement: a command above the configured
        # threshold, or above 0 if unset -- a probe-level or holding command must still draw
        # current (an open wire is caught while holding too), unlike continuous heating, which
        # starts at a quarter of the limit
        thr = c.heating_threshold
        vi_thr = float(thr) if thr is not None else 0.0
        lim = np.array(
            [
                c.strain_min,
                c.strain_max,
                c.stale_s,
                c.stale_ticks,
                c.max_voltage_V,
                c.max_current_A,
                self.u_max,
                1.0 if self.drive_current else 0.0,
                # the limits on the estimates: the true maxima less how far the truth may
                # sit above the estimate
                c.max_T1_C - c.T1_estimate_margin_C,
                c.max_T2_C - c.T2_estimate_margin_C,
                self.heating_threshold,
                c.max_heating_s,
                c.missed_deadline_streak,
                float(MEASUREMENTS.index(self.measurement)),
                c.force_min_N,
                c.force_max_N,
                c.current_min_A,
                vi_thr,
                self.max_tick_gap_s,
                c.vi_R_min_ohm,
                c.vi_window_s,
            ],
            dtype=np.float64,
        )
        # in place once allocated: the compiled tick holds these arrays across a re-arm
        if self.__dict__.get("_lim") is None:
            self._lim = lim
            self._st = np.zeros(N_ST)
        else:
            self._lim[:] = lim
            self._st[:] = 0.0
        self._st[ST_LAST_T] = np.nan
        self.last_code = F_NONE
        self.detail = ""
        self.condition_present = False
        self._latched = F_NONE
        self._ticks = 0

    def clear(self) -> None:
        """Re-arm: forget the latched fault and the streaks."""
        self.reset()

    def rearm_refusal(self, estimator=None) -> str | None:
        """Why a re-arm must be refused now (None: it may go ahead).

        Refused while the latched fault's condition is still present (the last check found
        it again: a hot wire, a stale or implausible reading, a deadline streak), or while
        the estimator still reports divergence (a re-arm does not reset it)."""
        if self._latched != F_NONE and self.condition_present:
            return f"fault condition still present: {FAULT_NAMES.get(self.last_code, self.last_code)}: {self.detail}"
        quick = getattr(estimator, "diverged", None)
        if quick is not None and quick():
            return "fault condition still present: the estimator reports divergence (restart the service)"
        return None

    def active_fault(self) -> int:
        return self._latched

    def _fault(self, code: int, detail: str) -> int:
        self._st[ST_OFF] = 1.0
        self.last_code = code
        self.detail = detail
        self.condition_present = True
        if self._latched == F_NONE:
            self._latched = code
        return code

    def rig_fault(self) -> int:
        return self._fault(F_RIG, "rig fault")

    def check(
        self,
        t: float,
        sample: np.ndarray,
        x: np.ndarray,
        u: float,
        missed_streak: int,
        dt: float,
        estimator=None,
        T_offset: float = 0.0,
    ) -> int:
        """Return a fault code (0: none).  The per-tick checks are one compiled kernel;
        Python only runs to word the detail of a fault and to poll the estimator."""
        self._ticks += 1
        if estimator is not self._meas_est:
            self._follow(estimator)
        # the loop passes the same sample and estimate every tick: for them the kernel's entry
        # point skips numba's type dispatch (its float arguments take any real number; the
        # integer one is converted here, as the entry point would truncate silently)
        if sample is self._entry_sample and x is self._entry_x:
            code = self._entry(sample, x, u, int(missed_streak), dt, T_offset, self._lim, self._st)
        else:
            code = self._bind(sample, x)(
                sample, x, float(u), int(missed_streak), float(dt), float(T_offset), self._lim, self._st
            )
        self.condition_present = False
        if code:
            return self._fault(code, self._describe(code, sample, x, u, missed_streak, T_offset))
        if estimator is not None and self._ticks % DIVERGENCE_POLL_TICKS == 0:
            # an estimator's cheap flag, where it has one, spares building its stats() dict
            # (several µs) on every poll; the dict is built to word a fault
            quick = getattr(estimator, "diverged", None)
            if quick is not None and not quick():
                return F_NONE
            st = getattr(estimator, "stats", None)
            if st is not None:
                s = st()
                if s.get("diverged") or s.get("divergence"):
                    return self._divergence_fault(s)
        return F_NONE

    def compiled_stage(self, estimator) -> tuple[np.ndarray, np.ndarray]:
        """(limits, state) of ``check_kernel`` for the compiled tick (orca_ctrl.tick_kernel),
        which also polls the estimator's divergence flag every DIVERGENCE_POLL_TICKS checks;
        hand the outcome back with :meth:`compiled_done`."""
        if estimator is not self._meas_est:
            self._follow(estimator)
        return self._lim, self._st

    def compiled_done(
        self,
        checks: int,
        code: int,
        sample: np.ndarray,
        x: np.ndarray,
        u: float,
        missed_streak: int,
        T_offset: float,
        estimator=None,
    ) -> int:
        """The compiled tick ran the checks up to ``checks`` in all; ``code``: the last one's
        fault (0: none), worded and latched here exactly as :meth:`check` does."""
        self._ticks = int(checks)
        self.condition_present = False
        if not code:
            return F_NONE
        if code == F_DIVERGED:
            return self._divergence_fault(estimator.stats() if hasattr(estimator, "stats") else {})
        return self._fault(code, self._describe(code, sample, x, u, missed_streak, T_offset))

    def _divergence_fault(self, stats: dict) -> int:
        return self._fault(F_DIVERGED, f"estimator reports divergence: {stats}")

    def _follow(self, estimator) -> None:
        """Judge the reading ``estimator`` uses (unless fixed at construction)."""
        self._meas_est = estimator
        if self.measurement_fixed is None:
            self.measurement = measurement_of(estimator) or "strain"
            self._lim[L_MEAS] = float(MEASUREMENTS.index(self.measurement))

    def _bind(self, sample, x):
        """The check kernel for these arrays: its entry point (remembered) when both are float64
        vectors, else the dispatcher (which type-checks every call)."""
        if all(
            isinstance(a, np.ndarray) and a.dtype == np.float64 and a.ndim == 1 and a.flags.c_contiguous
            for a in (sample, x)
        ):
            from sim_plant.physics.jit import compiled_entry

            self._entry = compiled_entry(check_kernel, sample, x, 0.0, 0, 0.0, 0.0, self._lim, self._st)
            self._entry_sample, self._entry_x = sample, x
            return self._entry
        return check_kernel

    @property
    def checks(self) -> int:
        """Checks run so far (the divergence poll counts them)."""
        return self._ticks

    @property
    def bad_streak(self) -> int:
        return int(self._st[ST_BAD])

    @property
    def heating_s(self) -> float:
        return float(self._st[ST_HEAT])

    def _describe(self, code, sample, x, u, missed_streak, T_offset) -> str:
        c = self.cfg
        if code == F_STALE:
            return f"sample age {sample[S_AGE]:.3f} s > stale_s {c.stale_s} s for {c.stale_ticks} ticks"
        if code == F_INVALID:
            n = f"for at most {c.stale_ticks - 1} ticks"
            if self.measurement == "force":
                return (
                    f"invalid reading: force={float(sample[S_FORCE])!r} N, valid={float(sample[S_VALID])}, "
                    f"allowed range [{self._lim[L_FORCE_MIN]}, {self._lim[L_FORCE_MAX]}] N {n}"
                )
            if self.measurement == "resistance":
                return (
                    f"invalid reading: V={float(sample[S_V])!r} V, I={float(sample[S_I])!r} A, "
                    f"valid={float(sample[S_VALID])}, need finite V and I and I >= "
                    f"{self._lim[L_I_MIN]} A while heating {n}"
                )
            return (
                f"invalid reading: strain={float(sample[S_STRAIN])!r}, valid={float(sample[S_VALID])}, "
                f"allowed range [{c.strain_min}, {c.strain_max}] {n}"
            )
        if code == F_OVERVOLTAGE:
            return f"voltage readback {sample[S_V]:.3f} V or command {u!r} above max_voltage_V {c.max_voltage_V} / limit {self.u_max}"
        if code == F_OVERCURRENT:
            return f"current readback {sample[S_I]:.3f} A or command {u!r} above max_current_A {c.max_current_A} / limit {self.u_max}"
        if code == F_OVERTEMP_T1:
            return (
                f"estimated T1 {x[X_T1] + T_offset:.1f} °C + margin {c.T1_estimate_margin_C} °C > max_T1_C {c.max_T1_C}"
            )
        if code == F_OVERTEMP_T2:
            return (
                f"estimated T2 {x[X_T2] + T_offset:.1f} °C + margin {c.T2_estimate_margin_C} °C > max_T2_C {c.max_T2_C}"
            )
        if code == F_HEATING_TIME:
            return f"heating for {self._st[ST_HEAT]:.1f} s > max_heating_s {c.max_heating_s}"
        if code == F_DEADLINE:
            return f"{missed_streak} missed deadlines in a row >= missed_deadline_streak {c.missed_deadline_streak}"
        if code == F_HOST_STALL:
            return (
                f"host stall: {self._st[ST_GAP]:.3f} s between two ticks > max_tick_gap_s "
                f"{self.max_tick_gap_s:g} s (the output was left as it was meanwhile)"
            )
        if code == F_VI:
            V, I = float(sample[S_V]), float(sample[S_I])
            if I < c.current_min_A:
                return (
                    f"implausible V/I: current {I!r} A below current_min_A {c.current_min_A} A while "
                    f"commanding {u!r} {'A' if self.drive_current else 'V'} (open wire?), V = {V!r} V"
                )
            return (
                f"implausible V/I: resistance V/I = {V / I if I else math.nan:.4g} Ohm below vi_R_min_ohm "
                f"{c.vi_R_min_ohm} Ohm at I = {I!r} A (shorted wire?)"
            )
        return FAULT_NAMES.get(code, str(code))


TICK_GAP_PERIODS = 3.0  # the stall limit never sits below this many loop periods


def tick_gap_limit(cfg, period_s: float | None) -> float:
    """The host-stall limit, s: ``cfg.max_tick_gap_s``, or unset the default (longer of
    ``DEFAULT_TICK_GAP_S`` and TICK_GAP_PERIODS loop periods)."""
    from orca_ctrl.config import DEFAULT_TICK_GAP_S

    if cfg.max_tick_gap_s is not None:
        return float(cfg.max_tick_gap_s)
    return max(DEFAULT_TICK_GAP_S, TICK_GAP_PERIODS * period_s) if period_s else DEFAULT_TICK_GAP_S


# kernel state and limit slots
ST_BAD, ST_HEAT, ST_LAST_T, ST_SAME_T, ST_U_PREV, ST_GAP, ST_OFF, ST_VI_T = range(8)
N_ST = 8
(
    L_STRAIN_MIN,
    L_STRAIN_MAX,
    L_STALE_S,
    L_STALE_TICKS,
    L_MAX_V,
    L_MAX_I,
    L_U_MAX,
    L_DRIVE_I,
    L_MAX_T1,
    L_MAX_T2,
    L_HEAT_THR,
    L_MAX_HEAT,
    L_MISSED,
    L_MEAS,
    L_FORCE_MIN,
    L_FORCE_MAX,
    L_I_MIN,
    L_VI_THR,
    L_MAX_GAP,
    L_VI_R_MIN,
    L_VI_WINDOW,
) = range(21)


@njit(cache=True)
def check_kernel(sample, x, u, missed_streak, dt, T_offset, lim, st):  # pragma: no cover - compiled
    code = _checks(sample, x, u, missed_streak, dt, T_offset, lim, st)
    if code != F_NONE:
        st[ST_OFF] = 1.0  # any fault takes the safe state (until re-armed: reset)
    return code


@njit(cache=True)
def _checks(sample, x, u, missed_streak, dt, T_offset, lim, st):  # pragma: no cover - compiled
    # readings: invalid, NaN, out of range (of the measurement the estimator uses), stale
    # (a streak of stale_ticks makes a fault)
    meas = lim[L_MEAS]
    if meas == M_FORCE:
        y = sample[S_FORCE]
        y_bad = not (y >= lim[L_FORCE_MIN] and y <= lim[L_FORCE_MAX])  # NaN too
    elif meas == M_RESISTANCE:
        V = sample[S_V]
        I = sample[S_I]
        y_bad = not (V == V and I == I and abs(V) < np.inf and abs(I) < np.inf)
        if not y_bad and u > lim[L_VI_THR] and not (I >= lim[L_I_MIN]):
            y_bad = True  # heating, yet too little current for a V/I reading
    else:
        y = sample[S_STRAIN]
        y_bad = not (y >= lim[L_STRAIN_MIN] and y <= lim[L_STRAIN_MAX])  # NaN too
    # V/I plausibility whatever the measurement: heating on this tick and the last (the
    # readback follows the command a tick late), yet no current (open wire); or current
    # through a resistance below vi_R_min_ohm (short).  Unmeasured (NaN) V or I: no check;
    # after a fault (ST_OFF: the output is off whatever the controller asks) no current is
    # expected.
    V = sample[S_V]
    I = sample[S_I]
    vi_bad = False
    if I == I and abs(I) < np.inf:
        vi_thr = lim[L_VI_THR] if meas == M_RESISTANCE else lim[L_HEAT_THR]
        if u > vi_thr and st[ST_U_PREV] > vi_thr and I < lim[L_I_MIN] and st[ST_OFF] == 0.0:
            vi_bad = True
        elif I >= lim[L_I_MIN] and V == V and V < lim[L_VI_R_MIN] * I:
            vi_bad = True
    st[ST_U_PREV] = u
    age = sample[S_AGE]
    ts = sample[S_T]
    if ts == st[ST_LAST_T]:
        st[ST_SAME_T] += 1.0
    else:
        st[ST_SAME_T] = 0.0
        st[ST_LAST_T] = ts
    # stale first: a reading too old is stale whatever else is wrong with it (a frozen
    # instrument also clears its sample's valid flag)
    bad = 0
    if age > lim[L_STALE_S] or (not (age == age) and st[ST_SAME_T] * dt > lim[L_STALE_S]):
        bad = F_STALE
    elif sample[S_VALID] != 1.0 or y_bad:
        bad = F_INVALID
    if bad != 0:
        st[ST_BAD] += 1.0
        if st[ST_BAD] >= lim[L_STALE_TICKS]:
            return bad
    else:
        st[ST_BAD] = 0.0
    # implausible V/I for longer than vi_window_s (longer than the supply's limit-status
    # poll: a trip, which also stops the current, is then reported as the trip)
    if vi_bad and bad == 0:
        st[ST_VI_T] += dt
        if st[ST_VI_T] > lim[L_VI_WINDOW]:
            return F_VI
    else:
        st[ST_VI_T] = 0.0
    # a host stall: the previous tick's output stood for dt (a stopped or starved process)
    st[ST_GAP] = dt
    if dt > lim[L_MAX_GAP]:
        return F_HOST_STALL
    # supply readback and command (NaN command is a fault too)
    if sample[S_V] > lim[L_MAX_V]:
        return F_OVERVOLTAGE
    if sample[S_I] > lim[L_MAX_I]:
        return F_OVERCURRENT
    if not (u <= lim[L_U_MAX]):
        return F_OVERCURRENT if lim[L_DRIVE_I] > 0.0 else F_OVERVOLTAGE
    # estimated temperatures against the true maxima less the estimate margins
    # written as not(x <= lim) so that a NaN estimate faults too (NaN > lim is False)
    if not (x[X_T1] + T_offset <= lim[L_MAX_T1]):
        return F_OVERTEMP_T1
    if not (x[X_T2] + T_offset <= lim[L_MAX_T2]):
        return F_OVERTEMP_T2
    # continuous heating
    if u > lim[L_HEAT_THR]:
        st[ST_HEAT] += dt
        if st[ST_HEAT] > lim[L_MAX_HEAT]:
            return F_HEATING_TIME
    else:
        st[ST_HEAT] = 0.0
    if missed_streak >= lim[L_MISSED]:
        return F_DEADLINE
    return F_NONE
