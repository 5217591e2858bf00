"""The noise the readings' misfit moves a step to (orca_ctrl.ekf.misfit_weight, misfit_row;
estimator.Q_misfit_diag, Q_misfit_mean, Q_misfit_release_s): the weight is 0 up to its start and
at it, linear between, 1 at and past its end, on either sign of the mean; held, it falls back by
its whole over the release time and no faster, and without a hold it follows the mean; the step's
covariance takes exactly the blended diagonal (0: the step's own row, 1: the misfit's row); the
settings are checked with the field and the range named."""

from __future__ import annotations

import numpy as np
import pytest

from drivers.interface import S_FORCE, S_VALID, new_sample
from orca_ctrl import ekf as E
from orca_ctrl.estimator import (
    DEFAULT_Q,
    DEFAULT_Q_MISFIT,
    DEFAULT_Q_TRANSFORMING,
    Q_STRAIN_UNSHAPED,
    EKFSettings,
    make_estimator,
    make_linear_filter,
)
from orca_ctrl.interfaces import N_X
from orca_ctrl.validation import ConfigError

DT = 0.005
Q_OWN = np.full(N_X, 1e-6)
Q_MISFIT = np.linspace(1e-5, 8e-5, N_X)  # a different value per state: every channel checked


def _linear(start=0.1, full=0.2, release=0.0):
    H = np.zeros(N_X)
    H[0] = 1.0
    est = make_linear_filter(np.eye(N_X), np.zeros(N_X), H, Q_OWN, 1e-4, np.zeros(N_X), np.eye(N_X))
    est.W[E.W_QM, :N_X] = Q_MISFIT
    est.c[E.C_MISFIT_FROM], est.c[E.C_MISFIT_FULL], est.c[E.C_MISFIT_RELEASE] = start, full, release
    est.c[E.C_BIAS_TAU] = 5.0
    return est


def _weight(est, mean):
    """The weight after one tick whose running mean misfit was ``mean``."""
    est.k[E.K_BIAS] = mean
    E.misfit_weight(DT, est.c, est.k)
    return est.k[E.K_MISFIT]


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_the_weight_is_zero_to_its_start_linear_to_its_end_and_one_past_it(sign):
    est = _linear(0.1, 0.2)
    assert _weight(est, 0.0) == 0.0
    assert _weight(est, sign * 0.0999) == 0.0  # just below the start
    assert _weight(est, sign * 0.1) == 0.0  # at it
    assert _weight(est, sign * 0.1001) == pytest.approx(0.001, rel=1e-9)  # just above
    assert _weight(est, sign * 0.15) == pytest.approx(0.5, rel=1e-12)
    assert _weight(est, sign * 0.1999) == pytest.approx(0.999, rel=1e-9)
    assert _weight(est, sign * 0.2) == 1.0  # at the end
    assert _weight(est, sign * 0.9) == 1.0  # past it: clipped


def test_off_means_weight_zero_whatever_the_mean():
    est = _linear(0.0, 0.0)
    assert _weight(est, 5.0) == 0.0
    est = _linear(0.1, 0.2)
    est.c[E.C_MISFIT_FULL] = 0.0
    assert _weight(est, 5.0) == 0.0


def test_held_it_falls_back_by_its_whole_over_the_release_time_and_no_faster():
    est = _linear(0.1, 0.2, release=2.0)
    assert _weight(est, 0.3) == 1.0
    assert _weight(est, 0.0) == pytest.approx(1.0 - DT / 2.0, rel=1e-12)  # one tick's fall
    for _ in range(int(round(1.0 / DT)) - 1):  # a second on: half its whole
        _weight(est, 0.0)
    assert est.k[E.K_MISFIT] == pytest.approx(0.5, rel=1e-9)
    assert _weight(est, 0.18) == pytest.approx(0.8, rel=1e-9)  # a mean above the held weight lifts it
    assert _weight(est, 0.12) == pytest.approx(0.8 - DT / 2.0, rel=1e-9)  # one below it does not
    for _ in range(int(round(2.0 / DT)) + 10):
        _weight(est, 0.0)
    assert est.k[E.K_MISFIT] == 0.0  # released: never below 0


def test_without_a_hold_it_follows_the_mean():
    est = _linear(0.1, 0.2, release=0.0)
    assert _weight(est, 0.3) == 1.0
    assert _weight(est, 0.15) == pytest.approx(0.5, rel=1e-12)
    assert _weight(est, 0.0) == 0.0


