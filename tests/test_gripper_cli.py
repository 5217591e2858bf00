"""``orca-ctrl scene gripper-grasp`` through the real command line (subprocess), and the
scene's rig loop against the compiled protocol."""

import json
import subprocess
import sys

import numpy as np
import pytest

METRICS = ("time_to_target_s", "holding_rms_error_N", "energy_J", "release_time_s", "reset_time_s", "peak_force_N")


def cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "orca_ctrl", "scene", "gripper-grasp", *args],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )


def test_json_keys_plain_p(tmp_path):
    png = tmp_path / "grasp.png"
    r = cli("--json", "--plot", str(png))
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)  # exactly one JSON object on stdout
    for k in METRICS:
        assert isinstance(out[k], float), k
    assert out["matrix"] == "plain" and out["controller"] == "p" and out["rig"] == {"kind": "sim"}
    assert 1.0 < out["current_A"] < 10.0 and "own current" in out["current_note"]
    assert out["release_threshold_N"] == pytest.approx(0.0101725, rel=1e-5) and "reading" in out["release_on"]
    assert out["time_to_target_s"] == pytest.approx(6.0, abs=0.2)
    assert out["K_p_A_per_N"] == 60.0 and out["supply_update_hz"] == 10.0
    assert png.stat().st_size > 10_000


