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

LATENCY_TARGET_MS = 200.0
# The target is for a host that keeps the 200 Hz loop in real time.  On a starved host (the
# service itself missing more than this share of its deadlines: other jobs on 2 cores)
# only a bound that no buffering or batching bug would meet is asserted.
STARVED_MISSED_SHARE = 0.01
STARVED_LATENCY_BOUND_MS = 1000.0


def _need_browser():
    why = browser_missing()
    if why is None:
        return
    if os.environ.get("CI") == "true":
        pytest.fail(f"CI=true and no browser test can run: {why}")
    pytest.skip(why)


@pytest.mark.timeout(240)
def test_live_page_in_chromium_points_latency_fault_events_and_command(tmp_path):
    _need_browser()
    shot = tmp_path / "dashboard.png"
    # the fault comes 15 s into the loop: the dashboard, the browser, two pages and the command
    # through the form are done by then also on a loaded host (the probe checks it)
    r = run_probe(tmp_path, fault_at_s=15.0, after_fault_s=1.0, pages=2, screenshot=shot, command_ref=0.02)
    print("dashboard probe:", json.dumps({k: r[k] for k in ("latency_ms_p50", "latency_ms_p95", "latency_ms_max",
                                                            "latency_samples", "fault_shown_s", "points_new_in_1s",
                                                            "timings", "service")}))
    # two browsers at once, both fed
    assert r["hub"]["clients"] == 2
    # the charts receive new points: about rate_hz (30) a second on each page, not the 200 Hz stream
    assert all(10 <= n <= 45 for n in r["points_new_in_1s"]), r["points_new_in_1s"]
    assert r["hub"]["states_in"] > 4 * r["hub"]["states_out"] > 0          # decimated at the dashboard
    assert all(n > 50 for n in r["chart_points_last"])
    # publish (service's zenoh timestamp) to drawn on the page
    assert r["latency_samples"] > 100
    missed_share = r["service"]["missed_deadlines"] / max(1, r["service"]["ticks"])
    bound = LATENCY_TARGET_MS if missed_share <= STARVED_MISSED_SHARE else STARVED_LATENCY_BOUND_MS
    print(f"publish -> page p95 {r['latency_ms_p95']:.0f} ms (target {LATENCY_TARGET_MS:.0f} ms; the service missed "
          f"{100 * missed_share:.1f} % of its deadlines, so the bound asserted is {bound:.0f} ms)")
    assert r["latency_ms_p95"] is not None and 0.0 < r["latency_ms_p95"] < bound, (r["latency_ms_p95"], missed_share)
    # the injected fault shows on every page within one second of the service raising it
    assert r["service"]["faults"] and r["service"]["faults"][0]["fault"] == "overtemp_T1"
    assert all(s is not None and 0.0 <= s < 1.0 for s in r["fault_shown_s"]), r["fault_shown_s"]
    assert r["banner"] and "overtemp_T1" in r["banner"]
    # every event the service logged after the dashboard attached reached every page
    assert r["events_logged_after_attach"] >= 4           # inject, fault, safe_state, stopped (+ zones)
    assert r["events_missing"] == []
    # a reference set through the page's form went through the validated zenoh command
    assert r["command"] == {"controls_shown": True, "value": 0.02, "applied": True, "state_ref": 0.02,
                            "result_text": r["command"]["result_text"]}
    assert "orca/sim/cmd/reference" in r["command"]["result_text"]
    # the page went away from controls once the service was gone
    assert r["controls_shown"] == [False, False]
    assert shot.stat().st_size > 30_000