@pytest.mark.parametrize("a", [0.0, 0.25, 1.0])
def test_the_step_takes_the_blended_noise_on_every_state(a):
    est = _linear()
    ref = _linear()
    P0 = est.P.copy()
    est.k[E.K_MISFIT] = a
    qr = E.misfit_row(est.W, E.W_Q, est.k)
    assert qr == (E.W_Q if a == 0.0 else E.W_QB)
    np.testing.assert_allclose(est.W[qr, :N_X], Q_OWN + a * (Q_MISFIT - Q_OWN), rtol=1e-15)
    est.W[E.W_F : E.W_F + N_X, :N_X] = np.eye(N_X)
    E.cov_predict(est.W, 1.0, qr)
    np.testing.assert_allclose(np.diag(est.P), np.diag(P0) + Q_OWN + a * (Q_MISFIT - Q_OWN), rtol=1e-14)
    assert ref.k[E.K_MISFIT] == 0.0


def test_the_blend_starts_from_the_steps_own_row():
    est = _linear()
    q_moving = np.linspace(2e-6, 9e-6, N_X)
    est.W[E.W_QX, :N_X] = q_moving
    est.k[E.K_MISFIT] = 0.25
    qr = E.misfit_row(est.W, E.W_QX, est.k)
    np.testing.assert_allclose(est.W[qr, :N_X], q_moving + 0.25 * (Q_MISFIT - q_moving), rtol=1e-15)


@pytest.mark.parametrize("predict", [E.PREDICT_EKF, E.PREDICT_UKF])
def test_through_a_tick_the_weight_comes_from_the_last_mean_and_the_covariance_takes_it(predict):
    smp = new_sample()
    smp[S_VALID], smp[S_FORCE] = 0.0, 0.0  # no reading: the prediction alone
    est, own = _linear(0.1, 0.2), _linear(0.0, 0.0)
    est.c[E.C_PREDICT] = own.c[E.C_PREDICT] = predict  # f the identity: either gives P + Q
    est.k[E.K_BIAS] = own.k[E.K_BIAS] = 0.15  # the mean the last readings left: weight 0.5
    P0 = est.P.copy()
    est.update(0.0, smp, DT)
    own.update(0.0, smp, DT)
    assert est.k[E.K_MISFIT] == pytest.approx(0.5, rel=1e-12)
    assert own.k[E.K_MISFIT] == 0.0
    assert est.k[E.K_UKF_FALLBACK] == own.k[E.K_UKF_FALLBACK] == 0.0  # the unscented path itself ran
    np.testing.assert_allclose(np.diag(est.P), np.diag(P0) + 0.5 * (Q_OWN + Q_MISFIT), rtol=1e-14)
    np.testing.assert_allclose(np.diag(own.P), np.diag(P0) + Q_OWN, rtol=1e-14)
    assert est.stats()["misfit_weight"] == pytest.approx(0.5, rel=1e-12)


def test_the_settings_reach_the_kernel():
    q = tuple(float(v) for v in Q_MISFIT)
    est = make_estimator({"Q_misfit_diag": q, "Q_misfit_mean": [0.05, 0.12], "Q_misfit_release_s": 600.0})
    np.testing.assert_array_equal(est.W[E.W_QM, :N_X], q)
    assert (est.c[E.C_MISFIT_FROM], est.c[E.C_MISFIT_FULL], est.c[E.C_MISFIT_RELEASE]) == (0.05, 0.12, 600.0)
    # the misfit's noise unset: the kind's default, else its one tuned Q
    est = make_estimator({"Q_misfit_mean": [0.05, 0.12]})
    np.testing.assert_array_equal(est.W[E.W_QM, :N_X], DEFAULT_Q_MISFIT["strain"])
    est = make_estimator({"measurement": "resistance", "Q_misfit_mean": [0.05, 0.12]})
    assert DEFAULT_Q_MISFIT["resistance"] is None
    np.testing.assert_array_equal(est.W[E.W_QM, :N_X], DEFAULT_Q["resistance"])


def test_the_default_moves_the_lumped_strain_filter_to_the_one_q_and_no_other():
    def misfit(ov):
        est = make_estimator(ov)
        return tuple(est.c[[E.C_MISFIT_FROM, E.C_MISFIT_FULL, E.C_MISFIT_RELEASE]]), tuple(est.W[E.W_QM, :N_X])

    assert misfit({}) == ((0.1, 0.2, 600.0), Q_STRAIN_UNSHAPED)
    assert DEFAULT_Q["strain"] != Q_STRAIN_UNSHAPED != DEFAULT_Q_TRANSFORMING["strain"]
    # off: the other readings, the radial filter (its one Q is its Q), a Q given
    for ov in (
        {"measurement": "resistance"},
        {"measurement": "force"},
        {"thermal_model": "radial"},
        {"Q_diag": Q_STRAIN_UNSHAPED},
        {"Q_diag_transforming": Q_STRAIN_UNSHAPED},
    ):
        assert misfit(ov)[0][:2] == (0.0, 0.0), ov


