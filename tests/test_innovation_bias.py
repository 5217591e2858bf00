"""The health option on the mean normalised innovation (orca_ctrl.ekf._bias_average,
estimator.bias_diverge): the average is exactly the exponential mean of nu / sqrt(S) of the readings
folded in, an isolated gated spike leaves it alone and a run of gated readings counts at the gate;
the flag trips strictly above its bound (at, just below, just above, either sign; 0 never); it is
off by default for every reading, with the ranges named; through the service, with it on, a load
raised 30 % mid-run -- a T1 error past 10 degC that nothing else flags -- faults within a second,
before the true wire is further above the estimate than the default margin, and with the default
the same run is silent; and the published figures carry the reason it is off (a load rise moves
the mean less than 25 % further than a run it must not flag does: the radial filter's day, where a
ratchet transient moves it further than the rise; the lumped filter's quiet runs stay below half
of it)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from drivers.interface import S_FORCE, S_VALID, new_sample
from orca_ctrl import ekf as E
from orca_ctrl.estimator import DEFAULT_BIAS_DIVERGE, EKFSettings, make_estimator, make_linear_filter
from orca_ctrl.interfaces import N_X

ROOT = Path(__file__).resolve().parents[1]
DT = 0.005


def _linear(gate=25.0, tau=5.0, bound=0.4):
    H = np.zeros(N_X)
    H[0] = 1.0
    est = make_linear_filter(np.eye(N_X), np.zeros(N_X), H, np.full(N_X, 1e-6), 1e-4, np.zeros(N_X), np.eye(N_X), gate)
    est.c[E.C_BIAS_TAU] = tau
    est.c[E.C_BIAS_DIVERGE] = bound
    return est


def _read(est, y):
    smp = new_sample()
    smp[S_VALID], smp[S_FORCE] = 1.0, y
    est.update(0.0, smp, DT)


def test_the_average_is_the_exponential_mean_of_the_normalised_innovation():
    est = _linear()
    P00, R = est.P[0, 0], 1e-4
    _read(est, 0.5)
    # one reading folded in: z = nu / sqrt(S) with S = P00 + Q + R (the prediction adds Q)
    z = 0.5 / math.sqrt(P00 + 1e-6 + R)
    assert est.k[E.K_BIAS] == pytest.approx(z * DT / 5.0, rel=1e-12)
    assert math.copysign(math.sqrt(est.k[E.K_NIS]), est.k[E.K_INNOV]) == pytest.approx(z, rel=1e-12)
    before = est.k[E.K_BIAS]
    _read(est, est.x[0] - 0.01)  # a negative innovation pulls it back
    z2 = math.copysign(math.sqrt(est.k[E.K_NIS]), est.k[E.K_INNOV])
    assert z2 < 0.0
    assert est.k[E.K_BIAS] == pytest.approx(before + (z2 - before) * DT / 5.0, rel=1e-12)


def test_no_time_constant_means_no_average_and_a_short_one_takes_the_last_reading():
    est = _linear(tau=0.0)
    _read(est, 0.5)
    assert est.k[E.K_BIAS] == 0.0
    est = _linear(tau=DT / 2)  # dt / tau > 1: clipped to 1, the average is the reading's z
    _read(est, 0.5)
    assert est.k[E.K_BIAS] == pytest.approx(math.sqrt(est.k[E.K_NIS]), rel=1e-12)


def test_an_isolated_gated_spike_leaves_it_alone_a_run_counts_at_the_gate():
    est = _linear(gate=25.0)
    for _ in range(400):  # settle: P small, readings at the state
        _read(est, 0.0)
    settled = est.k[E.K_BIAS]
    _read(est, 10.0)  # far past the gate: gated
    assert est.k[E.K_GATED] == 1 and est.k[E.K_BIAS] == settled
    _read(est, 0.0)  # the next one is fine again: the spike was isolated
    after_ok = est.k[E.K_BIAS]
    _read(est, 10.0)
    assert est.k[E.K_BIAS] == after_ok  # first of a run
    _read(est, 10.0)  # second running: counted at +sqrt(gate)
    assert est.k[E.K_GATED] == 3
    assert est.k[E.K_BIAS] == pytest.approx(after_ok + (5.0 - after_ok) * DT / 5.0, rel=1e-12)
    _read(est, -10.0)  # a run's sign is each reading's own
    assert est.k[E.K_BIAS] < after_ok + (5.0 - after_ok) * DT / 5.0


def test_a_re_acquired_reading_counts_at_the_gate():
    est = _linear(gate=25.0)
    for _ in range(400):
        _read(est, 0.0)
    for _ in range(int(est.c[E.C_GATE_CONSEC])):  # a full run of gated readings
        _read(est, 10.0)
    assert est.k[E.K_REACQUIRED] == 0
    before = est.k[E.K_BIAS]
    _read(est, 10.0)  # the next is taken, clipped to the gate: z = +sqrt(25), not 10 / sqrt(S)
    assert est.k[E.K_REACQUIRED] == 1
    assert est.k[E.K_BIAS] == pytest.approx(before + (5.0 - before) * DT / 5.0, rel=1e-12)


def test_the_stats_name_the_check_the_flag_stands_on():
    est = make_estimator({"bias_diverge": 0.4})
    assert est.stats()["diverged_cause"] is None
    est.k[E.K_BIAS] = -0.5
    E.health(est.W, est.c, est.k)
    assert est.stats()["diverged_cause"] == "innovation mean -0.5 beyond ±0.4"
    est.k[E.K_NIS_AVG] = 16.0  # the earlier check in health's order
    E.health(est.W, est.c, est.k)
    assert est.stats()["diverged_cause"] == "NIS average 16 > 15"
    est.P[3, 3] = -1.0
    E.health(est.W, est.c, est.k)
    assert est.stats()["diverged_cause"].startswith("non-finite state or covariance")


@pytest.mark.parametrize("bound", [0.4, 1.3])
@pytest.mark.parametrize("sign", [1.0, -1.0])
@pytest.mark.parametrize("side", ["both", "positive", "negative"])
def test_the_flag_trips_strictly_above_the_bound(bound, sign, side):
    est = make_estimator({"bias_side": side})
    assert est.c[E.C_BIAS_SIDE] == E.BIAS_SIDE_NAMES.index(side)
    est.c[E.C_BIAS_DIVERGE] = bound
    # a one-sided bound never trips on the other sign, however far
    acts = side == "both" or (side == "positive") == (sign > 0.0)
    for value, tripped in (
        (np.nextafter(bound, 0.0), False),
        (bound, False),
        (np.nextafter(bound, np.inf), acts),
        (5.0, acts),
    ):
        est.k[E.K_BIAS] = sign * value
        E.health(est.W, est.c, est.k)
        assert bool(est.k[E.K_DIVERGED]) is tripped, (value, tripped)
        cause = est.stats()["diverged_cause"]
        mark = {"both": "±", "positive": "+", "negative": "-"}[side]
        assert cause == (f"innovation mean {sign * value:+.3g} beyond {mark}{bound:g}" if tripped else None), cause
    est.c[E.C_BIAS_DIVERGE] = 0.0  # not checked
    est.k[E.K_BIAS] = sign * 5.0
    E.health(est.W, est.c, est.k)
    assert est.k[E.K_DIVERGED] == 0.0


def test_the_kinds_defaults_reach_the_kernel_and_the_stats():
    assert DEFAULT_BIAS_DIVERGE == {"strain": 0.0, "resistance": 0.0, "force": 0.0}
    assert make_estimator({}).c[E.C_BIAS_SIDE] == E.BIAS_BOTH  # the size, unless one sign is asked
    with pytest.raises(ValueError, match="bias_side.*allowed one of: 'both', 'positive', 'negative'"):
        make_estimator({"bias_side": "above"})
    for kind, bound in DEFAULT_BIAS_DIVERGE.items():
        est = make_estimator({"measurement": kind})
        assert (est.c[E.C_BIAS_DIVERGE], est.c[E.C_BIAS_TAU]) == (bound, 5.0)
    est = make_estimator({"bias_diverge": 0.7, "bias_tau_s": 2.0})
    assert (est.c[E.C_BIAS_DIVERGE], est.c[E.C_BIAS_TAU]) == (0.7, 2.0)
    est.k[E.K_BIAS] = -0.25
    assert est.stats()["innovation_mean"] == -0.25


@pytest.mark.parametrize(
    "field,lo,hi",
    [("bias_diverge", 0.0, 5.0), ("bias_tau_s", 0.0, 3600.0)],
)
def test_the_settings_ranges_name_the_field(field, lo, hi):
    for ok in (lo, hi):
        EKFSettings(**{field: ok})
    for bad in (lo - 1e-9, hi * (1 + 1e-9)):
        with pytest.raises(ValueError, match=field):
            make_estimator({field: bad})


def test_a_check_without_a_time_constant_is_refused():
    # the mean is not kept with bias_tau_s = 0: a bound on it would never trip
    with pytest.raises(ValueError, match=r"bias_diverge = 0.4 needs bias_tau_s > 0"):
        make_estimator({"bias_diverge": 0.4, "bias_tau_s": 0.0})
    make_estimator({"bias_diverge": 0.0, "bias_tau_s": 0.0})  # off: allowed


# --- through the service: a load raised 30 % after the filter has learnt sigma -------------------
def _load_rise(overrides=None):
    from helpers import wire_track_through_service

    from orca_ctrl.interfaces import X_T1
    from orca_ctrl.runtime.records import C_TRUE0, COL
    from sim_plant.load_change import LoadChangePlant

    run = wire_track_through_service(
        3,
        lambda c: LoadChangePlant(sigma_after=260.0, at_s=30.0),
        overrides,
    )
    rows = run.rows
    return run.summary, rows[:, COL["t"]], rows[:, C_TRUE0 + X_T1], rows[:, COL["T1"]], rows[:, COL["u"]]


@pytest.mark.parametrize(
    "overrides,bound",
    [
        ({"bias_diverge": 0.4}, "±0.4"),
        ({"bias_diverge": 0.5, "bias_side": "positive"}, "+0.5"),  # the rise's readings run above
    ],
)
def test_with_the_check_on_a_load_rise_faults_within_a_second_inside_the_margin(overrides, bound):
    from orca_ctrl.config import SafetyConfig

    summary, t, true_T1, est_T1, u = _load_rise(overrides)
    faults = summary["faults"]
    assert [f["fault"] for f in faults] == ["estimator_diverged"], faults
    assert "'diverged_cause': 'innovation mean +" in faults[0]["detail"] and f"beyond {bound}" in faults[0]["detail"]
    k = faults[0]["tick"]
    assert 30.0 < t[k] < 31.0
    assert (u[k:] == 0.0).all()
    margin = SafetyConfig.model_fields["T1_estimate_margin_C"].default
    assert (true_T1[:k] - est_T1[:k]).max() < margin


@pytest.mark.parametrize("overrides", [None, {"bias_diverge": 0.4, "bias_side": "negative"}])
def test_with_the_default_the_same_load_rise_is_silent(overrides):
    # and so it is with the bound on the other sign only: the rise's mean is positive
    summary, t, true_T1, est_T1, _u = _load_rise(overrides)
    assert summary["faults"] == []
    assert (true_T1 - est_T1)[t > 30.0].max() > 10.0  # the true wire that far above its estimate


def _quiet_runs_of_the_default(est: dict) -> dict[str, float]:
    """The largest mean nu / sqrt(S) of every published run the check must not flag: the default
    filter on the consistency scenes (300 s and the hour), on its own stochastic twin, on every
    constant mismatch (the load changes are what it is for), and over the days: the default filter's
    and the hardware rig's default, the radial filter on its own kind of truth."""
    out = {}
    for study in ("consistency", "consistency_hour"):
        for r in est[study]:
            if r["filter"].split(" (")[0] == "default":  # the hour's label names the default's lift
                out[f"{study}: {r['scene']}"] = r["result"]["innovation_mean_max"]
    (own,) = [r for r in est["stochastic_twin"] if r["scene"].endswith("the default's Q on T1, T2")]
    assert own["filter"] == "default"
    out["stochastic twin"] = own["result"]["innovation_mean_max"]
    for r in est["mismatch"]["rows"]:
        if not r["case"].startswith("load "):
            out[f"mismatch: {r['case']}"] = r["innovation_mean_max"]
    for study in ("long", "long_body"):
        for r in est[study]:
            if r.get("label") in (None, "noise seed 1", est["long_body"][0]["label"]):
                out[f"{study}: {r['hours']:g} h, {r.get('label', 'default')}"] = r["innovation_mean_max"]
    return out


