"""The Q candidates on a rig whose parameters are off (``orca_ctrl.bench.estimator.q_mismatch``,
docs/control.md §6.4 "Off the nominal wire"): every candidate over the constant mismatches, run
as the service runs it, beside its ANEES on the default scene.  The published table carries the
reason for the default: the shaped Q meets the twin's band and, alone, trips on a wire off its
nominal; with the one Q given back on a misfit (the default) it meets the band and trips on none,
the only candidate that does both; a short run of the code gives it."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from orca_ctrl.bench import estimator as B
from orca_ctrl.estimator import DEFAULT_BIAS_DIVERGE, DEFAULT_BIAS_SIDE

EST_JSON = Path(__file__).resolve().parent.parent / "docs" / "figures" / "estimator.json"
DEFAULT_ROW = B.MISFIT_CANDIDATE
PREVIOUS_ROW = "… h lifted to 0.1 (not floored)"  # one Q on every step
SHAPED_LIFTED = "… h lifted to 0.1, Q_T x 1, 0.3; x 0.1, 0.03 transforming"


def test_the_cases_are_the_constant_mismatches_and_the_candidates_the_q_studys():
    cases = [c[0] for c in B.Q_MISMATCH_CASES]
    constant = [c[0] for c in B.MISMATCH if c[4] is None][1:]  # the first: the twin itself
    assert cases == constant and len(cases) == 13
    assert not any(c.startswith(("load", "none")) for c in cases)
    cand = dict(B.Q_CANDIDATES)
    assert all(label in cand for label in B.Q_MISMATCH_CANDIDATES)
    assert [label for label in B.Q_MISMATCH_CANDIDATES if B._is_default(cand[label])] == [DEFAULT_ROW]


def test_each_candidate_runs_with_the_services_health_check_and_keeps_its_own_q():
    ov = dict(B.Q_CANDIDATES)[SHAPED_LIFTED]
    served = B._as_served(ov)
    assert ov["bias_diverge"] == 0.0  # the Q study's own runs: off
    assert served["bias_diverge"] == DEFAULT_BIAS_DIVERGE["strain"] > 0.0
    assert served["bias_side"] == DEFAULT_BIAS_SIDE["strain"]
    assert {k: v for k, v in served.items() if not k.startswith("bias_")} == {
        k: v for k, v in ov.items() if not k.startswith("bias_")
    }


def test_the_published_table_carries_the_reason_for_the_default_q():
    rows = {r["label"]: r for r in json.loads(EST_JSON.read_text())["q_mismatch"]}
    assert list(rows) == list(B.Q_MISMATCH_CANDIDATES)

    def in_band(r, run="default_scene"):
        lo, hi = r["default_scene"]["anees_band"]  # the same seed count, the same band
        return lo < r[run]["anees_time_mean"] < hi

    for r in rows.values():
        assert r["default_scene_other_seeds"]["seeds"] == r["default_scene"]["seeds"] == 10, r["label"]

    default, previous, alone = rows[DEFAULT_ROW], rows[PREVIOUS_ROW], rows[SHAPED_LIFTED]
    for r in (default, previous):
        assert r["cases"] == 13 and r["flagged"] == [] and r["silent"] == [], r["label"]
        assert r["innovation_mean_positive_max"] < DEFAULT_BIAS_DIVERGE["strain"], r["label"]
    assert in_band(default) and in_band(default, "default_scene_other_seeds")
    assert not in_band(previous) and not in_band(previous, "default_scene_other_seeds")  # below: conservative
    # the shaped Q alone meets the band with the default's figures there and trips off the nominal
    assert in_band(alone) and in_band(alone, "default_scene_other_seeds") and alone["flagged"]
    # every other candidate that meets the twin's band on both sets of seeds trips the flag (the
    # service turns the output off) on a plausible mismatch of the wire
    inside = [r for r in rows.values() if in_band(r) and in_band(r, "default_scene_other_seeds")]
    assert len(inside) >= 4 and default in inside
    for r in inside:
        if r is not default:
            assert r["flagged"], r["label"]
            assert r["innovation_mean_positive_max"] > DEFAULT_BIAS_DIVERGE["strain"], r["label"]
    # and every other one that trips on none misses the band on one set at least
    robust = [r for r in rows.values() if not r["flagged"] and not r["silent"]]
    assert default in robust and previous in robust and len(robust) >= 6
    for r in robust:
        if r is not default:
            assert not (in_band(r) and in_band(r, "default_scene_other_seeds")), r["label"]
        assert r["innovation_mean_positive_max"] < DEFAULT_BIAS_DIVERGE["strain"], r["label"]
    # flagged runs are counted as flagged, not as silent: a silent one passed 10 degC first
    for r in rows.values():
        for case in r["rows"]:
            assert (case["case"] in r["flagged"]) == (case["flagged_s"] is not None)
            assert (case["case"] in r["silent"]) == case["silent_divergence"]


def test_published_markdown_marks_the_band_and_lists_what_tripped():
    rows = json.loads(EST_JSON.read_text())["q_mismatch"]
    md = B.q_mismatch_markdown(rows)
    (line,) = [s for s in md.splitlines() if s.startswith(f"| {SHAPED_LIFTED} |")]
    assert "**" in line.split("|")[2] and "C_A -10 %" in line
    (line,) = [s for s in md.splitlines() if s.startswith(f"| {DEFAULT_ROW} (**default**) |")]
    cells = line.split("|")
    assert "**" in cells[2] and "**" in cells[3] and "| 0 of 13 |" in line  # inside the band on both sets
    (line,) = [s for s in md.splitlines() if s.startswith(f"| {PREVIOUS_ROW} |")]
    cells = line.split("|")
    assert "**" not in cells[2] + cells[3] and "| 0 of 13 |" in line  # below the band on both sets
    assert sum("(**default**)" in s for s in md.splitlines()) == 1


@pytest.mark.parametrize("label, flagged", [(SHAPED_LIFTED, True), (DEFAULT_ROW, False), (PREVIOUS_ROW, False)])
def test_on_a_wire_with_c_a_ten_per_cent_low_the_trusting_q_faults_and_the_default_does_not(label, flagged):
    # 60 s of the default scene, as the service runs the candidate: the shaped pair's innovations
    # pass the bound at 40.6 s (published), the default's and the one Q's stay below it
    (case,) = [c for c in B.Q_MISMATCH_CASES if c[0] == "C_A -10 %"]
    ov = B._as_served(dict(B.Q_CANDIDATES)[label])
    r = B._mismatch_job((*case, dict(B.SCENE, controller="vpi", cycles=3), ov))
    published = {x["label"]: x for x in json.loads(EST_JSON.read_text())["q_mismatch"]}[label]
    (row,) = [x for x in published["rows"] if x["case"] == "C_A -10 %"]
    if flagged:
        assert r["flagged_s"] == pytest.approx(row["flagged_s"], abs=1e-9)
        assert 40.0 < r["flagged_s"] < 41.0
    else:
        assert r["flagged_s"] is None and row["flagged_s"] is None
        assert r["innovation_mean_positive_max"] < DEFAULT_BIAS_DIVERGE["strain"]
