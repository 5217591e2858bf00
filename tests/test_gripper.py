"""The reduced Orca gripper: calibration targets, the no-refit graphene prediction,
force at rest and after cooling, the stress solve, energy balance, validation."""

import json
import math

import numpy as np
import pytest
from pydantic import ValidationError

from sim_plant import gripper as G
from sim_plant.physics import gripper_kernels as GK
from sim_plant.physics.sma import M_f_star


@pytest.fixture(scope="module")
def plain_run():
    d = G.GripperDevice()
    I = G.plain_current(d)
    return d, I, G.source_protocol(d, I, record_every=1)


@pytest.fixture(scope="module")
def gnp5_run():
    d = G.GripperDevice().with_matrix("gnp5")
    I = G.device_current(d)
    return d, I, G.source_protocol(d, I, record_every=1)


# --- calibration targets, reproduced by the stored defaults -------------------------
def test_one_newton_at_six_seconds(plain_run):
    _, I, r = plain_run
    assert 1.0 < I < 10.0
    assert r["time_to_target_s"] == pytest.approx(6.0, abs=0.2)


def test_max_force_about_1_5_N():
    mf = G.max_force(G.GripperDevice())
    assert mf["max_force_N"] == pytest.approx(1.5, abs=0.15)
    assert mf["force_at_T_max_N"] == pytest.approx(mf["max_force_N"], rel=0.05)  # saturated by 90 degC


def test_release_88_s_and_reset_175_s_within_5_percent(plain_run):
    _, _, r = plain_run
    assert r["release_time_s"] == pytest.approx(88.0, rel=0.05)
    assert r["reset_time_s"] == pytest.approx(175.0, rel=0.05)
    assert r["release_time_s"] < r["reset_time_s"]
    assert r["contact_time_s"] == pytest.approx(G.T_CONTACT_S, rel=0.05)  # jaws on the fixtures at ~2 s


def test_calibration_script_reproduces_the_stored_defaults(capsys):
    from sim_plant import gripper_calibration as C

    assert C.main(["--json", "--quiet"]) == 0
    out = json.loads(capsys.readouterr().out)
    d = G.GripperDevice()
    for k in C.FITTED:
        assert out["fitted"][k] == pytest.approx(getattr(d, k), rel=2e-3), k
    a = out["stored_defaults_achieved"]
    assert a["release_time_s"] == pytest.approx(88.0, abs=1.0)
    assert a["reset_time_s"] == pytest.approx(175.0, abs=1.0)
    assert a["contact_time_s"] == pytest.approx(2.0, abs=0.05)


def test_bisection_current_is_by_construction():
    d = G.GripperDevice()
    I = G.calibrated_current(d)
    p = G.GripperPlant(d)
    assert p.run_to_force(I) == pytest.approx(6.0, abs=d.dt)
    p.reset()
    assert p.run_to_force(0.97 * I) > 6.0 + 0.1  # time to target falls with the current
    with pytest.raises(ValueError, match="cannot reach"):
        G.calibrated_current(d, I_hi=1.0)
    with pytest.raises(ValueError, match="already at"):
        G.calibrated_current(d, I_lo=5.0)


# --- graphene device: predicted, no refit --------------------------------------------
def test_gnp5_changes_only_the_matrix():
    plain, gnp5 = G.GripperDevice(), G.GripperDevice().with_matrix("gnp5")
    a, b = plain.model_dump(), gnp5.model_dump()
    assert {k for k in a if a[k] != b[k]} == {"matrix"}
    assert gnp5.material.k == 0.399 and plain.material.k == 0.256  # physics.md table, 5 and 0 wt %
    assert G.GripperPlant(gnp5).p[23] == 0.399  # P_K_MAT reaches the kernels
    assert (plain.mechanics.E, gnp5.mechanics.E) == (0.115, 0.168)  # the mechanical table
    assert gnp5.K_body_MPa > 1.4 * plain.K_body_MPa  # the stiffer body returns harder
    assert gnp5.sigma_pre_MPa > 1.4 * plain.sigma_pre_MPa
    assert G.GripperPlant(gnp5).gp[GK.GP_K_B] == gnp5.K_body_MPa


