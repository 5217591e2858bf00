"""Against a real CPX400DP: pytest tests/hardware --hardware-supply RESOURCE.

Connect a load that tolerates 0.1 A at 1 V (the wire, or a 1-10 ohm resistor).
Limits are kept tiny: OVP 2 V, OCP 0.3 A.
"""

from __future__ import annotations

import pytest

from drivers.cpx400dp import SupplyWorker, measure_supply, open_cpx400dp

pytestmark = pytest.mark.hardware


def test_identify_lock_and_unlock(hardware_supply):
    with open_cpx400dp(hardware_supply, timeout_s=1.0) as d:
        d.start(ovp_V=2.0, ocp_A=0.3, voltage_V=1.0, current_A=0.0, enable=False)
        assert "CPX400" in d.idn.upper()
        assert d.lock_status() == 1 and not d.output_enabled
        assert d.ovp == pytest.approx(2.0, abs=0.02) and d.ocp == pytest.approx(0.3, abs=0.02)
    with open_cpx400dp(hardware_supply, timeout_s=1.0) as d:
        d.transport.open()
        assert d.lock_status() == 0  # released by the previous session


def test_current_drive_small_current(hardware_supply):
    with open_cpx400dp(hardware_supply, timeout_s=1.0) as d:
        d.start(ovp_V=2.0, ocp_A=0.3, voltage_V=1.0, current_A=0.0)
        w = SupplyWorker(d, max_setpoint=0.1, poll_hz=5)
        w.start()
        try:
            w.set(0.1)
            import time

            time.sleep(1.0)
            rb = w.latest()
            assert rb is not None and not w.faulted
            assert rb.I == pytest.approx(0.1, abs=0.02) or rb.V == pytest.approx(1.0, abs=0.05)
        finally:
            w.stop()
    # Output off after stop: a new session reads it back.
    with open_cpx400dp(hardware_supply, timeout_s=1.0) as d:
        d.transport.open()
        assert d.output_enabled is False


def test_measured_rate_and_latency(hardware_supply, capsys):
    with open_cpx400dp(hardware_supply, timeout_s=1.0) as d:
        d.start(ovp_V=2.0, ocp_A=0.3, voltage_V=1.0, current_A=0.0)
        s = measure_supply(d, duration_s=3.0, feed_hz=500, max_current_A=0.1, poll_hz=5)
    with capsys.disabled():
        print(
            f"\nCPX400DP {hardware_supply}: command rate {s['command_rate_hz']} Hz, "
            f"RTT p50 {s['rtt_s']['p50']} s, p99 {s['rtt_s']['p99']} s"
        )
    assert s["fault"] is None and s["commands"] > 0
