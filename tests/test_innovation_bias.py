"""The health option on the mean normalised innovation (orca_ctrl.ekf._bias_average,
estimator.bias_diverge): the average is exactly the exponential mean of nu / sqrt(S) of the readings
folded in, an isolated gated spike leaves it alone and a run of gated readings counts at the gate;
the flag trips strictly above its bound (at, just below, just above, either sign; 0 never); on
strain it is on by default, on the positive side only, and off for the other readings, with the
ranges named; through the service a load raised 30 % mid-run -- a T1 error near 10 degC that
nothing else flags -- faults within a second, before the true wire is further above the estimate
than the default margin, and with the check off or on the other sign the same run is silent; and
the published figures carry the reason for the default (every load rise flagged within a second,
every run it must not flag below the bound on its side, and the radial filter's day beyond it in
size, on the other sign)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from drivers.interface import S_FORCE, S_VALID, new_sample
from orca_ctrl import ekf as E
from orca_ctrl.estimator import (
    DEFAULT_BIAS_DIVERGE,
    DEFAULT_BIAS_SIDE,
    Q_STRAIN_UNSHAPED,
    EKFSettings,
    make_estimator,
    make_linear_filter,
)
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
    est = make_estimator({"bias_diverge": 0.4, "bias_side": "both"})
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
    # on strain, the positive side (the readings above the prediction); on self-sensing the
    # negative (the resistance below the prediction); the force reading unmeasured: off
    assert DEFAULT_BIAS_DIVERGE == {"strain": 0.4, "resistance": 0.45, "force": 0.0}
    assert DEFAULT_BIAS_SIDE == {"strain": "positive", "resistance": "negative", "force": "both"}
    with pytest.raises(ValueError, match="bias_side.*allowed one of: 'both', 'positive', 'negative'"):
        make_estimator({"bias_side": "above"})
    for kind, bound in DEFAULT_BIAS_DIVERGE.items():
        est = make_estimator({"measurement": kind})
        assert (est.c[E.C_BIAS_DIVERGE], est.c[E.C_BIAS_TAU]) == (bound, 5.0)
        assert est.c[E.C_BIAS_SIDE] == E.BIAS_SIDE_NAMES.index(DEFAULT_BIAS_SIDE[kind])
    assert make_estimator({"bias_side": "both"}).c[E.C_BIAS_SIDE] == E.BIAS_BOTH  # the settings' own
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
    make_estimator({"bias_diverge": 0.0, "bias_tau_s": 0.0, "Q_misfit_mean": (0.0, 0.0)})  # off: allowed
    # the strain default's misfit noise reads the same mean: refused without it, named
    with pytest.raises(ValueError, match=r"bias_tau_s = 0.0 with the strain reading's misfit noise.*\(0, 3600\]"):
        make_estimator({"bias_diverge": 0.0, "bias_tau_s": 0.0})


def test_the_kinds_default_bound_without_a_time_constant_is_refused_too():
    # the settings' own check cannot see the kind's default bound; the filter's configuration does
    from orca_ctrl.config import config_from_dict

    with pytest.raises(
        ValueError, match=r"estimator.bias_tau_s = 0.0 with the strain reading's bound .*0.4.*\(0, 3600\]"
    ):
        make_estimator({"bias_tau_s": 0.0})
    with pytest.raises(ValueError, match=r"estimator.bias_tau_s"):
        make_estimator(config_from_dict({"estimator": {"bias_tau_s": 0.0}}))
    with pytest.raises(ValueError, match=r"estimator.bias_tau_s = 0.0 with the resistance reading's bound"):
        make_estimator({"bias_tau_s": 0.0, "measurement": "resistance"})
    make_estimator({"bias_tau_s": 0.0, "measurement": "force"})  # its default is off
    make_estimator({"bias_tau_s": 1e-9})  # just above: kept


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
        (None, "+0.4"),  # the default: the rise's readings run above the prediction
        ({"bias_side": "both"}, "±0.4"),
        # a higher bound trips with one Q; the default's misfit noise (the one Q from a mean of 0.2)
        # holds this early rise's mean at 0.43, below it (docs/control.md §1 "Innovation bias")
        ({"Q_diag": Q_STRAIN_UNSHAPED, "bias_diverge": 0.5}, "+0.5"),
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


@pytest.mark.parametrize("overrides", [{"bias_diverge": 0.0}, {"bias_side": "negative"}])
def test_with_the_check_off_the_same_load_rise_is_silent(overrides):
    # and so it is with the bound on the other sign only: the rise's mean is positive
    summary, t, true_T1, est_T1, _u = _load_rise(overrides)
    assert summary["faults"] == []
    assert (true_T1 - est_T1)[t > 30.0].max() > 10.0  # the true wire that far above its estimate


def _quiet_runs_of_the_default(est: dict) -> dict[str, dict]:
    """Every published run of a default filter the check must not flag: the default filter on the
    consistency scenes (300 s and the hour), on its own stochastic twin and against the radial
    bodies, every constant mismatch of both filters (the load changes are what it is for), and
    the days of the default filter and of the hardware rig's, the radial one on its own kind of
    truth.  Each: its largest mean above 0, in size, and its diverged ticks."""

    def entry(r):
        return {k: r[k] for k in ("innovation_mean_positive_max", "innovation_mean_max", "diverged_ticks")}

    out = {}
    for study in ("consistency", "consistency_hour"):
        for r in est[study]:
            if r["filter"].split(" (")[0] == "default":  # the hour's label names the default's lift
                out[f"{study}: {r['scene']}"] = entry(r["result"])
    (own,) = [r for r in est["stochastic_twin"] if r["scene"].endswith("the default's Q on T1, T2")]
    assert own["filter"] == "default"
    out["stochastic twin"] = entry(own["result"])
    for r in est["body"]:
        out[f"body: {r['filter']}, {r['scene']}"] = entry(r["result"])
    for study in ("mismatch", "mismatch_radial"):
        for r in est[study]["rows"]:
            if not r["case"].startswith("load "):
                out[f"{study}: {r['case']}"] = entry(r)
    for study in ("long", "long_body"):
        for r in est[study]:
            if r.get("label") in (None, "noise seed 1", est["long_body"][0]["label"]):
                out[f"{study}: {r['hours']:g} h, {r.get('label', 'default')}"] = entry(r)
    return out


def test_the_published_figures_carry_the_reason_for_the_default():
    # docs/control.md §1 "Innovation bias", §6.6, §6.7: on its side the bound lies between every
    # run it must not flag and every load rise; in size it would not (the radial filter's day)
    from orca_ctrl.bench.estimator import LOAD_CHANGE_AT_S

    bound = DEFAULT_BIAS_DIVERGE["strain"]
    est = json.loads((ROOT / "docs" / "figures" / "estimator.json").read_text())
    for study in ("mismatch", "mismatch_radial"):
        rows = {r["case"]: r for r in est[study]["rows"]}
        for step in ("+15", "+30", "+60"):
            rise = rows[f"load {step} % at {LOAD_CHANGE_AT_S:.0f} s"]
            flagged = rise["flagged_s"] is not None
            assert flagged == (rise["innovation_mean_positive_max"] > bound), (study, rise)
            assert not flagged or LOAD_CHANGE_AT_S < rise["flagged_s"] < LOAD_CHANGE_AT_S + 1.0, (study, rise)
        # from +30 % flagged by both filters, before the T1 error reaches 10 degC at +30 %; the
        # lumped filter from +15 % (the radial one's +15 % stays below the bound: covered by the margin)
        assert rows["load +30 % at 130 s"]["flagged_s"] and not rows["load +30 % at 130 s"]["silent_divergence"]
        assert rows["load +60 % at 130 s"]["flagged_s"]
        assert (rows["load +15 % at 130 s"]["flagged_s"] is not None) == (study == "mismatch"), study
        for step in ("-15", "-30"):  # the estimate above the truth: the safe side, not flagged
            fall = rows[f"load {step} % at {LOAD_CHANGE_AT_S:.0f} s"]
            assert fall["flagged_s"] is None and fall["innovation_mean_positive_max"] < bound, (study, fall)
    quiet = _quiet_runs_of_the_default(est)
    assert len(quiet) >= 3 + 3 + 1 + 10 + 14 + 13 + 3 + 2, sorted(quiet)
    assert all(q["diverged_ticks"] == 0 for q in quiet.values()), quiet
    above = {k: q["innovation_mean_positive_max"] for k, q in quiet.items()}
    assert max(above.values()) < bound, max(above, key=above.get)
    assert all(r["diverged_ticks"] == 0 for r in est["wrong_starts"])
    # in size the radial filter's day passes the bound (a ratchet transient, its estimate above
    # the truth): a bound on both signs would fault a safe day
    (day,) = [q for k, q in quiet.items() if k.startswith("long_body: 24 h")]
    assert day["innovation_mean_max"] > bound > day["innovation_mean_positive_max"], day


def test_the_study_counts_the_errors_only_while_the_output_may_heat():
    # the mismatch study with the check on: after the flag the service switches the output off and
    # the estimate of a wire left to cool is no one's to trust; the margin figure stops there
    from orca_ctrl.bench.estimator import MISMATCH, SCENE, SILENT_T1_C, _mismatch_job
    from orca_ctrl.config import SafetyConfig

    margin = SafetyConfig.model_fields["T1_estimate_margin_C"].default
    (rise,) = [c for c in MISMATCH if c[0] == "load +30 % at 130 s"]
    on = _mismatch_job((*rise, dict(SCENE, controller="vpi", cycles=8)))  # the default: on
    off = _mismatch_job((*rise, dict(SCENE, controller="vpi", cycles=8), {"bias_diverge": 0.0}))
    assert 130.0 < on["flagged_s"] < 131.0 and on["diverged_ticks"] > 0
    assert off["flagged_s"] is None and off["silent_divergence"]  # the same run, the check off
    # up to the output off: below the default margin, and below the same run's error left on
    assert on["T1_under_max"] < min(margin, off["T1_under_max"])
    assert on["innovation_mean_positive_max"] > DEFAULT_BIAS_DIVERGE["strain"]  # the tripping tick counts
    assert on["T1"]["max"] < SILENT_T1_C and not on["silent_divergence"]


# --- self-sensing: the resistivities are the sensor's calibration ------------------------------
def _self_sensing_low_rho(overrides=None):
    from orca_ctrl.bench import estimator as B

    (case,) = [c for c in B.MISMATCH if c[0] == "resistivities -10 %"]
    return B._mismatch_job((*case, dict(B.SELF_SENSING, cycles=1), *((overrides,) if overrides else ())))


def test_self_sensing_a_wire_whose_resistivities_are_ten_per_cent_low_faults_within_a_second():
    # docs/control.md §6.7 "Self-sensing": the default's negative-side bound turns the output off
    # at 0.53 s; with the check off the same 20 s run the true wire past the rig's 120 degC, unflagged
    est = json.loads((ROOT / "docs" / "figures" / "estimator.json").read_text())["mismatch_self_sensing"]
    (published,) = [r for r in est["rows"] if r["case"] == "resistivities -10 %"]
    on = _self_sensing_low_rho()
    assert on["flagged_s"] == pytest.approx(published["flagged_s"], abs=1e-9) and on["flagged_s"] < 0.6
    assert on["true_T1_max"] < 80.0
    assert on["innovation_mean_max"] > DEFAULT_BIAS_DIVERGE["resistance"]
    off = _self_sensing_low_rho({"bias_diverge": 0.0})
    assert off["flagged_s"] is None and off["diverged_ticks"] == 0 and off["true_T1_max"] > 120.0
    # the bound's side: with it on the positive side only the same wire is not flagged either
    assert _self_sensing_low_rho({"bias_side": "positive"})["flagged_s"] is None


def test_self_sensing_published_figures_and_the_operators_margin():
    import re

    est = json.loads((ROOT / "docs" / "figures" / "estimator.json").read_text())["mismatch_self_sensing"]
    rows = {r["case"]: r for r in est["rows"]}
    flagged = {k for k, r in rows.items() if r["flagged_s"] is not None}
    assert flagged == {"resistivities -10 %", "load +60 % at 130 s"}
    assert rows["resistivities -10 %"]["flagged_s"] < 1.0
    # every constant mismatch but the low resistivities runs through, with no diverged tick
    quiet = [r for k, r in rows.items() if not k.startswith("load ") and k != "resistivities -10 %"]
    assert len(quiet) == 13 and all(r["diverged_ticks"] == 0 for r in quiet)
    # the operator's guide asks a self-sensing rig for at least the measured margins, and the
    # strain reading's default does not cover them
    from orca_ctrl.config import SafetyConfig

    text = (ROOT / "deploy" / "OPERATOR.md").read_text()
    (t1,) = re.findall(r"set `T1_estimate_margin_C = (\d+)` on a\s+self-sensing rig", text)
    assert float(t1) >= est["T1_margin_C"] > SafetyConfig.model_fields["T1_estimate_margin_C"].default
    assert est["T2_margin_C"] <= SafetyConfig.model_fields["T2_estimate_margin_C"].default
