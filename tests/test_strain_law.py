"""The filter's strain is the constitutive law's (docs/control.md §6.1, "The strain"): the law's
partial derivatives against finite differences of the law itself, the plant's total-law invariant
in closed form, and the estimate kept on that invariant with noise (where a strain state of its
own leaves it)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from orca_ctrl.interfaces import X_EPS, X_SIGMA, X_T1, X_XI_S, X_XI_T
from orca_ctrl.scenes.wire_track import run_wire_track
from sim_plant.actuator import Actuator
from sim_plant.physics import layout as L
from sim_plant.physics.sma import sma_init, strain, strain_partials

P = Actuator().to_params()
T_REF = 25.0  # the filter's and the plant's starting temperature in the scene


def total_law(x: np.ndarray) -> np.ndarray:
    """eps = (sigma - Theta (T1 - T_ref)) / D(xi) + eps_L (xi_S + chi xi_T), per row of states."""
    xi = x[:, X_XI_S] + x[:, X_XI_T]
    D = P[L.P_D_A] + xi * (P[L.P_D_M] - P[L.P_D_A])
    return (x[:, X_SIGMA] - P[L.P_THETA] * (x[:, X_T1] - T_REF)) / D + P[L.P_EPS_L] * (
        x[:, X_XI_S] + P[L.P_CHI] * x[:, X_XI_T]
    )


@settings(max_examples=200, deadline=None)
@given(
    T1=st.floats(-20.0, 150.0),
    sigma=st.floats(0.0, 600.0),
    xi_S=st.floats(0.0, 1.0),
    xi_T=st.floats(0.0, 1.0),
    m=st.tuples(st.floats(-20.0, 150.0), st.floats(0.0, 600.0), st.floats(0.0, 1.0), st.floats(0.0, 1.0)),
)
def test_the_laws_partials_are_its_derivatives_at_any_state_and_memory(T1, sigma, xi_S, xi_T, m):
    xi_T = min(xi_T, 1.0 - xi_S)
    s = np.zeros(L.N_S)
    sma_init(m[0], m[1], m[2], min(m[3], 1.0 - m[2]), s, P)  # a consistent zone memory
    s[L.S_XI_S], s[L.S_XI_T] = xi_S, xi_T
    got = strain_partials(T1, sigma, s, P)

    def law(dT=0.0, ds=0.0, dxs=0.0, dxt=0.0):
        q = s.copy()
        q[L.S_XI_S] += dxs
        q[L.S_XI_T] += dxt
        return strain(T1 + dT, sigma + ds, q, P)

    # the law is affine in T1 and sigma and smooth in xi: central differences to round-off
    h = (1e-2, 1e-1, 1e-6, 1e-6)
    fd = (
        (law(dT=h[0]) - law(dT=-h[0])) / (2 * h[0]),
        (law(ds=h[1]) - law(ds=-h[1])) / (2 * h[1]),
        (law(dxs=h[2]) - law(dxs=-h[2])) / (2 * h[2]),
        (law(dxt=h[3]) - law(dxt=-h[3])) / (2 * h[3]),
    )
    for g, f in zip(got, fd):
        assert abs(g - f) <= 1e-7 * max(1.0, abs(f)), (got, fd)


def test_the_plant_keeps_the_total_law_and_so_does_the_filter_with_noise():
    opts = {"controller": "vpi", "cycles": 6}
    law = run_wire_track(opts)
    truth = law.truth
    # the plant: the incremental law keeps the total law to round-off over every zone change
    assert np.max(np.abs(truth[:, X_EPS] - total_law(truth))) < 1e-14
    # the filter's strain is the law's at its own estimate, reading after reading
    assert np.max(np.abs(law.x_hat[:, X_EPS] - total_law(law.x_hat))) < 1e-14
    # a strain state of its own leaves the invariant (what the law rule exists to prevent)
    own = run_wire_track(opts, {"eps_rule": "state"})
    assert np.max(np.abs(own.x_hat[:, X_EPS] - total_law(own.x_hat))) > 1e-5
