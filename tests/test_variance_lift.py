"""The variance lift (ekf.joseph_update, ``estimator.P_lift_diag``): a reading's full update is
kept, and a lifted state's variance is raised back to its lift where the update took it below
(process noise added on demand).  Unlike the floor, the state keeps learning: on the SMA filter,
h from a wrong start keeps converging where the floor holds it."""

from __future__ import annotations

import math

import numpy as np
import pytest
from linear_filter import DT, one_direct_reading, reading

from orca_ctrl import ekf as E
from orca_ctrl.estimator import DEFAULT_P_FLOOR, DEFAULT_P_LIFT, EKFSettings, make_estimator, make_linear_filter
from orca_ctrl.interfaces import N_X, X_H, X_SIGMA
from orca_ctrl.validation import ConfigError


def _lifted_step(x, P, H, R, y, lift):
    """The reference in numpy: the textbook update (Joseph form of the optimal gain), then each
    lifted state's variance raised back to its lift."""
    a = P @ H
    s = H @ a + R
    K = a / s
    x = x + K * (y - H @ x)
    IKH = np.eye(N_X) - np.outer(K, H)
    P = IKH @ P @ IKH.T + R * np.outer(K, K)
    for i in range(N_X):
        P[i, i] = max(P[i, i], lift[i])
    return x, P


def test_a_lift_is_the_full_update_with_the_variance_raised_back_and_p_stays_positive_definite():
    rng = np.random.default_rng(7)
    M = rng.normal(size=(N_X, N_X))
    P0 = M @ M.T + np.eye(N_X)
    x0 = rng.normal(size=N_X)
    R = 0.05
    Hs = rng.normal(size=(200, N_X))
    xt = rng.normal(size=N_X)
    ys = Hs @ xt + rng.normal(size=200) * math.sqrt(R)
    # lifts on the two states the readings inform most, at 3x the plain filter's final variance
    Pp = P0.copy()
    for H, y in zip(Hs, ys):
        Pp = _lifted_step(x0, Pp, H, R, y, np.zeros(N_X))[1]
    i, j = np.argsort(np.diag(Pp) / np.diag(P0))[:2]
    lift = np.zeros(N_X)
    lift[i], lift[j] = 3.0 * Pp[i, i], 3.0 * Pp[j, j]
    est = make_linear_filter(np.eye(N_X), np.zeros(N_X), Hs[0], np.zeros(N_X), R, x0, P0, P_lift=lift)
    xr, Pr = x0.copy(), P0.copy()
    lifted = np.zeros(N_X, bool)
    for H, y in zip(Hs, ys):
        est.c[E.C_MP + 1 : E.C_MP + 1 + N_X] = H
        d_before = np.diag(Pr).copy()
        xr, Pr = _lifted_step(xr, Pr, H, R, y, lift)
        est.update(0.0, reading(y), DT)
        np.testing.assert_allclose(est.x, xr, rtol=1e-8, atol=1e-10)
        np.testing.assert_allclose(est.P, Pr, rtol=1e-7, atol=1e-10)
        assert np.all(np.diag(est.P)[lift > 0] >= lift[lift > 0])
        assert np.all(np.linalg.eigvalsh(est.P) > 0.0)
        lifted |= (d_before <= lift * (1 + 1e-12)) & (lift > 0)
    assert lifted[i] and lifted[j]  # both reached their lift and were held at it exactly
    np.testing.assert_allclose(np.diag(est.P)[[i, j]], lift[[i, j]], rtol=1e-12)


@pytest.mark.parametrize("where, raised", [("at", False), ("just below", False), ("just above", True)])
def test_the_lift_at_just_below_and_just_above_the_full_update(where, raised):
    """One scalar state read directly: the full update takes P to P R / (P + R).  A lift at
    that value or just below leaves it; just above, P is raised to the lift.  The estimate moves
    by the full gain in every case (what the floor would cut)."""
    P, R, nu = 2.0, 0.5, 1.3
    after = P * R / (P + R)
    lift_v = {"at": after, "just below": after * (1 - 1e-6), "just above": after * (1 + 1e-6)}[where]
    est = one_direct_reading(P, R, nu, P_lift=lift_v)
    assert est.x[0] == pytest.approx(P / (P + R) * nu, rel=1e-12)
    assert est.P[0, 0] == pytest.approx(lift_v if raised else after, rel=1e-12)
    assert bool(est.P[0, 0] > after * (1 + 1e-9)) is raised  # the two differ by 1e-6


