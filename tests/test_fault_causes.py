"""Every fault event names its real cause: on the hardware rig (the real CPX400DP driver over
TCP to the virtual CPX400DP, a load cell with the NI reader's interface) a supply that stops
replying is a rig fault naming the timeout, not ``invalid_reading: force=...``; a frozen load
cell is stale, not invalid; an out-of-range force stays an invalid reading."""

from __future__ import annotations

import threading

import pytest

from orca_ctrl.runtime.runlog import read_events
from sim_plant.virtual.cpx400dp_server import VirtualSupplyServer
from sim_plant.virtual.load_cell import VirtualLoadCell


def _run(tmp_path, monkeypatch, spoil, force=0.3, reply_delay_s=0.0, **safety):
    from drivers.hardware_rig import make_rig
    from orca_ctrl.config import load_config
    from orca_ctrl.loop import run_service
    from orca_ctrl.runtime import service

    with VirtualSupplyServer(lambda: 2.0, port=0, reply_delay_s=reply_delay_s) as srv:
        inst = srv.instrument
        cell = VirtualLoadCell(lambda: force, lambda: inst.output(1)[1], lambda: inst.output(1)[0], rate_hz=1000)
        monkeypatch.setattr(service, "make_rig", lambda cfg, plant_factory=None: make_rig(cfg, daq=cell))
        cfg = load_config(
            None,
            {
                "rig": {"kind": "hardware", "id": "hw", "supply_resource": srv.resource, "supply_timeout_s": 0.3},
                "controller": {"drive": "current", "I_max": 1.0},
                "safety": {"max_current_A": 2.0, "max_voltage_V": 10.0, "stale_s": 0.1, **safety},
                "estimator": {"measurement": "force"},
                "loop": {"sched_fifo": 0, "mlock": False},
                "telemetry": {"enabled": False},
                "logging": {"dir": str(tmp_path)},
                "run": {"scene": "hold"},
            },
        )
        # spoilt 0.8 s after the rig started (on_ready: just before the first tick)
        timer = threading.Timer(0.8, spoil, (inst, cell)) if spoil else None
        try:
            s = run_service(
                cfg,
                duration_s=2.5,
                telemetry=False,
                install_signals=False,
                on_ready=lambda info: timer.start() if timer else None,
            )
        finally:
            if timer:
                timer.cancel()
        assert inst.out[1].enabled is False
    return s


def _mute(inst, cell):
    for _ in range(200):  # every reply from now on goes missing
        inst.inject("mute")


def _freeze(inst, cell):
    cell.freeze()


@pytest.mark.timeout(60)
def test_a_supply_that_stops_replying_is_named_so_not_an_invalid_force(tmp_path, monkeypatch):
    """The readback goes stale (0.1 s) before the driver's 0.3 s timeout: the fault names the
    supply; the driver's timeout is in the rig's health of the summary."""
    s = _run(tmp_path, monkeypatch, _mute)
    f = s["faults"][0]
    assert f["fault"] in ("stale", "rig_fault"), f
    assert "supply" in f["detail"] or "timeout" in f["detail"].lower(), f
    assert 0.3 < f["t"] < 1.5
    ev = [e for e in read_events(s["log_path"]) if e["kind"] == "fault"]
    assert ev[0]["fault"] == f["fault"] and ev[0]["detail"] == f["detail"]  # logged as such
    assert "timeout" in str(s["rig"]["supply"]["fault"]).lower()


@pytest.mark.timeout(60)
def test_a_frozen_load_cell_is_stale_not_invalid(tmp_path, monkeypatch):
    s = _run(tmp_path, monkeypatch, _freeze)
    f = s["faults"][0]
    assert f["fault"] == "stale", f
    assert "load cell" in f["detail"] and "stopped" in f["detail"] and "stale_s 0.1 s" in f["detail"]
    assert 0.3 < f["t"] < 1.3  # the freeze 0.8 s after the rig started (about t = 0)


@pytest.mark.timeout(60)
def test_an_out_of_range_force_stays_an_invalid_reading(tmp_path, monkeypatch):
    s = _run(tmp_path, monkeypatch, None, force=10.0, force_max_N=5.0)
    assert [f["fault"] for f in s["faults"]][:1] == ["invalid_reading"]


@pytest.mark.timeout(60)
def test_a_long_gc_pass_does_not_stale_the_first_readback(tmp_path, monkeypatch):
    """The loop's full collection holds the GIL for as long as the heap is large; a long-lived
    process's takes 0.5 s.  Held for 0.7 s here (more than the readback's 0.5 s limit), it must
    come before the rig starts, so its I/O threads find the first tick's readback fresh.  The
    supply answers in 20 ms (a real one's link), so after a hold the worker's next readback
    comes well after the first tick (without the delay it could slip in while the loop sleeps to
    its first deadline, and the old order would pass)."""
    import ctypes
    import gc

    libc = ctypes.PyDLL(None)  # a PyDLL call keeps the GIL, as the collector does
    collect = gc.collect
    held = []

    def slow_collect(*a):
        held.append(libc.usleep(700_000))
        return collect(*a)

    monkeypatch.setattr(gc, "collect", slow_collect)
    s = _run(tmp_path, monkeypatch, None, reply_delay_s=0.02)
    assert held, "the loop made no gc pass (loop.gc_freeze is on by default)"
    assert s["faults"] == [], s["faults"]
    assert s["rig"]["stale_supply"] == 0 and s["ticks"] > 0
    assert gc.isenabled() and gc.get_freeze_count() == 0  # released after the run


@pytest.mark.timeout(60)
def test_a_rig_that_fails_to_start_leaves_the_gc_on(tmp_path, monkeypatch):
    """The heap is settled (GC off) before the rig starts: a start that fails must undo it, or
    the process that asked for the run would go on without a cyclic GC."""
    import gc

    from drivers.hardware_rig import make_rig
    from orca_ctrl.config import load_config
    from orca_ctrl.loop import RigStartFailed, run_service
    from orca_ctrl.runtime import service

    def refusing_rig(cfg, plant_factory=None):
        rig = make_rig(cfg, daq=VirtualLoadCell(lambda: 0.3, lambda: 0.0, lambda: 0.0, rate_hz=1000))

        def start():
            assert not gc.isenabled()  # settled before the start
            raise OSError("no route to the supply")

        rig.start = start
        return rig

    monkeypatch.setattr(service, "make_rig", refusing_rig)
    cfg = load_config(
        None,
        {
            "rig": {"kind": "hardware", "id": "hw", "supply_resource": "TCPIP::127.0.0.1::9::SOCKET"},
            "controller": {"drive": "current", "I_max": 1.0},
            "loop": {"sched_fifo": 0, "mlock": False},
            "telemetry": {"enabled": False},
            "logging": {"dir": str(tmp_path)},
            "run": {"scene": "hold"},
        },
    )
    with pytest.raises(RigStartFailed, match="no route to the supply"):
        run_service(cfg, duration_s=1.0, telemetry=False, install_signals=False)
    assert gc.isenabled() and gc.get_freeze_count() == 0
