"""The twin test: the filter's model is the plant's, no noise, the correct start: the
estimate equals the truth to round-off, for both controllers and both sensing modes.

Here 300 s of the default scene (1-3 %, 20 s period, 2 s contracted); the full hour is
``python -m orca_ctrl.bench.estimator twin`` (published in docs/control.md, checked
against the code by test_estimator_docs.py).
"""

from __future__ import annotations

import pytest

from orca_ctrl.bench.estimator import twin_case

# relative round-off over 60 000 ticks: the states are O(1)-O(100); 1e-12 is thousands of ulps
ROUNDOFF = 1e-12


@pytest.mark.parametrize("controller", ["spi", "vpi"])
@pytest.mark.parametrize("sensing", ["strain", "resistance"])
def test_estimate_equals_truth_on_its_own_model_without_noise(controller, sensing):
    r = twin_case(controller, sensing, 300.0)
    assert r["max_rel_error"] < ROUNDOFF
    assert r["zone_mismatch_ticks"] == 0
    assert r["gated"] == 0 and r["rejected"] == 0 and not r["diverged"]
    assert r["zone_changes"] >= 2 * 15  # it went through the transformations, every cycle


def test_the_sources_selector_leaves_the_truth_at_the_first_zone_change():
    # the cause the design removes: the selector's low-pass and hold lag the plant's zone
    r = twin_case("vpi", "strain", 20.0, zone_mode="selector")
    assert r["max_abs_error"]["T1"] > 0.1
    assert 0.5 < r["first_departure_s"] < 1.0  # the first contraction's zone 0 -> 1
    assert r["zone_mismatch_ticks"] > 0
