"""The hardware rig class, run as the HIL rig: real driver + virtual CPX400DP + virtual load cell."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from drivers.hardware_rig import HardwareRig
from drivers.interface import (
    DRIVE_CURRENT,
    DRIVE_VOLTAGE,
    S_AGE,
    S_FORCE,
    S_I,
    S_T,
    S_V,
    S_VALID,
    Rig,
    RigFault,
    new_sample,
)
from drivers.transport import SetpointRangeError
from sim_plant.virtual.cpx400dp_server import VirtualSupplyServer
from sim_plant.virtual.load_cell import VirtualLoadCell

R_LOAD = 2.0  # ohm: wire + leads


@pytest.fixture
def server():
    with VirtualSupplyServer(lambda: R_LOAD, port=0) as srv:
        yield srv


def plant_cell(server, **kw):
    """A load cell whose force follows the supply current (0.5 N/A), V and I from the output."""
    inst = server.instrument
    return VirtualLoadCell(
        force=lambda: 0.5 * inst.output()[1], current=lambda: inst.output()[1], voltage=lambda: inst.output()[0], **kw
    )


def make_rig(server, cell=None, **kw):
    kw.setdefault("poll_hz", 50.0)
    kw.setdefault("supply_stale_s", 0.2)
    return HardwareRig.from_resource(server.resource, cell or plant_cell(server), kind="hil", timeout_s=0.3, **kw)


def wait_sample(rig, pred, timeout_s=2.0):
    out = new_sample()
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        rig.read(out)
        if pred(out):
            return out
        time.sleep(0.005)
    return out


def test_is_a_rig_and_reads_valid_samples(server):
    rig = make_rig(server)
    assert isinstance(rig, Rig) and rig.kind == "hil" and rig.drive == DRIVE_CURRENT
    with rig:
        out = new_sample()
        rig.read(out)
        assert out[S_VALID] == 1.0 and out[S_AGE] < 0.2
        assert out[S_T] <= time.monotonic()
        rig.write(1.2)
        out = wait_sample(rig, lambda o: abs(o[S_I] - 1.2) < 1e-6)
        assert out[S_I] == pytest.approx(1.2)
        assert out[S_V] == pytest.approx(1.2 * R_LOAD)
        assert out[S_FORCE] == pytest.approx(0.6)
        assert server.instrument.out[1].V_set == pytest.approx(10.0)  # compliance
        h = rig.health()
        assert h["kind"] == "hil" and "CPX400DP" in h["supply_idn"]
        assert h["supply_commands"] >= 1 and h["supply_errors"] == 0
    assert server.instrument.out[1].enabled is False
    assert server.instrument.lock_owner is None
    rig.stop()  # idempotent


def test_vi_from_supply_readback(server):
    cell = VirtualLoadCell(force=lambda: 0.0)  # no V/I channels: NaN
    with make_rig(server, cell, vi_source="daq") as rig:
        rig.write(0.5)
        out = wait_sample(rig, lambda o: abs(o[S_I] - 0.5) < 1e-6)
        assert out[S_I] == pytest.approx(0.5) and out[S_V] == pytest.approx(1.0)  # fallback


def test_write_out_of_range_raises(server):
    with make_rig(server, max_current_A=2.0) as rig:
        with pytest.raises(SetpointRangeError, match=r"allowed range \[0, 2\] A"):
            rig.write(2.5)
        with pytest.raises(RigFault):
            rig.write(math.nan)


def test_write_before_start_is_a_fault(server):
    rig = make_rig(server)
    with pytest.raises(RigFault, match="before start"):
        rig.write(0.1)


def test_safe_state_switches_off_and_stays_off(server):
    with make_rig(server) as rig:
        rig.write(1.0)
        wait_sample(rig, lambda o: abs(o[S_I] - 1.0) < 1e-6)
        t0 = time.monotonic()
        rig.safe_state()
        while server.instrument.out[1].enabled and time.monotonic() - t0 < 1.0:
            time.sleep(0.001)
        assert server.instrument.out[1].enabled is False
        assert time.monotonic() - t0 < 0.2  # one in-flight I/O call, then OP1 0
        rig.write(1.5)  # ignored: safe until re-armed
        out = wait_sample(rig, lambda o: o[S_I] == 0.0)
        assert out[S_I] == 0.0 and server.instrument.out[1].I_set == pytest.approx(1.0)
        # the worker records the confirmation when safe_off's readback returns, which under load
        # can come after the instrument already shows the output off (None: not yet confirmed)
        t1 = time.monotonic()
        while rig.health()["output_off_confirmed"] is None and time.monotonic() - t1 < 2.0:
            time.sleep(0.001)
        assert rig.health()["output_off_confirmed"] is True
        rig.safe_state()  # idempotent


def test_stale_load_cell_is_reported_as_stale(server):
    # a frozen cell is stale, not invalid: its age says so and the safety words it so
    from orca_ctrl.config import SafetyConfig
    from orca_ctrl.runtime.safety import F_STALE, Safety

    cell = plant_cell(server, stale_s=0.05)
    with make_rig(server, cell, daq_stale_s=0.05) as rig:
        assert wait_sample(rig, lambda o: o[S_VALID] == 1.0 and o[S_AGE] < 0.05)[S_VALID] == 1.0
        cell.freeze()
        out = wait_sample(rig, lambda o: o[S_AGE] > 0.05)
        assert out[S_AGE] > 0.05 and out[S_VALID] == 0.0
        assert rig.health()["stale_load_cell"] >= 1
        s = Safety(SafetyConfig(stale_ticks=1), measurement="force")
        assert s.check(0.0, out, np.full(8, 30.0), 0.0, 0, 0.005) == F_STALE and "sample age" in s.detail
        cell.freeze(False)
        assert wait_sample(rig, lambda o: o[S_VALID] == 1.0 and o[S_AGE] < 0.05)[S_AGE] < 0.05


def test_force_out_of_range_is_invalid(server):
    cell = VirtualLoadCell(force=lambda: 400.0)
    with make_rig(server, cell) as rig:
        out = new_sample()
        rig.read(out)
        assert out[S_FORCE] == 400.0 and out[S_VALID] == 0.0


def wait_for_fault(rig, timeout_s=5.0):
    t_end = time.monotonic() + timeout_s
    while rig.fault is None and time.monotonic() < t_end:
        time.sleep(0.01)
    return rig.fault is not None


def test_supply_lost_invalidates_and_reports(server):
    rig = make_rig(server)
    rig.start()
    try:
        server.kill()
        out = new_sample()
        t_end = time.monotonic() + 5.0
        with pytest.raises(RigFault, match=r"hil rig: supply: ") as e:
            while time.monotonic() < t_end:  # the lost supply is a RigFault naming its cause
                rig.read(out)
                time.sleep(0.005)
        # first what the worker waits for, or the worker's own fault, whichever comes first
        assert "reply to" in str(e.value) or "SOCKET" in str(e.value)
        assert wait_for_fault(rig) and rig.fault.startswith("supply:") and "SOCKET" in rig.fault
        assert rig.health()["supply_errors"] >= 1
    finally:
        t0 = time.monotonic()
        rig.stop()
        assert time.monotonic() - t0 < 3.0


def test_start_failure_switches_off_and_raises(server):
    class DeadCell:
        fault = None

        def start(self):
            pass

        def stop(self):
            pass

        def latest(self):
            return None

        def health(self):
            return {}

    rig = make_rig(server, DeadCell(), first_sample_timeout_s=0.2)
    with pytest.raises(RigFault, match="no first sample"):
        rig.start()
    assert server.instrument.out[1].enabled is False and server.instrument.lock_owner is None


def test_voltage_drive(server):
    with make_rig(server, drive=DRIVE_VOLTAGE, current_limit_A=2.5, max_voltage_V=8.0) as rig:
        rig.write(3.0)
        out = wait_sample(rig, lambda o: abs(o[S_V] - 3.0) < 1e-6)
        assert out[S_V] == pytest.approx(3.0) and out[S_I] == pytest.approx(1.5)
        assert server.instrument.out[1].I_set == pytest.approx(2.5)


@pytest.mark.parametrize(
    "kw,match",
    [
        (dict(compliance_V=12.0, ovp_V=12.0), r"compliance_V.*\[0, 12\] V"),
        (dict(max_current_A=3.0, ocp_A=3.0), r"max_current_A.*\[0, 3\] A"),
        (dict(ovp_V=70.0), r"ovp_V.*\[1, 66\] V"),
        (dict(supply_stale_s=0.01, poll_hz=10.0), r"supply_stale_s.*\[0.2, 60\] s"),
        (dict(vi_source="shunt"), r"vi_source: 'shunt'; allowed values daq, supply"),
        (dict(kind="sim"), r"kind: 'sim'"),
    ],
)
def test_config_validation(server, kw, match):
    kw.setdefault("poll_hz", 50.0)
    with pytest.raises(SetpointRangeError, match=match):
        HardwareRig.from_resource(server.resource, plant_cell(server), **kw)


# Builder used by orca_ctrl.rigs ------------------------------------------------------
def _cfg(resource, **over):
    from orca_ctrl.config import OrcaConfig

    rig = {"kind": "hardware", "supply_resource": resource, "supply_timeout_s": 0.3}
    rig.update(over.pop("rig", {}))
    return OrcaConfig(
        rig=rig,
        controller={"drive": "current", "I_max": 1.5},
        safety={"max_current_A": 2.0, "max_voltage_V": 10.0, "stale_s": 0.1},
        **over,
    )


def test_make_rig_from_config_runs_against_the_virtual_supply(server):
    from drivers.hardware_rig import make_rig

    rig = make_rig(_cfg(server.resource), daq=plant_cell(server))
    assert rig.kind == "hardware" and rig.drive == DRIVE_CURRENT
    # OVP/OCP 5 % above the configured maxima; the command range is the controller's.
    assert rig.ovp_V == pytest.approx(10.5) and rig.ocp_A == pytest.approx(2.1)
    assert rig.u_max == 1.5 and rig.v_set == 10.0
    with rig:
        assert server.instrument.out[1].ovp == pytest.approx(10.5)
        assert server.instrument.out[1].ocp == pytest.approx(2.1)
        rig.write(1.0)
        out = wait_sample(rig, lambda o: abs(o[S_I] - 1.0) < 1e-6)
        assert out[S_VALID] == 1.0 and out[S_AGE] < 0.1
        with pytest.raises(SetpointRangeError):
            rig.write(1.6)
    assert server.instrument.out[1].enabled is False


def test_make_rig_daq_channels_and_missing_runtime(server):
    from drivers.hardware_rig import make_rig
    from drivers.ni_daq import DaqRuntimeMissing, list_ni_devices

    cfg = _cfg(
        server.resource,
        rig={
            "daq_rate_hz": 1000.0,
            "daq_channels": [
                {"name": "force", "physical": "cDAQ2Mod1/ai3", "scale": 1 / 0.03, "offset": -0.2},
                {"name": "current", "physical": "cDAQ2Mod1/ai1", "scale": 5.0},
            ],
        },
    )
    rig = make_rig(cfg)
    d = rig.daq.config
    assert d.force_channel == "cDAQ2Mod1/ai3" and d.physical_channel(d.force_channel) == "cDAQ2Mod1/ai3"
    assert d.force_V_per_N == pytest.approx(0.03) and d.shunt_ohm == pytest.approx(0.2)
    assert d.rate_hz == 1000.0 and d.chunk == 10 and d.stale_s == 0.1
    assert rig.daq._offset_V[0] == pytest.approx(0.006)  # -0.2 N at 0 V
    if list_ni_devices()[0]:
        pytest.skip("NI-DAQmx runtime present")
    with pytest.raises(DaqRuntimeMissing, match="NI-DAQmx runtime not found"):
        rig.start()
    # The DAQ starts first: the supply was never touched.
    assert list(server.instrument.received) == []


def test_make_rig_rejects_strain_channel(server):
    from types import SimpleNamespace

    from drivers.hardware_rig import make_rig
    from orca_ctrl.config import ConfigError

    # the configuration model rejects it first (exit 2 naming the field) ...
    with pytest.raises(ConfigError, match=r"rig\.daq_channels\.0\.name = 'strain'"):
        _cfg_checked(
            server.resource, rig={"daq_channels": [{"name": "strain", "physical": "cDAQ1Mod1/ai3", "scale": 1.0}]}
        )
    # ... and the driver keeps its own guard for duck-typed configurations
    cfg = _cfg(server.resource)
    cfg = SimpleNamespace(
        rig=SimpleNamespace(
            **{
                **cfg.rig.__dict__,
                "daq_channels": [SimpleNamespace(name="strain", physical="cDAQ1Mod1/ai3", scale=1.0, offset=0.0)],
            }
        ),
        safety=cfg.safety,
        controller=cfg.controller,
    )
    with pytest.raises(SetpointRangeError, match="rig.daq_channels.*allowed names force, current, voltage"):
        make_rig(cfg)


def _cfg_checked(resource, **over):
    from orca_ctrl.config import config_from_dict

    rig = {"kind": "hardware", "supply_resource": resource, "supply_timeout_s": 0.3}
    rig.update(over.pop("rig", {}))
    return config_from_dict(
        {
            "rig": rig,
            "controller": {"drive": "current", "I_max": 1.5},
            "safety": {"max_current_A": 2.0, "max_voltage_V": 10.0, "stale_s": 0.1},
            **over,
        }
    )
