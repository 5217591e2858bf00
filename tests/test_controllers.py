"""Controllers (orca_ctrl.controllers): standard PI, variable PI zones/latches/gains,
the A_H direct action at and below its threshold, the force P loop."""

from __future__ import annotations

import math

import numpy as np
import pytest

from orca_ctrl.controllers import ControllerSettings, make_controller
from orca_ctrl.interfaces import (
    CZ_A,
    CZ_A100,
    CZ_AH,
    CZ_FC,
    CZ_FH,
    CZ_M,
    CZ_MH,
    X_EPS,
    X_SIGMA,
    X_T1,
    X_T2,
    X_XI_S,
    X_XI_T,
)

DT = 0.005
MS_STAR = 47.0 + (200.0 - 36.7) / 6.7  # 71.37 degC at 200 MPa


def _x(eps=0.02, T1=80.0, T2=50.0, xi_S=0.5, xi_T=0.0, sigma=200.0):
    x = np.zeros(8)
    x[X_EPS], x[X_T1], x[X_T2], x[X_XI_S], x[X_XI_T], x[X_SIGMA] = eps, T1, T2, xi_S, xi_T, sigma
    x[7] = 15.0
    return x


# --- standard PI ------------------------------------------------------------------------
def test_spi_law_saturation_and_heating_only():
    c = make_controller({"kind": "spi"})
    x = _x(eps=0.0301)
    u = c.update(0.03, math.nan, x, 0, DT)  # e = -1e-4: K_P e = 0.2 V, I = 40 * 1e-4 * dt
    assert u == pytest.approx(0.2 + 40 * 1e-4 * DT, rel=1e-12)
    assert c.controller_zone == CZ_FH
    x[X_EPS] = 0.035  # e = -5e-3: 10 V demanded -> V_sat
    assert c.update(0.03, math.nan, x, 0, DT) == 2.0
    assert c.stats()["saturated_ticks"] == 1
    c.reset()
    x[X_EPS] = 0.02  # e > 0: no active cooling
    assert c.update(0.03, math.nan, x, 0, DT) == 0.0
    assert c.controller_zone == CZ_FC


def test_spi_integral_clamp_and_reset_on_every_reference_change():
    c = make_controller({"kind": "spi"})
    x = _x(eps=0.0302)  # e = -2e-4 forever
    for _ in range(200_000):  # 40 * 2e-4 * 1000 s = 8 V unclamped
        c.update(0.03, math.nan, x, 0, DT)
    assert c.integral == 0.6
    u = c.update(0.03, math.nan, x, 0, DT)
    assert u == pytest.approx(0.4 + 0.6)
    c.update(0.0301, math.nan, x, 0, DT)  # reference change: integral restarts
    assert c.integral == pytest.approx(40 * 1e-4 * DT)
    x[X_EPS] = 0.02  # positive error drains it, never below 0
    for _ in range(1000):
        c.update(0.0301, math.nan, x, 0, DT)
    assert c.integral == 0.0


def test_feedback_measurement_option_uses_y():
    c = make_controller({"kind": "spi", "feedback": "measurement"})
    x = _x(eps=0.02)
    assert c.update(0.03, 0.0301, x, 0, DT) > 0.0  # y says too long: heat (the estimate would say 0)
    assert c.update(0.03, math.nan, x, 0, DT) == pytest.approx(c.integral)  # NaN y: the estimate


# --- variable PI: logic zones and gains ------------------------------------------------------
def _vpi():
    return make_controller({"kind": "vpi"})


def test_vpi_logic_zones_and_gains():
    c = _vpi()
    x = _x(eps=0.0305, xi_S=0.6)
    c.update(0.03, math.nan, x, 0, DT)
    assert c.controller_zone == CZ_FH and c.cs[11] == -4000.0 and c.cs[12] == -40.0
    c.update(0.03, math.nan, x, 1, DT)
    assert c.controller_zone == CZ_A and c.cs[11] == -6000.0 and c.cs[12] == -300.0
    c.update(0.03, math.nan, x, 2, DT)
    assert c.controller_zone == CZ_M and c.cs[11] == -4000.0
    for zone in (3, 4, 5, 6, 7):  # Zone in 2..5 (5', 5'', 5''' are 5, 6, 7)
        c.update(0.03, math.nan, x, zone, DT)
        assert c.controller_zone == CZ_M
    x[X_EPS] = 0.0295
    c.reset()
    c.update(0.03, math.nan, x, 0, DT)
    assert c.controller_zone == CZ_FC