def test_at_its_lift_a_state_keeps_learning_where_at_its_floor_it_is_held():
    """Two correlated states read together, the second at 1 = its floor or its lift: floored it
    never moves, lifted it moves by the gain of a variance of 1 on every reading."""
    H = np.zeros(N_X)
    H[0], H[1] = 1.0, 1.0
    P0 = np.eye(N_X)
    P0[0, 1] = P0[1, 0] = 0.3
    at = np.zeros(N_X)
    at[1] = 1.0
    args = (np.eye(N_X), np.zeros(N_X), H, np.zeros(N_X), 0.2, np.zeros(N_X), P0)
    floored, lifted = make_linear_filter(*args, P_floor=at), make_linear_filter(*args, P_lift=at)
    for y in (0.8, -0.2, 1.5, 0.4):
        P, x = lifted.P.copy(), lifted.x.copy()
        floored.update(0.0, reading(y), DT)
        lifted.update(0.0, reading(y), DT)
        assert floored.x[1] == 0.0
        assert P[1, 1] == pytest.approx(1.0, rel=1e-12)
        assert lifted.x[1] == pytest.approx(x[1] + (P @ H)[1] / (H @ P @ H + 0.2) * (y - H @ x), rel=1e-12)
        assert lifted.x[1] != 0.0 and lifted.P[1, 1] == pytest.approx(1.0, rel=1e-12)


@pytest.mark.parametrize("bad", [-1e-3, float("nan"), float("inf"), 1e9])
def test_a_bad_lift_is_refused_naming_the_field_and_the_state(bad):
    v = [0.0] * N_X
    v[X_SIGMA] = bad
    with pytest.raises((ConfigError, ValueError), match=r"P_lift_diag\[6\] \(sigma\).*allowed range \[0, 1e9\)"):
        EKFSettings(P_lift_diag=tuple(v))
    with pytest.raises((ConfigError, ValueError), match="P_lift_diag"):
        EKFSettings(P_lift_diag=(0.0,) * (N_X - 1))


def test_strain_lifts_h_by_default_no_other_kind_lifts_and_a_lift_reaches_the_workspace():
    h_lifted = (0.0,) * X_H + (0.1,)
    assert DEFAULT_P_LIFT == {"strain": h_lifted, "resistance": (0.0,) * N_X, "force": (0.0,) * N_X}
    # h is lifted, not floored: a floor at or above the lift would hold h as before
    assert DEFAULT_P_FLOOR["strain"][X_H] == 0.0
    for kind, lift in DEFAULT_P_LIFT.items():
        for model in ("lumped", "radial"):  # the radial filter shares the kind's default
            st = {"measurement": kind, "thermal_model": model}
            assert tuple(make_estimator(st).W[E.W_PLIFT, :N_X]) == lift, (kind, model)
    assert np.all(make_estimator({"P_lift_diag": (0.0,) * N_X}).W[E.W_PLIFT] == 0.0)
    lift = (0.0,) * X_SIGMA + (0.5, 0.0)
    assert tuple(make_estimator({"P_lift_diag": lift}).W[E.W_PLIFT, :N_X]) == lift


def test_h_lifted_keeps_converging_from_a_wrong_start_where_its_floor_holds_it():
    """The source protocol from sigma0 180 / h0 5 (the wrong start whose h the floored filter
    ends furthest from): h's variance reaches a floor of 0.1 while h is still 0.76 off, and the
    floor holds it there; lifted to 0.1 in its place (the default), h keeps learning."""
    from orca_ctrl.bench.estimator import H_FLOORED
    from orca_ctrl.scenes.wire_track import run_wire_track

    opts = {"controller": "spi", "delay": 120.0, "activation": 36.0, "period": 120.0, "cycles": 3}
    opts |= {"sigma0_estimate": 180.0, "h0_estimate": 5.0}

    def h_error(run, t):
        m = (run.t > t - 20.0) & (run.t < t)
        return float(np.mean(run.x_hat[m, X_H] - run.truth[m, X_H]))

    floored, lifted = run_wire_track(opts, H_FLOORED), run_wire_track(opts)
    held = [h_error(floored, t) for t in (240.0, 360.0)]
    assert held[0] < -0.7 and held[1] == pytest.approx(held[0], abs=1e-3)
    learnt = [h_error(lifted, t) for t in (240.0, 360.0)]
    assert held[0] < learnt[0] < learnt[1] < 0.0 and learnt[1] > -0.45


def test_the_q_study_s_lifted_candidates_differ_from_their_base_in_h_alone():
    from orca_ctrl.bench import estimator as B

    cand = dict(B.Q_CANDIDATES)
    pairs = (
        ("T1 step 1.25 sd, floor σ 0.25, h 0.32", "… h lifted to 0.1 (not floored)"),
        (
            "… h 0.32, Q_T x 1, 0.3; x 0.1, 0.03 transforming",
            "… h lifted to 0.1, Q_T x 1, 0.3; x 0.1, 0.03 transforming",
        ),
    )
    for base, lifted in pairs:
        a, b = cand[base], cand[lifted]
        assert a["P_floor_diag"][X_H] == 0.1 and a["P_lift_diag"] == (0.0,) * N_X
        assert b["P_floor_diag"] == a["P_floor_diag"][:X_H] + (0.0,)
        assert b["P_lift_diag"] == (0.0,) * X_H + (0.1,)
        assert {k: v for k, v in b.items() if k not in ("P_floor_diag", "P_lift_diag")} == {
            k: v for k, v in a.items() if k not in ("P_floor_diag", "P_lift_diag")
        }
