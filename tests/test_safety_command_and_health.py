"""The safety check's command limit at, just below and just above u_max and for a NaN command
(a NaN compares false with every bound: the limit must be written so that NaN faults), in both
drives; and the filter's health flag read directly: no fault before the poll tick, the
divergence fault at it and latched, none with a healthy filter."""

from __future__ import annotations

import math

import numpy as np

from drivers.interface import S_AGE, S_I, S_STRAIN, S_T, S_V, S_VALID, new_sample
from orca_ctrl.config import SafetyConfig
from orca_ctrl.runtime.safety import DIVERGENCE_POLL_TICKS, F_DIVERGED, F_NONE, F_OVERCURRENT, F_OVERVOLTAGE, Safety

DT = 0.005
CFG = dict(stale_ticks=1, heating_threshold=0.5, max_voltage_V=5.0, max_current_A=10.0, max_tick_gap_s=0.25)


def _sample():
    smp = new_sample()
    smp[S_T], smp[S_VALID], smp[S_STRAIN], smp[S_AGE], smp[S_V], smp[S_I] = 1.0, 1.0, 0.03, 0.0, 1.0, 3.0
    return smp


def _x():
    return np.full(8, 40.0)


def test_command_limit_at_below_above_and_nan():
    for drive_current, code in ((False, F_OVERVOLTAGE), (True, F_OVERCURRENT)):
        for u, want in (
            (2.0, F_NONE),
            (np.nextafter(2.0, -np.inf), F_NONE),
            (np.nextafter(2.0, np.inf), code),
            (math.nan, code),
        ):
            s = Safety(SafetyConfig(**CFG), u_max=2.0, drive_current=drive_current)
            assert s.check(1.0, _sample(), _x(), u, 0, DT) == want, (drive_current, u)


class _Est:
    def __init__(self, flag):
        self.flag = flag

    def diverged(self):
        return self.flag

    def stats(self):
        return {"diverged": self.flag}


def test_divergence_faults_at_the_poll_tick_and_only_then():
    for flag in (False, True):
        s = Safety(SafetyConfig(**CFG), u_max=2.0)
        est = _Est(flag)
        smp, x = _sample(), _x()
        codes = [s.check(k * DT, smp, x, 0.1, 0, DT, est) for k in range(1, DIVERGENCE_POLL_TICKS + 1)]
        assert codes[:-1] == [F_NONE] * (DIVERGENCE_POLL_TICKS - 1)
        assert codes[-1] == (F_DIVERGED if flag else F_NONE), flag
        if flag:
            assert s.active_fault() == F_DIVERGED
