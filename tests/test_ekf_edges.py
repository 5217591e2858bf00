"""The filter kernels' limits at, just below and just above their value, and the branches the
scenes never reach: the process noise's scaling with the period, the innovation gate, the
health flag's bounds and its covariance scan, the state bounds, and each reading's defaults
reaching the kernel."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drivers.interface import S_FORCE, S_VALID, new_sample
from orca_ctrl import ekf as E
from orca_ctrl.estimator import DEFAULT_P_FLOOR, DEFAULT_Q, make_estimator, make_linear_filter
from orca_ctrl.interfaces import N_X, X_H, X_SIGMA, X_XI_S, X_XI_T

I = np.eye(N_X)
Z = np.zeros(N_X)


def _sample(y: float | None) -> np.ndarray:
    smp = new_sample()
    smp[S_VALID] = 0.0 if y is None else 1.0
    if y is not None:
        smp[S_FORCE] = y
    return smp


@pytest.mark.parametrize("dt", [0.0025, 0.005, 0.02])
def test_a_predict_adds_the_process_noise_in_proportion_to_the_period(dt):
    """Q is given per 5 ms (DT_Q): a random walk's variance grows with time, so a 20 ms period
    adds 4 Q and a 2.5 ms one Q / 2."""
    est = make_linear_filter(I, Z, I[0], np.full(N_X, 1e-3), 0.1, Z, I)
    est.update(0.0, _sample(None), dt)  # no reading: the predict alone
    np.testing.assert_allclose(np.diag(est.P), 1.0 + 1e-3 * dt / E.DT_Q, rtol=1e-12)


def _gate_filter():
    # S = P00 + R = 0.75 + 0.25 = 1 exactly: the NIS is the innovation squared
    P0 = I.copy()
    P0[0, 0] = 0.75
    return make_linear_filter(I, Z, I[0], Z, 0.25, Z, P0, gate=25.0)


@pytest.mark.parametrize(
    "y, folded",
    [(np.nextafter(5.0, 0.0), True), (5.0, True), (np.nextafter(5.0, np.inf), False)],
    ids=["below", "at", "above"],
)
def test_a_reading_at_the_gate_is_folded_in_and_one_above_it_is_gated(y, folded):
    est = _gate_filter()
    est.update(0.0, _sample(float(y)), 0.005)
    st = est.stats()
    assert est.k[E.K_NIS] == pytest.approx(y * y, rel=1e-15)
    assert (st["corrected"], st["gated"]) == ((1, 0) if folded else (0, 1))


@pytest.mark.parametrize("offset, trips", [(-1, False), (0, False), (1, True)], ids=["below", "at", "above"])
def test_the_nis_bound_trips_strictly_above_its_value(offset, trips):
    est = make_estimator({})
    b = est.c[E.C_NIS_DIVERGE]
    est.k[E.K_NIS_AVG] = {-1: np.nextafter(b, 0.0), 0: b, 1: np.nextafter(b, np.inf)}[offset]
    E.health(est.W, est.c, est.k)
    assert bool(est.k[E.K_DIVERGED]) is trips


@pytest.mark.parametrize("variance, trips", [(-1e-300, True), (0.0, True), (1e-300, False)])
def test_a_variance_that_is_not_positive_trips_the_health_flag(variance, trips):
    est = make_estimator({})
    est.P[3, 3] = variance
    E.health(est.W, est.c, est.k)
    assert bool(est.k[E.K_DIVERGED]) is trips
    if trips:
        assert est.stats()["diverged_cause"].startswith("non-finite state or covariance")


@pytest.mark.parametrize("i, j", [(0, 3), (7, 6), (2, 2)])
@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_a_non_finite_covariance_entry_anywhere_trips_the_health_flag(i, j, bad):
    est = make_estimator({})
    est.P[i, j] = est.P[j, i] = bad
    E.health(est.W, est.c, est.k)
    assert est.stats()["diverged"]


@pytest.mark.parametrize(
    "state, value, bounded, hit",
    [
        (X_H, -1.0, None, True),  # raised to the floor
        (X_H, 0.1, 0.1, False),  # at it: untouched
        (X_H, 0.2, 0.2, False),
        (X_SIGMA, -1e-9, 0.0, True),
        (X_SIGMA, 0.0, 0.0, False),
        (X_XI_S, 1.0 + 1e-12, 1.0, True),
        (X_XI_S, -1e-12, 0.0, True),
        (X_XI_T, -1e-12, 0.0, True),
    ],
)
def test_each_state_bound_holds_its_own_state_and_is_counted(state, value, bounded, hit):
    est = make_estimator({})
    x = est.x
    # xi_T 0: xi_S's upper bound then holds xi_S alone (their sum's bound is the next test)
    x[X_H], x[X_SIGMA], x[X_XI_S], x[X_XI_T] = 15.0, 200.0, 0.3, 0.0
    assert est.c[E.C_H_MIN] == 0.1  # the schema's h floor (W/(m^2 K))
    before = x.copy()
    x[state] = value
    E.apply_bounds(x, est.c, est.k)
    assert x[state] == (est.c[E.C_H_MIN] if bounded is None else bounded)
    others = [i for i in range(N_X) if i != state]
    np.testing.assert_array_equal(x[others], before[others])
    assert est.k[E.K_BOUND_HITS] == (1.0 if hit else 0.0)


def test_xi_T_is_bounded_by_what_xi_S_leaves():
    est = make_estimator({})
    x = est.x
    x[X_XI_S], x[X_XI_T] = 0.7, 0.3 + 1e-9
    E.apply_bounds(x, est.c, est.k)
    assert x[X_XI_T] == pytest.approx(0.3, abs=1e-15) and est.k[E.K_BOUND_HITS] == 1.0


@pytest.mark.parametrize("kind", ["strain", "resistance", "force"])
def test_each_reading_gets_its_own_default_process_noise_and_floor(kind):
    est = make_estimator({"measurement": kind})
    assert tuple(est.W[E.W_Q, :N_X]) == DEFAULT_Q[kind]
    assert tuple(est.W[E.W_PMIN, :N_X]) == DEFAULT_P_FLOOR[kind]


def test_a_reading_range_of_zero_width_is_refused_naming_both_ends():
    # strain's default y_max is 0.09: one end set to the other's default is an empty range
    with pytest.raises(ValueError, match="must be below y_max"):
        make_estimator({"y_min": 0.09})
    make_estimator({"y_min": float(np.nextafter(0.09, 0.0))})  # just below: accepted