@pytest.mark.parametrize(
    "field, value, named",
    [
        ("Q_misfit_mean", [0.2, 0.1], "0 <= from < full <= 5"),
        ("Q_misfit_mean", [0.1, 0.1], "0 <= from < full <= 5"),
        ("Q_misfit_mean", [-0.01, 0.1], "0 <= from < full <= 5"),
        ("Q_misfit_mean", [0.0, 5.000001], "0 <= from < full <= 5"),
        ("Q_misfit_mean", [0.0, float("nan")], "0 <= from < full <= 5"),
        ("Q_misfit_release_s", -1e-9, "Q_misfit_release_s"),
        ("Q_misfit_release_s", 1.000001e6, "Q_misfit_release_s"),
    ],
)
def test_a_bad_setting_is_named_with_its_range(field, value, named):
    with pytest.raises(ConfigError) as e:
        make_estimator({field: value})
    assert field in str(e.value) and named in str(e.value)


def test_a_bad_misfit_noise_names_the_state():
    q = [1e-6] * N_X
    q[6] = -1e-9
    with pytest.raises(ConfigError, match=r"Q_misfit_diag\[6\] \(sigma\).*\[0, 1e9\)"):
        make_estimator({"Q_misfit_diag": q})


def test_the_edges_of_the_ranges_are_accepted():
    for mean in ([0.0, 5.0], [0.0, 0.0], [4.999, 5.0]):
        EKFSettings(Q_misfit_mean=mean)
    EKFSettings(Q_misfit_release_s=0.0)
    EKFSettings(Q_misfit_release_s=1e6)


def test_it_needs_the_running_mean():
    with pytest.raises(ConfigError, match="bias_tau_s"):
        make_estimator({"Q_misfit_mean": [0.1, 0.2], "bias_tau_s": 0.0, "bias_diverge": 0.0})
    make_estimator({"Q_misfit_mean": [0.0, 0.0], "bias_tau_s": 0.0, "bias_diverge": 0.0})  # off: no mean needed


def test_a_q_given_alone_is_the_q_of_every_step():
    from orca_ctrl.estimator import q_misfit_mean

    q = (1e-3,) * N_X
    assert q_misfit_mean(EKFSettings(Q_diag=q)) == (0.0, 0.0)
    assert q_misfit_mean(EKFSettings(Q_diag_transforming=q)) == (0.0, 0.0)
    assert q_misfit_mean(EKFSettings(Q_diag=q, Q_misfit_mean=(0.1, 0.3))) == (0.1, 0.3)


def _off_nominal_wire(overrides, cycles=3):
    """The default scene (vpi) through the service on a wire whose C_A is 10 % below the filter's."""
    from orca_ctrl.bench import estimator as B
    from orca_ctrl.scenes.wire_track import DT, TrackParams
    from sim_plant.actuator import Actuator, SMAParams
    from sim_plant.plant import WirePlant

    nominal = Actuator()
    wire = SMAParams(**{"C_A": nominal.wire.C_A * 0.9})
    truth = Actuator(wire=wire.model_dump())
    params = TrackParams(**dict(B.SCENE, controller="vpi", cycles=cycles))
    return B.scene_run(params, overrides, plant_factory=lambda cfg: WirePlant(truth, model="lumped", dt=DT))


def test_on_a_wire_off_its_nominal_the_misfit_gives_the_one_q_back_before_the_flag():
    """The default's shaped Q alone trips the health flag on this wire (its innovations' mean past
    +0.4 at 40.6 s, docs/control.md §6.4); with the misfit's noise -- the default -- the weight rises
    once the mean passes 0.1, is held, and the run goes through unflagged."""
    from orca_ctrl.scenes.wire_track import DT

    alone = _off_nominal_wire({"Q_misfit_mean": (0.0, 0.0)})
    served = _off_nominal_wire(None)
    t = served["t"]
    assert alone["diverged"].any()
    first = float(alone["t"][np.argmax(alone["diverged"])])
    assert 30.0 < first < 50.0, first
    assert not served["diverged"].any()
    w = served["misfit_weight"]
    assert w.max() > 0.25  # a good part of the one Q
    on = int(np.argmax(w > 0.0))
    m = np.abs(served["innovation_mean"])
    assert w[on] == pytest.approx(min(1.0, (m[on - 1] - 0.1) / 0.1), rel=1e-12)
    assert float(t[on]) < first  # before the flag of the filter without it
    # a tick's weight comes from the mean the tick before left
    assert abs(served["innovation_mean"][on - 2]) <= 0.1 < abs(served["innovation_mean"][on - 1])
    assert np.all(np.diff(w[on:]) >= -DT / 600.0 - 1e-12)  # held: it falls no faster than its release
