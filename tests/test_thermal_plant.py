"""Heat transfer and the plant against closed forms, conservation and convergence."""

import math

import numpy as np
import pytest

from sim_plant.actuator import Actuator
from sim_plant.physics import layout as L
from sim_plant.physics import plant_kernels as K
from sim_plant.physics.thermal import lumped_resistances, radial_step
from sim_plant.plant import WirePlant


def hot_austenite(model, **kw):
    """Current-driven plant starting above A_f*: no transformation on the way to steady state."""
    a = Actuator(**kw)
    pl = WirePlant(a, model=model, drive="current", dt=0.05, n_sheath=kw.pop("n", 16) if "n" in kw else 16)
    pl.reset(T0=100.0)
    return a, pl


@pytest.mark.parametrize("model", ["lumped", "radial"])
def test_steady_state_matches_resistance_network(model):
    a, pl = hot_austenite(model)
    I = 3.2
    u = np.full(int(4000 / pl.dt), I)
    pl.run(u)
    assert pl.xi == 0.0 and pl.zone == 0
    P = pl.P_in
    Lw = pl.length_m
    R_t1, R_t2 = lumped_resistances(a.h, Lw, pl.p)
    if model == "lumped":
        assert pl.T1 == pytest.approx(a.T_amb + P * (R_t1 + R_t2), rel=1e-6)
        assert pl.T2 == pytest.approx(a.T_amb + P * R_t2, rel=1e-6)
    else:
        # closed form of the radial network: every sheath face carries P, a wire
        # face the share of P generated inside it
        faces, halves, vol, nw = pl.faces, pl.halves, pl.vol, pl.n_wire
        p = pl.p
        n = pl.T.size
        k_w = p[L.P_K_A]
        k_m = p[L.P_K_MAT]
        T = np.empty(n)
        T[n - 1] = a.T_amb + P * (halves[0, n - 1] / (2 * math.pi * k_m) + 1 / (2 * math.pi * faces[n] * a.h)) / Lw
        for j in range(n - 2, -1, -1):
            kP = k_w if j < nw else k_m
            kE = k_w if j + 1 < nw else k_m
            R = (1 / (8 * math.pi * kP) if j == 0 else halves[0, j] / (2 * math.pi * kP)) + halves[1, j + 1] / (
                2 * math.pi * kE
            )
            if j == nw - 1:
                R += a.R_c / (2 * math.pi * a.r1)
            share = 1.0 if j >= nw else vol[: j + 1].sum() / vol[:nw].sum()
            T[j] = T[j + 1] + P * share * R / Lw
        assert pl.T == pytest.approx(T, rel=1e-6)


def test_initial_heating_rate_is_P_over_m1c1():
    for model in ("lumped", "radial"):
        pl = WirePlant(Actuator(), model=model, dt=1e-5)
        P0 = 2.0**2 / pl.R_el
        pl.step(2.0)
        C1 = pl.p[L.P_C1]
        assert (pl.T1 - 25.0) / pl.dt == pytest.approx(P0 / C1, rel=2e-3)


@pytest.mark.parametrize("model", ["lumped", "radial"])
@pytest.mark.parametrize("V", [1.0, 3.0])
@pytest.mark.parametrize("full_cycle", [False, True])
def test_energy_balance_of_a_pulse_closes(model, V, full_cycle):
    a = Actuator()
    pl = WirePlant(a, model=model)
    xi0 = pl.xi
    T0 = pl.T.copy()
    C = pl.capacities()
    while pl.T1 < a.A_f_star:
        pl.step(V)
    pl.run(np.full(100, V))  # 0.5 s more, above A_f*: the 5 Hz latent-rate filter settles
    if full_cycle:
        while pl.T1 > a.M_f_star - 1.0:
            pl.step(0.0)
        pl.run(np.zeros(200))
    E_el = pl.q[K.Q_E_EL]
    sensible = float(C @ (pl.T - T0))
    latent = pl.p[L.P_M1] * pl.p[L.P_L_H] * (xi0 - pl.xi)
    air = pl.q[K.Q_E_AIR]
    assert abs(E_el - (sensible + latent + air)) / E_el < 1e-3
    if full_cycle:
        assert pl.xi == 1.0 and latent == 0.0
    else:
        assert pl.xi == 0.0
        assert latent == pytest.approx(3.46, abs=0.05)  # m1 L_h, physics.md: about 3.5 J


def test_heating_to_A_f_star_stores_10_5_J_sensible():
    a = Actuator()
    C1 = WirePlant(a).p[L.P_C1]
    assert C1 * (a.A_f_star - 25.0) == pytest.approx(10.5, abs=0.2)


def test_one_cell_radial_is_the_lumped_model():
    a = Actuator()
    lum = WirePlant(a, model="lumped")
    rad = WirePlant(a, model="radial", n_wire=1, n_sheath=1)
    u = np.concatenate((np.full(300, 2.0), np.zeros(2000)))
    T1l, T2l, _ = lum.run(u)
    T1r, T2r, _ = rad.run(u)
    # The only difference is the core cell's 1/(8 pi k_w) (about 0.3 % of R_t1).
    assert np.max(np.abs(T1l - T1r)) < 0.5
    assert np.max(np.abs(T2l - T2r)) < 0.2


