"""The filter that learns the wire (``estimator.learn_wire_sd``): C_A and the resistivities as
factors on their nominal values, states of their own beyond the public eight.  Off by default
and then the kernel is the eight-state filter, bit for bit; on, it is exact on its own model and
the factors' columns of F carry the physics' signs.  Its cost on the consistency and mismatch
checks is measured in docs/control.md §6.4 "The wire learnt"."""

from __future__ import annotations

import numpy as np
import pytest

from drivers.interface import S_VALID, new_sample
from orca_ctrl import ekf as E
from orca_ctrl.bench.estimator import twin_case
from orca_ctrl.estimator import WIRE_PARAMS, make_estimator
from orca_ctrl.interfaces import N_X, X_R_EL, X_T1
from orca_ctrl.validation import ConfigError
from sim_plant.physics import layout as L

ROUNDOFF = 1e-12  # as the twin test's
DT = 0.005
BOTH = {"C_A": 0.05, "resistivities": 0.05}


def _run(est, n, u=2.0):
    """n ticks of prediction alone (no reading: f and its Jacobian, not the update)."""
    smp = new_sample()
    smp[S_VALID] = 0.0
    for _ in range(n):
        est.update(u, smp, DT)


def test_the_default_filter_carries_the_eight_states_only():
    est = make_estimator()
    assert not est.learns_wire and est.wire_factors() is None and "wire_factors" not in est.stats()
    assert est.W[E.W_MODEL, 3] == N_X
    _run(est, 200)
    # nothing beyond the eight is touched: no state, no covariance, no Jacobian column
    assert np.all(est.W[E.W_X, N_X:] == 0.0)
    assert np.all(est.W[E.W_P : E.W_P + E.N_XA, N_X:] == 0.0)
    assert np.all(est.W[E.W_F : E.W_F + E.N_XA, N_X:] == 0.0)
    assert est.x.shape == (N_X,) and est.P.shape == (N_X, N_X) and est.is_spd()


@pytest.mark.parametrize("learn", [{"C_A": 0.05}, {"resistivities": 0.05}, BOTH])
def test_each_learnt_parameter_is_a_state_starting_at_its_nominal(learn):
    est = make_estimator({"learn_wire_sd": learn})
    names = [k for k in WIRE_PARAMS if k in learn]
    assert est.wire_names == tuple(names)
    assert est.W[E.W_MODEL, 3] == N_X + len(names)
    for j, name in enumerate(names):
        assert est.W[E.W_WIRE, j] == WIRE_PARAMS[name]
        assert est.W[E.W_X, N_X + j] == 1.0
        assert est.W[E.W_P + N_X + j, N_X + j] == pytest.approx(learn[name] ** 2)
    assert est.stats()["wire_factors"] == {k: (1.0, pytest.approx(learn[k])) for k in names}
    _run(est, 200)
    assert est.is_spd() and not est.diverged()


@pytest.mark.parametrize("sensing", ["strain", "resistance"])
def test_learning_the_wire_keeps_the_twin_exact(sensing):
    # its own model, no noise, the correct start: no innovation, so nothing moves the factors off 1
    r = twin_case("vpi", sensing, 60.0, learn_wire_sd=BOTH)
    assert set(r["wire_factors"]) == set(BOTH)  # the filter did carry them
    assert all(f == 1.0 for f, _ in r["wire_factors"].values())
    assert "wire_factors" not in twin_case("vpi", sensing, 1.0)
    assert r["max_rel_error"] < ROUNDOFF
    assert r["zone_mismatch_ticks"] == 0 and r["gated"] == 0 and not r["diverged"]
    assert r["zone_changes"] >= 2 * 3


@pytest.mark.parametrize("drive, sign", [("voltage", -1.0), ("current", 1.0)])
def test_the_resistivity_column_of_f_carries_the_joule_heats_sign(drive, sign):
    """A higher resistivity heats the wire less at a held voltage (V^2 / R) and more at a held
    current (I^2 R); it raises R_el in both."""
    est = make_estimator({"learn_wire_sd": BOTH, "drive": drive})
    _run(est, 50, u=2.0 if drive == "voltage" else 3.0)
    j = N_X + est.wire_names.index("resistivities")
    F = est.W[E.W_F : E.W_F + E.N_XA]
    assert sign * F[X_T1, j] > 0.0
    assert F[X_R_EL, j] > 0.0
    # R_el's share: R scales with the resistivity, so dR/dk = R (to the FD step's truncation)
    assert F[X_R_EL, j] == pytest.approx(est.x[X_R_EL], rel=1e-3)
    assert F[j, j] == pytest.approx(1.0)  # a constant of the rig


