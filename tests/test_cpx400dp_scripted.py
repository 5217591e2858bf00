"""CPX400DP driver against a scripted command/reply exchange that must be consumed exactly."""

from __future__ import annotations

import math
import re

import pytest

from drivers.cpx400dp import (
    CPX400DP,
    InstrumentError,
    LimitStatus,
    ReplyError,
    SetpointRangeError,
    SupplyWorker,
    TransportClosed,
    TransportTimeout,
    decode_eer,
    decode_esr,
)
from drivers.interface import DRIVE_CURRENT, DRIVE_VOLTAGE, RigFault
from drivers.transport import (
    DROP,
    REOPEN,
    REOPEN_FAIL,
    TIMEOUT,
    DriverError,
    ScriptedResource,
    ScriptError,
    VisaTransport,
    strict_range,
)

IDN = "THURLBY THANDAR, CPX400DP, 0, 1.00-4.00"
RES = "TCPIP0::127.0.0.1::9221::SOCKET"

START = [
    ("*IDN?", IDN),
    ("IFLOCK", "1"),
    ("*CLS", None),
    ("OP1 0", None),
    ("CONFIG 2", None),
    ("OVP1 12.000", None),
    ("OCP1 3.000", None),
    ("V1 10.000", None),
    ("I1 0.000", None),
    ("OVP1?", "VP1 12.000"),
    ("OCP1?", "CP1 3.000"),
    ("V1?", "V1 10.000"),
    ("I1?", "I1 0.000"),
    ("EER?", "0"),
    ("QER?", "0"),
    ("LSR1?", "0"),
    ("OP1 1", None),
    ("OP1?", "1"),
]
STOP = [("OP1 0", None), ("OP1?", "0"), ("IFUNLOCK", "0")]
RESYNC = [REOPEN, ("*IDN?", IDN), ("IFLOCK", "1")]


def make(script: list) -> tuple[CPX400DP, ScriptedResource]:
    fake = ScriptedResource(script)
    return CPX400DP(VisaTransport(RES, 0.2, opener=fake.opener)), fake


def started(extra: list) -> tuple[CPX400DP, ScriptedResource]:
    d, fake = make(START + extra)
    d.start(ovp_V=12, ocp_A=3, voltage_V=10, current_A=0)
    return d, fake


def test_start_stop_exact_sequence():
    d, fake = started(STOP)
    assert d.idn == IDN and d.locked and d.started
    d.stop()
    fake.assert_done()
    assert not d.locked and fake.closed == 1


def test_stop_is_idempotent_and_context_manager_stops_on_error():
    d, fake = make(START + STOP)
    with pytest.raises(RuntimeError, match="boom"):
        with d:
            d.start(ovp_V=12, ocp_A=3, voltage_V=10, current_A=0)
            raise RuntimeError("boom")
    d.stop()  # nothing more is sent: the script would fail on any extra write
    fake.assert_done()


def test_script_fails_on_unexpected_and_leftover_steps():
    # The fake itself must be able to fail, or the tests above prove nothing.
    d, fake = make([("*IDN?", IDN), ("IFLOCK", "1")])
    d.transport.open()
    d.identify()
    with pytest.raises(ScriptError, match="not consumed"):
        fake.assert_done()
    with pytest.raises(ScriptError, match="expected"):
        d.transport.write("OP1 1")


def test_setpoints_and_readback_formats():
    d, fake = started(
        [
            ("I1 1.500", None),
            ("V1 11.250", None),
            ("V1O?", "3.000V"),
            ("I1O?", "1.500A"),
            ("LSR1?", "2"),
            ("I1?", "I1 1.500"),
            ("V1?", "V1 11.250"),
            ("OVP1?", "VP1 12.000"),
            ("OCP1?", "CP1 3.000"),
            ("IFLOCK?", "1"),
            ("EER?", "100"),
            ("QER?", "0"),
        ]
        + STOP
    )
    d.current_setpoint = 1.5
    d.voltage_setpoint = 11.25
    assert d.voltage == pytest.approx(3.0)
    assert d.current == pytest.approx(1.5)
    lsr = d.limit_status()
    assert lsr.cc and not lsr.cv and not lsr.tripped and lsr.describe() == "CC"
    assert d.current_setpoint == pytest.approx(1.5)
    assert d.voltage_setpoint == pytest.approx(11.25)
    assert d.ovp == pytest.approx(12.0)
    assert d.ocp == pytest.approx(3.0)
    assert d.lock_status() == 1
    with pytest.raises(InstrumentError, match="EER 100: range error"):
        d.check_errors()
    d.stop()
    fake.assert_done()