def _step_down(c, x):
    """Reference 3 % then 1 %: the last step went down (contraction)."""
    c.update(0.03, math.nan, x, 0, DT)
    c.update(0.01, math.nan, x, 0, DT)


def _step_up(c, x):
    c.update(0.01, math.nan, x, 0, DT)
    c.update(0.03, math.nan, x, 0, DT)


def test_A_H_sets_only_while_contracting_in_A_with_positive_error():
    c = _vpi()
    x = _x(eps=0.0105, T1=82.0)
    _step_down(c, x)
    c.update(0.01, math.nan, x, 1, DT)  # e < 0 in zone 1: A
    assert c.controller_zone == CZ_A and not c.latches()["A_H"]
    x[X_EPS] = 0.0099  # e > K_H = 0 while in A and contracting
    c.update(0.01, math.nan, x, 1, DT)
    assert c.controller_zone == CZ_AH and c.latches()["A_H"]
    x[X_EPS] = 0.0105  # latched: stays even when e < 0 again
    c.update(0.01, math.nan, x, 1, DT)
    assert c.controller_zone == CZ_AH
    # resolved ambiguity: after a step UP the same situation must not set A_H
    c2 = _vpi()
    _step_up(c2, x)
    x[X_EPS] = 0.0099  # e = 0.03 - 0.0099 > 0, still in zone 1
    c2.update(0.03, math.nan, x, 1, DT)  # last step was up: the wire must be released
    assert not c2.latches()["A_H"] and c2.controller_zone != CZ_AH
    c3 = _vpi()
    _step_up(c3, x)
    x[X_EPS] = 0.031
    c3.update(0.03, math.nan, x, 1, DT)  # e < 0: no
    x[X_EPS] = 0.0295
    c3.update(0.03, math.nan, x, 1, DT)  # e > 0 in zone 1 after a step up: no A_H
    assert not c3.latches()["A_H"] and c3.controller_zone == CZ_A


def test_A_H_resets_on_reference_change_and_on_zone_2_to_5():
    for how in ("ref", 2, 3, 5, 7):
        c = _vpi()
        x = _x(eps=0.0099, T1=82.0)
        _step_down(c, x)
        c.update(0.01, math.nan, x, 1, DT)
        assert c.latches()["A_H"]
        if how == "ref":
            c.update(0.012, math.nan, x, 1, DT)
            assert not c.latches()["A_H"]
        else:
            c.update(0.01, math.nan, x, how, DT)
            assert not c.latches()["A_H"] and c.controller_zone == CZ_M


def test_M_H_sets_only_while_extending_in_M_with_non_positive_error():
    c = _vpi()
    x = _x(eps=0.025, T1=65.0, T2=55.0)
    _step_up(c, x)
    c.update(0.03, math.nan, x, 2, DT)  # e > 0: M
    assert c.controller_zone == CZ_M
    x[X_EPS] = 0.03  # e <= 0 (equality included)
    c.update(0.03, math.nan, x, 2, DT)
    assert c.controller_zone == CZ_MH and c.latches()["M_H"]
    assert c.cs[11] == pytest.approx(-200.0 * (90.0 - 55.0)) and c.cs[12] == -80.0
    x[X_EPS] = 0.028
    c.update(0.03, math.nan, x, 0, DT)  # latched through zone 0
    assert c.controller_zone == CZ_MH
    # not while contracting
    c2 = _vpi()
    _step_down(c2, x)
    x[X_EPS] = 0.009
    c2.update(0.01, math.nan, x, 2, DT)
    assert not c2.latches()["M_H"] and c2.controller_zone == CZ_M


def test_M_H_resets_on_reference_change_and_on_zone_1():
    for how in ("ref", 1):
        c = _vpi()
        x = _x(eps=0.0301, T1=65.0)
        _step_up(c, x)
        c.update(0.03, math.nan, x, 2, DT)
        assert c.latches()["M_H"]
        if how == "ref":
            c.update(0.01, math.nan, x, 2, DT)
        else:
            c.update(0.03, math.nan, x, 1, DT)
        assert not c.latches()["M_H"]