def test_the_c_a_factor_scales_the_austenite_slope_in_f():
    """f with the C_A factor k equals f of the nominal filter on a wire whose C_A is k C_A."""
    from sim_plant.actuator import Actuator, SMAParams

    k = 0.9
    learnt = make_estimator({"learn_wire_sd": {"C_A": 0.05}})
    nominal = Actuator()
    wire = SMAParams(**{**nominal.wire.model_dump(), "C_A": nominal.wire.C_A * k})
    other = make_estimator({}, actuator=Actuator(**{**nominal.model_dump(), "wire": wire.model_dump()}))
    assert other.p[L.P_C_A] == pytest.approx(k * learnt.p[L.P_C_A])
    learnt.W[E.W_X, N_X] = k
    for est in (learnt, other):
        _run(est, 400, u=2.5)  # into the heating transformation, where C_A sets its start
    np.testing.assert_allclose(learnt.x, other.x, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize(
    "bad, field",
    [
        ({"learn_wire_sd": {"C_A": 0.0}}, "learn_wire_sd.C_A"),
        ({"learn_wire_sd": {"C_A": -0.01}}, "learn_wire_sd.C_A"),
        ({"learn_wire_sd": {"C_A": 0.5000001}}, "learn_wire_sd.C_A"),
        ({"learn_wire_sd": {"h": 0.1}}, "learn_wire_sd"),
        ({"learn_wire_sd": {"C_A": 0.1}, "learn_wire_floor_sd": {"C_A": 0.51}}, "learn_wire_floor_sd.C_A"),
        ({"learn_wire_sd": {"C_A": 0.1}, "learn_wire_floor_sd": {"C_A": -1e-9}}, "learn_wire_floor_sd.C_A"),
        ({"learn_wire_sd": {"C_A": 0.1}, "learn_wire_lift_sd": {"resistivities": 0.01}}, "learn_wire_lift_sd"),
    ],
)
def test_bad_learning_settings_name_the_field_and_range(bad, field):
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        make_estimator(bad)


def test_the_learning_settings_accept_their_range_ends():
    for v in (1e-9, 0.5):
        assert make_estimator({"learn_wire_sd": {"C_A": v}}).wire_factors()["C_A"][1] == pytest.approx(v)
    est = make_estimator(
        {"learn_wire_sd": BOTH, "learn_wire_floor_sd": {"C_A": 0.5}, "learn_wire_lift_sd": {"C_A": 0.0}}
    )
    assert est.W[E.W_PMIN, N_X] == 0.25 and est.W[E.W_PLIFT, N_X] == 0.0


def test_the_published_table_carries_the_reason_the_default_does_not_learn_the_wire():
    import json
    from pathlib import Path

    from orca_ctrl.bench import estimator as B

    pub = json.loads((Path(__file__).resolve().parent.parent / "docs" / "figures" / "estimator.json").read_text())
    cand = dict(B.wire_learnt_candidates())
    rows = {r["label"]: r for r in pub["wire_learnt"]}
    assert list(rows) == list(cand)
    # the first row, not learnt, is the off-nominal table's one-Q row (the previous default), figure
    # for figure: every filter here keeps one Q
    (q_one,) = [r for r in pub["q_mismatch"] if r["label"] == "… h lifted to 0.1 (not floored)"]
    (default,) = [r for lab, r in rows.items() if cand[lab] == B.ONE_Q]
    assert {k: v for k, v in default.items() if k != "label"} == {k: v for k, v in q_one.items() if k != "label"}
    assert all(cand[lab]["Q_diag"] == B.ONE_Q["Q_diag"] for lab, _ in B.WIRE_LEARNT_CANDIDATES)

    def in_band(r, run):
        lo, hi = r["default_scene"]["anees_band"]
        return lo < r[run]["anees_time_mean"] < hi

    learnt = {lab: r for lab, r in rows.items() if "learn_wire_sd" in cand[lab]}
    both = [r for r in learnt.values() if in_band(r, "default_scene") and in_band(r, "default_scene_other_seeds")]
    assert both  # one variant does meet the band on both seed sets ...
    assert all(r["flagged"] or r["silent"] for r in both)  # ... and trips on a wire the default runs through
    assert not default["flagged"] and not default["silent"]
    # learning C_A: where the true wire's lead over the estimate is halved, eps_L 10 % low trips
    learns_c_a = [r for lab, r in learnt.items() if "C_A" in cand[lab]["learn_wire_sd"]]
    halved = [r for r in learns_c_a if r["T1_under_max"] < default["T1_under_max"] / 1.9]
    assert len(halved) >= 7 and all("eps_L -10 %" in r["flagged"] for r in halved)
    # a floored C_A factor stays near 1 on the wire whose C_A is 10 % high, and reads the low one
    for lab, r in learnt.items():
        if "C_A" in cand[lab].get("learn_wire_floor_sd", {}):
            ends = {x["case"]: x["wire_factors_end"]["C_A"][0] for x in r["rows"]}
            assert abs(ends["C_A +10 %"] - 1.0) < 0.01 and 0.86 < ends["C_A -10 %"] < 0.93, lab
    # the resistivities alone are learnt, and turn eps_L 10 % high into a silent run
    (rho,) = [r for lab, r in learnt.items() if list(cand[lab]["learn_wire_sd"]) == ["resistivities"]]
    ends = {x["case"]: x["wire_factors_end"]["resistivities"][0] for x in rho["rows"]}
    assert abs(ends["resistivities +10 %"] - 1.1) < 0.01 and abs(ends["resistivities -10 %"] - 0.9) < 0.01
    assert rho["silent"] == ["eps_L +10 %"]


def test_a_zeroed_workspace_is_the_eight_state_filters_and_fails_its_checks():
    """The count of states carried never falls below the eight: a zeroed workspace's covariance
    is checked over them (and is not positive definite), not over an empty matrix."""
    W = np.zeros((E.NW, E.N_XA))
    scratch = np.zeros((E.N_XA, E.N_XA))
    assert not E.is_spd(W, scratch)
    W[E.W_P : E.W_P + N_X, :N_X] = np.eye(N_X)
    assert E.is_spd(W, scratch)  # the eight; the factors' rows are not carried
    W[E.W_MODEL, 3] = E.N_XA
    assert not E.is_spd(W, scratch)  # carried, their zero variances fail it
    W[E.W_P + N_X : E.W_P + E.N_XA, N_X:] = np.eye(E.N_WIRE_MAX)
    assert E.is_spd(W, scratch)


@pytest.mark.parametrize(
    "start, kept, hit",
    [
        (E.WIRE_FACTOR_MIN - 1e-6, E.WIRE_FACTOR_MIN, True),
        (E.WIRE_FACTOR_MIN, E.WIRE_FACTOR_MIN, False),
        (E.WIRE_FACTOR_MAX, E.WIRE_FACTOR_MAX, False),
        (E.WIRE_FACTOR_MAX + 1e-6, E.WIRE_FACTOR_MAX, True),
        (-0.2, E.WIRE_FACTOR_MIN, True),
    ],
)
def test_a_learnt_factor_is_bounded_and_the_bound_counted(start, kept, hit):
    est = make_estimator({"learn_wire_sd": BOTH})
    j = N_X + est.wire_names.index("C_A")
    est.W[E.W_X, j] = start
    _run(est, 1, u=0.0)  # cold, no current: f leaves the factor where it is
    assert est.W[E.W_X, j] == kept
    assert est.stats()["bound_hits"] == (1 if hit else 0)


def test_the_service_configuration_sets_the_learnt_wire_and_names_a_bad_entry():
    import tomllib

    from orca_ctrl.config import config_from_dict

    cfg = config_from_dict(
        tomllib.loads("[estimator]\nlearn_wire_sd = { C_A = 0.03 }\nlearn_wire_floor_sd = { C_A = 0.02 }\n")
    )
    est = make_estimator(cfg)
    assert est.wire_names == ("C_A",) and est.W[E.W_PMIN, N_X] == pytest.approx(0.02**2)
    with pytest.raises(ConfigError, match=r"learn_wire_sd\.C_A = 0\.7: allowed range \(0, 0\.5\]"):
        config_from_dict(tomllib.loads("[estimator]\nlearn_wire_sd = { C_A = 0.7 }\n"))
    with pytest.raises(ConfigError, match=r"learn_wire_sd.*'C_A' or 'resistivities'"):
        config_from_dict(tomllib.loads("[estimator]\nlearn_wire_sd = { eps_L = 0.1 }\n"))