def test_trip_reset_and_voltage_drive_commands():
    d, fake = started([("TRIPRST", None), ("V1 5.000", None), ("I1 2.000", None)] + STOP)
    d.trip_reset()
    d.set_drive(DRIVE_VOLTAGE, 5.0)
    d.set_drive(DRIVE_CURRENT, 2.0)
    d.stop()
    fake.assert_done()


@pytest.mark.parametrize(
    "attr,value,msg",
    [
        ("current_setpoint", 25.0, r"current_setpoint: 25.0 A is out of range; allowed range \[0, 20\] A"),
        ("current_setpoint", -0.1, r"current_setpoint.*\[0, 20\] A"),
        ("current_setpoint", math.nan, r"current_setpoint.*\[0, 20\] A"),
        ("current_setpoint", True, r"current_setpoint: True is not a number"),
        ("current_setpoint", "1", r"current_setpoint: '1' is not a number"),
        ("voltage_setpoint", 61.0, r"voltage_setpoint.*\[0, 60\] V"),
        ("ovp", 70.0, r"ovp.*\[1, 66\] V"),
        ("ocp", 0.0, r"ocp.*\[0.1, 22\] A"),
    ],
)
def test_range_errors_raise_and_send_nothing(attr, value, msg):
    d, fake = started(STOP)
    with pytest.raises(SetpointRangeError, match=msg) as ei:
        setattr(d, attr, value)
    assert isinstance(ei.value, ValueError) and isinstance(ei.value, RigFault)
    d.stop()
    fake.assert_done()


def test_output_enabled_takes_bools_only():
    d, fake = started(STOP)
    with pytest.raises(SetpointRangeError, match="output_enabled"):
        d.output_enabled = 1
    d.stop()
    fake.assert_done()


@pytest.mark.parametrize(
    "kw,msg",
    [
        (dict(ovp_V=12, ocp_A=3, voltage_V=12, current_A=0), r"voltage_V: 12 V must be below ovp_V"),
        (dict(ovp_V=12, ocp_A=3, voltage_V=10, current_A=3), r"current_A: 3 A must be below ocp_A"),
        (dict(ovp_V=80, ocp_A=3, voltage_V=10, current_A=0), r"ovp_V.*\[1, 66\] V"),
        (dict(ovp_V=12, ocp_A=30, voltage_V=10, current_A=0), r"ocp_A.*\[0.1, 22\] A"),
    ],
)
def test_start_validates_before_sending(kw, msg):
    d, fake = make([])
    with pytest.raises(SetpointRangeError, match=msg):
        d.start(**kw)
    fake.assert_done()
    assert fake.opened == 0


def test_channel_validated():
    with pytest.raises(SetpointRangeError, match=r"channel: 3.*\{1, 2\}"):
        CPX400DP(VisaTransport(RES, 0.2, opener=ScriptedResource([]).opener), channel=3)


def test_lock_refused_switches_off_and_does_not_unlock():
    d, fake = make([("*IDN?", IDN), ("IFLOCK", "-1"), ("OP1 0", None), ("OP1?", "0")])
    with pytest.raises(InstrumentError, match="IFLOCK refused"):
        d.start(ovp_V=12, ocp_A=3, voltage_V=10, current_A=0)
    fake.assert_done()


def test_not_a_cpx400dp():
    d, fake = make([("*IDN?", "KEITHLEY INSTRUMENTS,2400"), ("OP1 0", None), ("OP1?", "0")])
    with pytest.raises(InstrumentError, match="not a CPX400DP"):
        d.start(ovp_V=12, ocp_A=3, voltage_V=10, current_A=0)
    fake.assert_done()


def test_error_register_at_start_aborts_before_enable():
    script = START[:13] + [("EER?", "104"), ("QER?", "0")] + STOP
    d, fake = make(script)
    with pytest.raises(InstrumentError, match="EER 104: command not valid with the output on"):
        d.start(ovp_V=12, ocp_A=3, voltage_V=10, current_A=0)
    fake.assert_done()


def test_trip_before_enable_aborts():
    script = START[:15] + [("LSR1?", "8")] + STOP
    d, fake = make(script)
    with pytest.raises(InstrumentError, match="OCP trip"):
        d.start(ovp_V=12, ocp_A=3, voltage_V=10, current_A=0)
    fake.assert_done()


def test_protection_readback_mismatch_aborts():
    script = START[:9] + [("OVP1?", "VP1 66.000")] + STOP
    d, fake = make(script)
    with pytest.raises(InstrumentError, match="ovp reads back 66 V, sent 12 V"):
        d.start(ovp_V=12, ocp_A=3, voltage_V=10, current_A=0)
    fake.assert_done()


