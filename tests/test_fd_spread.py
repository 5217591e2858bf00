"""T1's Jacobian step in its standard deviations (ekf.fd_columns, estimator.fd_spread_T1): the
step and its direction, the other columns untouched, and the point of it -- a transformation's
start within T1's uncertainty is in the slope before the tick that crosses it."""

from __future__ import annotations

import numpy as np
import pytest

from drivers.interface import S_STRAIN, S_VALID, new_sample
from orca_ctrl import ekf as E
from orca_ctrl.estimator import DEFAULT_FD_SPREAD, EKFSettings, make_estimator
from orca_ctrl.interfaces import N_X, X_T1, X_XI_S, X_XI_T
from orca_ctrl.validation import ConfigError

DT = 0.005


def _jac(est, u, spread):
    W, S = est.W.copy(), est.S.copy()
    er = int(est.c[E.C_EPS_RULE])
    E.fd_jacobian(E.MODEL_SMA, u, 0, E.ZONE_OWN, DT, W, S, est.p, False, er, spread)
    return W[E.W_F : E.W_F + N_X, :N_X].copy(), W[E.W_XB, :N_X].copy()


def _f(est, x, u):
    s = est.S[E.S_PERSIST].copy()
    xo = np.empty(N_X)
    E.f_eval(E.MODEL_SMA, x, u, 0, E.ZONE_OWN, DT, s, est.p, est.W, xo, int(est.c[E.C_EPS_RULE]))
    return xo


def _walk(u_of_t, seconds):
    """The default filter on its own prediction (readings equal to it), states along the way."""
    est = make_estimator({})
    smp = new_sample()
    smp[S_VALID] = 1.0
    out = []
    for j in range(int(seconds / DT)):
        u = u_of_t(j * DT)
        out.append((est.W.copy(), est.S.copy(), u))
        smp[S_STRAIN] = _f(est, est.x.copy(), u)[4]
        est.update(u, smp, DT)
    return est, out


@pytest.mark.parametrize("u, sign", [(6.0, 1.0), (0.0, -1.0)])
def test_the_t1_column_is_the_divided_difference_over_spread_sds_the_way_t1_moves(u, sign):
    est, states = _walk(lambda t: 6.0 if t < 3.0 else 0.0, 3.5 if u == 0.0 else 1.0)
    est.W[:], est.S[:] = states[-1][0], states[-1][1]
    k = 1.25
    F, xb = _jac(est, u, k)
    F0, _ = _jac(est, u, 0.0)
    x = est.x.copy()
    assert np.sign(xb[X_T1] - x[X_T1]) == sign  # heating, then cooling
    d = sign * max(est.W[E.W_FD, X_T1], k * np.sqrt(est.P[X_T1, X_T1]))
    assert abs(d) > 10 * est.W[E.W_FD, X_T1]  # the spread, not the fixed step, here
    xp = x.copy()
    xp[X_T1] += d
    np.testing.assert_array_equal(F[:, X_T1], (_f(est, xp, u) - _f(est, x, u)) / d)
    others = [j for j in range(N_X) if j != X_T1]
    np.testing.assert_array_equal(F[:, others], F0[:, others])


def test_a_small_uncertainty_keeps_the_fixed_step():
    est = make_estimator({})
    est.W[E.W_P + X_T1, X_T1] = 1e-9  # sd 3e-5 degC: 1.25 sd is below the 1e-3 degC step
    F, _ = _jac(est, 6.0, 1.25)
    F0, _ = _jac(est, 6.0, 0.0)
    np.testing.assert_array_equal(F, F0)


def test_the_spread_sees_the_start_of_the_transformation_before_the_tick_that_crosses_it():
    """Heating slowly from cold (1 V: T1 rises 0.026 degC a tick, its sd about 0.3 degC): on the
    20 ticks before the filter's own prediction starts to transform, the fixed step's fractions
    do not depend on T1, the spread step's do."""
    est, states = _walk(lambda t: 1.0, 6.0)
    xi = np.array([w[E.W_X, X_XI_S] + w[E.W_X, X_XI_T] for w, _, _ in states])
    start = int(np.flatnonzero(np.abs(np.diff(xi)) > 0)[0])  # the first step that transforms
    ahead = 0
    for j in range(max(0, start - 20), start):
        est.W[:], est.S[:] = states[j][0], states[j][1]
        F, _ = _jac(est, 1.0, 1.25)
        F0, _ = _jac(est, 1.0, 0.0)
        assert F0[X_XI_S, X_T1] == 0.0 and F0[X_XI_T, X_T1] == 0.0
        ahead += F[X_XI_S, X_T1] < 0.0  # heating detwinned martensite: xi_S falls as T1 rises
    assert ahead == 20, ahead


def test_the_setting_per_kind_and_its_range():
    assert DEFAULT_FD_SPREAD == {"strain": 1.25, "resistance": 0.0, "force": 0.0}
    assert make_estimator({}).c[E.C_FD_SPREAD] == 1.25
    assert make_estimator({"measurement": "resistance"}).c[E.C_FD_SPREAD] == 0.0
    assert make_estimator({"fd_spread_T1": 0.0}).c[E.C_FD_SPREAD] == 0.0
    for ok in (0.0, 3.0):
        assert EKFSettings(fd_spread_T1=ok).fd_spread_T1 == ok
    for bad in (-0.01, 3.01):
        with pytest.raises((ConfigError, ValueError), match="fd_spread_T1"):
            EKFSettings(fd_spread_T1=bad)
