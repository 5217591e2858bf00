"""The dashboard in a real headless browser (Debian's chromium, driven by Playwright),
against ``orca-ctrl run`` on the sim rig and ``orca-ctrl dashboard``, both as
subprocesses on loopback ports.

Without a browser the test is skipped with the reason, except under CI=true, where a
missing browser fails the run (CI installs chromium before the tests).
"""

import json
import os

import pytest

from orca_ctrl.dashboard.probe import browser_missing, run_probe

# Bounds this test asserts on a shared 2-core host, where Chromium, the dashboard and the
# 200 Hz service compete for the cores: loose enough that host stalls cannot fail them (the
# fault is one sample: a single stall of the page's main thread lands on it), tight enough
# that a buffering or pacing bug would (a keepalive-paced stream takes 15 s, a browser
# reconnect per event 1 s and more).  The targets (p95 under 200 ms, a fault shown within
# 1 s) are measured by the probe's long run, reported in docs/dashboard.md and checked there.
LATENCY_P95_BOUND_MS = 1000.0
FAULT_SHOWN_BOUND_S = 2.0


def _need_browser():
    why = browser_missing()
    if why is None:
        return
    if os.environ.get("CI") == "true":
        pytest.fail(f"CI=true and no browser test can run: {why}")
    pytest.skip(why)


@pytest.mark.timeout(600)
def test_live_page_in_chromium_points_latency_fault_events_and_command(tmp_path):
    _need_browser()
    shot = tmp_path / "dashboard.png"
    # every step waits for the one before (bounded): load makes the run longer, not out of order
    r = run_probe(tmp_path, live_s=2.0, after_fault_s=1.0, pages=2, screenshot=shot, command_ref=0.02)
    print(
        "dashboard probe:",
        json.dumps(
            {
                k: r[k]
                for k in (
                    "latency_ms_p50",
                    "latency_ms_p95",
                    "latency_ms_max",
                    "latency_samples",
                    "fault_shown_s",
                    "fault_raised_to_shown_s",
                    "points_new_in_1s",
                    "points_window_s",
                    "point_spacing_ms_min",
                    "timings",
                    "service",
                )
            }
        ),
    )
    # the dashboard was started before the service and waited for it
    assert r["dashboard_waited"]["connected"] is False and r["bridge"]["connect_attempts"] >= 2
    # two browsers at once, both fed
    assert r["hub"]["clients"] == 2
    # the charts receive new points, never closer together than the throttle's period
    # (stamped by the dashboard as each left, read back from the page: exact under any load)
    assert all(n > 0 for n in r["points_new_in_1s"]), r["points_new_in_1s"]
    assert r["point_spacing_ms_min"] >= 1000.0 / r["rate_hz"] - 1e-3, r["point_spacing_ms_min"]
    assert r["hub"]["states_in"] > 4 * r["hub"]["states_out"] > 0  # decimated at the dashboard
    assert all(n > 20 for n in r["chart_points_last"])
    # publish (service's zenoh timestamp) to drawn on the page
    assert r["latency_samples"] > 50
    assert 0.0 < r["latency_ms_p95"] < LATENCY_P95_BOUND_MS, r["latency_ms_p95"]
    # the fault, raised by the service's safety check after the pages were live, on every
    # page within the bound of the service publishing it
    assert r["fault_trigger"] == {"command": "reference", "value": 0.0}
    assert r["service"]["faults"] and r["service"]["faults"][0]["fault"] == "overtemp_T1"
    assert all(s is not None and 0.0 <= s < FAULT_SHOWN_BOUND_S for s in r["fault_shown_s"]), r["fault_shown_s"]
    assert r["banner"] and "overtemp_T1" in r["banner"]
    # every event the service emitted after the dashboard's first state sample reached every page
    assert r["events_logged_after_attach"] >= 5  # command_applied x2, fault, safe_state, stopped (+ zones)
    assert r["events_missing"] == []
    # a reference set through the page's form went through the validated zenoh command
    assert r["command"] == {
        "controls_shown": True,
        "value": 0.02,
        "applied": True,
        "state_ref": 0.02,
        "result_text": r["command"]["result_text"],
    }
    assert "orca/sim/cmd/reference" in r["command"]["result_text"]
    # the service's stop reached the pages, which then took the controls away
    assert r["stopped_seen"] == [True, True] and r["controls_shown"] == [False, False]
    assert shot.stat().st_size > 30_000
