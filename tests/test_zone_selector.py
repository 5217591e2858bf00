"""Zone selector (orca_ctrl.zone_selector): low-pass, direction hysteresis, 0.1 s hold,
zone conditions from sim_plant.physics.sma.classify_zone, memory reset on change."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from orca_ctrl import ekf as E
from orca_ctrl import zone_selector as Z
from sim_plant.actuator import Actuator
from sim_plant.physics import layout as L
from sim_plant.physics.sma import classify_zone, sma_init

DT = 0.005
P = Actuator().to_params()
HOLD_TICKS = round(0.1 / DT)


def _run(T1, sig, zp=None):
    zs = Z.new_state()
    out = np.empty(len(T1), dtype=np.int64)
    Z.select_sequence(
        np.asarray(T1, float), np.asarray(sig, float), DT, zs, Z.default_params() if zp is None else zp, P, out
    )
    return out, zs


def _change_gaps(z):
    idx = np.nonzero(np.diff(z))[0] + 1
    return np.diff(idx), idx


def test_low_pass_is_first_order_50_Hz():
    zs = Z.new_state()
    zp = Z.default_params()
    Z.select_zone(25.0, 200.0, DT, zs, zp, P)
    Z.select_zone(35.0, 200.0, DT, zs, zp, P)
    a = 2 * math.pi * 50 * DT
    a = a / (1 + a)
    assert zs[Z.ZS_T1F] == pytest.approx(25.0 + a * 10.0, rel=1e-14)
    assert zs[Z.ZS_DT1] == pytest.approx(a * 10.0 / DT, rel=1e-12)


def test_direction_flags_have_hysteresis_and_ignore_noise():
    rng = np.random.default_rng(0)
    zs = Z.new_state()
    zp = Z.default_params(deadband_T_C_per_s=2.0)
    dirs = []
    T = 40.0
    for k in range(400):  # ramp up at 20 degC/s, then noisy plateau
        T = 40.0 + 20.0 * DT * min(k, 200)
        Z.select_zone(T + (rng.normal() * 0.001 if k >= 200 else 0.0), 10.0, DT, zs, zp, P)
        dirs.append(zs[Z.ZS_DIR_T])
    dirs = np.array(dirs)
    assert np.all(dirs[5:200] == 1.0)
    assert np.all(dirs[200:] == 1.0)  # the plateau's noise stays inside the deadband: flag kept


def test_zone_5_paths_from_filtered_derivatives():
    # sigma_s_cr < sigma < sigma_f_cr and M_f < T1 < M_s: zone 5, split by path
    n = 200
    T_down = np.linspace(45.0, 35.0, n)
    T_up = T_down[::-1]
    s_up = np.linspace(60.0, 110.0, n)
    s_down = s_up[::-1]
    z, _ = _run(T_down, s_up)
    assert z[-1] == 5  # 5'  cooling and loading
    z, _ = _run(T_up, s_up)
    assert z[-1] == 6  # 5'' heating and loading
    z, _ = _run(T_down, s_down)
    assert z[-1] == 7  # 5''' cooling and unloading
    z, _ = _run(T_up, s_down)
    assert z[-1] == 0  # heating and unloading: nothing transforms


def test_new_zone_is_held_for_a_tenth_of_a_second():
    # T1 flips across M_s* (zone 2 / zone 0 boundary at 200 MPa) every tick
    Ms_star = 47.0 + (200.0 - 36.7) / 6.7
    T = np.where(np.arange(400) % 2 == 0, Ms_star - 1.0, Ms_star + 1.0)
    z, _ = _run(T, np.full(400, 200.0))
    gaps, idx = _change_gaps(z)
    assert idx.size >= 10
    assert gaps.min() >= HOLD_TICKS


def test_steady_inputs_give_classify_zone():
    for T1, sig in ((25.0, 200.0), (80.0, 200.0), (60.0, 200.0), (40.0, 10.0), (25.0, 80.0)):
        z, _ = _run(np.full(50, T1), np.full(50, sig))
        assert z[-1] == classify_zone(T1, sig, 0, 0, P)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.tuples(st.floats(10.0, 110.0), st.floats(0.0, 300.0)), min_size=30, max_size=400), st.floats(0.0, 5.0)
)
def test_no_chatter_faster_than_the_hold(seq, db):
    T1 = np.array([a for a, _ in seq])
    sig = np.array([b for _, b in seq])
    z, zs = _run(T1, sig, Z.default_params(deadband_T_C_per_s=db))
    gaps, idx = _change_gaps(z)
    if gaps.size:
        assert gaps.min() >= HOLD_TICKS
    assert zs[Z.ZS_CHANGES] == idx.size
    assert set(np.unique(z)) <= set(range(8))


def test_zone_change_resets_the_memory_in_the_filter_model():
    """The selector only chooses; f hands the zone to sma_advance_in_zone, whose zone
    change sets the memory to the previous step's values."""
    s = np.zeros(L.N_S)
    sma_init(70.0, 200.0, 1.0, 0.0, s, P)
    x = np.array([70.0, 50.0, 1.0, 0.0, s[L.S_EPS], 0.3, 200.0, 15.0])
    xo = np.empty(8)
    W = E.new_workspace()[0]
    W[E.W_MODEL, 0] = DT
    assert int(s[L.S_ZONE]) == classify_zone(70.0, 200.0, 1, -1, P)
    # force zone 1 from outside (as the selector would)
    s[L.S_ZONE] = 0
    E.f_sma(x, 2.0, E.DRIVE_VOLTAGE, 1, DT, s, P, W, xo, False)
    assert int(s[L.S_ZONE]) == 1
    assert s[L.S_M_T1] == 70.0 and s[L.S_M_SIG] == 200.0
    assert s[L.S_M_XI_S] == 1.0 and s[L.S_M_EPS] == x[4]
    # staying in the zone keeps the memory
    x2 = xo.copy()
    E.f_sma(x2, 2.0, E.DRIVE_VOLTAGE, 1, DT, s, P, W, xo, False)
    assert s[L.S_M_T1] == 70.0