def test_timeout_reopens_and_never_reads_the_stale_reply():
    d, fake = started(
        [
            ("V1O?", TIMEOUT),
            REOPEN,
            # The late reply to V1O? arrives first on the fresh link: it must be discarded.
            ("*IDN?", ["3.000V", IDN]),
            ("IFLOCK", "1"),
            ("I1O?", "0.250A"),
        ]
        + STOP
    )
    with pytest.raises(TransportTimeout, match="timeout"):
        _ = d.voltage
    assert d.stale_discarded == 1 and d.resyncs == 1
    assert d.in_flight is None  # no reply awaited after the failure
    assert d.current == pytest.approx(0.25)  # fresh, not the stale 3.000V
    d.stop()
    fake.assert_done()


@pytest.mark.parametrize(
    "reply,match",
    [
        ("#$%!", "unexpected reply '#\\$%!'"),
        ("V1 12.000", "unexpected reply 'V1 12.000'"),  # a reply of another query
        (b"\xff\xfe12V\r\n", "non-ASCII"),
        (b"12.000V\n", "ends without"),  # wrong terminator
        (b"12.0", "partial line"),  # line cut, then silence
        (b"1\x072.000V\r\n", "control characters"),
    ],
)
def test_garbage_and_partial_replies_raise_and_resync(reply, match):
    d, fake = started([("V1O?", reply)] + RESYNC + STOP)
    with pytest.raises(ReplyError, match=match) as ei:
        _ = d.voltage
    assert isinstance(ei.value, DriverError) and isinstance(ei.value, RigFault)
    d.stop()
    fake.assert_done()


def test_garbage_int_reply():
    d, fake = started([("LSR1?", "CC")] + RESYNC + [("LSR1?", "300")] + RESYNC + STOP)
    with pytest.raises(ReplyError, match="LSR1"):
        d.limit_status()
    with pytest.raises(ReplyError, match="LSR1"):
        d.limit_status()
    d.stop()
    fake.assert_done()


def test_dropped_connection_raises_and_output_off_is_attempted():
    d, fake = started([("I1O?", DROP), REOPEN, ("OP1 0", None), ("OP1?", "0"), ("IFUNLOCK", "0")])
    with pytest.raises(TransportClosed, match="connection lost"):
        _ = d.current
    assert d.in_flight is None
    d.stop()  # safe_off: write fails on the dead link, reopens, switches off, confirms
    fake.assert_done()


def test_dropped_connection_and_reopen_fails():
    d, fake = started([("I1O?", DROP), REOPEN_FAIL])
    with pytest.raises(TransportClosed):
        _ = d.current
    assert d.safe_off() is False
    assert "cannot open" in d.last_error
    d.stop()
    fake.assert_done()


def test_resync_failure_is_noted_on_the_original_error():
    d, fake = started([("V1O?", TIMEOUT), REOPEN_FAIL])
    with pytest.raises(TransportTimeout) as ei:
        _ = d.voltage
    assert d.in_flight is None
    assert any("resynchronisation failed" in n for n in ei.value.__notes__)
    fake.assert_done()


def test_decoders():
    assert LimitStatus(0x04 | 0x02).ovp_trip and LimitStatus(0x40).hard_trip
    assert LimitStatus(0x08).tripped and not LimitStatus(0x03).tripped
    assert decode_eer(200) == "interface locked by another interface"
    assert "hardware error 3" in decode_eer(3)
    assert decode_esr(0x24) == ["query error", "command error"]
    with pytest.raises(SetpointRangeError, match=r"x: 5.0 V is out of range; allowed range \[0, 1\] V"):
        strict_range("x", 5.0, 0, 1, "V")


# Worker, stepped by hand on the scripted link -----------------------------------
class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def worker(extra: list, **kw) -> tuple[SupplyWorker, CPX400DP, ScriptedResource, Clock]:
    d, fake = started(extra)
    clk = Clock()
    kw.setdefault("max_setpoint", 2.0)
    w = SupplyWorker(d, clock=clk, **kw)
    return w, d, fake, clk