def test_A_100_sets_on_full_austenite_and_resets_in_M():
    c = _vpi()
    x = _x(eps=0.004, T1=90.0, xi_S=0.0, xi_T=5e-7)
    _step_down(c, x)
    c.update(0.005, math.nan, x, 0, DT)
    assert c.latches()["A_100"] and c.controller_zone == CZ_A100
    assert c.cs[11] == pytest.approx(-250.0 / 200.0) and c.cs[12] == 0.0
    c.update(0.005, math.nan, x, 1, DT)  # zone 1 alone does not leave A_100
    assert c.controller_zone == CZ_A100
    x[X_XI_T] = 0.01
    c.update(0.005, math.nan, x, 2, DT)  # controller zone M resets it
    assert not c.latches()["A_100"] and c.controller_zone == CZ_M
    # reset dominates a simultaneous set
    x[X_XI_T] = 0.0
    c.update(0.005, math.nan, x, 2, DT)
    assert not c.latches()["A_100"]
    # sigma floor in the gain
    c2 = _vpi()
    x2 = _x(xi_S=0.0, sigma=0.0)
    c2.update(0.01, math.nan, x2, 0, DT)
    assert c2.cs[11] == pytest.approx(-250.0 / 1.0)


# --- the A_H direct action ------------------------------------------------------------------
def _in_A_H(T1, eps=0.0099):
    c = _vpi()
    x = _x(eps=0.0105, T1=T1)
    _step_down(c, x)
    x[X_EPS] = eps
    u = c.update(0.01, math.nan, x, 1, DT)
    assert c.controller_zone == CZ_AH
    return c, x, u


def test_A_H_law_above_threshold():
    T1 = MS_STAR + 2.0 + 5.0  # gap 5 degC
    c, x, u = _in_A_H(T1, eps=0.0099)
    # K_I = 0 in A_H: no integral term (what F_H had accumulated is cleared)
    assert c.integral == 0.0
    assert u == pytest.approx(-500.0 * 1e-4 + 0.5 / 5.0, rel=1e-9)
    # the "frozen" variant keeps it
    c2 = make_controller({"kind": "vpi", "integral_in_KI0_zones": "frozen"})
    x = _x(eps=0.0105, T1=T1)
    _step_down(c2, x)
    x[X_EPS] = 0.0099
    u2 = c2.update(0.01, math.nan, x, 1, DT)
    assert c2.controller_zone == CZ_AH and 0.0 < c2.integral < 1e-3
    assert u2 == pytest.approx(-500.0 * 1e-4 + c2.integral + 0.5 / 5.0, rel=1e-9)
    c, x, u = _in_A_H(T1, eps=0.0099 - 0.003)  # large positive error: law + K_P e < 0 -> 0 V
    assert u == 0.0


@pytest.mark.parametrize("gap", [0.25, 0.1, 1e-12, 0.0, -1e-12, -3.0, -40.0])
def test_A_H_at_or_below_threshold_drives_V_sat(gap):
    """gap <= K_TC / V_sat (0.25 degC): where the law saturates, is singular (0) or
    negative, the output is V_sat whatever the error: never let go of the position."""
    c, x, u = _in_A_H(MS_STAR + 2.0 + gap, eps=0.0099 - 0.002)
    assert u == 2.0
    assert math.isfinite(u)


def test_A_H_just_above_threshold_is_continuous_with_the_law():
    c, x, u = _in_A_H(MS_STAR + 2.0 + 0.2500001, eps=0.01 - 1e-12)  # e = +1e-12
    assert u == pytest.approx(2.0, rel=1e-5)


# --- force controller ----------------------------------------------------------------------
def test_force_P_law_held_between_10_Hz_updates():
    c = make_controller({"kind": "force", "u_sat": 3.0, "K_p_force": 60.0, "force_every": 20})
    x = _x()
    u0 = c.update(1.0, 0.99, x, 0, DT)  # 60 * 0.01 = 0.6
    assert u0 == pytest.approx(0.6)
    for _ in range(19):  # held for the rest of the 0.1 s
        assert c.update(1.0, 0.5, x, 0, DT) == u0
    assert c.update(1.0, 0.98, x, 0, DT) == pytest.approx(1.2)
    c2 = make_controller({"kind": "force", "u_sat": 3.0, "force_every": 1})
    assert c2.update(1.0, 0.0, x, 0, DT) == 3.0  # saturated
    assert c2.update(1.0, 2.0, x, 0, DT) == 0.0  # no negative current


