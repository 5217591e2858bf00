"""The filter's process noise shaped by the transformation (``estimator.Q_diag_transforming``,
DEFAULT_Q_TRANSFORMING; ekf.q_row): a step in which the predicted fractions move takes
``Q_diag_transforming``, a still step ``Q_diag`` -- in the linearised and the unscented
prediction, every tick, checked from one covariance by two filters that differ in that row
alone; which Q each setting gives; and the range of the new field."""

from __future__ import annotations

import numpy as np
import pytest

from drivers.interface import S_VALID, new_sample
from orca_ctrl import ekf as E
from orca_ctrl.estimator import (
    DEFAULT_Q,
    DEFAULT_Q_TRANSFORMING,
    Q_STRAIN_UNSHAPED,
    RADIAL_Q,
    make_estimator,
)
from orca_ctrl.interfaces import N_X, X_XI_S, X_XI_T

Q_STILL = (1e-3, 1e-4, 1e-9, 1e-9, 1e-10, 1e-12, 1e-6, 1e-7)
Q_MOVING = tuple(3.0 * q for q in Q_STILL)


def _pair(predict):
    base = {"Q_diag": Q_STILL, "predict": predict}
    return make_estimator(base), make_estimator({**base, "Q_diag_transforming": Q_MOVING})


@pytest.mark.parametrize("predict", ["ekf", "ukf"])
def test_a_step_that_moves_the_fractions_takes_the_transforming_q_and_a_still_step_the_other(predict):
    """Open loop (no reading, no bounds: the prediction alone), 2 V until the wire has transformed and
    cooling after: every tick both filters start from the same workspace; their covariances then
    differ by (Q_MOVING - Q_STILL) dt/DT_Q on the diagonal exactly where the step moved the
    fractions, and not at all elsewhere."""
    a, b = _pair(predict)
    for est in (a, b):  # the estimate after a tick without a reading is then the prediction itself
        est.c[E.C_BOUNDS] = 0.0  # (the bounds may clip a predicted fraction back)
    smp = new_sample()
    smp[S_VALID] = 0.0
    dt = 0.005
    moved = still = 0
    extra = (np.array(Q_MOVING) - np.array(Q_STILL)) * (dt / E.DT_Q)
    for i in range(1600):
        u = 2.0 if i < 800 else 0.0
        own = b.W[E.W_QX].copy()  # b's one difference, kept
        for src, dst in ((a.W, b.W), (a.S, b.S), (a.k, b.k), (a.zs, b.zs)):
            dst[:] = src
        b.W[E.W_QX] = own
        xi = a.x[X_XI_S] + a.x[X_XI_T]
        a.update(u, smp, dt)
        b.update(u, smp, dt)
        np.testing.assert_array_equal(a.x, b.x)  # the noise enters the covariance only
        d = b.P - a.P
        if a.x[X_XI_S] + a.x[X_XI_T] != xi:
            moved += 1
            # to round-off of P's own entries (sigma's variance is 400 MPa^2 beside 2e-6)
            ulp = 4.0 * np.finfo(float).eps * np.abs(np.diag(a.P))
            assert np.all(np.abs(np.diag(d) - extra) <= 1e-12 * extra + ulp), (i, np.diag(d), extra)
            np.testing.assert_array_equal(d - np.diag(np.diag(d)), 0.0)
        else:
            still += 1
            np.testing.assert_array_equal(d, 0.0)
    assert moved > 20 and still > 20, (moved, still)  # both kinds of step were met


def test_which_q_each_setting_gives():
    def rows(ov):
        est = make_estimator(ov)
        return tuple(est.W[E.W_Q, :N_X]), tuple(est.W[E.W_QX, :N_X])

    # unset, lumped on strain: the default pair, shaped (T1 a tenth, T2 3 % of the one Q where the
    # fractions move, T2 30 % where they are still)
    assert rows({}) == (DEFAULT_Q["strain"], DEFAULT_Q_TRANSFORMING["strain"])
    still, moving = np.array(rows({})[0]), np.array(rows({})[1])
    one = np.array(Q_STRAIN_UNSHAPED)
    np.testing.assert_allclose(still / np.where(one > 0, one, 1.0), [1, 0.3, 1, 1, 1, 1, 0, 0], rtol=1e-12)
    np.testing.assert_allclose(moving / np.where(one > 0, one, 1.0), [0.1, 0.03, 1, 1, 1, 1, 0, 0], rtol=1e-12)
    assert still[6] == still[7] == moving[6] == moving[7] == 0.0  # sigma, h: constants of the rig
    # the radial filter keeps one Q on strain
    assert rows({"thermal_model": "radial"}) == (RADIAL_Q["strain"], RADIAL_Q["strain"]) == (Q_STRAIN_UNSHAPED,) * 2
    # a Q given alone is the Q of every step; the transforming one alone leaves the still default
    assert rows({"Q_diag": Q_STILL}) == (Q_STILL, Q_STILL)
    assert rows({"Q_diag_transforming": Q_MOVING}) == (DEFAULT_Q["strain"], Q_MOVING)
    assert rows({"Q_diag": Q_STILL, "Q_diag_transforming": Q_MOVING}) == (Q_STILL, Q_MOVING)
    # the other readings: one Q, lumped or radial
    for kind in ("resistance", "force"):
        for thermal in ("lumped", "radial"):
            assert rows({"measurement": kind, "thermal_model": thermal}) == (DEFAULT_Q[kind], DEFAULT_Q[kind])


@pytest.mark.parametrize("i", range(N_X))
def test_the_transforming_q_range_names_the_field_and_the_state(i):
    from orca_ctrl.interfaces import STATE_NAMES

    for ok in (0.0, float(np.nextafter(1e9, 0.0))):
        q = list(Q_STILL)
        q[i] = ok
        make_estimator({"Q_diag_transforming": tuple(q)})
    for bad in (-1e-12, 1e9, float("nan"), float("inf")):
        q = list(Q_STILL)
        q[i] = bad
        with pytest.raises(
            ValueError, match=rf"Q_diag_transforming\[{i}\] \({STATE_NAMES[i]}\).*allowed range \[0, 1e9\)"
        ):
            make_estimator({"Q_diag_transforming": tuple(q)})


def test_the_transforming_q_has_one_value_per_state():
    for n in (N_X - 1, N_X + 1):
        with pytest.raises(ValueError, match="Q_diag_transforming"):
            make_estimator({"Q_diag_transforming": (1e-3,) * n})
