"""A NaN estimate is a fault (NaN > limit is False: the comparison must be written the other way)."""

import math

import numpy as np
import pytest

from drivers.interface import S_AGE, S_I, S_STRAIN, S_T, S_V, S_VALID, new_sample
from orca_ctrl.config import config_from_dict
from orca_ctrl.interfaces import N_X, X_EPS, X_T1, X_T2
from orca_ctrl.runtime.safety import Safety

CFG = config_from_dict({})


def _sample(k):
    s = new_sample()
    s[S_T], s[S_VALID], s[S_STRAIN], s[S_AGE], s[S_V], s[S_I] = k * 0.005, 1.0, 0.03, 0.0, 0.5, 2.0
    return s


@pytest.mark.parametrize("slot", [X_T1, X_T2])
def test_nan_temperature_estimate_faults_on_the_first_tick(slot):
    saf = Safety(CFG.safety, u_max=2.0)
    x = np.zeros(N_X)
    x[X_T1] = x[X_T2] = 40.0
    x[X_EPS] = 0.03
    assert saf.check(0.0, _sample(0), x, 0.5, 0, 0.005) == 0
    x[slot] = math.nan
    assert saf.check(0.005, _sample(1), x, 0.5, 0, 0.005) != 0


def test_finite_temperatures_below_the_limits_pass():
    # the limits on the estimates: the true maxima less the estimate margins
    c = CFG.safety
    saf = Safety(c, u_max=2.0)
    x = np.zeros(N_X)
    x[X_T1], x[X_T2], x[X_EPS] = (
        c.max_T1_C - c.T1_estimate_margin_C - 1.0,
        c.max_T2_C - c.T2_estimate_margin_C - 1.0,
        0.03,
    )
    assert all(saf.check(k * 0.005, _sample(k), x, 0.5, 0, 0.005) == 0 for k in range(5))
