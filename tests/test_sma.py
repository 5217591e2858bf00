"""SMA kernel against closed forms: each zone's start and end point, two-way
effect, constitutive law, resistance, partial cycles, hazards."""

import math

import numpy as np
import pytest

from sim_plant.actuator import Actuator
from sim_plant.physics import layout as L
from sim_plant.physics.sma import (
    A_f_star,
    M_f_star,
    M_s_star,
    classify_zone,
    resistance,
    sma_advance,
    sma_advance_in_zone,
    sma_init,
    strain,
    transform,
)

P = Actuator().to_params()
W = Actuator().wire


def state(T1_i, sig_i, xS_i, xT_i, xS_a=None, xT_a=None, eps_i=0.02):
    s = np.zeros(L.N_S)
    s[L.S_M_T1], s[L.S_M_SIG], s[L.S_M_XI_S], s[L.S_M_XI_T], s[L.S_M_EPS] = T1_i, sig_i, xS_i, xT_i, eps_i
    s[L.S_XI_S] = xS_i if xS_a is None else xS_a
    s[L.S_XI_T] = xT_i if xT_a is None else xT_a
    return s


def test_derived_temperatures_at_200MPa():
    assert A_f_star(200.0, P) == pytest.approx(83.63, abs=0.01)
    assert M_s_star(200.0, P) == pytest.approx(71.37, abs=0.01)
    assert M_f_star(200.0, P) == pytest.approx(56.45, abs=0.01)


def test_zone1_start_and_end():
    sig = 100.0
    T1_i = W.A_s + sig / W.C_A + 1.0  # inside the band
    s = state(T1_i, sig, 0.5, 0.2, xS_a=0.6, xT_a=0.3)  # actual has more martensite: accept
    transform(1, T1_i, sig, s, P)
    assert (s[L.S_XI_S], s[L.S_XI_T]) == pytest.approx((0.5, 0.2))
    transform(1, W.A_f + sig / W.C_A, sig, s, P)
    assert (s[L.S_XI_S], s[L.S_XI_T]) == pytest.approx((0.0, 0.0), abs=1e-12)


def test_zone1_split_keeps_ratio():
    sig = 100.0
    T1_i = W.A_s + sig / W.C_A
    s = state(T1_i, sig, 0.6, 0.3)
    transform(1, T1_i + 3.0, sig, s, P)
    assert s[L.S_XI_S] / s[L.S_XI_T] == pytest.approx(2.0)
    assert 0 < s[L.S_XI_S] + s[L.S_XI_T] < 0.9


def test_zone2_start_and_end():
    sig = 200.0
    T1_i = M_s_star(sig, P) - 1.0  # se_i just inside the band
    s = state(T1_i, sig, 0.3, 0.4, xS_a=0.2)
    transform(2, T1_i, sig, s, P)
    assert (s[L.S_XI_S], s[L.S_XI_T]) == pytest.approx((0.3, 0.4))
    transform(2, M_f_star(sig, P), sig, s, P)
    assert (s[L.S_XI_S], s[L.S_XI_T]) == pytest.approx((1.0, 0.0), abs=1e-12)


def test_zone3_start_and_end():
    s = state(45.0, 10.0, 0.2, 0.1, xT_a=0.05)
    transform(3, 45.0, 10.0, s, P)
    assert (s[L.S_XI_S], s[L.S_XI_T]) == pytest.approx((0.2, 0.1))
    transform(3, W.M_f, 10.0, s, P)
    assert (s[L.S_XI_S], s[L.S_XI_T]) == pytest.approx((0.2, 0.8))


@pytest.mark.parametrize("zone", [4, L.ZONE_5_HEAT_LOAD])
def test_zone4_and_5pp_start_and_end(zone):
    T = 25.0 if zone == 4 else 40.0
    s = state(T, 50.0, 0.2, 0.8, xS_a=0.1)
    transform(zone, T, 50.0, s, P)
    assert (s[L.S_XI_S], s[L.S_XI_T]) == pytest.approx((0.2, 0.8))
    transform(zone, T, W.sigma_f_cr, s, P)
    assert (s[L.S_XI_S], s[L.S_XI_T]) == pytest.approx((1.0, 0.0), abs=1e-12)


def test_zone5p_start_and_end():
    s = state(45.0, 50.0, 0.2, 0.3, xS_a=0.1)
    transform(L.ZONE_5_COOL_LOAD, 45.0, 50.0, s, P)
    assert (s[L.S_XI_S], s[L.S_XI_T]) == pytest.approx((0.2, 0.3))
    transform(L.ZONE_5_COOL_LOAD, W.M_f, W.sigma_f_cr, s, P)
    assert (s[L.S_XI_S], s[L.S_XI_T]) == pytest.approx((1.0, 0.0), abs=1e-12)


