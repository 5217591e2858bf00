"""The temperature limits bound the TRUE wire and matrix temperatures: the check acts on the
estimate, which may sit below the truth, so it faults strictly above ``max - margin``.

At, just below and just above ``max - margin`` for T1 and T2, in the stage-by-stage check and
in the compiled tick's safety stage; the fault worded with the estimate, the margin and the
limit; the default margins cover the estimator study's published measurements; and through
the service, a truth the filter's model does not match (the study's worst constant mismatch,
with a 10 degC margin) cannot take the true wire above ``max_T1_C`` without a fault -- with the
margin ignored, it does."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from drivers.interface import S_AGE, S_I, S_STRAIN, S_T, S_V, S_VALID, new_sample
from orca_ctrl.config import ESTIMATE_LIMIT_FLOOR_C, ActuatorConfig, ConfigError, SafetyConfig, config_from_dict
from orca_ctrl.interfaces import X_T1, X_T2
from orca_ctrl.runtime.records import C_TRUE0, COL
from orca_ctrl.runtime.safety import F_NONE, F_OVERTEMP_T1, F_OVERTEMP_T2, Safety, check_kernel

ROOT = Path(__file__).resolve().parents[1]
DT = 0.005

# (state, its fault, max, margin): the defaults and margins that are not round in binary
CASES = [
    ("T1", X_T1, F_OVERTEMP_T1, 120.0, 10.0),
    ("T1", X_T1, F_OVERTEMP_T1, 120.0, 9.3),
    ("T1", X_T1, F_OVERTEMP_T1, 150.0, 0.0),
    ("T2", X_T2, F_OVERTEMP_T2, 90.0, 10.0),
    ("T2", X_T2, F_OVERTEMP_T2, 95.0, 7.7),
    ("T2", X_T2, F_OVERTEMP_T2, 90.0, 0.0),
]
IDS = [f"{c[0]}-max{c[3]:g}-margin{c[4]:g}" for c in CASES]


def _safety(name, hi, margin):
    return Safety(SafetyConfig(**{f"max_{name}_C": hi, f"{name}_estimate_margin_C": margin}), u_max=2.0)


def _inputs(slot, value):
    smp = new_sample()
    smp[S_T], smp[S_VALID], smp[S_STRAIN], smp[S_AGE], smp[S_V], smp[S_I] = 1.0, 1.0, 0.03, 0.0, 0.1, 0.3
    x = np.full(8, 40.0)
    x[slot] = value
    return smp, x


def _stage_by_stage(name, slot, hi, margin, value):
    s = _safety(name, hi, margin)
    smp, x = _inputs(slot, value)
    return s.check(1.0, smp, x, 0.1, 0, DT), s


def _compiled_stage(name, slot, hi, margin, value):
    # the limits and state the compiled tick is handed (Safety.compiled_stage) through the
    # kernel its safety stage calls, worded by compiled_done as the compiled tick does
    s = _safety(name, hi, margin)
    lim, st = s.compiled_stage(None)
    smp, x = _inputs(slot, value)
    code = check_kernel(smp, x, 0.1, 0, DT, 0.0, lim, st)
    s.compiled_done(1, code, smp, x, 0.1, 0, 0.0)
    return code, s


@pytest.mark.parametrize("path", [_stage_by_stage, _compiled_stage], ids=["stage_by_stage", "compiled"])
@pytest.mark.parametrize("name,slot,code,hi,margin", CASES, ids=IDS)
def test_the_estimate_faults_strictly_above_max_less_the_margin(path, name, slot, code, hi, margin):
    lim = hi - margin
    assert path(name, slot, hi, margin, lim)[0] == F_NONE, "at max - margin must pass"
    assert path(name, slot, hi, margin, np.nextafter(lim, -np.inf))[0] == F_NONE, "just below must pass"
    got, s = path(name, slot, hi, margin, np.nextafter(lim, np.inf))
    assert got == code, "just above max - margin must fault"
    assert s.detail == f"estimated {name} {lim:.1f} °C + margin {margin} °C > max_{name}_C {hi}"


@pytest.mark.parametrize("path", [_stage_by_stage, _compiled_stage], ids=["stage_by_stage", "compiled"])
@pytest.mark.parametrize("name,slot,code", [("T1", X_T1, F_OVERTEMP_T1), ("T2", X_T2, F_OVERTEMP_T2)], ids=["T1", "T2"])
def test_an_estimate_inside_the_margin_below_the_maximum_faults(path, name, slot, code):
    # a check that ignored the margin would pass these: the estimate is below max_*_C
    hi = 120.0 if name == "T1" else 90.0
    for value in (hi - 9.0, hi - 0.5, hi):
        assert path(name, slot, hi, 10.0, value)[0] == code, value
    assert path(name, slot, hi, 10.0, hi - 11.0)[0] == F_NONE


def test_the_defaults_carry_the_margins():
    c = SafetyConfig()
    assert (c.max_T1_C, c.T1_estimate_margin_C, c.max_T2_C, c.T2_estimate_margin_C) == (120.0, 14.0, 90.0, 10.0)
    s = Safety(c, u_max=2.0)
    smp, x = _inputs(X_T1, 106.0)
    assert s.check(1.0, smp, x, 0.1, 0, DT) == F_NONE
    smp, x = _inputs(X_T1, 106.5)
    assert s.check(1.0, smp, x, 0.1, 0, DT) == F_OVERTEMP_T1
    assert s.detail == "estimated T1 106.5 °C + margin 14.0 °C > max_T1_C 120.0"


@pytest.mark.parametrize("name", ["T1", "T2"])
@pytest.mark.parametrize("filt", ["mismatch", "mismatch_radial"])
def test_the_default_margins_cover_the_published_measurement(name, filt):
    # the estimator study (docs/control.md §6.7), for the default filter and for the radial one: if
    # a measured margin grows, the default must follow
    study = json.loads((ROOT / "docs" / "figures" / "estimator.json").read_text())[filt]
    default = SafetyConfig.model_fields[f"{name}_estimate_margin_C"].default
    worst = max(r[f"{name}_under_max"] for r in study["rows"])
    assert study[f"worst_{name}_under_C"] == worst
    assert study[f"{name}_margin_C"] - 1.0 < worst <= study[f"{name}_margin_C"]  # rounded up
    assert default >= study[f"{name}_margin_C"], (default, study[f"{name}_margin_C"])


@pytest.mark.parametrize("name", ["T1", "T2"])
def test_a_margin_out_of_range_is_refused_naming_the_field_and_the_range(name):
    for bad in (-0.1, 100.1):
        with pytest.raises(ConfigError) as e:
            config_from_dict({"safety": {f"{name}_estimate_margin_C": bad}})
        assert f"safety.{name}_estimate_margin_C" in str(e.value) and "[0.0, 100.0]" in str(e.value)
    config_from_dict({"safety": {f"{name}_estimate_margin_C": 0.0}})


@pytest.mark.parametrize("name", ["T1", "T2"])
def test_the_limit_on_the_estimate_stays_above_the_highest_ambient(name):
    # a limit on the estimate at or below the ambient would fault a wire at rest
    assert ActuatorConfig.model_fields["T_amb"].metadata[-1].le <= ESTIMATE_LIMIT_FLOOR_C
    hi = 90.0
    with pytest.raises(ConfigError) as e:
        config_from_dict({"safety": {f"max_{name}_C": hi, f"{name}_estimate_margin_C": hi - ESTIMATE_LIMIT_FLOOR_C}})
    msg = str(e.value)
    assert f"max_{name}_C - {name}_estimate_margin_C" in msg and "(60, 300] °C" in msg
    c = config_from_dict({"safety": {f"max_{name}_C": hi, f"{name}_estimate_margin_C": 29.9}})
    assert getattr(c.safety, f"max_{name}_C") - getattr(c.safety, f"{name}_estimate_margin_C") > ESTIMATE_LIMIT_FLOOR_C


# --- through the service: the study's worst constant mismatch, a strain sheath too short ----
def _mismatched_run(margin_C: float, max_T1_C: float = 80.0):
    """One 20 s cycle of the study's default scene, the truth's eps_L 10 % below the filter's
    (docs/control.md §6.7's worst constant mismatch), through the service: sim rig, compiled tick."""
    from orca_ctrl.bench.estimator import SCENE
    from orca_ctrl.runtime.service import run_protocol
    from orca_ctrl.scenes.wire_track import DT as PLANT_DT
    from orca_ctrl.scenes.wire_track import TrackParams, WireTrackProtocol, estimator_settings, scene_config
    from sim_plant.actuator import Actuator, SMAParams
    from sim_plant.plant import WirePlant

    params = TrackParams(**dict(SCENE, controller="vpi", cycles=1))
    nominal = Actuator()
    truth = Actuator(wire=SMAParams(eps_L=0.9 * nominal.wire.eps_L).model_dump())
    cfg = scene_config(params, actuator={"thickness_mm": truth.thickness_mm})
    safety = {**cfg.safety.model_dump(), "max_T1_C": max_T1_C, "T1_estimate_margin_C": margin_C}
    cfg = cfg.model_copy(update={"safety": SafetyConfig(**safety)})
    proto = WireTrackProtocol(params)
    run = run_protocol(
        cfg,
        proto,
        duration_s=proto.duration_s,
        telemetry=False,
        install_signals=False,
        plant_factory=lambda c: WirePlant(truth, model="lumped", dt=PLANT_DT),
        estimator_overrides=estimator_settings(params),
    )
    return run.summary, run.rows


def test_a_plausible_mismatch_cannot_overheat_the_true_wire_without_a_fault():
    summary, rows = _mismatched_run(margin_C=10.0)
    true_T1, est_T1 = rows[:, C_TRUE0 + X_T1], rows[:, COL["T1"]]
    faults = summary["faults"]
    assert [f["fault"] for f in faults] == ["overtemp_T1"]
    k = faults[0]["tick"]
    assert est_T1[k] > 70.0 >= est_T1[:k].max()  # the first tick above max - margin
    assert (rows[k:, COL["u"]] == 0.0).all()
    assert true_T1.max() <= 80.0, true_T1.max()


def test_with_the_margin_ignored_the_same_mismatch_overheats_the_true_wire_silently():
    # the limit on the estimate alone: the filter reads the wire several degrees cool, the
    # true T1 passes max_T1_C and nothing faults (the test above would fail so)
    summary, rows = _mismatched_run(margin_C=0.0)
    assert summary["faults"] == []
    assert rows[:, C_TRUE0 + X_T1].max() > 80.0
