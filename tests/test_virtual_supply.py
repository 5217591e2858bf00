"""The real CPX400DP driver over TCP against the virtual CPX400DP on a free loopback port."""

from __future__ import annotations

import time

import pytest

from drivers.cpx400dp import (
    InstrumentError,
    SupplyWorker,
    TransportTimeout,
    measure_supply,
    open_cpx400dp,
)
from drivers.transport import DriverError, VisaTransport
from sim_plant.virtual.cpx400dp_server import IDN, VirtualSupplyServer


class Load:
    """A resistive load whose value the test changes (a heating wire, in the plant)."""

    def __init__(self, R: float) -> None:
        self.R = R

    def __call__(self) -> float:
        return self.R


@pytest.fixture
def load():
    return Load(2.0)


@pytest.fixture
def server(load):
    calls = []
    srv = VirtualSupplyServer(load, host="127.0.0.1", port=0, on_output=lambda V, I, en: calls.append((V, I, en)))
    srv.calls = calls
    with srv:
        yield srv


def wait_for(pred, timeout_s=3.0):
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if pred():
            return True
        time.sleep(0.005)
    return False


def test_cv_and_cc_modes(server, load):
    with open_cpx400dp(server.resource, timeout_s=0.5) as d:
        d.start(ovp_V=12, ocp_A=3, voltage_V=3, current_A=2)
        assert d.idn == IDN
        # CV: V_set = 3 V < I_set * R = 4 V
        assert d.voltage == pytest.approx(3.0) and d.current == pytest.approx(1.5)
        lsr = d.limit_status()
        assert lsr.cv and not lsr.cc
        # CC: compliance 10 V, 1.5 A into 2 ohm -> 3 V
        d.voltage_setpoint = 10.0
        d.current_setpoint = 1.5
        assert d.voltage == pytest.approx(3.0) and d.current == pytest.approx(1.5)
        assert d.limit_status().cc
        # The wire heats, R rises: CC holds the current, the voltage follows.
        load.R = 4.0
        assert d.current == pytest.approx(1.5) and d.voltage == pytest.approx(6.0)
        assert server.calls[-1] == (pytest.approx(6.0, abs=3.1), pytest.approx(1.5), True)
    assert server.instrument.out[1].enabled is False
    assert server.instrument.lock_owner is None
    assert server.calls[-1][2] is False


def test_readback_formats_on_the_wire(server):
    t = VisaTransport(server.resource, 0.5)
    t.open()
    try:
        for cmd in ("V1 12.5", "I1 0.5", "OVP1 20", "OCP1 2", "OP1 1"):
            t.write(cmd)
        assert t.query("*IDN?") == IDN
        assert t.query("V1?") == "V1 12.500"
        assert t.query("I1?") == "I1 0.500"
        assert t.query("OVP1?") == "VP1 20.000"
        assert t.query("OCP1?") == "CP1 2.000"
        assert t.query("V1O?") == "1.000V"  # 0.5 A into 2 ohm: CC
        assert t.query("I1O?") == "0.500A"
        assert t.query("OP1?") == "1"
        assert t.query("LSR1?") == "2"
        t.write("V1 70")  # out of range: ignored, EER 100
        assert t.query("EER?") == "100"
        assert t.query("EER?") == "0"  # query and clear
        t.write("BOGUS 1")
        assert int(t.query("*ESR?")) & 0x20
        t.write("OP1 0")
    finally:
        t.close()


def test_ovp_trip_switches_output_off(server):
    with open_cpx400dp(server.resource, timeout_s=0.5) as d:
        d.start(ovp_V=5, ocp_A=3, voltage_V=4, current_A=2.9)
        assert d.limit_status().cv
        d.voltage_setpoint = 6.0  # 2.9 A limit into 2 ohm: CC at 5.8 V > OVP 5 V
        lsr = d.limit_status()
        assert lsr.ovp_trip and not d.output_enabled
        assert d.voltage == 0.0
        d.output_enabled = True  # a latched trip keeps the output off
        assert not d.output_enabled
        d.voltage_setpoint = 4.0
        d.trip_reset()
        d.output_enabled = True
        assert d.output_enabled and not d.limit_status().tripped


