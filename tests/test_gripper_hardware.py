"""``gripper-grasp`` on the hardware rig: ``drivers.hardware_rig.make_rig`` from the service
configuration, the real CPX400DP driver over TCP to the virtual CPX400DP on loopback (standing in
for the instrument), and a load cell with the NI reader's interface whose force follows the
supply's actual output current (a fast stand-in device, so the real-time protocol takes ~2 s)."""

from __future__ import annotations

import math
import subprocess
import sys
import threading
import time

import pytest

from sim_plant.virtual.cpx400dp_server import VirtualSupplyServer
from sim_plant.virtual.load_cell import VirtualLoadCell

# dF/dt = A*I - B*(F + BIAS): N/(A s), 1/s, N; B = B_ON, or B_OFF (fast spring-back) once no current
# has flowed for OFF_S.  A*K_p*0.1 s = 0.9 < 1: the source's 10 Hz P loop is stable on it; 1 N in ~2 s.
A, B_ON, B_OFF, BIAS, OFF_S = 0.15, 0.1, 3.0, 0.02, 0.25
R_LOAD = 1.0  # ohm


class FastDevice:
    """Force from the supply output the driver actually produced (not from the command)."""

    def __init__(self, inst):
        self.inst = inst
        self.F, self.t, self.t_current = 0.0, None, -math.inf
        self.lock = threading.Lock()

    def force(self) -> float:
        with self.lock:
            now = time.monotonic()
            V, I, en = self.inst.output(1)
            if self.t is not None:
                I = I if en else 0.0
                if I > 1e-3:
                    self.t_current = now
                b = B_ON if now - self.t_current < OFF_S else B_OFF
                self.F += (A * I - b * (self.F + BIAS)) * (now - self.t)
            self.t = now
            return self.F


def _cfg(resource, **controller):
    from orca_ctrl.config import OrcaConfig

    return OrcaConfig(
        rig={"kind": "hardware", "supply_resource": resource, "supply_timeout_s": 0.3},
        safety={"stale_s": 0.1},
        controller=controller,
    )


def test_gripper_scene_on_the_hardware_rig_through_make_rig():
    from orca_ctrl.scenes.gripper_grasp import gripper_grasp

    with VirtualSupplyServer(lambda: R_LOAD, port=0) as srv:
        inst, resource = srv.instrument, srv.resource
        dev = FastDevice(inst)
        cell = VirtualLoadCell(dev.force, lambda: inst.output(1)[1], lambda: inst.output(1)[0], rate_hz=1000)
        r = gripper_grasp("plain", "p", "hardware", cfg=_cfg(srv.resource), daq=cell, hold_s=1.0, t_release_max=5.0)
        received = list(inst.received)
        assert inst.out[1].enabled is False  # output off at the end
    I = r["current_A"]
    rig = r["rig"]
    assert rig["kind"] == "hardware" and rig["resource"] == resource
    assert "CPX400DP" in rig["supply_idn"] and rig["supply_commands"] > 5 and rig["supply_errors"] == 0
    assert rig["invalid_reads"] == 0
    # the driver programmed protection before enabling the output, and drove the constant current
    i_ocp = next(i for i, s in enumerate(received) if s.startswith("OCP1"))
    i_on = received.index("OP1 1")
    assert i_ocp < i_on
    assert f"I1 {I:.3f}" in received
    # metrics on the measured force: the stand-in device reaches 1 N at the closed-form time
    # (from F = 0; the device may have relaxed to -BIAS before the first current, a few 10 ms later)
    F_inf = A * I / B_ON - BIAS
    t_expect = -math.log((F_inf - 1.0) / F_inf) / B_ON
    assert r["metrics_on"].startswith("measured")
    assert t_expect - 0.01 < r["time_to_target_s"] < t_expect + 0.12
    # the P loop (K_p = 60 A/N) leaves the steady error of a P loop on this device
    F_ss = (60.0 * A - B_ON * BIAS) / (60.0 * A + B_ON)
    assert r["holding_rms_error_N"] == pytest.approx(1.0 - F_ss, rel=0.5)
    assert r["release_time_s"] is not None and 0.5 < r["release_time_s"] < 2.5
    assert r["reset_time_s"] is None  # T1 is not measured on hardware
    # supply energy from the measured V*I (1 ohm): the grasp current until 1 N, then the P loop's hold current
    I_hold = 60.0 * (1.0 - F_ss)
    assert r["energy_J"] == pytest.approx(I * I * R_LOAD * r["time_to_target_s"] + I_hold**2 * R_LOAD * 1.0, rel=0.05)
    # the loop is not starved: a blocking call in the tick (a supply write waiting for its reply)
    # would miss nearly every deadline. A loaded host delays some ticks -- the in-process virtual
    # instruments' threads hold the GIL for up to its 5 ms switch interval (10 of 904, then 53 of
    # 853 seen under CI's load, each ~6 ms late) -- which the real-time figures of `bench loop`
    # measure, not this test; the metrics above count the skipped deadlines' time
    assert r["missed_deadlines"] < 0.25 * r["ticks"]


def cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "orca_ctrl", "scene", "gripper-grasp", *args],
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_cli_hardware_bad_config_exits_2(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text('[[rig.daq_channels]]\nname = "force"\nphysical = "cDAQ1Mod1/ai0"\nscale = 0.0\n')
    r = cli("--rig", "hardware", "--config", str(p), "--json")
    assert r.returncode == 2 and r.stdout == ""
    assert "rig.daq_channels.0.scale" in r.stderr and "(0.0, 1000000000.0]" in r.stderr
    # a command range that cannot reach the grasp current
    p.write_text("[controller]\nI_max = 1.0\n")
    r = cli("--rig", "hardware", "--config", str(p), "--json")
    assert r.returncode == 2 and "controller.I_max" in r.stderr and "allowed range" in r.stderr


def test_cli_hardware_unreachable_supply_is_a_fault_exit_1(tmp_path):
    import socket

    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # nothing listens there
    p = tmp_path / "c.toml"
    p.write_text(f'[rig]\nsupply_resource = "TCPIP0::127.0.0.1::{port}::SOCKET"\nsupply_timeout_s = 0.3\n')
    r = cli("--rig", "hardware", "--config", str(p), "--json")
    assert r.returncode == 1, r.stderr
    assert r.stdout == "" and "rig fault" in r.stderr
