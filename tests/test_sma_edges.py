"""The SMA kernel and the source's zone selector at, just below and just above their limits,
and mid-band against the closed forms of physics.md §1 (a start or end point alone cannot tell
a fraction that converts from one that does not: at the band's end the caps force the answer).
Parameters: Actuator() defaults (M_f 32.1, M_s 47, A_s 49.4, A_f 56.6 degC, C_A 7.4, C_M 6.7
MPa/degC, sigma_s_cr 36.7, sigma_f_cr 136.7 MPa)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from orca_ctrl import zone_selector as Z
from sim_plant.actuator import Actuator
from sim_plant.physics import layout as L
from sim_plant.physics.sma import M_f_star, classify_zone, sma_advance, sma_init, transform

P = Actuator().to_params()
M_F, M_S, SIG_F = P[L.P_M_F], P[L.P_M_S], P[L.P_SIG_F_CR]
EPS = 1e-9
DT = 0.005


def _state(T1_i, sig_i, xS_i, xT_i, xS_a, xT_a):
    s = np.zeros(L.N_S)
    s[L.S_M_T1], s[L.S_M_SIG], s[L.S_M_XI_S], s[L.S_M_XI_T] = T1_i, sig_i, xS_i, xT_i
    s[L.S_XI_S], s[L.S_XI_T] = xS_a, xT_a
    return s


def test_M_f_star_below_at_and_above_sigma_f_cr():
    # below and at sigma_f_cr the cooling band ends at M_f; above, M_s + (sigma - sigma_f_cr)/C_M
    assert (M_F, M_S, SIG_F, P[L.P_C_M]) == (32.1, 47.0, 136.7, 6.7)
    assert M_f_star(100.0, P) == M_F
    assert M_f_star(SIG_F - EPS, P) == M_F
    assert M_f_star(SIG_F, P) == M_F
    assert M_f_star(SIG_F + EPS, P) == pytest.approx(M_S + EPS / 6.7, abs=1e-12)
    assert M_f_star(SIG_F + 6.7, P) == pytest.approx(48.0, abs=1e-12)


def test_zone2_needs_T1_strictly_above_M_s():
    # at 80 MPa, T1 = M_s: se = 80 (in the detwinning band) but T1 > M_s fails; th = 36.2 < A_s
    assert classify_zone(47.0, 80.0, -1, -1, P) == 0
    assert classify_zone(47.0 + EPS, 80.0, -1, -1, P) == 2
    assert classify_zone(47.0 - EPS, 80.0, -1, -1, P) == L.ZONE_5_COOL_UNLOAD


def test_zone4_includes_T1_equal_M_f():
    assert classify_zone(32.1, 80.0, 1, 1, P) == 4
    assert classify_zone(32.1 - EPS, 80.0, 1, 1, P) == 4
    assert classify_zone(32.1 + EPS, 80.0, 1, 1, P) == L.ZONE_5_HEAT_LOAD


def test_zone5_steady_temperature_counts_as_heating():
    # dT1 >= 0 is "heating": steady T1 with steady/unloading stress transforms nothing (zone 0),
    # steady T1 with loading is 5''; only dT1 < 0 is cooling
    assert classify_zone(40.0, 80.0, 0, 0, P) == 0
    assert classify_zone(40.0, 80.0, 0, -1, P) == 0
    assert classify_zone(40.0, 80.0, 0, 1, P) == L.ZONE_5_HEAT_LOAD
    assert classify_zone(40.0, 80.0, -1, 0, P) == L.ZONE_5_COOL_UNLOAD
    assert classify_zone(40.0, 80.0, -1, 1, P) == L.ZONE_5_COOL_LOAD


def test_cooling_at_constant_stress_in_zone5_is_unloading():
    # ds = 0 is not loading: cooling from M_s to 40 degC at 80 MPa runs 5''' (= zone 3) with
    # memory T1_i = M_s: xi_T = 1/2 + 1/2 cos(pi (40 - M_f)/(M_s - M_f)) = 0.452631
    s = np.zeros(L.N_S)
    sma_init(47.0, 80.0, 0.0, 0.0, s, P)
    sma_advance(40.0, 80.0, s, P)
    assert int(s[L.S_ZONE]) == L.ZONE_5_COOL_UNLOAD
    assert s[L.S_XI_S] == 0.0
    assert s[L.S_XI_T] == pytest.approx(0.5 + 0.5 * math.cos(math.pi * (40.0 - M_F) / (M_S - M_F)), abs=1e-12)


def test_zone5p_twinned_follows_the_current_detwinned_fraction():
    # memory (45 degC, 50 MPa, 0.2, 0.3); at (35 degC, 60 MPa):
    # xi_S = 0.6 + 0.4 cos(pi (60-136.7)/(50-136.7)) = 0.225974,
    # xi_T = ((1-xi_S)+0.3)/2 + ((1-xi_S)-0.3)/2 cos(pi (35-32.1)/(45-32.1)) = 0.717333
    s = _state(45.0, 50.0, 0.2, 0.3, 0.1, 0.3)
    transform(L.ZONE_5_COOL_LOAD, 35.0, 60.0, s, P)
    xS = 0.6 + 0.4 * math.cos(math.pi * (60.0 - SIG_F) / (50.0 - SIG_F))
    room = 1.0 - xS  # the current detwinned fraction's room, not the memory's
    xT = 0.5 * (room + 0.3) + 0.5 * (room - 0.3) * math.cos(math.pi * (35.0 - M_F) / (45.0 - M_F))
    assert s[L.S_XI_S] == pytest.approx(xS, abs=1e-12) and xS == pytest.approx(0.225974, abs=1e-6)
    assert s[L.S_XI_T] == pytest.approx(xT, abs=1e-12) and xT == pytest.approx(0.717333, abs=1e-6)


def test_selector_first_change_is_not_held():
    # nothing was selected before the first call: the next call may change at once
    zs, zp = Z.new_state(), Z.default_params()
    assert Z.select_zone(25.0, 200.0, DT, zs, zp, P) == 0
    assert Z.select_zone(80.0, 200.0, DT, zs, zp, P) == 1
    assert zs[Z.ZS_CHANGES] == 1.0


def test_selector_hold_releases_exactly_at_20_ticks():
    zs, zp = Z.new_state(), Z.default_params()
    Z.select_zone(25.0, 200.0, DT, zs, zp, P)
    assert Z.select_zone(80.0, 200.0, DT, zs, zp, P) == 1  # change: hold starts
    zones = [Z.select_zone(25.0, 200.0, DT, zs, zp, P) for _ in range(21)]  # candidate 0
    assert zones[:19] == [1] * 19  # held 0.005 .. 0.095 s
    assert zones[19] == 0  # held 0.1 s (to within float round-off): released
    assert zs[Z.ZS_CHANGES] == 2.0


def test_direction_deadband_edges_keep_the_old_flag():
    band = 0.5
    assert Z._direction(band, band, -1.0) == -1.0  # at the edge: inside
    assert Z._direction(band - EPS, band, -1.0) == -1.0
    assert Z._direction(band + EPS, band, -1.0) == 1.0
    assert Z._direction(-band, band, 1.0) == 1.0
    assert Z._direction(-band - EPS, band, 1.0) == -1.0
    assert Z._direction(0.0, 0.0, -1.0) == -1.0  # zero deadband: zero derivative keeps the flag


def test_zone4_twinned_converts_in_proportion_mid_band():
    # memory (25 degC, 50 MPa, 0.2, 0.4): at 100 MPa xi_S = 0.6 + 0.4 cos(pi (100-136.7)/(50-136.7))
    # = 0.695456 and xi_T = 0.4/(1-0.2) (1 - xi_S) = 0.152272 (not xi_T_i, and below 1 - xi_S)
    s = _state(25.0, 50.0, 0.2, 0.4, 0.1, 0.4)
    transform(4, 25.0, 100.0, s, P)
    xS = 0.6 + 0.4 * math.cos(math.pi * (100.0 - SIG_F) / (50.0 - SIG_F))
    xT = 0.4 / (1.0 - 0.2) * (1.0 - xS)  # in proportion to what detwinned
    assert s[L.S_XI_S] == pytest.approx(xS, abs=1e-12) and xS == pytest.approx(0.695456, abs=1e-6)
    assert s[L.S_XI_T] == pytest.approx(xT, abs=1e-12) and xT == pytest.approx(0.152272, abs=1e-6)