def test_ocp_trip_is_a_worker_fault_and_output_goes_off(server):
    with open_cpx400dp(server.resource, timeout_s=0.5) as d:
        d.start(ovp_V=12, ocp_A=1.0, voltage_V=10, current_A=0.5)
        w = SupplyWorker(d, max_setpoint=2.0, poll_hz=50)
        w.start()
        try:
            w.set(1.5)  # above OCP: the supply trips
            assert wait_for(lambda: w.faulted)
            assert "OCP trip" in w.fault
            w.stop()  # joins: the off-switch attempt has finished
            assert w.output_off_confirmed is True
            assert server.instrument.out[1].enabled is False
        finally:
            w.stop()


def test_worker_tracks_setpoints(server, load):
    with open_cpx400dp(server.resource, timeout_s=0.5) as d:
        d.start(ovp_V=12, ocp_A=3, voltage_V=10, current_A=0)
        w = SupplyWorker(d, max_setpoint=2.0, poll_hz=100)
        w.start()
        try:
            w.set(1.25)
            assert wait_for(lambda: (rb := w.latest()) is not None and rb.I == pytest.approx(1.25))
            rb = w.latest()
            assert rb.V == pytest.approx(2.5) and rb.lsr & 0x02 and rb.setpoint == 1.25
            assert server.instrument.out[1].I_set == pytest.approx(1.25)
            s = w.stats()
            assert s["commands"] >= 1 and s["errors"] == 0 and s["rtt_s"]["p50"] < 0.05
        finally:
            w.stop()


def test_lock_held_by_another_interface(server):
    with open_cpx400dp(server.resource, timeout_s=0.5) as first:
        first.start(ovp_V=12, ocp_A=3, voltage_V=10, current_A=0.5)
        second = open_cpx400dp(server.resource, timeout_s=0.5)
        with pytest.raises(InstrumentError, match="IFLOCK refused"):
            second.start(ovp_V=12, ocp_A=3, voltage_V=10, current_A=0.5)
        # The second interface could not touch the output of the first.
        assert server.instrument.out[1].enabled is True
        assert first.lock_status() == 1
        # Its refused OP1 0 left "interface locked" in the execution error register.
        assert first.execution_error() == 200
    # Released at stop: a new session gets the lock.
    with open_cpx400dp(server.resource, timeout_s=0.5) as third:
        third.start(ovp_V=12, ocp_A=3, voltage_V=10, current_A=0.5, enable=False)
        assert third.locked


def test_late_reply_is_never_read_as_fresh(server):
    with open_cpx400dp(server.resource, timeout_s=0.15) as d:
        d.start(ovp_V=12, ocp_A=3, voltage_V=10, current_A=1.0)
        server.instrument.inject("late", delay_s=0.3)
        with pytest.raises(TransportTimeout):
            _ = d.voltage  # its reply (2.000V) comes too late
        time.sleep(0.35)
        assert d.current == pytest.approx(1.0)  # the fresh reply, not "2.000V"
        assert d.resyncs == 1


@pytest.mark.parametrize(
    "kind,data,match",
    [
        ("garbage", b"\x00\x01zz\r\n", "control characters"),
        ("partial", b"", "partial line"),
        ("mute", b"", "timeout"),
    ],
)
def test_spoiled_replies_give_clear_errors_and_recover(server, kind, data, match):
    with open_cpx400dp(server.resource, timeout_s=0.15) as d:
        d.start(ovp_V=12, ocp_A=3, voltage_V=10, current_A=1.0)
        server.instrument.inject(kind, data)
        with pytest.raises(DriverError, match=match):
            _ = d.voltage
        assert d.voltage == pytest.approx(2.0)


