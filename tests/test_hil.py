"""The HIL rig end to end on loopback: the real CPX400DP driver (pyvisa-py, TCP socket)
and HardwareRig against the virtual supply and load cell, backed by the twin."""

import json
import socket
import time

import numpy as np
import pytest
from helpers import cli, generous_safety_toml

from drivers.interface import S_FORCE, S_I, S_STRAIN, S_V, S_VALID, RigFault, new_sample
from orca_ctrl.hil import build_hil_rig
from sim_plant.gripper import GripperPlant

pytestmark = pytest.mark.timeout(60)


def _read_for(rig, seconds, out):
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        time.sleep(0.005)
        rig.read(out)
    return out


def test_hil_rig_end_to_end():
    t0 = time.monotonic()
    plant = GripperPlant()
    plant.warm()
    rig = build_hil_rig(plant=plant)
    rig.start()
    try:
        assert rig.resource.startswith("TCPIP0::127.0.0.1::") and rig.resource.endswith("::SOCKET")
        s = new_sample()
        rig.read(s)
        assert s[S_VALID] == 1.0 and abs(s[S_FORCE]) < 1e-6 and s[S_I] == 0.0  # cold, output at 0 A
        steps0, t_twin = rig.twin.steps + rig.twin.lost_steps, time.monotonic()
        rig.write(3.7)
        _read_for(rig, 3.0, s)  # the jaws travel freely for ~2 s before they touch the fixtures
        # the command went through the driver to the virtual supply and into the twin
        V_out, I_out, enabled = rig.server.instrument.output(1)
        assert enabled and I_out == pytest.approx(3.7, abs=1e-9)
        assert s[S_VALID] == 1.0
        assert s[S_I] == pytest.approx(3.7, abs=1e-6)
        assert s[S_V] == pytest.approx(3.7 * plant.R_load, rel=0.02)  # wire + leads is the load
        assert 0.05 < s[S_FORCE] < 1.5 and s[S_FORCE] == pytest.approx(rig.twin.cell.y, abs=0.02)
        assert s[S_STRAIN] == pytest.approx(plant.eps, abs=1e-3) and s[S_STRAIN] < plant.eps_pre
        assert plant.T1 > 35.0
        # the twin keeps the wall clock (absolute deadlines: no drift from catch-up steps); steps
        # given up after a host pause longer than the catch-up allows are counted as lost
        rate = (rig.twin.steps + rig.twin.lost_steps - steps0) / (time.monotonic() - t_twin)
        assert rate == pytest.approx(200.0, rel=0.03)
        h = rig.health()
        assert h["kind"] == "hil" and "CPX400DP" in h["supply_idn"]
        assert h["supply_commands"] >= 1 and h["supply_errors"] == 0
        # safe state: the virtual output goes off, later writes are ignored
        rig.safe_state()
        t_end = time.monotonic() + 1.0
        while rig.server.instrument.output(1)[2] and time.monotonic() < t_end:
            time.sleep(0.005)
        assert rig.server.instrument.output(1)[2] is False
        rig.write(2.0)
        time.sleep(0.1)
        assert rig.server.instrument.output(1) == (0.0, 0.0, False)
        F_off = plant.F
        _read_for(rig, 0.5, s)
        assert plant.F < F_off  # twin cools with the output off
    finally:
        port = rig.port
        rig.stop()
    rig.stop()  # idempotent
    assert not rig.twin.alive
    with pytest.raises(OSError):
        socket.create_connection(("127.0.0.1", port), timeout=0.5).close()
    assert time.monotonic() - t0 < 30.0


def test_hil_rig_read_before_start_is_a_fault():
    rig = build_hil_rig(plant=GripperPlant())
    with pytest.raises(RigFault):
        rig.read(new_sample())
    rig.stop()


def test_hil_rig_rejects_out_of_range_current():
    from drivers.transport import SetpointRangeError

    rig = build_hil_rig(plant=GripperPlant(), u_max=5.0)
    rig.start()
    try:
        with pytest.raises(SetpointRangeError, match=r"allowed range \[0, 5\] A"):
            rig.write(6.0)
        assert rig.server.instrument.output(1)[1] == 0.0  # nothing reached the supply
    finally:
        rig.stop()


def test_run_on_hil_with_the_default_scene(tmp_path):
    """``orca-ctrl run --rig hil``: the default (wire-track) scene on a WirePlant twin in
    voltage drive; the run folder's summary carries the rig block."""
    conf = tmp_path / "orca.toml"  # a host pause on a loaded machine is not what this tests
    conf.write_text(generous_safety_toml())
    r = cli(
        "run", "--rig", "hil", "--duration", "2", "--no-zenoh", "--config", str(conf), "--log", str(tmp_path), "--json"
    )
    assert r.returncode == 0, r.stderr[-2000:]
    out = json.loads(r.stdout)
    summary = json.loads(next(tmp_path.rglob("summary.json")).read_text())
    # every one of the 400 slots is either a tick or a slot skipped after a host stall
    assert out["faults"] == [] and out["ticks"] + summary["skipped_ticks"] == 400
    for rig in (out["rig"], summary["rig"]):  # the --json summary carries the rig block too
        assert rig["kind"] == "hil" and "CPX400DP" in rig["supply_idn"]
        assert rig["supply_commands"] > 10 and rig["supply_errors"] == 0
        assert rig["virtual_output"]["enabled"] is False  # output off at exit, seen by the instrument
        assert rig["output_off_confirmed"] is True  # and confirmed by OP1?
    assert rig["twin"]["fault"] is None and rig["twin"]["steps"] >= 300
    assert np.isfinite(rig["twin"]["plant_t_s"])


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_grasp_scene_on_hil_matches_sim():
    """Grasp + hold through the real driver stack in real time (release cut at 2 s)
    against the same scene on the sim rig."""
    from orca_ctrl.scenes.gripper_grasp import gripper_grasp

    sim = gripper_grasp("plain", "p", "sim", t_release_max=2.0)
    # the twin catches up after any host pause (up to 10 s of steps at once): its plant keeps
    # the wall clock, so the comparison holds on a loaded host
    hil = gripper_grasp("plain", "p", "hil", t_release_max=2.0, hil_options={"twin_max_catchup": 2000})
    assert hil["rig"]["kind"] == "hil" and hil["rig"]["supply_errors"] == 0
    assert 40 <= hil["rig"]["supply_commands"] <= 80  # 10 Hz updates over 6 s, plus the grasp current
    assert hil["rig"]["twin"]["lost_steps"] == 0  # the twin kept the wall clock
    assert hil["time_to_target_s"] == pytest.approx(sim["time_to_target_s"], abs=0.05)
    assert hil["holding_rms_error_N"] == pytest.approx(sim["holding_rms_error_N"], rel=0.1)
    assert hil["energy_J"] == pytest.approx(sim["energy_J"], rel=0.02)
    assert hil["missed_deadlines"] < 0.1 * hil["ticks"]  # a loop blocked on I/O would miss most
