"""The virtual CPX400DP answers the instrument's whole command set (IEEE 488.2 common commands
included), bounds what a client can send, and injects the supply-side faults of a real rig."""

from __future__ import annotations

import socket
import time

import numpy as np
import pytest

from drivers.cpx400dp import CPX400DP, TransportTimeout
from drivers.interface import S_FORCE, S_I, S_STRAIN, S_VALID, new_sample
from drivers.transport import DriverError, VisaTransport
from sim_plant.virtual.cpx400dp_server import IDN, MAX_CLIENTS, MAX_LINE, VirtualSupplyServer


@pytest.fixture
def srv():
    with VirtualSupplyServer(lambda: 2.0) as s:
        yield s


@pytest.fixture
def link(srv):
    t = VisaTransport(srv.resource, 0.5)
    t.open()
    yield t
    t.close()


def test_ieee488_common_queries_are_answered(link):
    q = link.query
    assert q("*IDN?") == IDN
    assert q("*STB?") == "0" and q("*ESR?") == "0" and q("*OPC?") == "1" and q("*TST?") == "0"
    assert q("*ESE?") == "0" and q("*SRE?") == "0" and q("*PRE?") == "0" and q("*IST?") == "0"
    link.write("BOGUS")  # command error: ESR bit 5
    link.write("*ESE 32")
    assert q("*STB?") == "32"  # ESB: an enabled event is set
    link.write("*SRE 32")
    assert q("*STB?") == str(32 | 64)  # MSS follows
    assert q("*ESR?") == "32" and q("*ESR?") == "0"  # read and cleared
    link.write("*OPC")
    assert q("*ESR?") == "1"
    link.write("BOGUS")
    link.write("*CLS")
    assert q("*ESR?") == "0"
    link.write("*WAI")
    link.write("*TRG")
    assert q("ADDRESS?") == "11" and q("*ESR?") == "0"


@pytest.mark.parametrize("n", [1, 2])
def test_steps_stores_limit_enables_and_reset(link, srv, n):
    q, w = link.query, link.write
    w(f"V{n} 5.000")
    w(f"DELTAV{n} 0.250")
    w(f"INCV{n}")
    w(f"INCV{n}V")
    assert q(f"V{n}?") == f"V{n} 5.500" and q(f"DELTAV{n}?") == f"DELTAV{n} 0.250"
    w(f"DECV{n}")
    assert q(f"V{n}?") == f"V{n} 5.250"
    w(f"I{n} 1.000")
    w(f"DELTAI{n} 0.100")
    w(f"INCI{n}")
    assert q(f"I{n}?") == f"I{n} 1.100" and q(f"DELTAI{n}?") == f"DELTAI{n} 0.100"
    w(f"DECI{n}")
    w(f"SAV{n} 3")
    w(f"V{n} 1.000")
    w(f"RCL{n} 3")
    assert q(f"V{n}?") == f"V{n} 5.250" and q(f"I{n}?") == f"I{n} 1.000"
    w(f"RCL{n} 7")  # an empty store: execution error
    assert q("*ESR?") == "16" and q("EER?") == "116"
    w(f"LSE{n} 3")
    assert q(f"LSE{n}?") == "3"
    if n == 1:  # output 1 drives the 2 Ohm load: CC
        w("OP1 1")
        assert q("LSR1?") == "2" and q("*STB?") == "1"  # LIM1: CC enabled by LSE1
    w("RATIO 50")
    assert q("RATIO?") == "50"
    w("*RST")
    assert q(f"V{n}?") == f"V{n} 0.000" and q(f"OP{n}?") == "0"


def _wait_for(pred, timeout_s=10.0, what="condition"):
    t_end = time.monotonic() + timeout_s
    while not pred():
        assert time.monotonic() < t_end, f"{what}: not within {timeout_s} s"
        time.sleep(0.01)


def test_a_line_without_terminator_drops_the_client_not_the_server(srv):
    # a long timeout: on a loaded host the server's thread may take a while to read and drop
    # us, while the kernel's buffers fill and sendall blocks
    s = socket.create_connection(("127.0.0.1", srv.port), timeout=30.0)
    with pytest.raises((ConnectionResetError, BrokenPipeError)):
        for _ in range(4096):  # up to 16 MB; dropped after MAX_LINE + one recv
            s.sendall(b"V" * 4096)
    s.close()
    _wait_for(lambda: srv._server.dropped_clients == 1, what="the client dropped")
    assert srv._server.max_pending <= MAX_LINE + 4096  # never more than one read beyond the bound
    t = VisaTransport(srv.resource, 0.5)  # the instrument serves the next client
    t.open()
    assert t.query("*IDN?") == IDN
    t.close()
    assert MAX_LINE <= 1024


