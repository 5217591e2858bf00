"""Against a real NI cDAQ-9174 + NI-9223: pytest tests/hardware --hardware-daq cDAQ1Mod1."""

from __future__ import annotations

import time

import pytest

from drivers.ni_daq import DaqConfig, NiDaqLoadCell

pytestmark = pytest.mark.hardware


def test_continuous_acquisition_and_tare(hardware_daq):
    lc = NiDaqLoadCell(DaqConfig(device=hardware_daq, rate_hz=1000.0, chunk=10))
    lc.start()
    try:
        off = lc.tare(n_samples=500, timeout_s=5.0)
        assert abs(off) < 1.0  # V: an unloaded amplifier sits near 0
        time.sleep(1.0)
        h = lc.health()
        assert h["fault"] is None and h["overflows"] == 0
        assert 900 <= h["samples"] <= 3000  # about 1 kHz for ~1.5 s
        r = lc.latest()
        assert r is not None and r.valid and abs(r.force_N) < 0.5
        assert not lc.is_stale(time.monotonic())
    finally:
        lc.stop()
