"""Statistical consistency (docs/control.md §6.4): the default filter (T1's Jacobian step in its
standard deviations, a floor on sigma, h lifted, the temperatures' Q shaped by the transformation
with the one Q on a misfit), a Monte Carlo over noise seeds, the truth deterministic as the plant
is.  On the default scene the time means of the ensemble-averaged NIS and NEES of (T1, T2, sigma,
h) lie inside their chi-square 95 % bands, and no state alone is over-confident, where the one Q
(the previous default) sits below the band (the conservative side); on the low-convection scene
(h 5, standard PI) the NEES is below its upper edge and within 2x of its lower, and after 15
minutes h is not over-confident there (without its floor it is).  The previous
filter (a fixed T1 step, sigma's variance left to fall as 1/t: ANEES 2170 on the default scene)
fails, as would one that claims far more uncertainty than it has."""

from __future__ import annotations

import pytest

from orca_ctrl.bench.estimator import PREVIOUS, Q_SCENES, SCENE, consistency

SEEDS = 6
CYCLES = 15  # 300 s, counted from 40 s


@pytest.fixture(scope="module")
def default_scene():
    return consistency(dict(SCENE, controller="vpi", h=15.0, cycles=CYCLES), SEEDS, None, workers=2)


def test_the_nees_of_the_default_scene_is_inside_its_band_and_the_one_q_below_it(default_scene):
    """Inside the band (docs/control.md §6.4: 4.08 over seeds 0-9, 3.55 over 10-19), no single state
    over-confident; the one Q, the previous default, claims more uncertainty than it has (below)."""
    from orca_ctrl.bench.estimator import ONE_Q

    c = default_scene
    lo, hi = c["anees_band"]
    assert c["diverged_ticks"] == 0
    assert lo < c["anees_time_mean"] < hi, c
    assert max(c["anees_each_time_mean"]) < 1.5, c
    one = consistency(dict(SCENE, controller="vpi", h=15.0, cycles=CYCLES), SEEDS, ONE_Q, workers=2)
    assert one["anees_time_mean"] < lo, one


def test_the_nis_of_the_default_scene_is_inside_its_band(default_scene):
    c = default_scene
    lo, hi = c["anis_band"]
    assert lo < c["anis_time_mean"] < hi, c


def test_the_nees_of_the_low_convection_scene_is_not_over_confident_and_at_most_2x_conservative():
    name, opts = Q_SCENES[1]
    assert "h 5" in name
    c = consistency(dict(opts, cycles=CYCLES), 4, None, workers=2)
    lo, hi = c["anees_band"]
    assert c["diverged_ticks"] == 0
    assert lo / 2 < c["anees_time_mean"] < hi, c
    lo, hi = c["anis_band"]
    assert lo < c["anis_time_mean"] < hi, c


@pytest.fixture(scope="module")
def low_convection_15_min():
    """The h 5 scene's first 15 minutes, one seed, the default filter (h lifted), the one with
    h floored in its place and the one with neither (bench.estimator.HOUR_FILTERS): each state's
    e²/P over the last 5 minutes."""
    from concurrent.futures import ProcessPoolExecutor

    from orca_ctrl.bench.estimator import HOUR_FILTERS

    name, opts = Q_SCENES[1]
    assert "h 5" in name
    with ProcessPoolExecutor(max_workers=2) as ex:
        out = list(ex.map(_last_5_of_15_min, [(opts, ov) for _, ov in HOUR_FILTERS]))
    return dict(zip((label for label, _ in HOUR_FILTERS), out))


def _last_5_of_15_min(job):
    opts, ov = job
    return consistency(dict(opts, cycles=45), 1, ov, windows=((600.0, 900.0),))["windows"][0]["anees_each_time_mean"]


def test_h_stays_consistent_for_15_minutes_of_weak_convection_lifted_or_floored_and_not_without(low_convection_15_min):
    """h keeps an offset of -0.3 W/(m^2 K) at h 5 (every seed): with its variance left to fall,
    its e²/P grows with time (5.1 over minutes 10–15, 26 over the last 10 of the hour, docs/control.md §6.4);
    lifted back to sd 0.32 after each reading (the default, learning on) it stays below 1, and so
    it does held there by a floor."""
    lifted, one_q, floored, without = low_convection_15_min.values()
    X_H = 3  # in NEES_STATES' order: T1, T2, sigma, h
    for each in (lifted, one_q):  # the default's and the previous one's (one Q), both lifted
        assert each[X_H] < 1.0, each
        assert max(each) < 1.5, each
    assert without[X_H] > 3.0, without
    assert floored[X_H] < 1.0 and max(floored) < 1.5, floored


def test_the_previous_filter_is_over_confident():
    """The control: the previous default (a fixed T1 step, no floor: sigma's variance left to
    fall) on fewer seeds, shorter: the NEES is far outside the band, sigma its cause."""
    c = consistency(dict(SCENE, controller="vpi", h=15.0, cycles=8), 2, PREVIOUS, workers=2)
    assert c["anees_time_mean"] > 3 * c["anees_band"][1], c
    each = c["anees_each_time_mean"]
    assert each[2] == max(each), c  # sigma