def test_zone5ppp_is_zone3():
    a = state(45.0, 50.0, 0.2, 0.1, xT_a=0.0)
    b = a.copy()
    transform(3, 40.0, 50.0, a, P)
    transform(L.ZONE_5_COOL_UNLOAD, 40.0, 50.0, b, P)
    assert np.array_equal(a, b)


def test_acceptance_rejects_reverse_direction():
    # zone 2 candidate below the actual detwinned fraction is rejected
    s = state(70.0, 200.0, 0.3, 0.0, xS_a=0.9)
    transform(2, 70.0, 200.0, s, P)
    assert s[L.S_XI_S] == 0.9


@pytest.mark.parametrize(
    "T1,sigma,dT,ds,zone",
    [
        (80.0, 200.0, 1, -1, 1),
        (65.0, 200.0, -1, -1, 2),
        (40.0, 10.0, -1, -1, 3),
        (25.0, 80.0, 1, 1, 4),
        (40.0, 80.0, -1, 1, 5),
        (40.0, 80.0, 1, 1, 6),
        (40.0, 80.0, -1, -1, 7),
        (40.0, 80.0, 1, -1, 0),
        (25.0, 200.0, 1, -1, 0),
        (100.0, 200.0, 1, -1, 0),
    ],
)
def test_classify_zone(T1, sigma, dT, ds, zone):
    assert classify_zone(T1, sigma, dT, ds, P) == zone


def test_full_detwinned_at_200MPa_by_loading_path():
    s = np.zeros(L.N_S)
    sma_init(20.0, 0.0, 0.0, 1.0, s, P)  # cold, twinned, unloaded
    assert s[L.S_EPS] == pytest.approx(W.chi * W.eps_L)
    for sig in np.linspace(0, 200, 81)[1:]:
        sma_advance(20.0, sig, s, P)
    assert s[L.S_XI_S] == pytest.approx(1.0)
    assert s[L.S_EPS] == pytest.approx(200.0 / W.D_M + W.eps_L, rel=1e-9)
    assert s[L.S_EPS] == pytest.approx(0.0555, abs=2e-4)


def test_two_way_elongation_on_cooling_at_zero_stress():
    s = np.zeros(L.N_S)
    sma_init(80.0, 0.0, 0.0, 0.0, s, P)  # hot austenite, no load
    eps_hot = s[L.S_EPS]
    for T in np.linspace(80.0, 20.0, 241)[1:]:
        sma_advance(T, 0.0, s, P)
    assert s[L.S_XI_T] == pytest.approx(1.0)
    thermal = W.Theta * 60.0 / W.D_M  # Theta term of the cooling
    assert s[L.S_EPS] - eps_hot == pytest.approx(W.chi * W.eps_L, abs=thermal + 2e-3)
    assert s[L.S_EPS] - eps_hot > 0.8 * W.chi * W.eps_L


def test_strain_continuous_through_heating_and_cooling():
    s = np.zeros(L.N_S)
    sma_init(25.0, 200.0, 1.0, 0.0, s, P)
    eps = [s[L.S_EPS]]
    for T in np.concatenate((np.linspace(25, 95, 701), np.linspace(95, 25, 701))):
        sma_advance(T, 200.0, s, P)
        eps.append(s[L.S_EPS])
    d = np.abs(np.diff(eps))
    assert d.max() < 2e-3  # no jump at any zone change (0.1 degC steps)
    assert eps[-1] == pytest.approx(eps[0], abs=1e-9)  # closed loop at constant stress


def test_resistance_closed_form():
    r1 = P[L.P_R1]
    A0 = math.pi * r1**2
    assert resistance(0.0, 0.0, P) == pytest.approx(0.1 * 1e-6 / A0)
    eps = 0.05
    expect = 0.1 * (1 + eps) / (A0 * (1 - 0.33 * eps) ** 2) * 0.8e-6
    assert resistance(eps, 1.0, P) == pytest.approx(expect)


