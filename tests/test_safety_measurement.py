"""The safety kernel's reading-validity check follows the measurement the estimator uses:
strain (S_STRAIN in [strain_min, strain_max]), force (S_FORCE in [force_min_N, force_max_N]) and
resistance (S_V, S_I finite; I >= current_min_A while heating).  The hardware rig sends
S_STRAIN = NaN: with a force (or resistance) estimator that is not a fault."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drivers.interface import S_AGE, S_FORCE, S_I, S_STRAIN, S_T, S_V, S_VALID, new_sample
from orca_ctrl.config import SafetyConfig, load_config
from orca_ctrl.runtime.safety import F_INVALID, F_NONE, Safety

DT = 0.005


def hardware_sample(force=0.5, V=1.0, I=2.0):
    s = new_sample()
    s[S_VALID] = 1.0
    s[S_STRAIN] = math.nan  # the hardware rig has no strain sensor
    s[S_FORCE], s[S_V], s[S_I], s[S_AGE] = force, V, I, 0.0
    return s


def run(safety, sample, ticks=10, u=0.0, estimator=None, **set_each_tick):
    x = np.full(8, 25.0)
    code = F_NONE
    for k in range(ticks):
        sample[S_T] = k * DT
        for slot, v in set_each_tick.items():
            sample[slot] = v
        code = safety.check(k * DT, sample, x, u, 0, DT, estimator)
        if code:
            return code, k
    return code, None


CFG = SafetyConfig(force_min_N=-2.0, force_max_N=5.0, current_min_A=0.1, heating_threshold=0.05)


def test_strain_default_rejects_nan_strain_as_before():
    code, k = run(Safety(CFG), hardware_sample())
    assert code == F_INVALID and k == CFG.stale_ticks - 1


def test_force_measurement_accepts_nan_strain_and_judges_force():
    assert run(Safety(CFG, measurement="force"), hardware_sample())[0] == F_NONE
    for bad in (math.nan, 5.5, -2.5, math.inf):
        s = Safety(CFG, measurement="force")
        code, k = run(s, hardware_sample(force=bad))
        assert code == F_INVALID and k == CFG.stale_ticks - 1, bad
        assert "force=" in s.detail and "[-2.0, 5.0] N" in s.detail
    # a short bad streak is tolerated, then good readings reset it
    s = Safety(CFG, measurement="force")
    smp = hardware_sample(force=math.nan)
    assert run(s, smp, ticks=CFG.stale_ticks - 1)[0] == F_NONE
    smp[S_FORCE] = 1.0
    assert run(s, smp, ticks=20)[0] == F_NONE and s.bad_streak == 0


def test_resistance_measurement_needs_finite_v_i_and_current_while_heating():
    s = Safety(CFG, drive_current=True, measurement="resistance")
    assert run(s, hardware_sample(I=2.0), u=2.0)[0] == F_NONE
    # not heating: no current needed (cooling phase), V/I still must be finite
    assert run(Safety(CFG, drive_current=True, measurement="resistance"), hardware_sample(V=0.0, I=0.0))[0] == F_NONE
    s = Safety(CFG, drive_current=True, measurement="resistance")
    code, _ = run(s, hardware_sample(I=0.02), u=2.0)  # heating, yet no current: open circuit
    assert code == F_INVALID and "I >= 0.1 A" in s.detail
    for slot in (S_V, S_I):
        s = Safety(CFG, drive_current=True, measurement="resistance")
        smp = hardware_sample()
        smp[slot] = math.nan
        assert run(s, smp)[0] == F_INVALID


def test_invalid_flag_still_faults_whatever_the_measurement():
    for m in ("strain", "force", "resistance"):
        smp = hardware_sample()
        smp[S_STRAIN] = 0.03
        smp[S_VALID] = 0.0
        assert run(Safety(CFG, measurement=m), smp)[0] == F_INVALID, m


def test_unfixed_safety_follows_the_estimators_measurement():
    from orca_ctrl.estimator import make_estimator

    cfg = load_config(None, {"estimator": {"measurement": "force"}, "rig": {"kind": "hardware"}})
    est = make_estimator(cfg)
    s = Safety(cfg.safety)
    assert run(s, hardware_sample(), estimator=est)[0] == F_NONE and s.measurement == "force"
    strain_est = make_estimator(load_config())
    assert run(Safety(cfg.safety), hardware_sample(), estimator=strain_est)[0] == F_INVALID
    # fixed at construction: the estimator does not override it
    s = Safety(cfg.safety, measurement="strain")
    assert run(s, hardware_sample(), estimator=est)[0] == F_INVALID


def test_bad_measurement_name_rejected():
    with pytest.raises(ValueError, match="allowed one of strain, resistance, force"):
        Safety(CFG, measurement="voltage")


def test_holding_a_partly_contracted_wire_is_not_continuous_heating():
    # unset heating_threshold: a quarter of the output limit.  The default service holds 3 %
    # with 0.2-0.4 V for as long as it runs; a stuck 0.6 V (or more) is still caught
    from orca_ctrl.config import OrcaConfig
    from orca_ctrl.runtime.safety import F_HEATING_TIME, F_NONE

    cfg = OrcaConfig().safety
    x = np.zeros(8)
    x[0] = x[1] = 40.0
    for u, fault_at in ((0.45, None), (0.55, 600.0)):
        s = Safety(cfg, u_max=2.0)
        assert s.heating_threshold == 0.5
        smp = new_sample()
        smp[S_VALID], smp[S_STRAIN], smp[S_AGE] = 1.0, 0.03, 0.0
        code, t = F_NONE, 0.0
        for k in range(int(700.0 / 0.005)):
            smp[S_T] = t = k * 0.005
            code = s.check(t, smp, x, u, 0, 0.005)
            if code:
                break
        if fault_at is None:
            assert code == F_NONE
        else:
            assert code == F_HEATING_TIME and t == pytest.approx(fault_at, abs=0.01)
    assert Safety(cfg, drive_current=True, u_max=7.0).heating_threshold == 1.75
    assert Safety(SafetyConfig(heating_threshold=0.05), u_max=2.0).heating_threshold == 0.05


def test_an_open_wire_while_holding_is_still_an_invalid_reading():
    # the V/I check keeps "any command above 0" when heating_threshold is unset: holding at
    # 0.3 V with no current is an open circuit, although it is not "continuous heating"
    from orca_ctrl.config import OrcaConfig

    s = Safety(OrcaConfig().safety, u_max=2.0, measurement="resistance")
    code, k = run(s, hardware_sample(V=0.3, I=0.0), u=0.3)
    assert code == F_INVALID and "I >=" in s.detail
