"""Real time by default: the service asks for SCHED_FIFO and mlockall at start in the real-time
pace, fails soft with the reason, never in the fast pace, and gives both back at the end."""

from __future__ import annotations

import os

import pytest

from orca_ctrl.config import load_config
from orca_ctrl.runtime.realtime import apply_niceties
from orca_ctrl.runtime.records import EventBus


def test_defaults_ask_for_sched_fifo_and_mlock():
    loop = load_config(None).loop
    assert loop.sched_fifo == 10 and loop.mlock is True
    assert load_config(None, {"loop": {"sched_fifo": 0, "mlock": False}}).loop.sched_fifo == 0


def test_realtime_pace_takes_sched_fifo_and_gives_it_back():
    before = os.sched_getscheduler(0)
    cfg = load_config(None, {"loop": {"mlock": False}}).loop
    out, restore = apply_niceties(cfg, EventBus(), "realtime")
    try:
        if out["sched_fifo"] == "ok":
            assert os.sched_getscheduler(0) == os.SCHED_FIFO and os.sched_getparam(0).sched_priority == 10
        else:  # not permitted here: the reason names what to grant
            assert "LimitRTPRIO" in out["sched_fifo"]
    finally:
        restore()
    assert os.sched_getscheduler(0) == before
    assert out["mlock"].startswith("not asked")


def test_a_refused_sched_fifo_fails_soft_with_the_logged_reason(monkeypatch, caplog):
    def refuse(*a):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    events = EventBus()
    cfg = load_config(None, {"loop": {"mlock": False}}).loop
    with caplog.at_level("WARNING", logger="orca_ctrl.realtime"):
        out, restore = apply_niceties(cfg, events, "realtime")
    restore()
    assert out["sched_fifo"].startswith("PermissionError") and "LimitRTPRIO" in out["sched_fifo"]
    assert any("sched_fifo" in r.message for r in caplog.records)
    ev = [e for e in events.history if e["kind"] == "nicety_failed"]
    assert [e["nicety"] for e in ev] == ["sched_fifo"]


@pytest.mark.parametrize(
    "pace, loop, why",
    [
        ("fast", {}, "not asked in the fast pace"),
        ("realtime", {"sched_fifo": 0, "mlock": False}, "not asked (loop."),
    ],
)
def test_not_asked_in_the_fast_pace_or_when_configured_off(monkeypatch, pace, loop, why):
    called = []
    monkeypatch.setattr(os, "sched_setscheduler", lambda *a: called.append(a))
    out, restore = apply_niceties(load_config(None, {"loop": loop}).loop, EventBus(), pace)
    restore()
    assert called == []
    assert out["sched_fifo"].startswith(why) and out["mlock"].startswith(why)
