"""The gripper's physics pieces on their own: free stroke then one-sided contact, the
surface's free convection and radiation against their closed forms, the body's law
from the material table, the current search and the release threshold."""

import math
from itertools import pairwise

import numpy as np
import pytest

from sim_plant import gripper as G
from sim_plant.physics import gripper_kernels as GK


# --- stroke and contact ------------------------------------------------------------------
def test_free_stroke_then_contact():
    """Under constant current the wire first shortens with no force (the jaws travel
    freely, only the body resists), then the force rises from the instant the wire's
    strain passes eps_c, and only then."""
    d = G.GripperDevice()
    p = G.GripperPlant(d)
    rec = p.run(np.full(int(6.0 / d.dt), G.device_current(d)))
    F, eps = rec[:, 1], rec[:, 6]
    free = eps > p.eps_c
    assert free[0] and not free[-1]
    k = int(np.argmin(free))  # first step in contact
    assert np.all(free[:k]) and not np.any(free[k:])  # one crossing
    assert np.all(F[:k] == 0.0) and np.all(F[k:] > 0.0)
    assert p.eps_pre - eps[k - 1] < d.stroke <= p.eps_pre - eps[k]  # the stroke is travelled before contact
    assert p.t_contact == pytest.approx(rec[k, 0])
    assert rec[k - 1, 0] > 1.0  # the stroke takes time: heating to the austenite band
    # in free travel the wire's stress is the body's alone
    sig_body = d.sigma_pre_MPa + d.K_body_MPa * (p.eps_pre - eps[:k])
    assert np.max(np.abs(rec[:k, 5] - sig_body)) < 1e-5


def test_contact_one_sided_force_never_negative():
    """A full cycle (heat well past the target, then cool to ambient): F >= 0 at every
    step, exactly 0 whenever the wire is longer than eps_c, and the force is the
    contact's share of the wire's stress."""
    d = G.GripperDevice()
    p = G.GripperPlant(d)
    u = np.concatenate((np.full(int(9.0 / d.dt), 4.0), np.zeros(int(300.0 / d.dt))))
    rec = p.run(u)
    F, eps, sig = rec[:, 1], rec[:, 6], rec[:, 5]
    assert F.min() == 0.0 and F.max() > 1.2
    assert np.all(F[eps >= p.eps_c] == 0.0)
    in_c = eps < p.eps_c
    assert in_c.any() and (~in_c[-100:]).all()  # the jaws leave the fixtures on cooling
    F_from_sigma = p.gA * (sig - d.sigma_pre_MPa - d.K_body_MPa * (p.eps_pre - eps))
    assert np.max(np.abs(F_from_sigma[in_c] - F[in_c])) < 1e-4


def test_contact_force_kernel_at_the_kink():
    gp = G.GripperPlant().gp
    e_c = gp[GK.GP_EPS_C]
    assert GK.contact_force(e_c, gp) == 0.0
    assert GK.contact_force(np.nextafter(e_c, 1.0), gp) == 0.0
    assert GK.contact_force(np.nextafter(e_c, -1.0), gp) > 0.0
    assert GK.contact_force(e_c - 1e-3, gp) == pytest.approx(
        gp[GK.GP_G] * gp[GK.GP_A0] * 1e6 * gp[GK.GP_K_C] * 1e-3, rel=1e-12
    )
    assert GK.contact_force(e_c + 0.01, gp) == 0.0


def test_force_hook_is_exact_for_the_plant():
    """The estimator's affine force hook reproduces the plant's force in and out of contact."""
    p = G.GripperPlant()
    mp = p.force_hook()
    x = np.zeros(8)
    out = []
    for I in [3.6] * 1400 + [0.0] * 600:
        p.step(I)
        p.truth(x)
        out.append((p.F, mp[0] + np.dot(mp[1:], x)))
    a = np.array(out)
    assert a[:, 0].max() > 1.0
    assert np.max(np.abs(a[:, 0] - a[:, 1])) < 1e-4
    assert p.eps_at_force(0.0) == p.eps_c
    assert p.eps_at_force(1.0) == pytest.approx(p.eps_c - 1.0 / (p.gA * p.device.K_contact_MPa), rel=1e-12)