def test_server_killed_mid_run_gives_clear_error(load):
    srv = VirtualSupplyServer(load, port=0).start()
    d = open_cpx400dp(srv.resource, timeout_s=0.2)
    try:
        d.start(ovp_V=12, ocp_A=3, voltage_V=10, current_A=0)
        w = SupplyWorker(d, max_setpoint=2.0, poll_hz=50)
        w.start()
        w.set(0.5)
        assert wait_for(lambda: w.latest() is not None)
        resource = srv.resource
        srv.kill()
        assert wait_for(lambda: w.faulted, timeout_s=5.0)
        # Clear: which instrument, what happened, and that it cannot be reached again.
        assert resource in w.fault and "resynchronisation failed" in w.fault
        assert "cannot open" in w.fault or "connection lost" in w.fault
        w.stop()
        assert w.output_off_confirmed is False  # nobody left to switch off: reported
    finally:
        t0 = time.monotonic()
        d.stop()
        assert time.monotonic() - t0 < 2.0
        srv.stop()


def test_measure_supply_reports_rate_and_latency(server):
    with open_cpx400dp(server.resource, timeout_s=0.5) as d:
        d.start(ovp_V=12, ocp_A=3, voltage_V=10, current_A=0)
        s = measure_supply(d, duration_s=0.3, feed_hz=2000, max_current_A=1.0)
    assert s["fault"] is None and s["commands"] > 50
    assert s["command_rate_hz"] > 100
    assert 0 < s["rtt_s"]["p50"] < 0.02


# CLI: instruments, serve-virtual-supply ------------------------------------------
import json
import re
import signal
import subprocess
import sys

import typer
from typer.testing import CliRunner

from orca_ctrl.cli import instruments as cli_instruments


def _app():
    app = typer.Typer()
    cli_instruments.register(app, typer.Typer())
    return app


def test_instruments_json_identifies_named_resources(server, monkeypatch):
    # Keep the test hermetic: no probing of this machine's serial ports.
    monkeypatch.setattr(cli_instruments, "_serial_resources", lambda: ([], []))
    dead = "TCPIP0::127.0.0.1::1::SOCKET"
    r = CliRunner().invoke(
        _app(), ["instruments", "--json", "--resource", server.resource, "--resource", dead, "--timeout", "0.2"]
    )
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout)
    assert set(out) == {"visa_resources", "ni_devices", "ni_runtime", "messages"}
    by = {v["resource"]: v for v in out["visa_resources"]}
    assert by[server.resource]["idn"] == IDN
    assert "error" in by[dead] and dead in by[dead]["error"]
    if not out["ni_runtime"]:
        assert out["ni_devices"] == []
        assert any("NI-DAQmx runtime not found" in m for m in out["messages"])


def test_instruments_nothing_found_message(monkeypatch):
    monkeypatch.setattr(cli_instruments, "_serial_resources", lambda: ([], []))
    r = CliRunner().invoke(_app(), ["instruments", "--json"])
    out = json.loads(r.stdout)
    assert out["visa_resources"] == []
    assert any("No VISA resources found" in m and "--resource" in m for m in out["messages"])
    r = CliRunner().invoke(_app(), ["instruments", "--timeout", "50"])
    assert r.exit_code == 2 and "--timeout" in r.output and "[0.01, 10]" in r.output


def test_serve_virtual_supply_runs_until_sigterm():
    p = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "from orca_ctrl.cli import main; main()",
            "serve-virtual-supply",
            "--port",
            "0",
            "--resistance",
            "2.5",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        line = p.stderr.readline()
        m = re.search(r"(TCPIP0::127\.0\.0\.1::\d+::SOCKET)", line)
        assert m, line
        with open_cpx400dp(m.group(1), timeout_s=0.5) as d:
            d.start(ovp_V=12, ocp_A=3, voltage_V=10, current_A=1.2)
            assert d.voltage == pytest.approx(3.0) and d.limit_status().cc
        t0 = time.monotonic()
        p.send_signal(signal.SIGTERM)
        assert p.wait(5) == 0
        assert time.monotonic() - t0 < 2.0
        assert "stopped after" in p.stderr.read()
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
        p.stdout.close()
        p.stderr.close()


@pytest.mark.parametrize(
    "args,match",
    [
        (["--port", "70000"], r"--port: 70000 is out of range; allowed range \[0, 65535\]"),
        (["--port", "0", "--resistance", "0"], r"--resistance: 0.0 ohm is out of range"),
    ],
)
def test_serve_virtual_supply_bad_input(args, match):
    r = CliRunner().invoke(_app(), ["serve-virtual-supply", *args])
    assert r.exit_code == 2 and re.search(match, r.output)
