"""The gripper scene's supply energy from the readback (no plant energy: the hardware rig):
each record's V I counts the periods since the previous record, so the deadlines a late tick
skipped are not lost from the integral."""

from __future__ import annotations

import numpy as np
import pytest

from orca_ctrl.runtime.records import COL, N_COLS
from orca_ctrl.scenes.gripper_grasp import DT, _supply_energy


def _rows(t, V, I):
    rows = np.full((len(t), N_COLS), np.nan)
    rows[:, COL["t"]] = t
    rows[:, COL["V"]] = V
    rows[:, COL["I"]] = I
    return rows


def test_every_period_counts_once_on_schedule():
    t = np.arange(6) * DT
    E = _supply_energy(_rows(t, np.full(6, 2.0), np.full(6, 1.5)))
    np.testing.assert_allclose(E, 3.0 * DT * np.arange(1, 7), rtol=1e-15)


def test_a_late_tick_counts_the_deadlines_it_skipped():
    # the fourth tick started two periods late: deadlines 3 and 4 were skipped, its reading holds
    t = np.array([0, 1, 2, 5, 6]) * DT
    E = _supply_energy(_rows(t, np.full(5, 2.0), np.full(5, 1.5)))
    assert E[-1] == pytest.approx(3.0 * DT * 7)  # 7 periods of 3 W, not 5
    assert np.diff(E)[2] == pytest.approx(3.0 * 3 * DT)


def test_the_plant_energy_wins_where_there_is_one():
    rows = _rows(np.arange(3) * DT, np.ones(3), np.ones(3))
    rows[:, COL["true_E_J"]] = [0.1, 0.2, 0.4]
    np.testing.assert_array_equal(_supply_energy(rows), [0.1, 0.2, 0.4])