def _pulse_T1(n_sheath, dt, n_wire=4, t_end=20.0):
    pl = WirePlant(Actuator(thickness_mm=4.0), model="radial", dt=dt, n_wire=n_wire, n_sheath=n_sheath)
    n = int(round(t_end / dt))
    t = (np.arange(n) + 1) * dt
    T1, _, _ = pl.run(np.where(t <= 1.5 + 1e-12, 2.0, 0.0))
    return t, T1


@pytest.fixture(scope="module")
def reference():
    return _pulse_T1(256, 0.0005, n_wire=8)


def _err(ref, n_sheath, dt):
    t, T1 = _pulse_T1(n_sheath, dt)
    return np.abs(np.interp(ref[0], t, T1, left=25.0) - ref[1]).max()


def test_radial_converges_in_cells(reference):
    e = [_err(reference, n, 0.0005) for n in (4, 8, 16, 32, 64)]
    assert all(e[i + 1] < e[i] for i in range(len(e) - 1)), e
    assert e[-1] < 0.1


def test_radial_converges_in_step(reference):
    e = [_err(reference, 128, dt) for dt in (0.02, 0.01, 0.005, 0.0025)]
    assert all(e[i + 1] < e[i] for i in range(len(e) - 1)), e
    ratios = [e[i] / e[i + 1] for i in range(len(e) - 1)]
    assert all(1.4 < r < 3.0 for r in ratios), ratios  # backward Euler: first order


def test_radial_stable_at_low_contact_resistance():
    pl = WirePlant(Actuator(R_c=1e-5, thickness_mm=15.0, k_matrix=1.4, h=35.0), model="radial", n_sheath=64)
    T1, T2, _ = pl.run(np.concatenate((np.full(400, 3.0), np.zeros(4000))))
    assert np.isfinite(T1).all()
    # backward Euler is monotone: no node undershoots ambient during cooling
    assert pl.T.min() >= 25.0 - 1e-9


def test_current_drive_power_is_I2R():
    pl = WirePlant(Actuator(), drive="current")
    R = pl.R_el
    pl.step(5.0)
    assert pl.P_in == pytest.approx(25.0 * R)
    assert pl.V == pytest.approx(5.0 * R)


def test_bad_plant_arguments_name_the_field():
    with pytest.raises(ValueError, match="model"):
        WirePlant(model="cfd")
    with pytest.raises(ValueError, match="dt"):
        WirePlant(dt=1.0)
    with pytest.raises(ValueError, match="sigma"):
        WirePlant().set_sigma(-1)


def test_radial_step_rejects_nothing_and_conserves_with_zero_input():
    pl = WirePlant(Actuator(), model="radial")
    pl.T[:] = np.linspace(90, 30, pl.T.size)
    C = pl.capacities()
    U0 = C @ pl.T
    loss = radial_step(pl.T, 0.0, 0.0, 15.0, 0.1, 0.005, pl.n_wire, pl.faces, pl.halves, pl.vol, pl.work, pl.p)
    assert U0 - C @ pl.T == pytest.approx(loss, rel=1e-9)


def test_radial_steady_state_against_the_analytic_cylinder():
    """Mesh-independent closed form: uniform generation in the wire (mean-to-surface
    P/(8 pi k_w L)), contact R_c/(2 pi r1 L), log conduction through the sheath,
    convection 1/(2 pi r2 h L); sheath mean from the log profile."""
    I = 3.2
    for n_sheath in (8, 64):
        a = Actuator()
        pl = WirePlant(a, model="radial", drive="current", dt=0.05, n_wire=1, n_sheath=n_sheath)
        pl.reset(T0=100.0)
        pl.run(np.full(int(4000 / pl.dt), I))
        P, Lw = pl.P_in, pl.length_m
        r1 = a.r1
        r2 = r1 + a.thickness_mm * 1e-3
        k_w, k_m = a.wire.k_A, a.k_m  # austenite (xi = 0)
        T_r2 = a.T_amb + P / (2 * math.pi * r2 * a.h * Lw)
        T_m_r1 = T_r2 + P * math.log(r2 / r1) / (2 * math.pi * k_m * Lw)
        T1 = T_m_r1 + P * a.R_c / (2 * math.pi * r1 * Lw) + P / (8 * math.pi * k_w * Lw)
        mean_log = 0.5 - r1**2 * math.log(r2 / r1) / (r2**2 - r1**2)
        T2 = T_r2 + P / (2 * math.pi * k_m * Lw) * mean_log
        assert pl.T1 == pytest.approx(T1, rel=1e-9)  # exact on any sheath mesh
        tol = 2e-3 if n_sheath == 64 else 0.05  # cell-centre sampling of the mean (2nd order)
        assert pl.T2 == pytest.approx(T2, abs=tol)


@pytest.mark.parametrize("t_M_mm", [1.0, 2.0, 4.0])
def test_the_radial_mesh_logs_are_libm_s_to_the_bit(t_M_mm):
    """The half-cell log factors are libm's, value by value: a radial figure must not depend on
    the CPU (NumPy's SIMD log on AVX-512 differs from libm's in the last bit, and the filter
    grows that into a different run)."""
    from sim_plant.physics.thermal import radial_mesh

    p = Actuator(thickness_mm=t_M_mm).to_params()
    faces, halves, _ = radial_mesh(p, 4, 32)
    centers = 0.5 * (faces[:-1] + faces[1:])
    assert halves[0].tolist() == [math.log(float(o) / float(c)) for o, c in zip(faces[1:], centers)]
    assert halves[1, 0] == 0.0
    assert halves[1, 1:].tolist() == [math.log(float(c) / float(i)) for c, i in zip(centers[1:], faces[1:-1])]
