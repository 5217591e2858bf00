"""Every CPX400DP command the driver sends, on both outputs: a command addressed to the
wrong output (e.g. the current set point hard-coded to output 1) must fail here."""

from __future__ import annotations

import pytest

from drivers.cpx400dp import CPX400DP, SupplyWorker
from drivers.interface import DRIVE_CURRENT, DRIVE_VOLTAGE
from drivers.transport import ScriptedResource, VisaTransport
from sim_plant.virtual.cpx400dp_server import VirtualSupplyServer

IDN = "THURLBY THANDAR, CPX400DP, 0, 1.00-4.00"
RES = "TCPIP0::127.0.0.1::9221::SOCKET"


def start_script(n: int) -> list:
    return [
        ("*IDN?", IDN),
        ("IFLOCK", "1"),
        ("*CLS", None),
        (f"OP{n} 0", None),
        ("CONFIG 2", None),
        (f"OVP{n} 12.000", None),
        (f"OCP{n} 3.000", None),
        (f"V{n} 10.000", None),
        (f"I{n} 0.000", None),
        (f"OVP{n}?", f"VP{n} 12.000"),
        (f"OCP{n}?", f"CP{n} 3.000"),
        (f"V{n}?", f"V{n} 10.000"),
        (f"I{n}?", f"I{n} 0.000"),
        ("EER?", "0"),
        ("QER?", "0"),
        (f"LSR{n}?", "0"),
        (f"OP{n} 1", None),
        (f"OP{n}?", "1"),
    ]


def stop_script(n: int) -> list:
    return [(f"OP{n} 0", None), (f"OP{n}?", "0"), ("IFUNLOCK", "0")]


@pytest.mark.parametrize("n", [1, 2])
def test_every_command_goes_to_the_driver_s_output(n):
    fake = ScriptedResource(
        start_script(n)
        + [
            (f"I{n} 1.500", None),
            (f"V{n} 4.250", None),  # set_drive current / voltage
            (f"I{n} 0.750", None),
            (f"V{n} 3.000", None),  # the set point properties
            (f"OVP{n} 11.000", None),
            (f"OCP{n} 2.500", None),
            (f"V{n}O?", "3.000V"),
            (f"I{n}O?", "0.750A"),
            (f"LSR{n}?", "2"),
            (f"V{n}?", f"V{n} 3.000"),
            (f"I{n}?", f"I{n} 0.750"),
            (f"OVP{n}?", f"VP{n} 11.000"),
            (f"OCP{n}?", f"CP{n} 2.500"),
            (f"OP{n}?", "1"),
            (f"OP{n} 0", None),
            (f"OP{n} 1", None),
            ("TRIPRST", None),
            (f"OP{n} 0", None),
            (f"OP{n}?", "0"),  # safe_off
        ]
        + stop_script(n)
    )
    d = CPX400DP(VisaTransport(RES, 0.2, opener=fake.opener), channel=n)
    d.start(ovp_V=12, ocp_A=3, voltage_V=10, current_A=0)
    d.set_drive(DRIVE_CURRENT, 1.5)
    d.set_drive(DRIVE_VOLTAGE, 4.25)
    d.current_setpoint = 0.75
    d.voltage_setpoint = 3.0
    d.ovp = 11.0
    d.ocp = 2.5
    assert d.voltage == 3.0 and d.current == 0.75 and d.limit_status().cc
    assert (d.voltage_setpoint, d.current_setpoint, d.ovp, d.ocp) == (3.0, 0.75, 11.0, 2.5)
    assert d.output_enabled is True
    d.output_enabled = False
    d.output_enabled = True
    d.trip_reset()
    assert d.safe_off() is True
    d.stop()
    fake.assert_done()
    assert not fake.failures


@pytest.mark.parametrize("n", [1, 2])
@pytest.mark.parametrize("drive,cmd", [(DRIVE_CURRENT, "I"), (DRIVE_VOLTAGE, "V")])
def test_worker_sends_syncs_and_polls_the_driver_s_output(n, drive, cmd):
    fake = ScriptedResource(
        start_script(n)
        + [
            (f"V{n}O?", "0.000V"),
            (f"I{n}O?", "0.000A"),
            (f"LSR{n}?", "2" if drive == DRIVE_CURRENT else "1"),
            (f"{cmd}{n} 1.250", None),
            (f"{cmd}{n}?", f"{cmd}{n} 1.250"),  # sync after every command
            (f"OP{n} 0", None),
            (f"OP{n}?", "0"),  # request_off
        ]
        + stop_script(n)
    )
    d = CPX400DP(VisaTransport(RES, 0.2, opener=fake.opener), channel=n)
    d.start(ovp_V=12, ocp_A=3, voltage_V=10, current_A=0)
    w = SupplyWorker(d, drive=drive, max_setpoint=2.0, sync_every=1, clock=lambda: 0.0)
    w.step()
    w.set(1.25)
    w.step()
    w.request_off()
    w.step()
    assert w.output_off_confirmed is True and not w.faulted
    d.stop()
    fake.assert_done()


@pytest.mark.parametrize("n", [1, 2])
def test_virtual_supply_takes_each_output_s_commands_on_that_output_only(n):
    other = 3 - n
    with VirtualSupplyServer(lambda: 2.0) as srv:
        d = CPX400DP(VisaTransport(srv.resource, 0.5), channel=n)
        d.start(ovp_V=12, ocp_A=3, voltage_V=10, current_A=0.5)
        d.set_drive(DRIVE_CURRENT, 1.25)
        d.set_drive(DRIVE_VOLTAGE, 9.5)
        # a query answers after the set commands before it: the model has taken them
        assert d.current_setpoint == 1.25 and d.voltage_setpoint == 9.5
        o, x = srv.instrument.out[n], srv.instrument.out[other]
        assert (o.V_set, o.I_set, o.ovp, o.ocp, o.enabled) == (9.5, 1.25, 12.0, 3.0, True)
        assert (x.V_set, x.I_set, x.enabled) == (0.0, 0.0, False)
        d.stop()
        assert not srv.instrument.out[n].enabled
