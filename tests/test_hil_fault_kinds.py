"""Every fault kind a real rig suffers, injected on the HIL rig while the service heats the
wire: the output is off within two ticks of detection, the fault names its true cause, and
the virtual supply's output is off at the end (checked on the instrument)."""
from __future__ import annotations

import pytest

from orca_ctrl.config import config_from_dict
from orca_ctrl.factory import make_controller, make_estimator, u_limit
from orca_ctrl.hil import build_hil_rig
from orca_ctrl.runtime.loop import ControlLoop, Injection
from orca_ctrl.runtime.records import RecordRing
from orca_ctrl.protocols import make_protocol
from orca_ctrl.safety import Safety

pytestmark = pytest.mark.timeout(60)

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


@pytest.mark.parametrize("kind", list(KINDS))
def test_fault_kind_on_hil_reaches_the_safe_state_with_its_cause(kind):
    cfg = config_from_dict({"rig": {"kind": "hil"}, "telemetry": {"enabled": False},
                            "logging": {"enabled": False}})
    rig = build_hil_rig(cfg)
    est, ctl = make_estimator(cfg), make_controller(cfg)
    safety = Safety(cfg.safety, u_max=u_limit(cfg), period_s=1.0 / cfg.loop.rate_hz)
    loop = ControlLoop(rig, est, ctl, safety, make_protocol("wire-track").ref, rate_hz=cfg.loop.rate_hz,
                       pace="realtime", ring=RecordRing(4096), injections=[Injection(kind, 0.4)])
    loop.warm()
    rig.start()
    try:
        res = loop.run(1.2)
    finally:
        rig.stop()
    fault, words = KINDS[kind]
    assert res.faults, f"{kind}: no fault"
    first = res.faults[0]
    assert first["fault"] == fault and words in first["detail"], first
    assert first["t"] >= 0.4
    assert res.safe_state["reached"] and res.safe_state["ticks_after_detection"] <= 2
    V, I, enabled = rig.server.instrument.output(1)
    if kind == "supply_disconnect":
        # a supply beyond reach cannot be switched off: the rig says so (the deadman and the
        # supply's own OVP/OCP are what is left)
        assert rig.health()["output_off_confirmed"] is False
    else:
        assert not enabled and I == 0.0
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
