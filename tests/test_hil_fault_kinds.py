"""Every fault kind a real rig suffers, injected on the HIL rig while the service heats the
wire: the loop takes the safe state within two ticks of detection, the fault names its true
cause, and the virtual supply's output goes off soon after the fault (time-stamped by the
instrument itself, before the rig is stopped: stopping switches the output off anyway)."""

from __future__ import annotations

import threading

import pytest
from helpers import GENEROUS_SAFETY

from orca_ctrl.config import config_from_dict
from orca_ctrl.factory import make_controller, make_estimator, u_limit
from orca_ctrl.hil import build_hil_rig
from orca_ctrl.protocols import make_protocol
from orca_ctrl.runtime.loop import ControlLoop, Injection
from orca_ctrl.runtime.records import RecordRing
from orca_ctrl.runtime.safety import Safety

pytestmark = pytest.mark.timeout(90)

# kind -> (fault recorded, words its detail must hold)
KINDS = {
    "supply_timeout": ("rig_fault", "reply to"),
    "supply_garbage": ("rig_fault", "reply"),
    "supply_disconnect": ("rig_fault", "supply"),
    "supply_trip": ("rig_fault", "OCP trip"),
    "open_wire": ("implausible_vi", "open wire"),
    "shorted_wire": ("implausible_vi", "shorted wire"),
    "loadcell_stale": ("stale", "sample age"),
    "reading_nan": ("invalid_reading", "nan"),
    "reading_spike": ("invalid_reading", "strain="),
}
INJECT_AT_S = 0.4
DEADLINE_S = 20.0  # loop time to wait for the first fault: a loaded host may be slow
RUN_ON_S = 0.5  # the loop runs on this long after the fault before it is stopped
OFF_WITHIN_S = 0.2  # the instrument's output off after the fault, at most (40 ticks)


def _config(kind):
    safety = dict(GENEROUS_SAFETY)
    if kind == "supply_trip":
        # A trip stops the current too, so the V/I check would see an open wire once
        # vi_window_s has passed; the trip is named only if the supply's limit-status poll
        # (10 Hz) sees the LSR trip bit first.  Either way the output goes off; which cause
        # comes first is a race on a loaded host, so this test widens the window to make
        # the trip's own report the first, as the window's default (above the poll
        # period) makes it on an unloaded one.
        safety["vi_window_s"] = 5.0
    if kind == "loadcell_stale":
        # A strain reading frozen while the wire heats runs above the filter's prediction: the
        # innovation-mean check faults it too, about half a second on (estimator.bias_diverge).
        # The kind's own limit tight (as tests/fault_matrix.py has it) names the stale reading first.
        safety["stale_s"] = 0.2
    return config_from_dict(
        {"rig": {"kind": "hil"}, "telemetry": {"enabled": False}, "logging": {"enabled": False}, "safety": safety}
    )


@pytest.mark.parametrize("kind", list(KINDS))
def test_fault_kind_on_hil_reaches_the_safe_state_with_its_cause(kind):
    cfg = _config(kind)
    rig = build_hil_rig(cfg)
    est, ctl = make_estimator(cfg), make_controller(cfg)
    safety = Safety(cfg.safety, u_max=u_limit(cfg), period_s=1.0 / cfg.loop.rate_hz)
    loop = ControlLoop(
        rig,
        est,
        ctl,
        safety,
        make_protocol("wire-track").ref,
        rate_hz=cfg.loop.rate_hz,
        pace="realtime",
        ring=RecordRing(4096),
        injections=[Injection(kind, INJECT_AT_S)],
    )
    # the instrument's own record of its output switching, in loop time
    inst = rig.server.instrument
    hook = inst.on_output
    switched: list[tuple[float, bool]] = []

    def on_output(V, I, enabled):
        hook(V, I, enabled)
        if not switched or switched[-1][1] != enabled:
            switched.append((loop.t, enabled))

    inst.on_output = on_output
    done = threading.Event()

    def stop_after_the_fault():  # run until the first fault, then a little longer
        while not done.wait(0.02):
            if loop.fault_tick is not None:
                done.wait(RUN_ON_S)
                loop.request_stop("test: fault seen")
                return

    watcher = threading.Thread(target=stop_after_the_fault, daemon=True)
    loop.warm()
    rig.start()
    try:
        watcher.start()
        res = loop.run(INJECT_AT_S + DEADLINE_S)
        on_at_the_end = inst.output(1)[2]
    finally:
        done.set()
        rig.stop()
    fault, words = KINDS[kind]
    assert res.faults, f"{kind}: no fault within {DEADLINE_S} s"
    first = res.faults[0]
    assert first["fault"] == fault and words in first["detail"], first
    assert first["t"] >= INJECT_AT_S
    assert res.safe_state["reached"] and res.safe_state["ticks_after_detection"] <= 2
    assert any(on and t < INJECT_AT_S for t, on in switched), f"{kind}: never heated: {switched}"
    offs = [t for t, on in switched if not on and t >= INJECT_AT_S - 0.05]
    if kind == "supply_disconnect":
        # a supply beyond reach cannot be switched off: the rig says so (the deadman and the
        # supply's own OVP/OCP are what is left)
        assert offs == [] and on_at_the_end
        assert rig.health()["output_off_confirmed"] is False
        return
    assert offs, f"{kind}: the instrument's output never went off after the fault: {switched}"
    assert offs[0] <= first["t"] + OFF_WITHIN_S, (offs[0], first)
    assert not on_at_the_end
    # a supply that answers nothing or garbage took OP1 0 (a command has no reply) but
    # cannot confirm it with OP1?: the rig reports it unconfirmed
    confirmed = kind not in ("supply_timeout", "supply_garbage")
    assert rig.health()["output_off_confirmed"] is confirmed


def test_the_docs_table_lists_these_kinds_and_faults():
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "drivers.md").read_text()
    text = text.split("## Fault kinds of a real rig", 1)[1].split("\n## ", 1)[0]
    rows = {}
    for line in text.splitlines():
        if line.startswith("| `") and "` |" in line:
            cells = [c.strip() for c in line.strip("|").split("|")]
            kind = cells[0].strip("`")
            rows[kind] = cells[2].split(":", 1)[0].strip("`")
    assert rows == {k: v[0] for k, v in KINDS.items()}
