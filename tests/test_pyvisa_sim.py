"""Smoke test: the CPX400DP driver against the pyvisa-sim definition shipped with it."""

from __future__ import annotations

from pathlib import Path

import pytest

import drivers
from drivers.cpx400dp import SetpointRangeError, SupplyWorker, open_cpx400dp
from drivers.transport import default_opener

YAML = Path(drivers.__file__).parent / "cpx400dp_sim.yaml"


@pytest.fixture(
    params=[("TCPIP0::127.0.0.1::9221::SOCKET", 1), ("ASRL1::INSTR", 1), ("TCPIP0::127.0.0.1::9221::SOCKET", 2)]
)
def psu(request):
    resource, channel = request.param
    d = open_cpx400dp(resource, channel=channel, timeout_s=0.3, opener=default_opener(f"{YAML}@sim"))
    with d:
        yield d


def test_definition_ships_with_the_package():
    assert YAML.is_file()


def test_start_setpoints_readback_stop(psu):
    psu.start(ovp_V=12, ocp_A=3, voltage_V=10, current_A=0.5)
    assert "CPX400DP" in psu.idn and psu.locked and psu.output_enabled
    psu.current_setpoint = 1.25
    assert psu.current_setpoint == pytest.approx(1.25)
    assert psu.ovp == pytest.approx(12.0) and psu.ocp == pytest.approx(3.0)
    # each output answers its own readback (output 2: 2 V, 0.25 A)
    assert (psu.voltage, psu.current) == ((1.0, 0.5) if psu.channel == 1 else (2.0, 0.25))
    assert psu.limit_status().cc
    with pytest.raises(SetpointRangeError, match="current_setpoint"):
        psu.current_setpoint = 21.0
    psu.check_errors()
    psu.stop()
    assert not psu.locked and not psu.started


def test_worker_over_sim(psu):
    psu.start(ovp_V=12, ocp_A=3, voltage_V=10, current_A=0.0)
    w = SupplyWorker(psu, max_setpoint=2.0, poll_hz=100)
    for u in (0.5, 1.0):
        w.set(u)
        w.step()
    w.step()  # sync or poll
    w.step()
    assert w.commands == 2 and not w.faulted
    rb = w.latest()
    V, I = (1.0, 0.5) if psu.channel == 1 else (2.0, 0.25)
    assert rb is not None and (rb.V, rb.I, rb.lsr, rb.setpoint) == (V, I, 2, 1.0)
    assert psu.current_setpoint == pytest.approx(1.0)


def test_common_queries_answered():
    from drivers.transport import VisaTransport

    t = VisaTransport("TCPIP0::127.0.0.1::9221::SOCKET", 0.3, opener=default_opener(f"{YAML}@sim"))
    t.open()
    try:
        assert [t.query(q) for q in ("*STB?", "*OPC?", "*TST?", "*ESE?", "*SRE?")] == ["0", "1", "0", "0", "0"]
    finally:
        t.close()
