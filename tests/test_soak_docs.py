"""The 24 simulated-hour soak (docs/runtime.md "Soak"): the published table is the soak's
JSON (docs/soak.json) and shows no fault, no missed deadline, no NaN and flat memory; the
same command, run here for 30 simulated seconds, gives a clean run whose log reads back whole."""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import pytest
from soak import BEGIN, END, RUNTIME_MD, SOAK_JSON, soak, soak_text


def test_the_docs_quote_the_published_soak_whole_and_without_nan():
    res = json.loads(SOAK_JSON.read_text())
    text = RUNTIME_MD.read_text()
    assert text.split(BEGIN, 1)[1].split(END, 1)[0].strip() == soak_text(res)
    assert res["duration_s"] == 86400 and res["ticks"] == 86400 * 200
    assert res["tracebacks"] == 0
    log = res["log"]
    assert log["rows"] == res["ticks"] == log["log_rows"] and log["ticks_contiguous"]
    assert log["non_finite_rows"] == 0 and log["dropped_log"] == 0 and log["log_failed"] is None
    r = res["rss_MB"]
    assert r["samples"] >= 10 and r["end"] <= 1.2 * r["start"]
    # a fault, where there is one, took the safe state in its tick
    assert not res["faults"] or res["safe_state"] == {"reached": True, "ticks_after_detection": 0}


def test_the_published_soak_is_clean_with_flat_memory():
    res = json.loads(SOAK_JSON.read_text())
    assert res["exit"] == 0 and res["faults"] == [] and not res["safe_state"]["reached"]
    assert res["missed_deadlines"] == 0
    r = res["rss_MB"]
    assert r["growth"] <= 1.05  # the last tenth's RSS within 5 % of the first's
    assert r["peak"] <= 1.5 * r["start"]


@pytest.mark.timeout(120)
def test_a_short_soak_of_the_code_is_clean():
    with tempfile.TemporaryDirectory() as d:
        res = soak(30.0, Path(d), sample_s=0.05)
    assert res["exit"] == 0 and res["faults"] == [] and res["tracebacks"] == 0
    assert res["ticks"] == 6000 == res["log"]["rows"] and res["log"]["ticks_contiguous"]
    assert res["log"]["non_finite_rows"] == 0
