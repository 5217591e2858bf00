"""Every safety limit at, just below and just above its value (np.nextafter).

A maximum faults strictly above its value, a minimum strictly below, a streak when it
reaches its count (safety.py's module doc).  A limit moved by one ulp in the kernel
(``>=`` for ``>``) fails here."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drivers.interface import S_AGE, S_FORCE, S_I, S_STRAIN, S_T, S_V, S_VALID, new_sample
from orca_ctrl.config import SafetyConfig
from orca_ctrl.interfaces import X_T1, X_T2
from orca_ctrl.runtime.safety import (
    F_DEADLINE,
    F_HEATING_TIME,
    F_HOST_STALL,
    F_INVALID,
    F_NONE,
    F_OVERCURRENT,
    F_OVERTEMP_T1,
    F_OVERTEMP_T2,
    F_OVERVOLTAGE,
    F_STALE,
    F_VI,
    ST_HEAT,
    ST_U_PREV,
    ST_VI_T,
    Safety,
)

DT = 0.005
# stale_ticks = 1: one reading decides; the continuous-heating threshold set so u = 0.1 is idle
CFG = dict(
    stale_ticks=1,
    heating_threshold=0.5,
    max_T1_C=120.0,
    max_T2_C=90.0,
    T1_estimate_margin_C=10.0,
    T2_estimate_margin_C=10.0,
    max_voltage_V=5.0,
    max_current_A=10.0,
    strain_min=-0.01,
    strain_max=0.09,
    force_min_N=-2.0,
    force_max_N=5.0,
    stale_s=0.05,
    max_heating_s=600.0,
    missed_deadline_streak=20,
    current_min_A=0.05,
    vi_R_min_ohm=0.01,
    max_tick_gap_s=0.25,
    vi_window_s=0.0,
)  # V/I: the second heating tick decides


def check(value, setter, measurement="strain", u=0.1, missed=0, dt=DT, u_max=2.0, pre=None, VI=(1.0, 3.0), **cfg_kw):
    s = Safety(SafetyConfig(**{**CFG, **cfg_kw}), u_max=u_max, measurement=measurement)
    smp = new_sample()
    smp[S_T], smp[S_VALID], smp[S_STRAIN], smp[S_FORCE], smp[S_AGE] = 1.0, 1.0, 0.03, 0.5, 0.0
    smp[S_V], smp[S_I] = VI  # default 0.33 Ohm, as the default wire
    x = np.full(8, 0.0)
    x[X_T1] = x[X_T2] = 40.0
    if pre is not None:
        pre(s)
    u = setter(smp, x, value, u)
    return s.check(1.0, smp, x, u, missed, dt if setter is not set_dt else value)


def set_slot(slot):
    def f(smp, x, v, u):
        smp[slot] = v
        return u

    return f


def set_x(slot):
    def f(smp, x, v, u):
        x[slot] = v
        return u

    return f


def set_u(smp, x, v, u):
    return v


def set_dt(smp, x, v, u):
    return u


# (limit field, value, setter, direction (+1: a maximum, -1: a minimum), code, measurement)
LIMITS = [
    ("strain_max", 0.09, set_slot(S_STRAIN), +1, F_INVALID, "strain"),
    ("strain_min", -0.01, set_slot(S_STRAIN), -1, F_INVALID, "strain"),
    ("force_max_N", 5.0, set_slot(S_FORCE), +1, F_INVALID, "force"),
    ("force_min_N", -2.0, set_slot(S_FORCE), -1, F_INVALID, "force"),
    ("stale_s", 0.05, set_slot(S_AGE), +1, F_STALE, "strain"),
    ("max_voltage_V", 5.0, set_slot(S_V), +1, F_OVERVOLTAGE, "strain"),
    ("max_current_A", 10.0, set_slot(S_I), +1, F_OVERCURRENT, "strain"),
    ("u_max", 2.0, set_u, +1, F_OVERVOLTAGE, "strain"),
    # the temperature maxima bound the true temperatures: the estimate's limit is max - margin
    ("max_T1_C - T1_estimate_margin_C", 110.0, set_x(X_T1), +1, F_OVERTEMP_T1, "strain"),
    ("max_T2_C - T2_estimate_margin_C", 80.0, set_x(X_T2), +1, F_OVERTEMP_T2, "strain"),
    ("max_tick_gap_s", 0.25, set_dt, +1, F_HOST_STALL, "strain"),
]


@pytest.mark.parametrize("field,value,setter,direction,code,meas", LIMITS, ids=[r[0] for r in LIMITS])
def test_limit_at_below_and_above(field, value, setter, direction, code, meas):
    inside = np.nextafter(value, -direction * np.inf)
    outside = np.nextafter(value, direction * np.inf)
    kw = {} if setter is set_u else {"u": 0.1}
    assert check(value, setter, meas, **kw) == F_NONE, f"{field} at its value must pass"
    assert check(inside, setter, meas, **kw) == F_NONE, f"{field} just inside must pass"
    assert check(outside, setter, meas, **kw) == code, f"{field} just beyond must fault"


def test_the_T1_limit_includes_the_offset_the_loop_adds():
    s = Safety(SafetyConfig(**CFG), u_max=2.0)
    smp = new_sample()
    smp[S_T], smp[S_VALID], smp[S_STRAIN], smp[S_AGE], smp[S_V], smp[S_I] = 1.0, 1.0, 0.03, 0.0, 0.1, 0.3
    x = np.full(8, 40.0)
    x[X_T1], x[X_T2] = 20.0, -20.0
    assert s.check(1.0, smp, x, 0.1, 0, DT, None, 90.0) == F_NONE  # 110 at the limit on the estimate
    assert s.check(1.0, smp, x, 0.1, 0, DT, None, np.nextafter(90.0, np.inf)) == F_OVERTEMP_T1


@pytest.mark.parametrize(
    "field,count,code,kw",
    [
        ("missed_deadline_streak", 20, F_DEADLINE, {}),
        ("stale_ticks", 3, F_STALE, {}),
    ],
)
def test_streak_limits_fault_when_the_streak_reaches_the_count(field, count, code, kw):
    if field == "missed_deadline_streak":
        for n, want in ((count - 1, F_NONE), (count, code), (count + 1, code)):
            s = Safety(SafetyConfig(**CFG), u_max=2.0)
            smp = new_sample()
            smp[S_T], smp[S_VALID], smp[S_STRAIN], smp[S_AGE], smp[S_V], smp[S_I] = 1.0, 1.0, 0.03, 0.0, 0.1, 0.3
            assert s.check(1.0, smp, np.full(8, 40.0), 0.1, n, DT) == want, n
        return
    s = Safety(SafetyConfig(**{**CFG, "stale_ticks": count}), u_max=2.0)
    smp = new_sample()
    smp[S_VALID], smp[S_STRAIN], smp[S_V], smp[S_I] = 1.0, 0.03, 0.1, 0.3
    codes = []
    for k in range(count + 1):
        smp[S_T], smp[S_AGE] = k * DT, 1.0  # stale every tick
        codes.append(s.check(k * DT, smp, np.full(8, 40.0), 0.1, 0, DT))
    assert codes[: count - 1] == [F_NONE] * (count - 1) and codes[count - 1] == code


def heat_preset(h):
    def pre(s):
        s._st[ST_HEAT] = h

    return pre


def test_max_heating_s_at_below_and_above():
    # dt = 0: the preset heating time is the one compared
    lim = 600.0
    for h, want in ((lim, F_NONE), (np.nextafter(lim, -np.inf), F_NONE), (np.nextafter(lim, np.inf), F_HEATING_TIME)):
        assert check(1.0, set_u, dt=0.0, pre=heat_preset(h)) == want, h


def test_heating_threshold_at_below_and_above():
    # heating time already at the maximum: a command counted as heating faults at once
    lim = 600.0
    thr = 0.5
    for u, want in ((thr, F_NONE), (np.nextafter(thr, -np.inf), F_NONE), (np.nextafter(thr, np.inf), F_HEATING_TIME)):
        assert check(u, set_u, dt=1e-9, pre=heat_preset(lim)) == want, u


def two_ticks(safety, smp, u, V, I):
    x = np.full(8, 40.0)
    smp[S_V], smp[S_I] = V, I
    smp[S_T] = 0.0
    safety.check(0.0, smp, x, u, 0, DT)
    smp[S_T] = DT
    return safety.check(DT, smp, x, u, 0, DT)


@pytest.mark.parametrize("meas", ["strain", "force"])
def test_current_min_A_while_heating_whatever_the_measurement(meas):
    lim = 0.05
    for I, want in ((lim, F_NONE), (np.nextafter(lim, np.inf), F_NONE), (np.nextafter(lim, -np.inf), F_VI)):
        s = Safety(SafetyConfig(**CFG), u_max=2.0, measurement=meas)
        smp = new_sample()
        smp[S_VALID], smp[S_STRAIN], smp[S_FORCE], smp[S_AGE] = 1.0, 0.03, 0.5, 0.0
        assert two_ticks(s, smp, 2.0, 1e-3, I) == want, I
    # not heating (at the threshold): no current expected
    s = Safety(SafetyConfig(**CFG), u_max=2.0, measurement=meas)
    assert two_ticks(s, smp, 0.5, 0.0, 0.0) == F_NONE
    s = Safety(SafetyConfig(**CFG), u_max=2.0, measurement=meas)
    assert two_ticks(s, smp, np.nextafter(0.5, np.inf), 0.0, 0.0) == F_VI and "open wire" in s.detail


def test_vi_R_min_ohm_at_below_and_above():
    lim = 0.01
    I = 2.0
    for R, want in ((lim, F_NONE), (np.nextafter(lim, np.inf), F_NONE), (np.nextafter(lim, -np.inf), F_VI)):
        s = Safety(SafetyConfig(**CFG), u_max=2.0)
        smp = new_sample()
        smp[S_VALID], smp[S_STRAIN], smp[S_AGE] = 1.0, 0.03, 0.0
        code = two_ticks(s, smp, 1.0, R * I, I)
        if want == F_NONE:
            assert code == F_NONE, R
        else:
            assert code == F_VI and "shorted" in s.detail, R


def test_vi_window_s_at_below_and_above():
    w = 0.25

    def pre(h):
        def f(s):
            s._st[ST_U_PREV], s._st[ST_VI_T] = 2.0, h

        return f

    for h, want in ((w, F_NONE), (np.nextafter(w, -np.inf), F_NONE), (np.nextafter(w, np.inf), F_VI)):
        code = check(2.0, set_u, dt=0.0, pre=pre(h), VI=(1.0, 0.0), vi_window_s=w)  # heating, no current
        assert code == want, h


def test_unmeasured_vi_is_not_judged():
    s = Safety(SafetyConfig(**CFG), u_max=2.0)
    smp = new_sample()
    smp[S_VALID], smp[S_STRAIN], smp[S_AGE] = 1.0, 0.03, 0.0
    assert two_ticks(s, smp, 2.0, math.nan, math.nan) == F_NONE


def test_no_open_wire_fault_after_the_safe_state():
    # after any fault the output is off whatever the controller asks: no current is expected
    s = Safety(SafetyConfig(**CFG), u_max=2.0)
    smp = new_sample()
    smp[S_VALID], smp[S_STRAIN], smp[S_AGE], smp[S_T] = 1.0, 0.03, 0.0, 0.0
    x = np.full(8, 40.0)
    x[X_T1] = 200.0
    assert s.check(0.0, smp, x, 1.0, 0, DT) == F_OVERTEMP_T1
    x[X_T1] = 40.0
    assert two_ticks(s, smp, 2.0, 0.0, 0.0) == F_NONE
