"""Property-based tests across the whole design range and at the hazards."""

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sim_plant.actuator import Actuator
from sim_plant.physics import layout as L
from sim_plant.physics.sma import sma_advance, sma_advance_in_zone, sma_init
from sim_plant.plant import WirePlant

SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])

design = st.fixed_dictionaries(
    {
        "R_c": st.floats(1e-5, 7e-2),
        "k_matrix": st.floats(0.2, 1.4),
        "thickness_mm": st.floats(1.0, 15.0),
        "h": st.floats(5.0, 35.0),
        "sigma": st.floats(0.0, 300.0),
    }
)


def valid_sma(s):
    return (
        np.isfinite(s).all()
        and 0.0 <= s[L.S_XI_S] <= 1.0
        and 0.0 <= s[L.S_XI_T] <= 1.0
        and s[L.S_XI_S] + s[L.S_XI_T] <= 1.0 + 1e-12
    )


@SETTINGS
@given(
    design,
    st.sampled_from(["lumped", "radial"]),
    st.lists(st.floats(0.0, 3.0), min_size=1, max_size=6),
    st.integers(0, 2**31),
)
def test_plant_stays_finite_valid_and_energy_bounded(params, model, volts, seed):
    a = Actuator(**params)
    pl = WirePlant(a, model=model, dt=0.005, n_sheath=16)
    rng = np.random.default_rng(seed)
    u = np.repeat(np.asarray(volts), rng.integers(50, 400, size=len(volts)))
    T1, T2, eps = pl.run(u)
    assert np.isfinite(T1).all() and np.isfinite(T2).all() and np.isfinite(eps).all()
    assert valid_sma(pl.s)
    C1 = pl.p[L.P_C1]
    E = pl.energy_in + pl.p[L.P_M1] * pl.p[L.P_L_H]  # electrical plus all latent heat there is
    assert T1.max() <= a.T_amb + E / C1 + 1e-6
    assert T1.min() >= a.T_amb - pl.p[L.P_M1] * pl.p[L.P_L_H] / C1 - 1e-6


@SETTINGS
@given(
    st.lists(st.tuples(st.floats(-20.0, 150.0), st.floats(0.0, 300.0)), min_size=1, max_size=60),
    st.floats(-20.0, 150.0),
    st.floats(0.0, 300.0),
    st.floats(0.0, 1.0),
    st.floats(0.0, 1.0),
)
def test_sma_any_path_keeps_fractions_valid(path, T0, sig0, a, b):
    p = Actuator().to_params()
    s = np.zeros(L.N_S)
    xS = a
    xT = (1.0 - a) * b
    sma_init(T0, sig0, xS, xT, s, p)
    for T, sig in path:
        sma_advance(T, sig, s, p)
        assert valid_sma(s)


@SETTINGS
@given(st.lists(st.tuples(st.integers(0, 7), st.floats(-20.0, 150.0), st.floats(0.0, 300.0)), min_size=1, max_size=60))
def test_sma_forced_zones_never_break_invariants(steps):
    """The estimator may select any zone at any point (a wrong zone from a bad estimate)."""
    p = Actuator().to_params()
    s = np.zeros(L.N_S)
    sma_init(25.0, 200.0, 1.0, 0.0, s, p)
    for zone, T, sig in steps:
        sma_advance_in_zone(zone, T, sig, s, p)
        assert valid_sma(s)


@SETTINGS
@given(
    st.sampled_from(["M_f", "sigma_f_cr", "A_f_th", "M_s", "A_s_th", "sigma_s_cr"]),
    st.floats(-1e-9, 1e-9),
    st.integers(0, 7),
)
def test_sma_exactly_on_boundaries(which, jitter, zone):
    pw = Actuator().wire
    p = Actuator().to_params()
    sig = {"sigma_f_cr": pw.sigma_f_cr, "sigma_s_cr": pw.sigma_s_cr}.get(which, 100.0)
    T = {"M_f": pw.M_f, "M_s": pw.M_s, "A_f_th": pw.A_f + sig / pw.C_A, "A_s_th": pw.A_s + sig / pw.C_A}.get(
        which, 40.0
    )
    s = np.zeros(L.N_S)
    sma_init(T + jitter, sig, 0.5, 0.5, s, p)
    sma_advance_in_zone(zone, T, sig, s, p)
    sma_advance(T - jitter, sig + jitter, s, p)
    assert valid_sma(s)
