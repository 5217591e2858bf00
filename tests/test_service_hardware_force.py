"""``run`` on the hardware rig: the service loop (estimator -> controller -> safety) over
``drivers.hardware_rig.make_rig`` -- the real CPX400DP driver against the virtual CPX400DP on
loopback, a load cell with the NI reader's interface injected (no NI-DAQmx runtime here).
The rig reports S_STRAIN = NaN; with ``estimator.measurement = "force"`` the filter reads the
load cell and the safety validity check judges the force, so the run is not a fault."""

from __future__ import annotations

from sim_plant.virtual.cpx400dp_server import VirtualSupplyServer
from sim_plant.virtual.load_cell import VirtualLoadCell


def _run(tmp_path, monkeypatch, measurement, force=0.3, **safety):
    import orca_ctrl.runtime.service as rigs
    from drivers.hardware_rig import make_rig
    from orca_ctrl.config import load_config
    from orca_ctrl.loop import run_service

    with VirtualSupplyServer(lambda: 2.0, port=0) as srv:
        inst = srv.instrument
        cell = VirtualLoadCell(lambda: force, lambda: inst.output(1)[1], lambda: inst.output(1)[0], rate_hz=1000)
        built = []

        def hw(cfg, plant_factory=None):
            built.append(make_rig(cfg, daq=cell))
            return built[-1]

        monkeypatch.setattr(rigs, "make_rig", hw)
        cfg = load_config(
            None,
            {
                "rig": {"kind": "hardware", "id": "hw", "supply_resource": srv.resource, "supply_timeout_s": 0.3},
                "controller": {"drive": "current", "I_max": 1.0},
                "safety": {"max_current_A": 2.0, "max_voltage_V": 10.0, "stale_s": 0.1, **safety},
                "estimator": {"measurement": measurement},
                "telemetry": {"enabled": False},
                "logging": {"dir": str(tmp_path)},
                "run": {"scene": "hold"},
            },
        )
        summary = run_service(cfg, duration_s=1.0, telemetry=False, install_signals=False)
        assert built and built[0].kind == "hardware"
        assert inst.out[1].enabled is False  # output off after the run, by any path
    return summary


def test_force_measurement_runs_clean_on_the_hardware_rig(tmp_path, monkeypatch):
    s = _run(tmp_path, monkeypatch, "force")
    assert s["faults"] == [], s["faults"]
    assert s["ticks"] >= 150
    assert s["rig"]["kind"] == "hardware" and s["rig"]["supply_errors"] == 0


def test_strain_measurement_on_the_hardware_rig_is_an_invalid_reading(tmp_path, monkeypatch):
    s = _run(tmp_path, monkeypatch, "strain")
    assert [f["fault"] for f in s["faults"]][:1] == ["invalid_reading"]


def test_out_of_range_force_is_an_invalid_reading(tmp_path, monkeypatch):
    s = _run(tmp_path, monkeypatch, "force", force=10.0, force_max_N=5.0)  # above safety.force_max_N
    assert [f["fault"] for f in s["faults"]][:1] == ["invalid_reading"]