# --- convection and radiation ----------------------------------------------------------------
@pytest.mark.parametrize("T_s,D", [(26.0, 4e-3), (45.0, 4.1e-3), (90.0, 2e-3), (60.0, 20e-3)])
def test_churchill_chu_against_the_reference(T_s, D):
    """Our kernel against an independent implementation of Churchill & Chu (ht) with air
    properties from our Sutherland fits; and those fits against tabulated dry air."""
    import ht  # Caleb Bell's heat-transfer library: an implementation independent of ours

    T_amb = 25.0
    k, nu, alpha = GK.air_properties(0.5 * (T_s + T_amb))
    Pr = nu / alpha
    beta = 1.0 / (0.5 * (T_s + T_amb) + 273.15)
    Gr = 9.80665 * beta * (T_s - T_amb) * D**3 / nu**2
    h_ref = ht.Nu_horizontal_cylinder_Churchill_Chu(Pr, Gr) * k / D
    assert GK.h_convection(T_s, T_amb, D) == pytest.approx(h_ref, rel=1e-12)


@pytest.mark.parametrize("T_C,k,nu,Pr", [(26.85, 0.0263, 15.89e-6, 0.707), (76.85, 0.0300, 20.92e-6, 0.700)])
def test_air_properties_against_the_table(T_C, k, nu, Pr):
    """Dry air at 1 atm, 300 K and 350 K (Incropera, table A.4)."""
    k_, nu_, alpha_ = GK.air_properties(T_C)
    assert k_ == pytest.approx(k, rel=0.01)
    assert nu_ == pytest.approx(nu, rel=0.02)
    assert nu_ / alpha_ == pytest.approx(Pr, rel=0.01)


def test_correlation_closed_form_at_one_point():
    """Nu by hand at Ra = 1000, Pr = 0.71: {0.6 + 0.387 * 1000^(1/6) / [1 + (0.559/0.71)^(9/16)]^(8/27)}^2."""
    f = (1.0 + (0.559 / 0.71) ** 0.5625) ** (8.0 / 27.0)
    assert GK.nusselt_churchill_chu(1000.0, 0.71) == pytest.approx((0.6 + 0.387 * 10**0.5 / f) ** 2, rel=1e-14)
    assert GK.nusselt_churchill_chu(0.0, 0.71) == pytest.approx(0.36, rel=1e-14)  # conduction limit 0.6^2


@pytest.mark.parametrize("T_s", [25.0, 25.5, 40.0, 90.0])
def test_radiation_closed_form(T_s):
    T_a = 25.0
    h = GK.h_radiation(T_s, T_a, 0.9)
    a, b = T_s + 273.15, T_a + 273.15
    assert h == pytest.approx(
        0.9 * 5.670374419e-8 * 4.0 * b**3 if T_s == T_a else 0.9 * 5.670374419e-8 * (a**4 - b**4) / (a - b), rel=1e-6
    )
    assert GK.h_radiation(T_s, T_a, 0.0) == 0.0


def test_h_of_the_device_is_about_15_and_rises_with_the_surface_temperature():
    """The correlation for this body (5 mm diameter) and the exposed share of its surface."""
    d = G.GripperDevice()
    h = [d.h_at(T) for T in (26.0, 35.0, 45.0, 60.0)]
    assert all(b > a for a, b in pairwise(h))
    assert 11.0 < d.h_at(45.0) < 20.0
    assert d.h == pytest.approx(d.exposed_area * d.h_at(45.0), rel=1e-12)


def test_plant_surface_h_follows_its_surface_temperature():
    """Each step uses h at the body's surface temperature; the heat balance closes with it."""
    d = G.GripperDevice()
    p = G.GripperPlant(d)
    rec = p.run(np.full(2400, G.device_current(d)))
    T_s, h = rec[:, 7], rec[:, 8]
    assert T_s[-1] > 30.0
    want = np.array([d.h_eff_at(T) for T in T_s[-200:]])
    assert np.max(np.abs(h[-200:] - want) / want) < 5e-3  # h lags T_s by one 5 ms step
    assert p.energy_wire + p.energy_latent - p.energy_air == pytest.approx(p.stored_heat(), rel=1e-9)


