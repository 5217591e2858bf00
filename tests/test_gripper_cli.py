"""``orca-ctrl scene gripper-grasp`` through the real command line (subprocess), and the
scene's rig loop against the compiled protocol."""
import json
import subprocess
import sys

import pytest

METRICS = ("time_to_target_s", "holding_rms_error_N", "energy_J", "release_time_s", "reset_time_s",
           "peak_force_N")


def cli(*args):
    return subprocess.run([sys.executable, "-m", "orca_ctrl", "scene", "gripper-grasp", *args],
                          capture_output=True, text=True, timeout=300)


def test_json_keys_plain_p(tmp_path):
    png = tmp_path / "grasp.png"
    r = cli("--json", "--plot", str(png))
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)          # exactly one JSON object on stdout
    for k in METRICS:
        assert isinstance(out[k], float), k
    assert out["matrix"] == "plain" and out["controller"] == "p" and out["rig"] == {"kind": "sim"}
    assert 1.0 < out["current_A"] < 10.0 and "own current" in out["current_note"]
    assert out["release_threshold_N"] == pytest.approx(0.0101725, rel=1e-5)
    assert out["time_to_target_s"] == pytest.approx(6.0, abs=0.2)
    assert out["K_p_A_per_N"] == 60.0 and out["supply_update_hz"] == 10.0
    assert png.stat().st_size > 10_000


def test_gnp5_vpi_runs_at_its_own_current():
    plain = json.loads(cli("--json").stdout)
    r = cli("--matrix", "gnp5", "--controller", "vpi", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["matrix"] == "gnp5" and out["controller"] == "vpi"
    assert out["current_A"] > plain["current_A"]                       # the graphene device needs more
    assert out["time_to_target_s"] == pytest.approx(6.0, abs=0.01)     # ... to reach 1 N in 6 s
    assert out["energy_J"] > plain["energy_J"]
    assert out["supply_update_hz"] == 200.0
    assert out["estimator"]["measurement"] == "force" and out["estimator"]["diverged"] is False
    for k in METRICS:
        assert isinstance(out[k], float), k


@pytest.mark.parametrize("opt,value,field", [("--matrix", "gnp10", "matrix"), ("--controller", "pid", "controller"),
                                             ("--rig", "lab", "rig"), ("--kp", "-1", "kp"),
                                             ("--t-release-max", "0", "t-release-max"),
                                             ("--noise-N", "2", "noise-N"), ("--current", "0", "current"),
                                             ("--current", "20.5", "current"),
                                             ("--release-threshold-N", "0", "release-threshold-N")])
def test_bad_option_exits_2_naming_the_field(opt, value, field):
    r = cli(opt, value, "--json")
    assert r.returncode == 2
    assert r.stdout == ""
    assert field in r.stderr and "allowed" in r.stderr


def test_current_overrides_the_device_current():
    r = cli("--current", "4.0", "--t-release-max", "5", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["current_A"] == 4.0 and "--current" in out["current_note"]
    assert out["time_to_target_s"] < 6.0 - 0.5                        # more current: 1 N sooner


def test_rig_loop_matches_the_compiled_protocol():
    """The scene's loop (read -> P controller of the service -> write -> advance on the
    gripper sim rig) reproduces the compiled source protocol tick for tick."""
    from orca_ctrl.scenes.gripper_grasp import gripper_grasp
    from sim_plant import gripper as G

    d = G.GripperDevice()
    ref = G.source_protocol(d, G.device_current(d))
    got = gripper_grasp("plain", "p")
    assert got["energy_J"] == pytest.approx(ref["energy_J"], rel=1e-9)
    assert got["holding_rms_error_N"] == pytest.approx(ref["holding_rms_error_N"], rel=1e-2)
    for k in ("time_to_target_s", "release_time_s", "reset_time_s"):
        assert got[k] == pytest.approx(ref[k], abs=0.011), k


def test_vpi_holds_closer_than_p():
    from orca_ctrl.scenes.gripper_grasp import gripper_grasp

    p = gripper_grasp("plain", "p")
    v = gripper_grasp("plain", "vpi")
    assert v["holding_rms_error_N"] < 0.5 * p["holding_rms_error_N"]
    assert v["time_to_target_s"] == p["time_to_target_s"]      # same constant-current grasp


def test_vpi_still_holds_closer_with_a_noisy_quantised_load_cell():
    from orca_ctrl.scenes.gripper_grasp import gripper_grasp

    p = gripper_grasp("plain", "p", noise_force_N=0.005, adc=True)
    v = gripper_grasp("plain", "vpi", noise_force_N=0.005, adc=True)
    assert v["load_cell"]["adc_quantum_N"] == pytest.approx(0.01017, abs=1e-4)
    assert v["holding_rms_error_N"] < 0.5 * p["holding_rms_error_N"]
    assert v["estimator"]["diverged"] is False and v["estimator"]["corrected"] > 1000


def test_scene_rejects_bad_names():
    from orca_ctrl.scenes.gripper_grasp import gripper_grasp

    with pytest.raises(ValueError, match="matrix"):
        gripper_grasp("gnp3")
    with pytest.raises(ValueError, match="controller"):
        gripper_grasp("plain", "spi")
    with pytest.raises(ValueError, match="K_p"):
        gripper_grasp("plain", "p", K_p=2000.0)


def test_invalid_sample_streak_is_a_fault_and_leaves_the_rig_safe():
    """The load cell fails 2 s into the grasp: the service's safety (an invalid reading for
    safety.stale_ticks ticks) puts the rig in the safe state and names the fault."""
    from drivers.interface import S_VALID
    from orca_ctrl.scenes.gripper_grasp import GripperGraspProtocol, gripper_grasp
    from sim_plant import gripper as G
    from sim_plant.rig import PlantTruthRig

    class DyingLoadCell(G.GripperSimRig):
        def read(self, out):
            super().read(out)
            if self.plant.t > 2.0:
                out[S_VALID] = 0.0

    class Dying(GripperGraspProtocol):
        def build_rig(self, cfg):
            self.plant = G.GripperPlant(self.device)
            self.rig = DyingLoadCell(self.plant)
            return PlantTruthRig(self.rig, self.plant)

    proto = Dying()
    r = gripper_grasp(protocol=proto)
    assert [f["fault"] for f in r["faults"]] == ["invalid_reading"]
    assert r["safe_state"] == {"reached": True, "ticks_after_detection": 0}
    assert proto.rig.safe and proto.rig.u == 0.0
    # detected on the third invalid reading (safety.stale_ticks = 3), stopped there
    assert proto.plant.t == pytest.approx(2.0 + 3 * 0.005, abs=0.006)
    assert r["energy_J"] is None and r["stop_reason"] == "fault"
