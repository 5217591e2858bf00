"""Re-arming is refused while the fault's condition is present; a host stall (a gap between two
ticks above the limit) is a fault with the output off in the tick that sees it."""

from __future__ import annotations

import numpy as np
from clocks import ScriptedClock

from drivers.interface import S_AGE, S_I, S_STRAIN, S_T, S_V, S_VALID, new_sample
from orca_ctrl.config import SafetyConfig, config_from_dict
from orca_ctrl.interfaces import X_T1
from orca_ctrl.loop import ControlLoop, RecordRing
from orca_ctrl.passthrough import PassthroughEstimator, PIController
from orca_ctrl.protocols import SquareReference
from orca_ctrl.runtime.safety import F_NONE, F_OVERTEMP_T1, Safety, tick_gap_limit
from sim_plant.rig import make_sim_rig


def sample():
    s = new_sample()
    s[S_T], s[S_VALID], s[S_STRAIN], s[S_AGE], s[S_V], s[S_I] = 0.0, 1.0, 0.03, 0.0, 0.0, 0.0
    return s


class Diverging:
    def __init__(self):
        self.flag = False

    def diverged(self):
        return self.flag


def test_rearm_refused_while_the_wire_is_hot_then_allowed():
    s = Safety(SafetyConfig(), u_max=2.0)
    x = np.full(8, 40.0)
    x[X_T1] = 130.0
    assert s.check(0.0, sample(), x, 0.0, 0, 0.005) == F_OVERTEMP_T1
    assert s.check(0.005, sample(), x, 0.0, 0, 0.005) == F_OVERTEMP_T1  # still hot
    why = s.rearm_refusal()
    assert why is not None and "overtemp_T1" in why and "130.0" in why
    x[X_T1] = 60.0
    assert s.check(0.01, sample(), x, 0.0, 0, 0.005) == F_NONE
    assert s.rearm_refusal() is None


def test_rearm_refused_while_the_estimator_reports_divergence():
    s = Safety(SafetyConfig(), u_max=2.0)
    est = Diverging()
    assert s.rearm_refusal(est) is None
    est.flag = True
    assert "divergence" in s.rearm_refusal(est)


def test_the_gap_limit_follows_the_period_unless_set():
    assert tick_gap_limit(SafetyConfig(), 0.005) == 0.25
    assert tick_gap_limit(SafetyConfig(), 1.0) == 3.0  # a 1 Hz loop: three periods
    assert tick_gap_limit(SafetyConfig(max_tick_gap_s=0.1), 0.005) == 0.1


def test_a_two_second_host_stall_is_a_fault_and_the_output_goes_off_that_tick():
    cfg = config_from_dict({"loop": {"pace": "fast"}})
    rig = make_sim_rig(cfg)
    clock = ScriptedClock({100: 2.0})  # tick 100 starts 2 s late (SIGSTOP, a swapped-out host)
    loop = ControlLoop(
        rig,
        PassthroughEstimator(),
        PIController(),
        Safety(cfg.safety, u_max=cfg.controller.V_sat, period_s=0.005),
        SquareReference().ref,
        pace="fast",
        ring=RecordRing(4096),
        clock=clock,
    )
    loop.warm()
    rig.start()
    res = loop.run(3.0)
    assert [f["fault"] for f in res.faults] == ["host_stall"]
    f = res.faults[0]
    assert f["tick"] == 100 and "2.0" in f["detail"] and "max_tick_gap_s 0.25" in f["detail"]
    assert res.safe_state == {"reached": True, "ticks_after_detection": 0}
    assert rig.safe and rig.u == 0.0
    # the late tick is also counted as one missed deadline (the streak limit alone would not fault)
    assert res.stats["missed_deadlines"] == 1