def test_fixed_h_reproduces_the_exponential_cooling_of_a_thin_body():
    """With the wire and a thin body (Biot << 1) at one temperature and a fixed h, the
    mean cools as exp(-t / tau), tau = C / (h A): the boundary of the plant's solve."""
    d = G.GripperDevice(h_fixed=10.0, exposed_area=1.0, body_thickness_mm=0.5, n_body=8)
    p = G.GripperPlant(d)
    p.T[:] = 45.0
    C = p.capacities().sum()
    A = 2.0 * math.pi * p.faces[-1] * p.p[22]
    tau = C / (10.0 * A)
    p.gp[GK.GP_EPS_C] = -1.0  # keep the SMA out of the way: no contact, no latent heat at 45 -> 35
    t = 0.0
    from sim_plant.physics.thermal import radial_step

    for _ in range(2000):
        radial_step(p.T, 0.0, 0.0, 10.0, p.p[22], 0.005, p.n_wire, p.faces, p.halves, p.vol, p.work, p.p)
        t += 0.005
    T_mean = float(np.dot(p.capacities(), p.T) / C)
    assert T_mean - 25.0 == pytest.approx(20.0 * math.exp(-t / tau), rel=0.02)


# --- the body's law per matrix ---------------------------------------------------------------
@pytest.mark.parametrize("name", ["gnp0", "gnp2", "gnp3", "gnp5"])
def test_mooney_rivlin_through_the_table(name):
    from sim_plant.materials import MECHANICS

    m = MECHANICS[name]
    C10, C01 = GK.mooney_rivlin_from_table(m.E, m.sigma_100)
    assert GK.mooney_rivlin_tangent(0.0, C10, C01) == pytest.approx(m.E, rel=1e-12)
    assert GK.mooney_rivlin_stress(1.0, C10, C01) == pytest.approx(m.sigma_100, rel=1e-12)
    assert GK.mooney_rivlin_stress(0.0, C10, C01) == 0.0
    e = 0.3
    num = (GK.mooney_rivlin_stress(e + 1e-6, C10, C01) - GK.mooney_rivlin_stress(e - 1e-6, C10, C01)) / 2e-6
    assert GK.mooney_rivlin_tangent(e, C10, C01) == pytest.approx(num, rel=1e-7)


def test_body_stiffness_and_bias_from_the_law_and_the_geometry():
    """A coaxial body bent with the wire: K_b = E_t(e0) ((r2/r1)^4 - 1), sigma_pre =
    s(e0) ((r2/r1)^4 - 1) r1/r2; at e0 = 0 (body moulded on the cold wire) no bias and the
    small-strain modulus; per matrix the table's figures, nothing else."""
    plain, gnp5 = G.GripperDevice(body_strain=0.0), G.GripperDevice(body_strain=0.0, matrix="gnp5")
    r1, r2 = 0.325, 0.325 + plain.body_thickness_mm
    assert plain.bending_ratio == pytest.approx((r2 / r1) ** 4 - 1.0, rel=1e-12)
    assert plain.K_body_MPa == pytest.approx(0.115 * plain.bending_ratio, rel=1e-12)
    assert gnp5.K_body_MPa == pytest.approx(0.168 * plain.bending_ratio, rel=1e-12)
    assert plain.sigma_pre_MPa == 0.0 and gnp5.sigma_pre_MPa == 0.0
    for m in ("plain", "gnp5"):
        d = G.GripperDevice(body_strain=1.0, matrix=m)  # e0 = 1: the stress at 100 % itself
        s100 = d.mechanics.sigma_100
        assert d.sigma_pre_MPa == pytest.approx(s100 * d.bending_ratio * r1 / r2, rel=1e-12)
    # overrides of the plain values scale by the laws' ratios at e0
    o = dict(K_body_plain_MPa=500.0, sigma_pre_plain_MPa=5.0, body_strain=1.0)
    p, g = G.GripperDevice(**o), G.GripperDevice(**o, matrix="gnp5")
    assert (p.K_body_MPa, p.sigma_pre_MPa) == (500.0, 5.0)
    assert g.sigma_pre_MPa == pytest.approx(5.0 * 0.125 / 0.063, rel=1e-12)


def test_bias_at_or_above_detwinning_is_refused():
    from pydantic import ValidationError

    # 25 MPa on the plain body is ~41 MPa on the gnp5 body at the default working strain
    G.GripperDevice(sigma_pre_plain_MPa=25.0)
    with pytest.raises(ValidationError, match="sigma_s_cr"):
        G.GripperDevice(sigma_pre_plain_MPa=25.0, matrix="gnp5")
    # and from the geometry: a thick body bent with the wire would detwin the cold wire
    with pytest.raises(ValidationError, match="sigma_s_cr"):
        G.GripperDevice(body_thickness_mm=4.0)


