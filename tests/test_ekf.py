"""The EKF (orca_ctrl.ekf / orca_ctrl.estimator): textbook equality, numerical health
over an hour with bad readings, recovery from wrong sigma/h, measurement models."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drivers.interface import S_FORCE, S_I, S_STRAIN, S_V, S_VALID, new_sample
from orca_ctrl import ekf as E
from orca_ctrl.controllers import make_controller
from orca_ctrl.estimator import EKFSettings, make_estimator, make_linear_filter
from orca_ctrl.interfaces import N_X, X_EPS, X_H, X_R_EL, X_SIGMA, X_T1, X_XI_S, X_XI_T
from sim_plant.actuator import Actuator
from sim_plant.plant import WirePlant

DT = 0.005


def _linear_case(seed=3):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(N_X, N_X)) * 0.2
    F = np.eye(N_X) * 0.9 + A * 0.1
    B = rng.normal(size=N_X)
    H = rng.normal(size=N_X)
    Q = rng.uniform(1e-4, 1e-2, N_X)
    R = 0.05
    x0 = rng.normal(size=N_X)
    M = rng.normal(size=(N_X, N_X))
    P0 = M @ M.T + np.eye(N_X)
    return rng, F, B, H, Q, R, x0, P0


def test_linear_special_case_equals_textbook_kalman_filter():
    rng, F, B, H, Q, R, x0, P0 = _linear_case()
    est = make_linear_filter(F, B, H, Q, R, x0, P0)
    smp = new_sample()
    smp[S_VALID] = 1.0
    x, P = x0.copy(), P0.copy()
    xt = rng.normal(size=N_X)
    for k in range(300):
        u = math.sin(0.05 * k)
        xt = F @ xt + B * u + rng.normal(size=N_X) * np.sqrt(Q)
        y = H @ xt + rng.normal() * math.sqrt(R)
        # textbook KF (the short-form covariance update)
        x = F @ x + B * u
        P = F @ P @ F.T + np.diag(Q)
        S = H @ P @ H + R
        K = P @ H / S
        x = x + K * (y - H @ x)
        P = (np.eye(N_X) - np.outer(K, H)) @ P
        smp[S_FORCE] = y
        est.update(u, smp, DT)
        np.testing.assert_allclose(est.x, x, rtol=1e-7, atol=1e-9)
        np.testing.assert_allclose(est.P, P, rtol=1e-6, atol=1e-9)
    st = est.stats()
    assert st["corrected"] == 300 and st["rejected"] == 0 and st["gated"] == 0


def test_bad_readings_are_rejected_counted_and_change_nothing():
    _, F, B, H, Q, R, x0, P0 = _linear_case(5)
    est = make_linear_filter(F, B, H, Q, R, x0, P0, gate=25.0)
    ref = make_linear_filter(F, B, H, Q, R, x0, P0, gate=25.0)
    smp = new_sample()
    for bad in ({S_VALID: 1.0, S_FORCE: math.nan}, {S_VALID: 0.0, S_FORCE: 0.1}, {S_VALID: 1.0, S_FORCE: math.inf}):
        for slot, v in bad.items():
            smp[slot] = v
        est.update(0.3, smp, DT)
        ref.update(0.3, smp, DT)
    assert est.stats()["rejected"] == 3
    assert est.stats()["corrected"] == 0
    # predict-only equals the textbook predict
    x, P = x0.copy(), P0.copy()
    for _ in range(3):
        x = F @ x + B * 0.3
        P = F @ P @ F.T + np.diag(Q)
    np.testing.assert_allclose(est.x, x, rtol=1e-8)
    np.testing.assert_allclose(est.P, P, rtol=1e-7)
    # a spike is gated (counted), the next normal reading is used
    smp[S_VALID] = 1.0
    smp[S_FORCE] = float(H @ est.x) + 1e3
    before = est.x.copy()
    est.update(0.0, smp, DT)
    assert est.stats()["gated"] == 1
    np.testing.assert_allclose(est.x, F @ before, rtol=1e-8)
    smp[S_FORCE] = float(H @ (F @ est.x))
    est.update(0.0, smp, DT)
    assert est.stats()["corrected"] == 1


def test_a_bad_period_skips_the_tick_and_is_counted():
    est = make_estimator({})
    smp = new_sample()
    smp[S_VALID] = 1.0
    smp[S_STRAIN] = est.x[X_EPS]
    x0, P0 = est.x.copy(), est.P.copy()
    for dt in (0.0, -0.005, math.nan, 5.0):
        est.update(1.0, smp, dt)
    assert est.stats()["bad_dt"] == 4
    np.testing.assert_array_equal(est.x, x0)
    np.testing.assert_array_equal(est.P, P0)
    est.update(1.0, smp, DT)
    assert est.stats()["corrected"] == 1 and np.all(np.isfinite(est.x))


def test_persistent_innovation_is_reacquired_after_the_gate_limit():
    _, _F, _B, H, _Q, _R, x0, _P0 = _linear_case(7)
    est = make_linear_filter(np.eye(N_X), np.zeros(N_X), H, np.full(N_X, 1e-9), 1e-6, x0, np.eye(N_X) * 1e-6, gate=25.0)
    smp = new_sample()
    smp[S_VALID] = 1.0
    smp[S_FORCE] = float(H @ x0) + 10.0
    for _ in range(11):
        est.update(0.0, smp, DT)
    st = est.stats()
    # default: ten consecutive outliers are refused, the next is a persistent change,
    # taken with its innovation clipped to the gate (5 sigma)
    assert st["gated"] == 10 and st["reacquired"] == 1 and st["corrected"] == 1
    assert est.k[E.K_NIS] > 25.0


def test_divergence_flag_on_a_persistent_misfit_and_not_on_spikes():
    _, _F, _B, H, _Q, _R, x0, _P0 = _linear_case(7)
    args = (np.eye(N_X), np.zeros(N_X), H, np.full(N_X, 1e-12), 1e-6, x0, np.eye(N_X) * 1e-8)
    est = make_linear_filter(*args, gate=25.0)
    smp = new_sample()
    smp[S_VALID] = 1.0
    for k in range(4000):  # 20 s of isolated 1000-sigma spikes every 10th reading
        smp[S_FORCE] = float(H @ est.x) + (1.0 if k % 10 == 0 else 0.0)
        est.update(0.0, smp, DT)
    st = est.stats()
    assert st["gated"] == 400 and not st["diverged"] and st["diverged_ticks"] == 0
    for _ in range(4000):  # then the reading walks away for good
        smp[S_FORCE] = float(H @ x0) + 10.0
        est.update(0.0, smp, DT)
    st = est.stats()
    assert st["diverged"] and st["diverged_ticks"] > 0 and st["reacquired"] > 100


def _one_hour(seed=0, hours=1.0):
    """Closed loop (lumped truth, standard PI) with noise, dropouts, NaN, out-of-range
    readings and spikes; returns counters and the health record."""
    rng = np.random.default_rng(seed)
    plant = WirePlant(Actuator(), model="lumped", dt=DT)
    est = make_estimator({})
    ctl = make_controller({"kind": "spi"})
    n = int(hours * 3600 / DT)
    kind = rng.choice(5, size=n, p=[0.97, 0.008, 0.006, 0.006, 0.01])  # ok, dropout, NaN, out of range, spike
    noise = rng.normal(size=n) * 5e-5
    smp = new_sample()
    x = est.x
    u = 0.0
    spd_ok = True
    finite = True
    eps_err = []
    for k in range(n):
        t = k * DT
        ref = 0.01 if (t % 20.0) < 2.0 else 0.03
        y = plant.eps + noise[k]
        smp[S_VALID] = 1.0
        kk = kind[k]
        if kk == 1:
            smp[S_VALID] = 0.0
        elif kk == 2:
            y = math.nan
        elif kk == 3:
            y = 0.5
        elif kk == 4:
            y += 0.004
        smp[S_STRAIN] = y
        est.update(u, smp, DT)
        u = ctl.update(ref, y, x, est.zone, DT)
        plant.step(u)
        if k % 500 == 0:
            spd_ok &= est.is_spd()
            finite &= bool(np.all(np.isfinite(est.P)) and np.all(np.isfinite(x)))
        if k % 50 == 0 and t > 30.0:
            eps_err.append(abs(x[X_EPS] - plant.eps))
    return est, kind, spd_ok, finite, np.array(eps_err)


def test_one_hour_with_noise_dropouts_and_bad_readings_stays_healthy():
    est, kind, spd_ok, finite, eps_err = _one_hour()
    st = est.stats()
    assert spd_ok and finite
    assert est.is_spd()
    P = est.P
    assert np.array_equal(P, P.T)
    assert np.all(np.linalg.eigvalsh(P) > 0.0)
    # every dropout, NaN and out-of-range reading rejected and counted, nothing else
    assert st["rejected"] == int(np.sum((kind == 1) | (kind == 2) | (kind == 3)))
    # spikes (0.4 % strain, 80 sigma) are gated
    assert st["gated"] >= 0.9 * int(np.sum(kind == 4))
    assert st["updates"] == kind.size
    assert not st["diverged"] and st["diverged_ticks"] == 0  # no false alarm for the safety layer
    # strain tracked throughout; the largest errors are the brief lags at zone
    # changes (the selector's 0.1 s hold) right after a reference step
    assert eps_err.mean() < 2e-4
    assert np.percentile(eps_err, 95) < 1e-3 and np.percentile(eps_err, 99) < 5e-3 and eps_err.max() < 1e-2
    x = est.x
    assert 0.0 <= x[X_XI_S] <= 1.0 and 0.0 <= x[X_XI_T] <= 1.0 - x[X_XI_S]
    assert x[X_H] > 0.0 and x[X_SIGMA] >= 0.0


def test_recovery_from_sigma_180_h_30_against_truth_200_15():
    """The source's estimator test: delay 120 s, 36 s contracted at 1 %, period 120 s
    at 3 %, standard PI driving; errors after the first 120 s."""
    from orca_ctrl.scenes.wire_track import run_wire_track

    run = run_wire_track(
        {
            "controller": "spi",
            "delay": 120,
            "period": 120,
            "activation": 36,
            "low": 1,
            "high": 3,
            "cycles": 2,
            "sigma0_estimate": 180,
            "h0_estimate": 30,
        }
    )
    e = run.metrics["estimator"]
    # converged within the delay
    k120 = int(120 / DT)
    assert abs(run.x_hat[k120, X_SIGMA] - 200.0) < 5.0
    assert abs(run.x_hat[k120, X_H] - 15.0) < 3.0
    assert e["sigma"]["mean_abs"] < 4.0 and e["sigma"]["max_abs"] < 8.0
    assert e["h"]["mean_abs"] < 0.5 and e["h"]["max_abs"] < 2.0
    assert e["T1"]["mean_abs"] < 1.0 and e["T1"]["max_abs"] < 4.0
    assert e["T2"]["mean_abs"] < 1.0
    assert e["eps"]["mean_abs"] < 5e-5
    assert e["wrong_zone_share"] < 0.03
    assert e["stats"]["rejected"] == 0


def test_jacobian_forward_matches_central_differences_wherever_f_is_smooth():
    est = make_estimator({})
    smp = new_sample()
    smp[S_VALID] = 1.0
    plant = WirePlant(Actuator(), dt=DT)
    ctl = make_controller({"kind": "spi"})
    u = 0.0
    errs, smooth = [], []
    for k in range(3000):
        smp[S_STRAIN] = plant.eps
        est.update(u, smp, DT)
        u = ctl.update(0.01 if k < 1500 else 0.03, plant.eps, est.x, est.zone, DT)
        plant.step(u)
        if k % 100 == 50:
            F = []
            for scale, central in ((1.0, False), (-1.0, False), (0.1, True)):
                W1, S1 = est.W.copy(), est.S.copy()
                W1[E.W_FD] *= scale
                E.fd_jacobian(E.MODEL_SMA, u, 0, E.ZONE_OWN, DT, W1, S1, est.p, central, int(est.c[E.C_EPS_RULE]))
                F.append(W1[E.W_F : E.W_F + N_X, :N_X].copy())
            fwd, bwd, cen = F
            # sigma and h are random walks
            assert fwd[X_SIGMA, X_SIGMA] == pytest.approx(1.0) and fwd[X_H, X_H] == pytest.approx(1.0)
            # a kink of f (an acceptance switch: the wire holding at the furthest point of its
            # transformation; a band edge inside the step) shows as one-sided derivatives
            # that disagree; there no linearisation is right, elsewhere FD must be exact
            smooth.append(np.linalg.norm(fwd - bwd) / np.linalg.norm(cen) < 1e-3)
            errs.append(np.linalg.norm(fwd - cen) / np.linalg.norm(cen))
    errs, smooth = np.array(errs), np.array(smooth)
    assert smooth.mean() >= 0.6
    assert errs[smooth].max() < 1e-4 and np.median(errs) < 1e-5


def test_resistance_reading_no_signal_and_propagated_noise():
    act = Actuator()
    est = make_estimator({"measurement": "resistance", "actuator": act})
    smp = new_sample()
    smp[S_VALID] = 1.0
    smp[S_V], smp[S_I] = 0.01, 0.01  # below I_min: nothing to read
    est.update(0.01, smp, DT)
    assert est.stats()["no_signal"] == 1 and est.stats()["rejected"] == 0
    smp[S_V], smp[S_I] = 1.0, math.nan
    est.update(1.0, smp, DT)
    assert est.stats()["rejected"] == 1
    # a consistent reading is taken; R_el is the resistance of the step just taken
    R = est.x[X_R_EL]
    smp[S_V], smp[S_I] = 1.0, 1.0 / R
    est.update(1.0, smp, DT)
    assert est.stats()["corrected"] == 1
    assert est.W[E.W_T, 3] > est.c[E.C_R]  # readback noise propagated into the variance


def test_settings_validation_names_field_and_range():
    with pytest.raises(ValueError, match="h0"):
        make_estimator({"h0": -1.0})
    with pytest.raises(ValueError, match=r"Q_diag\[6\] \(sigma\).*\[0, 1e9\)"):
        EKFSettings(Q_diag=(1e-3,) * 6 + (-1.0, 1e-3))
    with pytest.raises(ValueError, match="xi_S0 \\+ xi_T0"):
        EKFSettings(xi_S0=0.8, xi_T0=0.5)
    with pytest.raises(ValueError, match="unknown_key|Extra inputs"):
        make_estimator({"unknown_key": 1})


def test_make_estimator_from_service_config():
    from orca_ctrl.config import OrcaConfig

    est = make_estimator(OrcaConfig())
    assert est.settings.measurement == "strain"
    assert est.x[X_T1] == 25.0 and est.x[X_SIGMA] == 200.0
    assert est.stats()["kind"] == "ekf"


def test_current_drive_model_tracks_a_current_driven_plant():
    """f with DRIVE_CURRENT: P = I^2 R (the rig's supply is set in current)."""
    plant = WirePlant(Actuator(), dt=DT, drive="current")
    est = make_estimator({"drive": "current"})
    smp = new_sample()
    smp[S_VALID] = 1.0
    errT = []
    eps_min = 1.0
    for k in range(int(20 / DT)):
        I = 7.0 if k * DT < 1.5 else 2.5  # contract, then a lower current
        smp[S_STRAIN] = plant.eps
        est.update(I, smp, DT)
        plant.step(I)
        errT.append(abs(est.x[X_T1] - plant.T1))
        eps_min = min(eps_min, plant.eps)
    assert eps_min < 0.03  # it did contract
    assert abs(est.x[X_EPS] - plant.eps) < 2e-4
    assert np.mean(errT) < 1.0 and max(errT) < 5.0


@pytest.mark.parametrize("alpha", [1.0, 0.1])
def test_unscented_prediction_equals_the_kalman_filter_on_a_linear_model(alpha):
    rng, F, B, H, Q, R, x0, P0 = _linear_case(11)
    kf = make_linear_filter(F, B, H, Q, R, x0, P0)
    ukf = make_linear_filter(F, B, H, Q, R, x0, P0)
    ukf.c[E.C_PREDICT] = E.PREDICT_UKF
    ukf.c[E.C_UKF_ALPHA] = alpha
    smp = new_sample()
    smp[S_VALID] = 1.0
    for k in range(100):
        smp[S_FORCE] = rng.normal()
        kf.update(math.sin(0.1 * k), smp, DT)
        ukf.update(math.sin(0.1 * k), smp, DT)
        np.testing.assert_allclose(ukf.x, kf.x, rtol=1e-8, atol=1e-9)
        np.testing.assert_allclose(ukf.P, kf.P, rtol=1e-7, atol=1e-10)
    assert ukf.stats()["ukf_fallbacks"] == 0


def test_a_reused_jacobian_is_recomputed_every_m_ticks_and_at_every_zone_change():
    every = make_estimator({"jacobian_every": 1})
    reused = make_estimator({"jacobian_every": 10})
    smp = new_sample()
    smp[S_VALID] = 1.0
    plant = WirePlant(Actuator(), dt=DT)
    ctl = make_controller({"kind": "spi"})
    u, changes, zone = 0.0, 0, reused.zone
    for k in range(2000):
        smp[S_STRAIN] = plant.eps
        every.update(u, smp, DT)
        reused.update(u, smp, DT)
        changes += reused.zone != zone
        zone = reused.zone
        u = ctl.update(0.01 if k < 1000 else 0.03, plant.eps, reused.x, reused.zone, DT)
        plant.step(u)
    assert every.stats()["jacobians"] == 2000
    n = reused.stats()["jacobians"]
    assert changes >= 2
    # at least every 10th tick, and at each zone change; far fewer than every tick
    assert max(2000 // 10, changes) <= n < 2000 // 2
