"""The variance floor (ekf.joseph_update, ``estimator.P_floor_diag``): a reading lowers a
floored state's variance to the floor and no further, by the share of the gain that leaves it
exactly there; the covariance stays the exact covariance of that reduced-gain estimator; the
other states keep their full gain; at the floor the state is held (a consider state).  And on
the SMA filter: sigma and h learnt down to their floor, then held, over the default scene."""

from __future__ import annotations

import math

import numpy as np
import pytest
from linear_filter import DT, one_direct_reading, reading

from orca_ctrl import ekf as E
from orca_ctrl.estimator import (
    CONSISTENT_P_FLOOR,
    DEFAULT_P_FLOOR,
    DEFAULT_Q,
    DEFAULT_Q_TRANSFORMING,
    Q_STRAIN_UNSHAPED,
    RADIAL_Q,
    EKFSettings,
    make_linear_filter,
)
from orca_ctrl.interfaces import N_X, X_H, X_SIGMA
from orca_ctrl.validation import ConfigError


def _case(seed: int = 5):
    """Constants (F = I, Q = 0) read through one linear combination: every state correlated."""
    rng = np.random.default_rng(seed)
    H = rng.normal(size=N_X)
    M = rng.normal(size=(N_X, N_X))
    P0 = M @ M.T + np.eye(N_X)
    x0 = rng.normal(size=N_X)
    return rng, np.eye(N_X), np.zeros(N_X), H, np.zeros(N_X), 0.05, x0, P0


def _reduced_gain_step(x, P, H, R, y, floor):
    """The reference in numpy: the optimal gain, each floored state's share g = 1 - sqrt(1 - r)
    where the full drop would pass the floor, the Joseph covariance of that gain."""
    a = P @ H
    s = H @ a + R
    K = a / s
    for i in range(N_X):
        if floor[i] > 0.0:
            drop, room = a[i] ** 2 / s, P[i, i] - floor[i]
            if drop > room:
                K[i] *= 1.0 - math.sqrt(1.0 - max(room, 0.0) / drop)
    x = x + K * (y - H @ x)
    IKH = np.eye(N_X) - np.outer(K, H)
    return x, IKH @ P @ IKH.T + R * np.outer(K, K)


def test_no_floor_is_the_textbook_update_and_a_floor_the_exact_reduced_gain_covariance():
    rng, F, B, H, Q, R, x0, P0 = _case()
    xt = rng.normal(size=N_X)
    # a reading of another combination every tick (the force hook's parameters), so every
    # state is informed
    Hs = rng.normal(size=(200, N_X))
    ys = Hs @ xt + rng.normal(size=200) * math.sqrt(R)
    # floors on the two states the readings inform most, at 3x the plain filter's final variance
    Pp = P0.copy()
    for H, y in zip(Hs, ys):
        Pp = _reduced_gain_step(x0, Pp, H, R, y, np.zeros(N_X))[1]
    shrink = np.diag(Pp) / np.diag(P0)
    i, j = np.argsort(shrink)[:2]
    assert shrink[i] < 0.1 and shrink[j] < 0.1
    floor = np.zeros(N_X)
    floor[i], floor[j] = 3.0 * Pp[i, i], 3.0 * Pp[j, j]
    plain = make_linear_filter(F, B, H, Q, R, x0, P0)
    floored = make_linear_filter(F, B, H, Q, R, x0, P0, P_floor=floor)
    xr, Pr = x0.copy(), P0.copy()
    xp, Pp = x0.copy(), P0.copy()
    reached = np.zeros(N_X, bool)
    for H, y in zip(Hs, ys):
        for est in (plain, floored):
            est.c[E.C_MP + 1 : E.C_MP + 1 + N_X] = H
        xr, Pr = _reduced_gain_step(xr, Pr, H, R, y, floor)
        xp, Pp = _reduced_gain_step(xp, Pp, H, R, y, np.zeros(N_X))
        floored.update(0.0, reading(y), DT)
        plain.update(0.0, reading(y), DT)
        np.testing.assert_allclose(plain.x, xp, rtol=1e-8, atol=1e-10)
        np.testing.assert_allclose(plain.P, Pp, rtol=1e-7, atol=1e-10)
        np.testing.assert_allclose(floored.x, xr, rtol=1e-8, atol=1e-10)
        np.testing.assert_allclose(floored.P, Pr, rtol=1e-7, atol=1e-10)
        d = np.diag(floored.P)
        assert np.all(d[floor > 0] >= floor[floor > 0] * (1 - 1e-9))  # round-off of the Joseph form
        reached |= np.isclose(d, floor, rtol=1e-9) & (floor > 0)
        assert np.all(np.linalg.eigvalsh(floored.P) > 0.0)
    # both floors reached (the plain filter's variances went far below them) and held exactly
    assert reached[i] and reached[j]
    np.testing.assert_allclose(np.diag(floored.P)[[i, j]], floor[[i, j]], rtol=1e-9)
    assert np.all(np.diag(plain.P)[[i, j]] < floor[[i, j]] / 2.9)