def test_gnp5_body_draws_heat_from_the_wire_faster():
    """The thermal model alone (no SMA: the matrix is the only difference): the same
    hot wire (70 degC) in a body at 30 degC cools faster into the more conductive body."""
    from sim_plant.physics.thermal import radial_means, radial_step

    T1 = {}
    for m in ("plain", "gnp5"):
        p = G.GripperPlant(G.GripperDevice(matrix=m))
        T = p.T.copy()
        T[: p.n_wire] = 70.0
        T[p.n_wire :] = 30.0
        for _ in range(200):  # 1 s
            radial_step(T, 0.0, 0.0, p.device.h, p.p[22], 0.005, p.n_wire, p.faces, p.halves, p.vol, p.work, p.p)
        T1[m] = radial_means(T, p.n_wire, p.vol)[0]
    assert 70.0 - T1["gnp5"] > 1.05 * (70.0 - T1["plain"])


def test_gnp5_prediction_at_its_own_current(plain_run, gnp5_run):
    """Each device at its own current (1 N in 6 s): the graphene body takes more current
    and more energy (as the source measured); its release and reset are predicted, with
    no refit - docs/gripper.md compares them with the source."""
    _, Ip, rp = plain_run
    _, I5, r5 = gnp5_run
    assert r5["time_to_target_s"] == pytest.approx(6.0, abs=0.01)
    assert I5 > Ip + 0.05
    assert r5["energy_J"] > rp["energy_J"]
    assert r5["release_time_s"] is not None and r5["reset_time_s"] is not None


# --- force at rest, after cooling -------------------------------------------------------
def test_force_zero_when_cold():
    p = G.GripperPlant()
    assert p.F == 0.0 and p.sigma == p.device.sigma_pre_MPa
    rec = p.run(np.zeros(400))  # 2 s at ambient, no current
    assert np.max(np.abs(rec[:, 1])) < 1e-9
    assert p.xi == pytest.approx(1.0)


def test_force_never_negative_after_release(plain_run):
    """One-sided contact: after power off the force falls to exactly 0 and stays there
    (the jaws leave the fixtures), the quasi-static cycle likewise."""
    _, _, r = plain_run
    rec = r["_records"]
    assert r["min_force_after_release_N"] == 0.0
    assert rec[:, 1].min() == 0.0
    mf = G.max_force(G.GripperDevice())
    assert mf["force_after_cycle_N"] == 0.0 and mf["_out"][:, 0].min() == 0.0


def test_hold_is_a_p_loop_with_its_steady_error(plain_run):
    _, I, r = plain_run
    rec = r["_records"]
    t_sw = r["switch_time_s"]
    hold = rec[(rec[:, 0] > t_sw + 2.0) & (rec[:, 0] < t_sw + 6.0)]
    # I = 60 (1 - F_meas): a P loop without bias holds below 1 N by I/60
    assert np.all(hold[:, 1] < 1.0)
    assert np.allclose(1.0 - hold[:, 2], hold[:, 3] / 60.0, atol=0.01)
    assert 0.005 < r["holding_rms_error_N"] < 0.1


# --- the stress solve and the spring ---------------------------------------------------
def test_stress_solve_holds_the_spring_relation():
    """Wire and spring agree to 1e-5 MPa at every step but where a change of sigma changes
    the SMA zone and the wire's strain jumps (no exact balance exists there): then the
    solve brackets the jump and its residual is the jump's, a few mN-equivalent at most."""
    d = G.GripperDevice()
    p = G.GripperPlant(d)
    I = G.plain_current(d)
    off = []
    for k in range(3000):  # 15 s: free stroke, contact, the austenite band, then cooling
        p.step(I if k < 1800 else 0.0)
        spring = d.sigma_pre_MPa + d.K_body_MPa * (p.eps_pre - p.eps) + d.K_contact_MPa * max(0.0, p.eps_c - p.eps)
        off.append(abs(spring - p.sigma))
        assert abs(spring - p.sigma) == pytest.approx(abs(p.gq[GK.GQ_RESID]), abs=1e-9)
        assert p.gq[GK.GQ_ITER] < GK._MAX_ITER
    off = np.array(off)
    assert np.sum(off > 1e-5) <= 3
    assert off.max() < 0.01  # MPa: 0.01 MPa is 0.13 mN of force
    assert p.gq[GK.GQ_MAX_ITER] < GK._MAX_ITER


