"""The filter on the radial thermal model (estimator ``thermal_model = "radial"``).

Its twin is the radial plant on the filter's own mesh: exact without noise.  Against the
fine radial truth (4 + 32 cells) it must be far closer than the lumped filter, and its step
must be the plant's radial step from the profile shifted onto the estimated means.
"""

from __future__ import annotations

import numpy as np
import pytest

from orca_ctrl import ekf as E
from orca_ctrl.bench.estimator import SCENE, twin_case
from orca_ctrl.estimator import make_estimator
from orca_ctrl.interfaces import X_H, X_SIGMA, X_T1, X_T2, X_XI_S, X_XI_T
from orca_ctrl.validation import ConfigError
from sim_plant.physics import layout as L
from sim_plant.physics import plant_kernels as K
from sim_plant.physics.sma import strain
from sim_plant.plant import WirePlant

RADIAL = {"thermal_model": "radial"}
OWN_MESH = {"n_wire": 1, "n_sheath": 6}  # the filter's default mesh (radial_*_cells)
ROUNDOFF = 1e-12  # as the lumped twin test


@pytest.mark.parametrize("controller", ["spi", "vpi"])
@pytest.mark.parametrize("sensing", ["strain", "resistance"])
def test_the_radial_filter_equals_its_twin_without_noise(controller, sensing):
    r = twin_case(controller, sensing, 100.0, truth={"model": "radial"}, plant=OWN_MESH, **RADIAL)
    assert r["max_rel_error"] < ROUNDOFF, r["max_abs_error"]
    assert r["zone_mismatch_ticks"] == 0
    assert r["gated"] == 0 and r["rejected"] == 0 and not r["diverged"]
    assert r["zone_changes"] >= 2 * 5


def test_on_another_mesh_the_radial_filter_equals_the_plant_on_that_mesh():
    # two cells in the wire: T1 is their volume mean, and the shift moves both
    mesh = {"radial_wire_cells": 2, "radial_sheath_cells": 5}
    r = twin_case(
        "vpi", "strain", 40.0, truth={"model": "radial"}, plant={"n_wire": 2, "n_sheath": 5}, **RADIAL, **mesh
    )
    assert r["max_rel_error"] < ROUNDOFF, r["max_abs_error"]
    assert r["zone_mismatch_ticks"] == 0 and r["zone_changes"] >= 2 * 2


def test_the_lumped_filter_is_not_the_radial_plants_twin():
    # the same run with the default (lumped) filter leaves the truth: the test above can fail
    r = twin_case("vpi", "strain", 20.0, truth={"model": "radial"}, plant=OWN_MESH)
    assert r["max_abs_error"]["T1"] > 0.2


def test_against_the_fine_radial_truth_the_radial_filter_is_far_closer():
    from orca_ctrl.scenes.wire_track import run_wire_track

    opts = dict(SCENE, controller="vpi", cycles=3, model="radial", noise=0.0)
    err = {}
    for name, ov in (("lumped", {}), ("radial", RADIAL)):
        run = run_wire_track(opts, ov)  # the truth's mesh: the [plant] default, 4 + 32 cells
        err[name] = np.abs(run.x_hat[:, X_T1] - run.truth[:, X_T1])
    # measured: mean 0.035 / max 0.11 degC against the lumped filter's 0.57 / 1.6
    assert err["radial"].mean() < 0.1 and err["radial"].max() < 0.3
    assert err["lumped"].mean() > 5.0 * err["radial"].mean()


def _plant_step_from(cells: np.ndarray, s: np.ndarray, x: np.ndarray, u: float, est) -> np.ndarray:
    """The radial plant (the filter's mesh) one step from ``cells`` with the filter's SMA
    state and x's stress and convection: the cells after it."""
    pl = WirePlant(est.actuator, model="radial", n_wire=1, n_sheath=6)
    pl.T[:] = cells
    pl.s[:] = s[: L.N_S]
    pl.q[K.Q_SIGMA] = x[X_SIGMA]
    pl.q[K.Q_H] = x[X_H]
    pl.step(u)
    return pl.T.copy(), pl.q[K.Q_T1], pl.q[K.Q_T2]