def test_the_published_figures_carry_the_reason_the_check_is_off():
    # docs/control.md §1 "Innovation bias", §6.4, §6.7: the load rise the check was meant for moves
    # the mean less than 25 % further than a run it must not flag does
    est = json.loads((ROOT / "docs" / "figures" / "estimator.json").read_text())
    rows = {r["case"]: r for r in est["mismatch"]["rows"]}
    rise = rows["load +30 % at 130 s"]
    assert rise["silent_divergence"] and rise["flagged_s"] is None
    assert all(r["flagged_s"] is None for r in rows.values())  # off: nothing flagged by it
    quiet = _quiet_runs_of_the_default(est)
    assert len(quiet) >= 3 + 3 + 1 + 14 + 3 + 2, sorted(quiet)
    loudest = max(quiet.values())
    assert rise["innovation_mean_max"] < 1.25 * loudest, (rise["innovation_mean_max"], max(quiet, key=quiet.get))
    # with h lifted, the lumped filter's quiet runs stay below half the rise's mean; the loud one is
    # the radial filter's day (a ratchet transient, its estimate above the truth)
    lumped = max(v for k, v in quiet.items() if not k.startswith("long_body"))
    radial_day = max(v for k, v in quiet.items() if k.startswith("long_body"))
    assert lumped < 0.5 * rise["innovation_mean_max"] < radial_day, quiet


def test_the_study_counts_the_errors_only_while_the_output_may_heat():
    # the mismatch study with the check on: after the flag the service switches the output off and
    # the estimate of a wire left to cool is no one's to trust; the margin figure stops there
    from orca_ctrl.bench.estimator import MISMATCH, SCENE, _mismatch_job

    (rise,) = [c for c in MISMATCH if c[0] == "load +30 % at 130 s"]
    on = _mismatch_job((*rise, dict(SCENE, controller="vpi", cycles=8), {"bias_diverge": 0.4}))
    assert 130.0 < on["flagged_s"] < 131.0 and on["diverged_ticks"] > 0
    assert on["T1_under_max"] < 12.0  # up to the output off: the default margin holds
    assert on["innovation_mean_max"] > 0.4  # the tick that tripped it is counted
    assert on["T1"]["max"] < 12.0 and not on["silent_divergence"]
