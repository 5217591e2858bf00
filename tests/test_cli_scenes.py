"""The open-loop scenes and benches through the real command line (subprocess)."""

import json
import subprocess
import sys

import numpy as np
import pytest


def cli(*args):
    return subprocess.run([sys.executable, "-m", "orca_ctrl", *args], capture_output=True, text=True, timeout=300)


def test_wire_pulse_json_and_compare(tmp_path):
    png = tmp_path / "pulse.png"
    r = cli("scene", "wire-pulse", "--voltage", "2", "--compare", "--json", "--plot", str(png))
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["model"] == "lumped" and "Biot" in out["model_reason"]
    assert 0.5 < out["actuation_time_s"] < 3.0
    assert out["energy_J"] > 10.5 + 3.4  # at least sensible + latent to A_f*
    assert set(out["compare"]) >= {"T1_max_abs_C", "T1_mean_abs_C", "T2_mean_abs_C"}
    assert png.stat().st_size > 10_000


def test_wire_pulse_never_reaching_is_null():
    r = cli("scene", "wire-pulse", "--voltage", "0.3", "--h", "35", "--t-max", "60", "--json")
    out = json.loads(r.stdout)
    assert out["actuation_time_s"] is None and out["cooling_time_s"] is None


def test_auto_picks_radial_for_thick_sheath():
    out = json.loads(cli("scene", "wire-pulse", "--thickness-mm", "4", "--json").stdout)
    assert out["model"] == "radial" and "t_M = 4 mm" in out["model_reason"]


def test_wire_cycle_json_has_the_eight_metrics():
    out = json.loads(cli("scene", "wire-cycle", "--hold-s", "6", "--json").stdout)
    for k in (
        "activation_energy_J",
        "activation_time_s",
        "T2_after_activation_C",
        "holding_energy_J",
        "T2_after_holding_C",
        "deactivation_time_s",
        "T2_after_deactivation_C",
        "reset_time_s",
    ):
        assert isinstance(out[k], float), k
    assert out["T2_after_holding_C"] > out["T2_after_activation_C"]


def test_wire_recovery_json():
    out = json.loads(cli("scene", "wire-recovery", "--sigma", "150", "--json").stdout)
    assert out["sigma_MPa"] == 150 and len(out["loop"]) > 100
    assert abs(out["unrecovered_strain"]) < 1e-3


@pytest.mark.parametrize(
    "args,field",
    [
        (("scene", "wire-pulse", "--rc", "5"), "--rc (R_c)"),
        (("scene", "wire-cycle", "--thickness-mm", "40"), "--thickness-mm (thickness_mm)"),
        (("scene", "wire-pulse", "--model", "lumped", "--n-sheath", "0"), "--n-sheath = 0: allowed range [1, 512]"),
        (("scene", "wire-cycle", "--n-sheath", "513"), "--n-sheath"),
        (("scene", "wire-pulse", "--voltage", "-1"), "voltage"),
        (("scene", "wire-cycle", "--thickness-mm", "0"), "thickness_mm"),
        (("scene", "wire-cycle", "--hold-s", "-3"), "hold_s"),
        (("bench", "nonsense"), "NAME"),
        # one 0.1 s step at 60 V heated the model wire to ~7 300 °C: refused with the allowed --dt
        (("scene", "wire-pulse", "--voltage", "60", "--dt", "0.1"), "--dt"),
    ],
)
def test_bad_input_exits_2_naming_the_field(args, field):
    r = cli(*args)
    assert r.returncode == 2
    assert field in r.stderr


def test_bench_plant_json_keys():
    out = json.loads(cli("bench", "plant", "--json").stdout)
    assert out["lumped_realtime_factor"] > 0 and out["radial32_realtime_factor"] > 0
    assert {r["model"] for r in out["rows"]} == {"lumped", "radial"}


def test_wire_recovery_has_one_shape_for_one_or_several_stresses():
    one = json.loads(cli("scene", "wire-recovery", "--json").stdout)
    two = json.loads(cli("scene", "wire-recovery", "--sigma", "100", "--sigma", "300", "--json").stdout)
    assert set(one) == set(two) >= {"loop", "unrecovered_strain", "runs", "model"}
    assert one["sigma_MPa"] == 200 and [r["sigma_MPa"] for r in two["runs"]] == [100, 300]
    assert two["loop"] == two["runs"][0]["loop"]
    r = cli("scene", "wire-recovery", "--model", "radial")
    assert r.returncode == 2 and "--model" in r.stderr


def test_bench_ekf_and_tradeoff_json_keys():
    ekf = json.loads(cli("bench", "ekf", "--json").stdout)
    assert {"orca_tick_us_median", "ekf_step_us_median", "filterpy_step_us_median", "speedup"} <= set(ekf)
    assert ekf["speedup"] == pytest.approx(ekf["filterpy_step_us_median"] / ekf["orca_tick_us_median"], rel=1e-6)
    tr = json.loads(cli("bench", "tradeoff", "--json").stdout)
    rows = tr["rows"]
    assert {r["model"] for r in rows} == {"lumped", "radial"}
    for r in rows:
        assert {"model", "cells", "dt_s", "error_T1_max_C", "error_T1_mean_C", "wall_s_per_sim_s"} <= set(r)
    radial_1ms = [r["error_T1_mean_C"] for r in rows if r["model"] == "radial" and r["dt_s"] == 0.001]
    assert radial_1ms == sorted(radial_1ms, reverse=True)  # more cells: smaller error


def test_gripper_grasp_takes_model_and_names_bad_seed():
    r = cli("scene", "gripper-grasp", "--model", "lumped")
    assert r.returncode == 2 and "model" in r.stderr
    r = cli("scene", "gripper-grasp", "--seed", "-1")
    assert r.returncode == 2 and "--seed" in r.stderr


def test_a_long_fine_run_records_every_kth_step_instead_of_running_out_of_memory():
    from sim_plant.actuator import Actuator
    from sim_plant.plant import WirePlant
    from sim_plant.scenes import protocol

    plant = WirePlant(Actuator(), model="lumped", dt=0.005)
    keep = protocol.MAX_RECORD_ROWS
    protocol.MAX_RECORD_ROWS = 1000
    try:
        res = protocol.run_cycle(plant, 2.0, 0.0, False, 60.0)  # 12 000 steps, 12 per row
    finally:
        protocol.MAX_RECORD_ROWS = keep
    rec = res.record
    assert len(rec) <= 1002 and rec[-1, 0] > 3.0
    assert np.all(np.diff(rec[:, 0]) == pytest.approx(12 * 0.005))