def test_too_many_clients_and_a_flood_of_lines_are_dropped():
    # the refusal after a flood lasts long enough here that the reconnect below is surely
    # inside it, however slowly a loaded host runs this test
    with VirtualSupplyServer(lambda: 2.0, flood_refuse_s=60.0) as srv:
        socks = [socket.create_connection(("127.0.0.1", srv.port), timeout=30.0) for _ in range(MAX_CLIENTS)]
        _wait_for(lambda: len(srv._server.clients) == MAX_CLIENTS, what="every client served")
        extra = socket.create_connection(("127.0.0.1", srv.port), timeout=30.0)
        assert extra.recv(10) == b""  # closed at once
        extra.close()
        assert srv._server.dropped_clients == 1
        flood = socks[0]
        t_end = time.monotonic() + 30.0
        try:
            while time.monotonic() < t_end and srv._server.dropped_clients < 2:
                flood.sendall(b"*CLS\n" * 200)
        except (ConnectionResetError, BrokenPipeError):
            pass
        _wait_for(lambda: srv._server.dropped_clients == 2, what="the flooder dropped")
        _wait_for(lambda: len(srv._server.clients) == MAX_CLIENTS - 1, what="the others still served")
        for s in socks:
            s.close()
        again = socket.create_connection(("127.0.0.1", srv.port), timeout=30.0)
        assert again.recv(10) == b""  # refused: no fresh allowance by reconnecting
        again.close()
        assert srv._server.dropped_clients == 3
    # once the window has passed, a new client is served
    with VirtualSupplyServer(lambda: 2.0, flood_refuse_s=0.2) as srv:
        flood = socket.create_connection(("127.0.0.1", srv.port), timeout=30.0)
        t_end = time.monotonic() + 30.0
        try:
            while srv._server.dropped_clients < 1 and time.monotonic() < t_end:
                flood.sendall(b"*CLS\n" * 200)
        except (ConnectionResetError, BrokenPipeError):
            pass
        flood.close()
        _wait_for(lambda: srv._server.dropped_clients == 1, what="the flooder dropped")
        time.sleep(0.3)
        t = VisaTransport(srv.resource, 0.5)
        t.open()
        assert t.query("*IDN?") == IDN
        t.close()


def test_lasting_faults(srv, link):
    inst = srv.instrument
    d = CPX400DP(VisaTransport(srv.resource, 0.2))
    d.start(ovp_V=12, ocp_A=3, voltage_V=10, current_A=1.0)
    assert d.current == pytest.approx(1.0)
    inst.fault("open_wire")
    assert d.current == 0.0 and d.limit_status().cv
    inst.fault("short")
    assert d.current == pytest.approx(1.0) and d.voltage < 1e-3
    inst.fault("clear")
    inst.fault("trip_ocp")
    lsr = d.limit_status()
    assert lsr.ocp_trip and d.output_enabled is False
    d.trip_reset()
    inst.fault("timeout")
    with pytest.raises(TransportTimeout):
        _ = d.voltage
    inst.fault("garbage")
    with pytest.raises(DriverError):
        _ = d.voltage
    inst.fault("clear")
    d.resync()
    assert d.identify() == IDN
    d.stop()
    with pytest.raises(ValueError, match="allowed values timeout"):
        inst.fault("melt")


# --- the HIL rig: faults injected, and the output's off confirmed after a normal stop -----
def _hil():
    from orca_ctrl.hil import build_hil_rig
    from sim_plant.gripper import GripperPlant

    plant = GripperPlant()
    plant.warm()
    return build_hil_rig(plant=plant)


def test_hil_normal_stop_confirms_the_output_off():
    rig = _hil()
    rig.start()
    rig.write(1.0)
    time.sleep(0.1)
    rig.safe_state()
    rig.stop()  # stop right after the request: before, None
    assert rig.health()["output_off_confirmed"] is True
    assert rig.server.instrument.out[1].enabled is False


def test_hil_reading_faults_and_supply_faults():
    from orca_ctrl.hil import HIL_FAULTS, SPIKE_FORCE_N

    rig = _hil()
    rig.start()
    try:
        s = new_sample()
        rig.read(s)
        assert s[S_VALID] == 1.0 and np.isfinite(s[S_STRAIN])
        rig.inject("reading_nan")
        rig.read(s)
        assert np.isnan(s[S_FORCE]) and np.isnan(s[S_STRAIN])
        rig.inject("reading_nan", False)
        rig.inject("reading_spike")
        rig.read(s)
        assert s[S_FORCE] > SPIKE_FORCE_N / 2 and s[S_STRAIN] > 0.5
        rig.inject("reading_spike", False)
        rig.inject("loadcell_stale")
        rig.read(s)
        time.sleep(0.1)
        rig.read(s)
        from drivers.interface import S_AGE

        assert s[S_AGE] >= 0.1
        rig.inject("loadcell_stale", False)
        rig.write(2.0)
        time.sleep(0.1)
        rig.inject("open_wire")
        time.sleep(0.1)
        rig.read(s)
        assert s[S_I] == pytest.approx(0.0, abs=1e-9)
        rig.inject("open_wire", False)
        rig.inject("supply_trip")
        t_end = time.monotonic() + 15.0
        # the worker names the fault first, then switches the output off (a reply's wait later)
        while (rig.hw.fault is None or rig.health()["output_off_confirmed"] is None) and time.monotonic() < t_end:
            time.sleep(0.01)
        assert "OCP trip" in rig.hw.fault
        assert rig.health()["output_off_confirmed"] is True
        with pytest.raises(ValueError, match="allowed one of"):
            rig.inject("meteor")
        assert {"supply_timeout", "supply_garbage", "supply_disconnect", "shorted_wire"} <= set(HIL_FAULTS)
    finally:
        rig.stop()


@pytest.mark.parametrize(
    "kind,match", [("supply_timeout", "timeout"), ("supply_garbage", "in reply"), ("supply_disconnect", "")]
)
def test_hil_supply_link_faults_reach_the_rig_with_their_cause(kind, match):
    rig = _hil()
    rig.start()
    try:
        rig.inject(kind)
        t_end = time.monotonic() + 15.0
        while rig.hw.fault is None and time.monotonic() < t_end:
            time.sleep(0.01)
        assert rig.hw.fault is not None and match in rig.hw.fault, rig.hw.fault
    finally:
        rig.stop()
