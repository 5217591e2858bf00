"""NI-9223 load-cell reader logic through the injected task/reader seam (no NI hardware)."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from nidaqmx.errors import DaqError as NiDaqError
from nidaqmx.errors import DaqNotFoundError, DaqReadError

from drivers.ni_daq import (
    ERR_OVERFLOW,
    ERR_TIMEOUT,
    DaqConfig,
    DaqError,
    DaqRuntimeMissing,
    LowPass,
    NiDaqLoadCell,
    list_ni_devices,
)
from drivers.transport import SetpointRangeError


class FakeChannels:
    def __init__(self) -> None:
        self.added: list[tuple] = []

    def add_ai_voltage_chan(self, name, min_val, max_val):
        self.added.append((name, min_val, max_val))


class FakeTiming:
    def __init__(self) -> None:
        self.cfg = None

    def cfg_samp_clk_timing(self, rate, sample_mode, samps_per_chan):
        self.cfg = (rate, sample_mode, samps_per_chan)


class FakeTask:
    def __init__(self) -> None:
        self.ai_channels = FakeChannels()
        self.timing = FakeTiming()
        self.in_stream = object()
        self.log: list[str] = []

    def start(self):
        self.log.append("start")

    def stop(self):
        self.log.append("stop")

    def close(self):
        self.log.append("close")


class FakeReader:
    """Hands out scripted blocks (input volts, shape (3, n)) or raises scripted errors."""

    def __init__(self, items: list, default: np.ndarray | None = None) -> None:
        self.items = list(items)
        self.default = default  # handed out when the script is empty (a live signal)
        self.calls = 0

    def read_many_sample(self, data, number_of_samples_per_channel, timeout):
        self.calls += 1
        assert data.shape == (3, number_of_samples_per_channel)  # preallocated, exact shape
        if not self.items:
            time.sleep(0.001)
            if self.default is not None:
                data[:] = self.default
                return data.shape[1]
            raise NiDaqError("no data", ERR_TIMEOUT)
        item = self.items.pop(0)
        if isinstance(item, Exception):
            raise item
        data[:, : item.shape[1]] = item
        return item.shape[1]


def block(force_V, shunt_V=0.0, volt_V=0.0, n=10):
    return np.vstack([np.full(n, force_V), np.full(n, shunt_V), np.full(n, volt_V)]).astype(float)


def make(items, **cfg):
    cfg.setdefault("lowpass_hz", None)
    task = FakeTask()
    reader = FakeReader(items)
    lc = NiDaqLoadCell(DaqConfig(**cfg), task_factory=lambda: task, reader_factory=lambda t: reader)
    return lc, task, reader


def test_task_configuration():
    lc, task, reader = make([], device="cDAQ9Mod2", rate_hz=500.0, chunk=5)
    lc.open()
    assert task.ai_channels.added == [
        ("cDAQ9Mod2/ai0", -10.0, 10.0),
        ("cDAQ9Mod2/ai1", -10.0, 10.0),
        ("cDAQ9Mod2/ai2", -10.0, 10.0),
    ]
    from nidaqmx.constants import AcquisitionType

    assert task.timing.cfg == (500.0, AcquisitionType.CONTINUOUS, 1000)
    lc.stop()
    assert task.log == ["stop", "close"]


def test_scaling_30mV_per_N_and_200_mOhm_shunt():
    lc, task, reader = make([block(0.045, 0.3, 4.0)], voltage_ratio=2.0)
    lc.open()
    assert lc.read_once() == 10
    r = lc.latest()
    assert r.force_N == pytest.approx(1.5)  # 45 mV / 30 mV/N
    assert r.current_A == pytest.approx(1.5)  # 0.3 V / 0.2 ohm
    assert r.voltage_V == pytest.approx(8.0)  # divider ratio 2
    assert r.valid


def test_tare_zeroes_the_force_channel():
    lc, task, reader = make([])
    reader.default = block(0.006)  # unloaded cell: 6 mV amplifier offset
    lc.start()
    try:
        off = lc.tare(n_samples=20, timeout_s=2.0)
        assert off == pytest.approx(0.006)
        reader.default = block(0.036)  # 1 N on the cell
        assert wait_for(lambda: lc.latest() is not None and lc.latest().force_N == pytest.approx(1.0))
    finally:
        lc.stop()
    assert task.log[0] == "start" and task.log[-2:] == ["stop", "close"]


def test_tare_timeout_raises():
    lc, task, reader = make([])
    lc.start()
    try:
        with pytest.raises(DaqError, match="tare: fewer than 5 samples"):
            lc.tare(n_samples=5, timeout_s=0.05)
    finally:
        lc.stop()


def test_lowpass_step_response_is_first_order():
    fs, fc = 1000.0, 10.0
    lp = LowPass(1, fc, fs)
    x = np.ones((1, 100))
    x[0, 0] = 0.0  # seeds the state at 0
    y = [lp.run(x[:, k : k + 1])[0] for k in range(100)]
    tau_samples = fs / (2 * math.pi * fc)
    # After one time constant, 63 % of the step (the exact discretisation has no lag error).
    k = int(round(tau_samples))
    assert y[k] == pytest.approx(1 - math.exp(-k / tau_samples), rel=1e-6)
    assert all(b >= a for a, b in zip(y[:-1], y[1:], strict=True))  # monotone: no overshoot
    assert LowPass(1, None, fs).alpha == 1.0


def test_lowpass_in_reader_smooths_noise():
    rng = np.random.default_rng(0)
    blocks = [block(0.030) + rng.normal(0, 0.003, (3, 10)) for _ in range(50)]
    lc, task, reader = make(blocks, lowpass_hz=5.0)
    lc.open()
    ys = []
    for _ in range(50):
        lc.read_once()
        ys.append(lc.latest().force_N)
    # Raw noise is 0.1 N rms; filtered at 5 Hz from 1 kHz it is several times smaller.
    assert np.std(ys[20:]) < 0.03
    assert np.mean(ys[20:]) == pytest.approx(1.0, abs=0.03)


def test_stale_detection():
    now = [10.0]
    lc, task, reader = make([block(0.03)], stale_s=0.1)
    lc.clock = lambda: now[0]
    lc.open()
    assert lc.is_stale(now[0])  # nothing yet
    lc.read_once()
    assert not lc.is_stale(10.05)
    assert lc.is_stale(10.2)
    assert lc.health()["reads"] == 1


def test_saturated_or_nan_input_is_invalid_and_does_not_poison_the_filter():
    bad = block(0.03)
    bad[0, 3] = np.nan
    lc, task, reader = make([bad, block(10.0), block(0.03)], lowpass_hz=50.0)
    lc.open()
    lc.read_once()
    assert not lc.latest().valid
    lc.read_once()
    assert not lc.latest().valid  # 10 V: saturated input
    lc.read_once()
    r = lc.latest()
    assert r.valid and math.isfinite(r.force_N)
    assert lc.invalid_blocks == 2


def test_timeout_is_counted_not_a_fault():
    lc, task, reader = make([DaqReadError("timeout", ERR_TIMEOUT, 0), block(0.03)])
    lc.open()
    assert lc.read_once() == 0
    assert lc.timeouts == 1 and lc.fault is None
    assert lc.read_once() == 10


def test_overflow_restarts_the_task_then_gives_up():
    items = [DaqReadError("overflow", ERR_OVERFLOW, 0), block(0.03)] + [DaqReadError("overflow", ERR_OVERFLOW, 0)] * 3
    lc, task, reader = make(items, max_overflow_restarts=2)
    lc.open()
    assert lc.read_once() == 0
    assert lc.overflows == 1 and lc.restarts == 1 and task.log == ["stop", "start"]
    assert lc.read_once() == 10 and lc.latest().valid
    for _ in range(3):
        lc.read_once()
    assert lc.overflows == 4 and lc.restarts == 3
    assert "buffer overflow" in lc.fault and str(ERR_OVERFLOW) in lc.fault
    assert not lc.latest().valid  # the last sample is withdrawn on fault


def test_other_daq_error_is_a_fault_with_code():
    lc, task, reader = make([NiDaqError("Device cDAQ1Mod1 removed", -201003)])
    lc.start()
    try:
        assert wait_for(lambda: lc.fault is not None)
        assert "-201003" in lc.fault and "removed" in lc.fault
    finally:
        lc.stop()


def test_runtime_missing_message():
    def factory():
        raise DaqNotFoundError("Could not find an installation of NI-DAQmx.")

    lc = NiDaqLoadCell(DaqConfig(), task_factory=factory)
    with pytest.raises(DaqRuntimeMissing, match="NI-DAQmx runtime not found") as ei:
        lc.start()
    assert "ni.com" in str(ei.value) and "--rig hil" in str(ei.value)
    assert not issubclass(DaqNotFoundError, NiDaqError)  # why it is caught separately


def test_real_factory_without_runtime():
    ok, devices, msg = list_ni_devices()
    if ok:
        pytest.skip("NI-DAQmx runtime present on this machine")
    assert devices == [] and "NI-DAQmx runtime not found" in msg
    with pytest.raises(DaqRuntimeMissing):
        NiDaqLoadCell(DaqConfig()).start()


@pytest.mark.parametrize(
    "kw,match",
    [
        (dict(rate_hz=0.0), r"rate_hz.*\[1, 1e\+06\] Hz"),
        (dict(force_V_per_N=0.0), r"force_V_per_N"),
        (dict(shunt_ohm=-0.2), r"shunt_ohm"),
        (dict(lowpass_hz=600.0), r"lowpass_hz.*\[0.001, 500\] Hz"),
        (dict(read_timeout_s=0.001), r"read_timeout_s"),
        (dict(input_range_V=20.0), r"input_range_V.*\[0.001, 10\] V"),
    ],
)
def test_config_ranges(kw, match):
    with pytest.raises(SetpointRangeError, match=match):
        DaqConfig(**kw)


def wait_for(pred, timeout_s=2.0):
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if pred():
            return True
        time.sleep(0.002)
    return False
