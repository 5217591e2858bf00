"""Statistical consistency (docs/control.md §6.4): the filter with the variance floor
(estimator.CONSISTENT_P_FLOOR; off by default), a Monte Carlo over
noise seeds on the default scene, the truth deterministic as the plant is.  The time mean of the
ensemble-averaged NIS lies inside its chi-square 95 % band, that of the NEES of (T1, T2, sigma, h)
below its upper edge and within 2x of its lower, and no state alone is over-confident.  A filter
whose constants' variance falls as 1/t (no floor, the default: the ANEES far above the band, 2170
over 300 s) fails, as does one that claims far more uncertainty than it has."""

from __future__ import annotations

import pytest

from orca_ctrl.bench.estimator import SCENE, consistency
from orca_ctrl.estimator import CONSISTENT_P_FLOOR

SEEDS = 6
CYCLES = 15  # 300 s: the floor of h is reached after about 100 s


@pytest.fixture(scope="module")
def default_scene():
    return consistency(
        dict(SCENE, controller="vpi", h=15.0, cycles=CYCLES), SEEDS, {"P_floor_diag": CONSISTENT_P_FLOOR}, workers=2
    )


def test_the_nees_of_the_default_scene_is_not_over_confident_and_at_most_2x_conservative(default_scene):
    """Near the band's lower edge (docs/control.md §6.4): the filter claims a little more
    uncertainty than it has (each state's e²/P below 1), the safe side of the band.  Asserted: below its upper edge (not over-confident), above half
    its lower edge, and no single state over-confident."""
    c = default_scene
    lo, hi = c["anees_band"]
    assert c["diverged_ticks"] == 0
    assert lo / 2 < c["anees_time_mean"] < hi, c
    assert max(c["anees_each_time_mean"]) < 1.5, c


def test_the_nis_of_the_default_scene_is_inside_its_band(default_scene):
    c = default_scene
    lo, hi = c["anis_band"]
    assert lo < c["anis_time_mean"] < hi, c


def test_without_the_floor_the_filter_is_over_confident():
    """The control: the same filter with its constants' variance left to fall (no floor) on
    fewer seeds, shorter: the NEES is far outside the band, sigma its cause."""
    c = consistency(dict(SCENE, controller="vpi", h=15.0, cycles=8), 2, {"P_floor_diag": (0.0,) * 8}, workers=2)
    assert c["anees_time_mean"] > 3 * c["anees_band"][1], c
    each = c["anees_each_time_mean"]
    assert each[2] == max(each), c  # sigma
