"""SIGTERM / SIGINT during a hardware-rig grasp (the real CPX400DP driver over TCP to the
virtual CPX400DP, a stand-in load cell), in a subprocess: the service path switches the
output off, releases the interface lock, closes the run log and still prints its JSON."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from orca_ctrl.runtime.runlog import read_events, read_ticks
from sim_plant.virtual.cpx400dp_server import VirtualSupplyServer

CHILD = textwrap.dedent("""
    import json, sys, time
    from orca_ctrl.config import OrcaConfig
    from orca_ctrl.scenes.gripper_grasp import gripper_grasp
    from sim_plant.virtual.load_cell import VirtualLoadCell

    resource, log_dir = sys.argv[1], sys.argv[2]
    t0 = time.monotonic()
    # the force ramps at 0.05 N/s: the grasp (constant current until 1 N) lasts 20 s
    cell = VirtualLoadCell(lambda: 0.05 * (time.monotonic() - t0), rate_hz=1000)
    # generous staleness: the virtual supply runs in the test's process, which a loaded host
    # may stall for a while (the signal, not a stale reading, is under test here)
    cfg = OrcaConfig(rig={"kind": "hardware", "supply_resource": resource, "supply_timeout_s": 2.0},
                     safety={"stale_s": 1.0, "stale_ticks": 100})
    r = gripper_grasp("plain", "p", "hardware", cfg=cfg, daq=cell, logging=True, log_dir=log_dir,
                      install_signals=True)
    print(json.dumps({k: r[k] for k in ("faults", "stop_reason", "safe_state", "log_path", "ticks")}))
""")


@pytest.mark.timeout(120)
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_during_a_hardware_grasp_leaves_output_off_lock_released_log_closed(tmp_path, sig):
    with VirtualSupplyServer(lambda: 1.0, port=0) as srv:
        inst = srv.instrument
        child = subprocess.Popen(
            [sys.executable, "-c", CHILD, srv.resource, str(tmp_path)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            deadline = time.monotonic() + 90.0
            while not inst.output(1)[2]:  # wait for the grasp current
                assert child.poll() is None, child.stderr.read()
                assert time.monotonic() < deadline, "the output never came on"
                time.sleep(0.05)
            time.sleep(0.5)
            assert inst.output(1)[2]  # still grasping (1 N is 20 s away)
            n_before = len(inst.received)
            child.send_signal(sig)
            out, err = child.communicate(timeout=30)
        finally:
            if child.poll() is None:
                child.kill()
        assert child.returncode == 0, err  # a signal is a clean stop
        assert inst.output(1)[2] is False  # output off
        received = list(inst.received)  # a bounded deque on the server
        assert len(received) < inst.received.maxlen  # nothing dropped: the indices still hold
        after = received[n_before:]
        assert "OP1 0" in after and "IFUNLOCK" in after
        assert after.index("OP1 0") < after.index("IFUNLOCK")
        assert inst.lock_owner is None
    res = json.loads(out.strip().splitlines()[-1])
    assert res["faults"] == [] and res["stop_reason"] == sig.name, res
    run = tmp_path / res["log_path"].rsplit("/", 1)[-1]
    summary = json.loads((run / "summary.json").read_text())  # the log was closed with its summary
    assert summary["stop_reason"] == sig.name
    kinds = [e["kind"] for e in read_events(run)]
    assert "stop_requested" in kinds and kinds[-1] == "stopped"
    ticks = read_ticks(run)
    assert ticks.num_rows == res["ticks"]  # nothing recorded was lost
    assert ticks.column("armed")[-1].as_py() == 0.0 and ticks.column("u")[-1].as_py() == 0.0