def test_partial_cycle_resumes_where_it_stopped():
    sig = 200.0
    Af = A_f_star(sig, P)
    ref = np.zeros(L.N_S)
    sma_init(25.0, sig, 1.0, 0.0, ref, P)
    s = ref.copy()
    path = np.linspace(25.0, 80.0, 551)
    for T in path:
        sma_advance(T, sig, ref, P)
        sma_advance(T, sig, s, P)
    xi_stop = s[L.S_XI_S] + s[L.S_XI_T]
    assert 0.2 < xi_stop < 0.9  # stopped inside the band
    for T in np.linspace(80.0, 77.0, 31):  # cool a little (still zone 1: no transformation)
        sma_advance(T, sig, s, P)
    assert s[L.S_XI_S] + s[L.S_XI_T] == pytest.approx(xi_stop)
    for T in np.linspace(77.0, 80.0, 31):
        sma_advance(T, sig, s, P)
    assert s[L.S_XI_S] + s[L.S_XI_T] == pytest.approx(xi_stop)  # nothing until it passes the stop point
    for T in np.linspace(80.0, Af + 1, 101):
        sma_advance(T, sig, ref, P)
        sma_advance(T, sig, s, P)
        assert s[L.S_XI_S] == pytest.approx(ref[L.S_XI_S], abs=1e-12)  # resumes on the same curve
    assert s[L.S_XI_S] + s[L.S_XI_T] == 0.0


def test_interrupted_below_band_resumes_from_its_fraction():
    sig = 200.0
    s = np.zeros(L.N_S)
    sma_init(25.0, sig, 1.0, 0.0, s, P)
    for T in np.linspace(25.0, 80.0, 551):
        sma_advance(T, sig, s, P)
    xi_stop = s[L.S_XI_S] + s[L.S_XI_T]
    for T in np.linspace(80.0, 74.0, 61):  # out of the band (zone 0), above M_s*
        sma_advance(T, sig, s, P)
    assert s[L.S_XI_S] + s[L.S_XI_T] == pytest.approx(xi_stop)
    xs = []
    for T in np.linspace(74.0, 90.0, 161):
        sma_advance(T, sig, s, P)
        xs.append(s[L.S_XI_S] + s[L.S_XI_T])
    assert max(np.abs(np.diff(xs))) < 0.05  # continuous: no jump back to 1
    assert xs[-1] == 0.0


def test_jump_across_a_whole_band_completes_it():
    s = np.zeros(L.N_S)
    sma_init(25.0, 200.0, 1.0, 0.0, s, P)
    sma_advance(120.0, 200.0, s, P)  # one step across zone 1
    assert s[L.S_XI_S] + s[L.S_XI_T] == 0.0
    sma_advance(25.0, 200.0, s, P)  # and back across zone 2
    assert s[L.S_XI_S] == 1.0


def test_estimator_path_jump_completes_band_too():
    s = np.zeros(L.N_S)
    sma_init(25.0, 200.0, 1.0, 0.0, s, P)
    sma_advance_in_zone(1, 80.0, 200.0, s, P)
    sma_advance_in_zone(0, 120.0, 200.0, s, P)  # selector left zone 1 past its end
    assert s[L.S_XI_S] + s[L.S_XI_T] == 0.0


@pytest.mark.parametrize(
    "case", ["xi_i=0 zone1", "xiS_i=1 zone2", "xiS_i=1 zone4", "T1_i=M_f", "sigma_i=sigma_f_cr", "A_f=th_i", "boundary"]
)
def test_numerical_hazards_give_finite_valid_fractions(case):
    sig = 200.0
    if case == "xi_i=0 zone1":
        s, z, T, sg = state(80.0, sig, 0.0, 0.0), 1, 82.0, sig
    elif case == "xiS_i=1 zone2":
        s, z, T, sg = state(70.0, sig, 1.0, 0.0), 2, 60.0, sig
    elif case == "xiS_i=1 zone4":
        s, z, T, sg = state(25.0, 50.0, 1.0, 0.0), 4, 25.0, 100.0
    elif case == "T1_i=M_f":
        s, z, T, sg = state(W.M_f, 10.0, 0.0, 0.5, xT_a=0.4), 3, 40.0, 10.0
    elif case == "sigma_i=sigma_f_cr":
        s, z, T, sg = state(25.0, W.sigma_f_cr, 0.3, 0.7, xS_a=0.2), 4, 25.0, 100.0
    elif case == "A_f=th_i":
        s, z, T, sg = state(W.A_f + sig / W.C_A, sig, 0.6, 0.2), 1, 80.0, sig
    else:
        s, z, T, sg = state(W.A_s + sig / W.C_A, sig, 1.0, 0.0), 1, W.A_s + sig / W.C_A, sig
    transform(z, T, sg, s, P)
    e = strain(T, sg, s, P)
    assert np.isfinite(s).all() and np.isfinite(e)
    assert 0.0 <= s[L.S_XI_S] <= 1.0 and 0.0 <= s[L.S_XI_T] <= 1.0
    assert s[L.S_XI_S] + s[L.S_XI_T] <= 1.0 + 1e-12
