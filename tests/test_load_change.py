"""The plant whose load changes once (sim_plant.load_change): the lumped plant bit for bit before
the change; the step that starts at the change's time (not one before, not one after) runs under
the new stress; warm() does not use the change up; the ranges name the field; the compiled run is
refused; the service runs it stage by stage (its step is Python)."""

from __future__ import annotations

import numpy as np
import pytest

from sim_plant.load_change import LoadChangePlant
from sim_plant.plant import WirePlant

DT = 0.005


def _heat(plant, steps, u=6.0):
    for _ in range(steps):
        plant.step(u)
    return plant


def _same(a, b):
    np.testing.assert_array_equal(a.T, b.T)
    np.testing.assert_array_equal(a.s, b.s)
    np.testing.assert_array_equal(a.q, b.q)


def test_before_the_change_it_is_the_lumped_plant_bit_for_bit():
    _same(_heat(WirePlant(), 400), _heat(LoadChangePlant(sigma_after=260.0, at_s=2.0), 400))


def test_the_step_starting_at_the_change_runs_under_the_new_load():
    at_steps = 300
    p = LoadChangePlant(sigma_after=260.0, at_s=at_steps * DT)
    p.warm()  # a step of its own, the change not used up
    _heat(p, at_steps)
    assert p.sigma == 200.0 and not p.changed  # t = at_s - round-off: the next step changes it
    plain = WirePlant()
    plain.T[:], plain.s[:], plain.q[:] = p.T, p.s, p.q
    plain.set_sigma(260.0)
    p.step(6.0)
    plain.step(6.0)
    assert p.changed and p.sigma == 260.0
    _same(p, plain)  # that step is the plant's under 260 MPa
    # and the transformation temperatures moved: the wire's strain differs from the old load's
    old = _heat(WirePlant(), at_steps + 1)
    assert abs(p.eps - old.eps) > 1e-4


def test_a_change_late_in_a_run_is_on_its_step_whatever_the_sum_of_steps_rounds_to():
    p = LoadChangePlant(sigma_after=260.0, at_s=130.0)
    _heat(p, 26000, u=0.0)  # t is the sum of 26000 steps: 130 s give or take its round-off
    assert p.t == pytest.approx(130.0, abs=1e-9) and not p.changed
    p.step(0.0)
    assert p.changed


def test_an_at_s_off_the_step_grid_changes_the_first_step_starting_after_it():
    p = LoadChangePlant(sigma_after=260.0, at_s=0.0124)
    _heat(p, 3)  # steps starting at 0, 0.005, 0.010: before at_s
    assert p.sigma == 200.0 and not p.changed
    p.step(6.0)  # starts at 0.015
    assert p.changed and p.sigma == 260.0


def test_a_change_at_zero_applies_from_the_first_step_and_reset_rearms_it():
    p = LoadChangePlant(sigma_after=150.0, at_s=0.0)
    p.warm()
    assert p.sigma == 200.0 and not p.changed
    p.step(0.0)
    assert p.sigma == 150.0
    p.reset()
    assert (p.sigma, p.changed) == (200.0, False)


def test_ranges_name_the_field():
    for ok in (0.0, 600.0):
        LoadChangePlant(sigma_after=ok, at_s=0.0)
    for bad in (-1e-9, 600.0 + 1e-9, float("nan")):
        with pytest.raises(ValueError, match=r"sigma_after: must be in \[0, 600\] MPa"):
            LoadChangePlant(sigma_after=bad, at_s=1.0)
    for bad in (-1e-9, float("inf"), float("nan")):
        with pytest.raises(ValueError, match=r"at_s: must be a finite time >= 0 s"):
            LoadChangePlant(sigma_after=200.0, at_s=bad)


def test_the_compiled_run_is_refused():
    with pytest.raises(NotImplementedError, match="keeps one load"):
        LoadChangePlant(sigma_after=260.0, at_s=1.0).run(np.zeros(3))


def test_the_service_runs_it_stage_by_stage_and_the_truth_carries_the_new_load():
    from helpers import wire_track_through_service

    from orca_ctrl.interfaces import X_SIGMA
    from orca_ctrl.runtime.records import C_TRUE0, COL

    # the innovation-mean check off: it faults the rise (tests/test_innovation_bias.py); here the
    # plant's own behaviour over the whole run
    run = wire_track_through_service(1, lambda c: LoadChangePlant(sigma_after=230.0, at_s=10.0), {"bias_diverge": 0.0})
    assert run.summary["tick"] == "stages" and run.summary["faults"] == []
    t, sigma = run.rows[:, COL["t"]], run.rows[:, C_TRUE0 + X_SIGMA]
    assert (sigma[t < 10.0 - DT] == 200.0).all() and (sigma[t > 10.0 + DT] == 230.0).all()