def test_worker_coalesces_syncs_and_polls():
    w, d, fake, clk = worker(
        [
            ("V1O?", "0.000V"),
            ("I1O?", "0.000A"),
            ("LSR1?", "1"),  # first poll, due at once
            ("I1 0.300", None),  # 0.1, 0.2 coalesced
            ("I1 0.400", None),
            ("I1?", "I1 0.400"),  # sync after 2 commands
            ("V1O?", "0.800V"),
            ("I1O?", "0.400A"),
            ("LSR1?", "2"),  # next poll after 0.1 s
        ]
        + STOP,
        sync_every=2,
        poll_hz=10,
    )
    assert w.step() == 0.0
    rb = w.latest()
    assert rb.V == 0.0 and rb.lsr == 1 and rb.t == 100.0
    for u in (0.1, 0.2, 0.3):
        w.set(u)
    w.step()
    assert w.coalesced == 2 and w.commands == 1
    w.set(0.3)  # same value again: not resent
    assert w.step() == pytest.approx(0.1)
    w.set(0.4)
    w.step()
    assert w.step() == pytest.approx(0.1)  # nothing to do until the next poll
    clk.t += 0.1
    w.step()
    rb = w.latest()
    assert (rb.V, rb.I, rb.lsr, rb.setpoint) == (0.8, 0.4, 2, 0.4)
    assert w.cv_in_current_drive == 0 and w.commands == 2 and w.polls == 2
    d.stop()
    fake.assert_done()


def test_worker_counts_cv_in_current_drive():
    w, d, fake, clk = worker([("I1 1.000", None), ("V1O?", "10.000V"), ("I1O?", "0.500A"), ("LSR1?", "1")] + STOP)
    w.set(1.0)
    w.step()
    w.step()
    assert w.cv_in_current_drive == 1 and not w.faulted
    d.stop()
    fake.assert_done()


def test_worker_rejects_out_of_range_setpoints():
    w, d, fake, clk = worker(STOP, max_setpoint=2.0)
    for bad in (2.5, -1.0, math.nan):
        with pytest.raises(SetpointRangeError, match=r"setpoint.*allowed range \[0, 2\] A"):
            w.set(bad)
    with pytest.raises(SetpointRangeError, match=r"max_setpoint.*\[0, 20\] A"):
        SupplyWorker(d, max_setpoint=25.0)
    with pytest.raises(SetpointRangeError, match=r"poll_hz"):
        SupplyWorker(d, max_setpoint=1.0, poll_hz=0.0)
    d.stop()
    fake.assert_done()


def test_worker_trip_is_a_fault_and_switches_off():
    w, d, fake, clk = worker(
        [("V1O?", "0.000V"), ("I1O?", "0.000A"), ("LSR1?", "10"), ("OP1 0", None), ("OP1?", "0")] + STOP
    )
    w.step()
    assert w.faulted and "OCP trip" in w.fault and w.output_off_confirmed is True
    d.stop()  # stop switches off again (it cannot know the worker did) and unlocks
    fake.assert_done()


def test_worker_setpoint_not_applied_is_a_fault():
    w, d, fake, clk = worker(
        [("I1 1.000", None), ("I1?", "I1 0.000"), ("OP1 0", None), ("OP1?", "0")] + STOP, sync_every=1
    )
    w.set(1.0)
    w.step()
    assert w.faulted and "set point not applied" in w.fault
    d.stop()
    fake.assert_done()


def test_worker_timeout_fault_resyncs_then_switches_off():
    # the off goes out before the resync (a set command needs no reply), then is confirmed
    w, d, fake, clk = worker([("V1O?", TIMEOUT), ("OP1 0", None)] + RESYNC + [("OP1 0", None), ("OP1?", "0")] + STOP)
    w.step()
    assert w.faulted and "timeout" in w.fault and w.output_off_confirmed is True
    assert w.stats()["errors"] >= 1
    d.stop()
    fake.assert_done()


def test_worker_request_off():
    w, d, fake, clk = worker([("OP1 0", None), ("OP1?", "0")] + STOP)
    w.request_off()
    w.step()
    assert w.output_off_confirmed is True
    d.stop()
    fake.assert_done()


OFF = [("OP1 0", None), ("OP1?", "0")]


@pytest.mark.parametrize(
    "fault_steps,match",
    [
        ([("V1O?", "#$%"), ("OP1 0", None)] + RESYNC, "unexpected reply"),
        ([("V1O?", b"12.0"), ("OP1 0", None)] + RESYNC, "partial line"),
        ([("V1O?", b"12.000V\n"), ("OP1 0", None)] + RESYNC, "ends without"),
        ([("V1O?", DROP), REOPEN], "connection lost"),  # off is sent on the reopened link
    ],
)
def test_worker_fault_paths_switch_output_off(fault_steps, match):
    w, d, fake, clk = worker(fault_steps + OFF + STOP)
    w.step()
    assert w.faulted and re.search(match, w.fault)
    assert w.output_off_confirmed is True
    d.stop()
    fake.assert_done()


def test_worker_drop_without_reopen_reports_off_unconfirmed():
    w, d, fake, clk = worker([("V1O?", DROP), REOPEN_FAIL])
    w.step()
    assert w.faulted and "connection lost" in w.fault
    assert w.output_off_confirmed is False
    d.stop()  # link gone: nothing to send, must not raise or hang
    fake.assert_done()