@pytest.mark.parametrize("where, full", [("at", True), ("just below", True), ("just above", False)])
def test_the_floor_at_just_below_and_just_above_the_full_update(where, full):
    """One scalar state read directly: the full update takes P to P R / (P + R).  A floor at
    that value or just below lets the full gain through; just above it, the gain is cut to the
    share that lands exactly on the floor."""
    P, R, nu = 2.0, 0.5, 1.3
    after = P * R / (P + R)
    floor_v = {"at": after, "just below": after * (1 - 1e-6), "just above": after * (1 + 1e-6)}[where]
    est = one_direct_reading(P, R, nu, P_floor=floor_v)
    k_full = P / (P + R)
    if full:
        assert est.P[0, 0] == pytest.approx(after, rel=1e-12)
        assert est.x[0] == pytest.approx(k_full * nu, rel=1e-12)
    else:
        g = 1.0 - math.sqrt(1.0 - (P - floor_v) / (P * P / (P + R)))
        assert 0.99 < g < 1.0
        assert est.P[0, 0] == pytest.approx(floor_v, rel=1e-12)
        assert est.x[0] == pytest.approx(g * k_full * nu, rel=1e-12)


def test_at_the_floor_the_state_is_held_and_the_others_keep_learning():
    """A floored state at its floor takes no gain (a consider state): its estimate stays while
    a correlated, unfloored state read beside it still moves by its full gain."""
    H = np.zeros(N_X)
    H[0], H[1] = 1.0, 1.0
    P0 = np.eye(N_X)
    P0[0, 1] = P0[1, 0] = 0.3
    floor = np.zeros(N_X)
    floor[1] = 1.0  # = P0[1, 1]: already at the floor
    est = make_linear_filter(np.eye(N_X), np.zeros(N_X), H, np.zeros(N_X), 0.2, np.zeros(N_X), P0, P_floor=floor)
    x1 = []
    for y in (0.8, -0.2, 1.5, 0.4):
        P = est.P.copy()
        x = est.x.copy()
        est.update(0.0, reading(y), DT)
        s = H @ P @ H + 0.2
        assert est.x[0] == pytest.approx(x[0] + (P @ H)[0] / s * (y - H @ x), rel=1e-12)
        x1.append(est.x[1])
        assert est.P[1, 1] == pytest.approx(1.0, rel=1e-12)
    assert x1 == [0.0] * 4


@pytest.mark.parametrize("bad", [-1e-3, float("nan"), float("inf"), 1e9])
def test_a_bad_floor_is_refused_naming_the_field_and_the_state(bad):
    v = [0.0] * N_X
    v[X_SIGMA] = bad
    with pytest.raises((ConfigError, ValueError), match=r"P_floor_diag\[6\] \(sigma\).*allowed range \[0, 1e9\)"):
        EKFSettings(P_floor_diag=tuple(v))
    with pytest.raises((ConfigError, ValueError), match="P_floor_diag"):
        EKFSettings(P_floor_diag=(0.0,) * (N_X - 1))