def test_f_steps_the_profile_shifted_onto_the_estimated_means():
    est = make_estimator(RADIAL)
    assert est.W[E.W_MODEL, 1] == 7 and est.W[E.W_MODEL, 2] == 1
    s = est.S[E.S_PERSIST].copy()
    n = 7
    vol = est.W[E.W_RV, :n]
    # a profile of the heating (hot wire, falling through the sheath), its means not x's
    s[E.S_CELLS : E.S_CELLS + n] = np.array([80.0, 70.0, 62.0, 55.0, 49.0, 44.0, 40.0])
    x = est.x.copy()
    x[X_T1], x[X_T2] = 75.0, 50.0  # a correction moved T1 by -5, T2 by some other amount
    cells = s[E.S_CELLS : E.S_CELLS + n].copy()
    m2 = np.dot(cells[1:], vol[1:]) / vol[1:].sum()
    shifted = cells.copy()
    shifted[0] += x[X_T1] - cells[0]
    shifted[1:] += x[X_T2] - m2
    xo = np.empty(E.N_X)
    s_f = s.copy()
    E.f_sma(x, 2.0, E.DRIVE_VOLTAGE, E.ZONE_OWN, 0.005, s_f, est.p, est.W, xo, E.EPS_LAW)
    s_ref = s.copy()
    # the state f starts its step from (its prelude): x's fractions, the law's strain at x
    s_ref[L.S_XI_S], s_ref[L.S_XI_T] = x[X_XI_S], x[X_XI_T]
    s_ref[L.S_T1_PREV], s_ref[L.S_SIG_PREV] = x[X_T1], x[X_SIGMA]
    s_ref[L.S_EPS] = strain(x[X_T1], x[X_SIGMA], s_ref, est.p)
    T_ref, T1_ref, T2_ref = _plant_step_from(shifted, s_ref, x, 2.0, est)
    np.testing.assert_allclose(s_f[E.S_CELLS : E.S_CELLS + n], T_ref, rtol=0, atol=1e-12)
    assert xo[X_T1] == pytest.approx(T1_ref, abs=1e-12)
    assert xo[X_T2] == pytest.approx(T2_ref, abs=1e-12)
    # the shape is carried: the sheath's gradient survives the shift
    assert s_f[E.S_CELLS + 1] - s_f[E.S_CELLS + 6] > 10.0


def test_the_lumped_filter_leaves_the_cells_alone():
    est = make_estimator({})
    assert est.W[E.W_MODEL, 1] == 0
    before = est.S[E.S_PERSIST, E.S_CELLS :].copy()
    from drivers.interface import S_STRAIN, S_VALID, new_sample

    smp = new_sample()
    smp[S_VALID] = 1.0
    smp[S_STRAIN] = est.x[4]
    for _ in range(20):
        est.update(3.0, smp, 0.005)
    assert np.array_equal(est.S[E.S_PERSIST, E.S_CELLS :], before)
    assert est.x[X_T1] > est.settings.T0_C  # it heated, through the lumped nodes


def test_reset_starts_every_cell_at_T0():
    est = make_estimator(dict(RADIAL, T0_C=31.0))
    assert np.all(est.S[E.S_PERSIST, E.S_CELLS :] == 31.0)
    assert est.x[X_T1] == est.x[X_T2] == 31.0


@pytest.mark.parametrize(
    ("wire", "sheath", "ok"),
    [(1, 6, True), (2, 5, True), (1, 5, True), (2, 6, False), (3, 6, False)],
)
def test_the_mesh_fits_the_kernel_at_seven_cells_and_not_above(wire, sheath, ok):
    st = dict(RADIAL, radial_wire_cells=wire, radial_sheath_cells=sheath)
    if ok:
        est = make_estimator(st)
        assert est.W[E.W_MODEL, 1] == wire + sheath
        assert est.W[E.W_MODEL, 2] == wire
        assert np.all(np.diff(est.W[E.W_RF, : wire + sheath + 1]) > 0.0)
    else:
        with pytest.raises(
            ConfigError, match=r"radial_wire_cells \+ radial_sheath_cells = \d+: allowed range \[2, 7\]"
        ):
            make_estimator(st)


@pytest.mark.parametrize(
    ("field", "value"), [("radial_wire_cells", 0), ("radial_sheath_cells", 0), ("radial_sheath_cells", 7)]
)
def test_a_cell_count_out_of_range_names_its_field(field, value):
    with pytest.raises(ConfigError, match=field):
        make_estimator({**RADIAL, field: value})


def test_the_radial_filter_is_consistent_against_the_radial_body():
    from orca_ctrl.bench.estimator import consistency

    opts = dict(SCENE, controller="vpi", h=15.0, cycles=8, model="radial")
    r = consistency(opts, 2, RADIAL)
    lo, hi = r["anees_band"]
    # measured (4 seeds, 15 cycles): ANEES 2.45 in the band 1.73-7.21; the lumped filter's is 47
    assert lo < r["anees_time_mean"] < hi
    assert r["diverged_ticks"] == 0
    lumped = consistency(opts, 2)
    assert lumped["anees_time_mean"] > 3.0 * hi


@pytest.mark.parametrize(
    ("rig", "setting", "cells"),
    [("sim", None, 0), ("hil", None, 0), ("hardware", None, 7), ("hardware", "lumped", 0), ("sim", "radial", 7)],
)
def test_the_rig_decides_the_thermal_model_only_where_the_file_leaves_it_unset(rig, setting, cells):
    from orca_ctrl.config import config_from_dict

    data = {"rig": {"kind": rig}}
    if setting is not None:
        data["estimator"] = {"thermal_model": setting}
    est = make_estimator(config_from_dict(data))
    assert est.W[E.W_MODEL, 1] == cells
    assert est.settings.thermal_model == (setting or ("radial" if rig == "hardware" else "lumped"))