def test_settings_validation():
    with pytest.raises(ValueError, match="u_sat"):
        make_controller({"u_sat": -1.0})
    with pytest.raises(ValueError, match="u_min"):
        ControllerSettings(u_min=3.0, u_sat=2.0)
    with pytest.raises(ValueError, match="gains"):
        ControllerSettings(gains={"Z": (1.0, 1.0)})
    with pytest.raises(ValueError, match="kind"):
        make_controller({"kind": "pid"})


def test_make_controller_from_service_config():
    from orca_ctrl.config import OrcaConfig

    cfg = OrcaConfig.model_validate({"controller": {"kind": "vpi"}})
    c = make_controller(cfg)
    assert c.settings.kind == "vpi" and c.settings.u_sat == 2.0


def test_current_drive_converts_the_volt_gains_by_the_nominal_resistance():
    from orca_ctrl.config import config_from_dict
    from orca_ctrl.controllers import CP_GAINS, CP_I_CLAMP, CP_K_TC, CP_KI, CP_KP, make_controller
    from orca_ctrl.factory import make_pi_controller, nominal_resistance

    v = make_controller(config_from_dict({"controller": {"kind": "vpi"}}))
    i = make_controller(config_from_dict({"controller": {"kind": "vpi", "drive": "current"}}))
    R = nominal_resistance(config_from_dict({}))
    assert 0.25 < R < 0.35  # 0.65 mm x 100 mm NiTiCu, austenitic: ~0.30 Ohm
    for slot in (CP_KP, CP_KI, CP_I_CLAMP, CP_K_TC, CP_GAINS, CP_GAINS + 1):
        assert i.cp[slot] == pytest.approx(v.cp[slot] / R)
    assert i.settings.u_sat == 7.0 and v.settings.u_sat == 2.0
    # the plain PI (controller.kind = "pi", and the fallback) converts the same way
    pv = make_pi_controller(config_from_dict({"controller": {"kind": "pi"}}))
    pi = make_pi_controller(config_from_dict({"controller": {"kind": "pi", "drive": "current"}}))
    assert (pi.K_P, pi.K_I, pi.I_clamp) == pytest.approx((pv.K_P / R, pv.K_I / R, pv.I_clamp / R))


def test_current_drive_service_tracks_the_square_reference():
    import numpy as np

    from orca_ctrl.config import config_from_dict
    from orca_ctrl.factory import make_controller as mk_ctl
    from orca_ctrl.factory import make_estimator as mk_est
    from orca_ctrl.loop import COL, ControlLoop, RecordRing
    from orca_ctrl.protocols import SquareReference
    from orca_ctrl.runtime.safety import Safety
    from sim_plant.rig import make_sim_rig

    # with the volt gains read as amps and a 2 A ceiling the wire never left 28 degC
    cfg = config_from_dict({"loop": {"pace": "fast"}, "controller": {"drive": "current"}})
    rig = make_sim_rig(cfg)
    loop = ControlLoop(
        rig,
        mk_est(cfg),
        mk_ctl(cfg),
        Safety(cfg.safety, drive_current=True, u_max=7.0),
        SquareReference().ref,
        pace="fast",
        ring=RecordRing(1 << 14),
    )
    loop.warm()
    rig.start()
    res = loop.run(60.0)
    assert not res.faults
    rows = loop.ring.buf[: loop.ring.written]
    t, eps, ref = rows[:, COL["t"]], rows[:, COL["true_eps"]], rows[:, COL["ref"]]
    for lo, hi in ((15.0, 20.0), (35.0, 40.0), (41.5, 42.0)):
        m = (t > lo) & (t < hi)
        assert np.mean(np.abs(eps[m] - ref[m])) < 2e-3
    assert rows[:, COL["u"]].max() == pytest.approx(7.0)