@pytest.mark.parametrize("coupled", [True, False])
def test_a_floor_above_the_variance_makes_a_consider_state_with_the_exact_covariance(coupled):
    """A floor out of reach (above the state's variance from the start, as CONSIDER is for a
    fraction): the state takes no gain on any reading, the others the optimal gain of the filter
    that knows it, and P stays the Joseph covariance of those gains -- also where the state is
    not correlated with the reading at all (a gain of 0/0 unless guarded)."""
    H = np.zeros(N_X)
    H[0], H[1] = 1.0, 0.7 if coupled else 0.0
    P0 = np.eye(N_X)
    if coupled:
        P0[0, 1] = P0[1, 0] = 0.3
    floor = np.zeros(N_X)
    floor[1] = 5.0  # P[1, 1] is 1 and never grows (F = I, Q = 0)
    R = 0.2
    est = make_linear_filter(np.eye(N_X), np.zeros(N_X), H, np.zeros(N_X), R, np.zeros(N_X), P0, P_floor=floor)
    for y in (0.8, -0.2, 1.5, 0.4):
        P, x = est.P.copy(), est.x.copy()
        est.update(0.0, reading(y), DT)
        s = H @ P @ H + R
        K = P @ H / s
        K[1] = 0.0
        A = np.eye(N_X) - np.outer(K, H)
        np.testing.assert_allclose(est.x, x + K * (y - H @ x), rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(est.P, A @ P @ A.T + R * np.outer(K, K), rtol=1e-12, atol=1e-15)
        assert est.x[1] == 0.0 and np.all(np.isfinite(est.P))
    assert est.x[0] != 0.0  # the reading informed the other state
    # the consider state's variance is what it would be without any reading, the other's fell
    assert est.P[1, 1] == pytest.approx(1.0, rel=1e-12) and est.P[0, 0] < 0.5


def test_the_strain_default_floors_sigma_lifts_h_and_the_study_knows_the_default_and_the_previous():
    from orca_ctrl.bench import estimator as B
    from orca_ctrl.estimator import (
        CONSIDER,
        CONSISTENT_P_FLOOR,
        DEFAULT_FD_SPREAD,
        DEFAULT_P_LIFT,
        PREVIOUS_STRAIN_FILTER,
    )

    assert [i for i in range(N_X) if DEFAULT_P_FLOOR["strain"][i] > 0] == [X_SIGMA]
    assert [i for i in range(N_X) if DEFAULT_P_LIFT["strain"][i] > 0] == [X_H]
    # the consider option's floor is out of reach of a fraction's variance (at most 1/4 in [0, 1])
    assert CONSIDER > 0.25
    assert DEFAULT_P_FLOOR["strain"][X_SIGMA] == 0.0625  # sd 0.25 MPa
    assert DEFAULT_P_LIFT["strain"][X_H] == 0.1  # sd 0.32 W/(m^2 K)
    # the hour's comparison rows: the previous default (one Q, the misfit's noise off with it), then
    # that one with h floored at the default's lift in its place, then neither floored nor lifted;
    # neither lifts anything
    one_q, floored, neither = [ov for label, ov in B.HOUR_FILTERS if ov is not None]
    assert B.HOUR_FILTERS[0][1] is None
    assert one_q == B.ONE_Q == {"Q_diag": Q_STRAIN_UNSHAPED}
    for ov in (floored, neither):
        assert ov["Q_diag"] == Q_STRAIN_UNSHAPED
        assert [i for i in range(N_X) if ov["P_floor_diag"][i] != DEFAULT_P_FLOOR["strain"][i]] == (
            [X_H] if ov is floored else []
        )
        assert ov["P_lift_diag"] == (0.0,) * N_X
    assert floored["P_floor_diag"][X_H] == DEFAULT_P_LIFT["strain"][X_H]
    assert B.H_FLOORED is floored
    assert all(v == 0.0 for k in ("resistance", "force") for v in DEFAULT_P_FLOOR[k] + DEFAULT_P_LIFT[k])
    assert [i for i in range(N_X) if CONSISTENT_P_FLOOR[i] > 0] == [X_SIGMA, X_H]
    assert B._FLOOR_071 == CONSISTENT_P_FLOOR
    # the Q study's base is the strain default's one Q (the radial filter's too), and today's
    # default (shaped, its misfit noise the one Q), the previous (one Q, h lifted), the one before h
    # was lifted, the previous one with the fixed step and its floor option are candidates
    assert B._Q0 == PREVIOUS_STRAIN_FILTER["Q_diag"] == Q_STRAIN_UNSHAPED == RADIAL_Q["strain"]
    assert B._Q1 != B._Q0
    none = (0.0,) * N_X
    wanted = (
        (
            DEFAULT_Q["strain"],
            DEFAULT_Q_TRANSFORMING["strain"],
            DEFAULT_P_FLOOR["strain"],
            DEFAULT_P_LIFT["strain"],
            DEFAULT_FD_SPREAD["strain"],
        ),
        (B._Q0, B._Q0, DEFAULT_P_FLOOR["strain"], DEFAULT_P_LIFT["strain"], DEFAULT_FD_SPREAD["strain"]),
        (B._Q0, B._Q0, B.H_FLOORED["P_floor_diag"], none, DEFAULT_FD_SPREAD["strain"]),
        (B._Q0, B._Q0, PREVIOUS_STRAIN_FILTER["P_floor_diag"], none, 0.0),
        (B._Q0, B._Q0, CONSISTENT_P_FLOOR, none, 0.0),
    )
    for q, qx, f, lift, k in wanted:
        assert any(
            tuple(ov["Q_diag"]) == q
            and tuple(ov.get("Q_diag_transforming", ov["Q_diag"])) == qx
            and tuple(ov["P_floor_diag"]) == f
            and tuple(ov["P_lift_diag"]) == lift
            and ov["fd_spread_T1"] == k
            for _, ov in B.Q_CANDIDATES
        ), (q, qx, f, lift, k)
    # today's default is among them whole, its misfit's noise too
    assert sum(B._is_default(ov) for _, ov in B.Q_CANDIDATES) == 1
    assert B._is_default(dict(B.Q_CANDIDATES)[B.MISFIT_CANDIDATE])
    # no candidate moves with the default: every setting the candidates differ in is pinned
    for label, ov in B.Q_CANDIDATES:
        assert {"Q_diag", "P_floor_diag", "P_lift_diag", "fd_spread_T1"} <= set(ov), label
        assert ov["bias_diverge"] == 0.0, label  # the health check's bound off: no hour ends on a fault
    assert PREVIOUS_STRAIN_FILTER["P_lift_diag"] == B.BEFORE["P_lift_diag"] == none
    assert PREVIOUS_STRAIN_FILTER["bias_diverge"] == B.BEFORE["bias_diverge"] == 0.0  # as they ran


def test_sigma_and_h_are_learnt_down_to_their_floor_then_held_on_the_default_scene():
    """The floored filter (CONSISTENT_P_FLOOR) from a wrong start (sigma 180, h 30) over the default scene: the
    variances of sigma and h never pass below the floor, reach it, and from then on the two
    estimates do not move; the estimate has converged by then (within 5 MPa, 1.5 W/(m^2 K))."""
    from orca_ctrl.bench.estimator import SCENE, Traced
    from orca_ctrl.runtime.records import C_STATE0, C_TRUE0
    from orca_ctrl.runtime.service import run_protocol
    from orca_ctrl.scenes.wire_track import estimator_settings, scene_config, validate_params

    class Var(Traced):
        def __init__(self, params):
            super().__init__(params)
            self.var = []

        def stream(self, rows, estimator):
            super().stream(rows, estimator)
            self.var.append(np.diag(estimator.P)[[X_SIGMA, X_H]].copy())

    params = validate_params(dict(SCENE, controller="vpi", cycles=6, sigma0_estimate=180.0, h0_estimate=30.0))
    proto = Var(params)
    run_protocol(
        scene_config(params),
        proto,
        duration_s=proto.duration_s,
        telemetry=False,
        install_signals=False,
        estimator_overrides={**estimator_settings(params), "P_floor_diag": CONSISTENT_P_FLOOR},
    )
    var = np.array(proto.var)
    rows = np.array(proto.rows)
    est = rows[:, C_STATE0 : C_STATE0 + N_X]
    true = rows[:, C_TRUE0 : C_TRUE0 + N_X]
    floor = np.array(CONSISTENT_P_FLOOR)[[X_SIGMA, X_H]]
    # the forward-difference F of a constant's row is 1 to round-off only (x + d - x != d): the
    # variance erodes by ~1e-12 a tick, ~4e-8 over this run (1e-4 over a day), never more
    assert np.all(var >= floor * (1 - 1e-6))
    for j, i in enumerate((X_SIGMA, X_H)):
        at = np.flatnonzero(var[:, j] <= floor[j] * (1 + 1e-9))
        assert at.size, "the floor was never reached"
        first = at[0]
        assert first < len(var) - 2000  # held over the last 10 s at least
        # held from the floor on: bounded only by round-off of the zero gain
        assert np.ptp(est[first:, i]) == 0.0
    err = np.abs(est[-1] - true[-1])
    assert err[X_SIGMA] < 5.0 and err[X_H] < 1.5


@pytest.mark.parametrize("consider", [True, False])
def test_xi_t_as_a_consider_state_takes_no_gain_through_the_transformations_and_by_default_it_does(consider):
    """The service's filter on a closed-loop strain record (first contraction, its zone changes),
    with xi_T's floor at CONSIDER (the option) or the default's: with the option every reading folded
    in gives xi_T a gain of exactly 0, by default some give it one; xi_S, sigma and T1 take theirs."""
    from drivers.interface import S_STRAIN, S_VALID, new_sample
    from orca_ctrl.bench.ekf import _record
    from orca_ctrl.estimator import CONSIDER, make_estimator
    from orca_ctrl.interfaces import X_T1, X_XI_S, X_XI_T

    u_prev, y, _ref = _record(20.0)
    floor = list(DEFAULT_P_FLOOR["strain"])
    if consider:
        floor[X_XI_T] = CONSIDER
    est = make_estimator({"P_floor_diag": tuple(floor)})
    smp = new_sample()
    smp[S_VALID] = 1.0
    folded, gain = 0, np.zeros(N_X)
    for j in range(len(y)):
        smp[S_STRAIN] = y[j]
        before = est.k[E.K_CORRECTED]
        est.update(u_prev[j], smp, DT)
        if est.k[E.K_CORRECTED] > before:
            folded += 1
            gain = np.maximum(gain, np.abs(est.W[E.W_K, :N_X]))
    assert folded > 0.9 * len(y) and est.stats()["zone_changes"] > 0
    assert bool(gain[X_XI_T] == 0.0) is consider, gain[X_XI_T]
    assert gain[X_XI_S] > 0.0 and gain[X_SIGMA] > 0.0 and gain[X_T1] > 0.0