# --- the current search ------------------------------------------------------------------------
def test_current_search_gives_six_seconds_per_device():
    for m in ("plain", "gnp5"):
        d = G.GripperDevice(matrix=m)
        I = G.calibrated_current(d)
        assert G.time_to_force(d, I) <= 6.0 + 1e-9
        assert G.time_to_force(d, I) == pytest.approx(6.0, abs=d.dt)
        assert G.time_to_force(d, I - 5e-5) > 6.0 - 1e-9  # the smallest such current (tolerance 2e-5 A)
        assert G.time_to_force(d, 1.05 * I) < 6.0 - 0.1
    assert G.device_current(G.GripperDevice(matrix="gnp5")) > G.device_current(G.GripperDevice())


# --- the release threshold ----------------------------------------------------------------------
def test_release_threshold_sensitivity():
    """One run, several thresholds: release time falls as the threshold rises, the default
    (one ADC step: the reading shows 0) is the latest of them, and a threshold between two
    quantisation levels gives the time of the level below it."""
    d = G.GripperDevice()
    q = G.ADC_QUANTUM_N
    th = [q, 2 * q, np.nextafter(2 * q, 1.0), 0.05, 0.1, 0.2, 0.5]
    r = G.source_protocol(d, G.device_current(d), thresholds=th)
    rel = dict(r["release_by_threshold"])
    times = [rel[t] for t in th]
    assert all(t is not None for t in times)
    assert all(b <= a for a, b in pairwise(times))
    assert times[0] == r["release_time_s"] and times[-1] < times[0] - 20.0
    assert rel[2 * q] < rel[q]
    assert rel[np.nextafter(2 * q, 1.0)] <= rel[2 * q]
    assert r["contact_lost_s"] >= r["release_time_s"]  # the reading shows 0 before the force is exactly 0


def test_release_is_on_the_quantised_filtered_reading():
    """The release kernel and the metric from the record agree, and the reading is the
    filtered force rounded to ADC steps."""
    d = G.GripperDevice()
    p = G.GripperPlant(d)
    p.run(np.full(int(8.0 / d.dt), G.device_current(d)))
    assert p.reading == pytest.approx(G.ADC_QUANTUM_N * round(p.F_cell / G.ADC_QUANTUM_N), abs=1e-15)
    assert not p.released
    t_off = p.t
    rec = p.run(np.zeros(int(120.0 / d.dt)))
    m = G.release_metrics(rec, t_off, G.RELEASE_THRESHOLD_N, lambda s: np.full_like(s, 32.1))
    p2 = G.GripperPlant(d)
    p2.run(np.full(int(8.0 / d.dt), G.device_current(d)))
    k = p2.release(t_max=120.0)
    assert k["release_time_s"] == pytest.approx(m["release_time_s"], abs=1e-9)
    assert k["contact_lost_s"] == pytest.approx(m["contact_lost_s"], abs=1e-9)
    assert G.is_released(0.0) and not G.is_released(G.ADC_QUANTUM_N)
    assert G.reading_of(0.4999 * G.ADC_QUANTUM_N) == 0.0 and G.reading_of(0.5001 * G.ADC_QUANTUM_N) > 0.0


# --- numerics -------------------------------------------------------------------------------------
def test_release_and_reset_converged_in_mesh_and_step():
    """The published figures do not depend on the discretisation: the body mesh doubled and
    the step halved move the current, release and reset by less than their tolerances."""
    from sim_plant import gripper_calibration as C

    base = C.evaluate(G.GripperDevice())
    fine = C.evaluate(G.GripperDevice(n_wire=8, n_body=48, dt=0.0025))
    assert fine["current_A"] == pytest.approx(base["current_A"], rel=1e-3)
    assert fine["release_time_s"] == pytest.approx(base["release_time_s"], abs=0.2)
    assert fine["reset_time_s"] == pytest.approx(base["reset_time_s"], abs=0.2)
    assert fine["energy_J"] == pytest.approx(base["energy_J"], rel=2e-3)