def test_gnp5_vpi_runs_at_its_own_current():
    plain = json.loads(cli("--json").stdout)
    r = cli("--matrix", "gnp5", "--controller", "vpi", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["matrix"] == "gnp5" and out["controller"] == "vpi"
    assert out["current_A"] > plain["current_A"]  # the graphene device needs more
    assert out["time_to_target_s"] == pytest.approx(6.0, abs=0.01)  # ... to reach 1 N in 6 s
    assert out["energy_J"] > plain["energy_J"]
    assert out["supply_update_hz"] == 200.0
    assert out["estimator"]["measurement"] == "force" and out["estimator"]["diverged"] is False
    for k in METRICS:
        assert isinstance(out[k], float), k


@pytest.mark.parametrize(
    "opt,value,field",
    [
        ("--matrix", "gnp10", "matrix"),
        ("--controller", "pid", "controller"),
        ("--rig", "lab", "rig"),
        ("--kp", "-1", "kp"),
        ("--t-release-max", "0", "t-release-max"),
        ("--noise-N", "2", "noise-N"),
        ("--current", "0", "current"),
        ("--current", "20.5", "current"),
        ("--release-threshold-N", "0", "release-threshold-N"),
    ],
)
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
    assert out["time_to_target_s"] < 6.0 - 0.5  # more current: 1 N sooner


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
    assert v["time_to_target_s"] == p["time_to_target_s"]  # same constant-current grasp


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


# --- the release rule, the current and the force map on the service path ---------------------
def _short(threshold, **kw):
    """A short grasp (1 s hold) whose release is a high threshold, so it comes seconds after power off."""
    from orca_ctrl.scenes.gripper_grasp import GripperGraspProtocol, gripper_grasp

    proto = GripperGraspProtocol(hold_s=1.0, t_release_max=30.0, release_threshold_N=threshold, **kw)
    return proto, gripper_grasp(protocol=proto)


def test_finished_and_metrics_apply_one_release_rule_on_the_plants_reading():
    """The run stops on the release found by ``finished`` and the metrics report the same
    instant: the first tick after power off whose noise-free filtered, quantised reading is
    below the threshold (not the true force, which is still well above it)."""
    from sim_plant import gripper as G

    hi, r_hi = _short(0.5)
    lo, r_lo = _short(0.2)
    for proto, r, th in ((hi, r_hi, 0.5), (lo, r_lo, 0.2)):
        assert r["release_threshold_N"] == th and r["faults"] == []
        assert r["release_time_s"] is not None and r["release_time_s"] == pytest.approx(proto.t_release, abs=1e-9)
        # the tick of the release and the one before, on the readings the protocol took
        k_off = round(proto.t_off / 0.005)
        k = k_off + round(r["release_time_s"] / 0.005)
        assert G.is_released(proto._readings[k], th) and not G.is_released(proto._readings[k - 1], th)
        assert proto._readings[k] == pytest.approx(G.reading_of(proto._readings[k]), abs=1e-15)  # quantised
    assert r_hi["release_time_s"] < r_lo["release_time_s"]  # a higher threshold: released sooner
    assert r_lo["contact_lost_s"] is None or r_lo["contact_lost_s"] > r_lo["release_time_s"]


def test_release_threshold_and_current_are_validated_at_their_limits():
    from orca_ctrl.scenes.gripper_grasp import GripperGraspProtocol

    for bad in (0.0, np.nextafter(1.0, 2.0), float("nan")):
        with pytest.raises(ValueError, match=r"release_threshold_N.*allowed range \(0, 1\] N"):
            GripperGraspProtocol(release_threshold_N=bad)
    for bad in (0.0, np.nextafter(20.0, 21.0), float("nan"), -1.0):
        with pytest.raises(ValueError, match=r"current_A.*allowed range \(0, 20\] A"):
            GripperGraspProtocol(current_A=bad)
    assert GripperGraspProtocol(release_threshold_N=1.0, current_A=20.0).I_const == 20.0
    tiny = np.nextafter(0.0, 1.0)
    p = GripperGraspProtocol(release_threshold_N=tiny, current_A=tiny)
    assert p.release_threshold_N == tiny and p.I_const == tiny and p.params_plant.release_threshold_N == tiny


def test_each_device_gets_its_own_current_unless_set():
    from orca_ctrl.scenes.gripper_grasp import GripperGraspProtocol
    from sim_plant import gripper as G

    for m in ("plain", "gnp5"):
        assert GripperGraspProtocol(m).I_const == G.device_current(G.GripperDevice(matrix=m))
    assert GripperGraspProtocol("gnp5").I_const > GripperGraspProtocol("plain").I_const + 0.05
    p = GripperGraspProtocol("gnp5", current_A=3.0)
    assert p.I_const == 3.0 and p.current_set


def test_vpi_force_map_is_the_plants():
    """The VPI's force estimate is the plant's force hook (exact on the plant's own state in and
    out of contact), and its strain target the contact's strain at that force."""
    from orca_ctrl.scenes.gripper_grasp import (
        GripperGraspProtocol,
        SpringForceVPI,
        force_estimator_settings,
    )
    from sim_plant import gripper as G

    proto = GripperGraspProtocol(controller="vpi")
    vpi = SpringForceVPI(proto.device, proto.params_plant)
    assert force_estimator_settings(proto.device, proto.params_plant)["measurement_params"] == tuple(
        proto.params_plant.force_hook()
    )
    p = G.GripperPlant(proto.device)
    x = np.zeros(8)
    worst, F_max = 0.0, 0.0
    for I in [proto.I_const] * 1500 + [0.0] * 400:
        p.step(I)
        p.truth(x)
        worst = max(worst, abs(vpi.force_of_state(x) - p.F))
        F_max = max(F_max, p.F)
    assert F_max > 1.0 and worst < 1e-4
    assert vpi.eps_of_force(1.0) == p.eps_at_force(1.0) < p.eps_c


def test_run_scene_gripper_grasp_passes_current_and_threshold(tmp_path):
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "orca_ctrl",
            "run",
            "--scene",
            "gripper-grasp",
            "--pace",
            "fast",
            "--duration",
            "8",
            "--no-zenoh",
            "--json",
            "--log",
            str(tmp_path),
            "--current",
            "4.0",
            "--release-threshold-N",
            "0.25",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert r.returncode == 0, r.stderr
    m = json.loads(r.stdout)["metrics"]
    assert m["current_A"] == 4.0 and m["release_threshold_N"] == 0.25
    assert m["time_to_target_s"] < 6.0 - 0.5  # more than the device's own current
    for opts, field in (
        (["--scene", "gripper-grasp", "--current", "20.5"], "current_A"),
        (["--scene", "gripper-grasp", "--release-threshold-N", "0"], "release_threshold_N"),
        (["--scene", "wire-track", "--current", "4"], "--current"),
    ):
        r = subprocess.run(
            [
                sys.executable,
                "-m",
                "orca_ctrl",
                "run",
                "--pace",
                "fast",
                "--duration",
                "1",
                "--no-zenoh",
                "--json",
                *opts,
            ],
            capture_output=True,
            text=True,
            timeout=120,
            check=False,
        )
        assert r.returncode == 2 and r.stdout == "", (opts, r.stderr)
        assert field in r.stderr and ("allowed" in r.stderr or "only" in r.stderr), r.stderr