def test_force_proportional_to_g():
    a = G.max_force(G.GripperDevice(g=0.02))["max_force_N"]
    b = G.max_force(G.GripperDevice(g=0.04))["max_force_N"]
    assert b == pytest.approx(2.0 * a, rel=1e-12)


# --- energy balance ---------------------------------------------------------------------
def test_energy_balance_of_the_thermal_model():
    d = G.GripperDevice()
    p = G.GripperPlant(d)
    I = G.plain_current(d)
    p.run(np.full(1200, I))
    lat_heating = p.energy_latent
    assert lat_heating < -0.5  # latent heat absorbed by the austenite transformation
    assert p.energy_wire + p.energy_latent - p.energy_air == pytest.approx(p.stored_heat(), rel=1e-9)
    p.run(np.zeros(4000))
    assert p.energy_latent > lat_heating  # and released again on cooling
    lhs = p.energy_wire + p.energy_latent - p.energy_air
    assert lhs == pytest.approx(p.stored_heat(), rel=1e-9, abs=1e-9)
    assert p.energy_wire > 10.0 and p.energy_air > 0.0


def test_leads_take_9_5_percent_when_cold():
    p = G.GripperPlant()
    p.step(2.0)
    assert p.energy_leads / p.energy_supply == pytest.approx(0.095, rel=1e-6)
    assert p.V == pytest.approx(2.0 * (p.q[6] + p.R_leads), rel=1e-12)  # supply sees wire + leads


def test_reset_time_uses_M_f_star(plain_run):
    d, _, r = plain_run
    p = G.GripperPlant(d)
    assert M_f_star(30.0, p.p) == pytest.approx(32.1)  # below sigma_f_cr: M_f
    assert M_f_star(200.0, p.p) > 50.0


# --- validation ---------------------------------------------------------------------------
@pytest.mark.parametrize(
    "field,value",
    [
        ("h_fixed", 0.5),
        ("body_thickness_mm", 20.0),
        ("sigma_pre_plain_MPa", 40.0),
        ("matrix", "gnp10"),
        ("K_contact_MPa", -1.0),
        ("fixture_gap_mm", 12.0),
        ("stroke", -0.001),
        ("exposed_area", 0.0),
        ("emissivity", 1.01),
    ],
)
def test_device_rejects_out_of_range(field, value):
    with pytest.raises(ValidationError) as e:
        G.GripperDevice(**{field: value})
    assert field in str(e.value)


def test_device_rejects_unknown_field():
    with pytest.raises(ValidationError, match="Kp"):
        G.GripperDevice(Kp=3)


@pytest.mark.parametrize("I", [-0.1, 20.5, math.nan])
def test_plant_rejects_bad_current(I):
    p = G.GripperPlant()
    with pytest.raises(ValueError, match=r"I: .*allowed range \[0, 20\] A"):
        p.step(I)
    with pytest.raises(ValueError, match="u_seq"):
        p.run(np.array([1.0, I]))


def test_protocol_rejects_bad_arguments():
    d = G.GripperDevice()
    with pytest.raises(ValueError, match="K_p"):
        G.source_protocol(d, 3.0, K_p=-1.0)
    with pytest.raises(ValueError, match="I_const"):
        G.source_protocol(d, 0.0)
    with pytest.raises(ValueError, match="supply_period_s"):
        G.source_protocol(d, 3.0, supply_period_s=0.0123)