def test_estimator_zone_follows_the_selector():
    from drivers.interface import S_STRAIN, S_VALID, new_sample
    from orca_ctrl.estimator import make_estimator

    est = make_estimator({"zone_mode": "selector"})
    z0 = est.zone
    smp = new_sample()
    smp[S_VALID] = 1.0
    smp[S_STRAIN] = est.x[4]
    zones = []
    for _k in range(600):
        est.update(2.0, smp, DT)  # heat hard: zone 0 -> 1 (and on)
        smp[S_STRAIN] = est.x[4]
        zones.append(est.zone)
    zones = np.array(zones)
    assert 1 in zones
    gaps, _ = _change_gaps(zones)
    assert gaps.size == 0 or gaps.min() >= HOLD_TICKS
    assert est.stats()["zone_changes"] == int(np.count_nonzero(np.diff(zones))) + (zones[0] != z0)


def test_direction_flag_flips_on_a_real_reversal_and_zone_follows_the_path():
    """A falling ramp must flip the temperature flag to -1 (a flag stuck at +1 would pass
    the plateau test), and the cooling band at 80 MPa (M_f < T1 < M_s, loading absent)
    must then read as 5''' (cooling) rather than heating's zone 0."""
    zs = Z.new_state()
    zp = Z.default_params(deadband_T_C_per_s=2.0)
    dirs, zones = [], []
    for k in range(600):  # 46 -> 40 degC in 1 s, then 40 -> 34 degC in 1 s
        T = 46.0 - 6.0 * DT * k / 1.0 if k < 200 else (40.0 if k < 300 else 40.0 - 6.0 * DT * (k - 300))
        zones.append(Z.select_zone(T, 80.0, DT, zs, zp, P))
        dirs.append(zs[Z.ZS_DIR_T])
    dirs = np.array(dirs)
    assert np.all(dirs[20:200] == -1.0)  # cooling at 6 degC/s, well past the deadband
    assert set(zones[20:200]) == {L.ZONE_5_COOL_UNLOAD}
    # heating back up through the same band flips the flag and transforms nothing (zone 0)
    zs2 = Z.new_state()
    for k in range(200):
        z = Z.select_zone(34.0 + 6.0 * DT * k, 80.0, DT, zs2, zp, P)
    assert zs2[Z.ZS_DIR_T] == 1.0 and z == 0
