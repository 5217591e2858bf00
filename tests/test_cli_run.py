"""``orca-ctrl run`` through the real command line (subprocess)."""

import json
import subprocess
import sys
from pathlib import Path

from orca_ctrl.runtime.runlog import read_ticks

ROOT = Path(__file__).resolve().parents[1]
KEYS = {
    "ticks",
    "missed_deadlines",
    "lateness_us_p50",
    "lateness_us_p99",
    "lateness_us_max",
    "compute_us_p99",
    "published",
    "dropped_telemetry",
    "faults",
    "safe_state",
    "log_path",
}


def cli(*args, timeout=180):
    return subprocess.run(
        [sys.executable, "-m", "orca_ctrl", *args], capture_output=True, text=True, timeout=timeout, cwd=ROOT
    )


def test_run_fast_json_summary(tmp_path):
    r = cli("run", "--pace", "fast", "--duration", "5", "--no-zenoh", "--json", "--log", str(tmp_path))
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)  # exactly one JSON object on stdout
    assert set(out) == KEYS | {"scene", "metrics"}
    assert out["ticks"] == 1000 and out["missed_deadlines"] == 0
    # the default scene's metrics beside the summary, from the same tick records: the first
    # contraction (2 s) is complete, the extension after it is cut by the 5 s run
    m = out["metrics"]
    assert out["scene"] == "wire-track" and m["scene"] == "wire-track" and len(m["cycles"]) == 1
    heat = m["cycles"][0]["heating"]
    assert heat["rise_time_s"] is not None and 0.1 < heat["rise_time_s"] < 2.0 and heat["steady_error"] < 1e-3
    assert m["cycles"][0]["cooling"]["steady_error"] is None
    assert out["lateness_us_p50"] == 0.0 and out["lateness_us_max"] == 0.0  # virtual clock: never late
    assert 0.0 < out["compute_us_p99"] < 5000.0
    assert out["published"] == 0 and out["dropped_telemetry"] == 0  # --no-zenoh
    assert out["faults"] == [] and out["safe_state"] == {"reached": False, "ticks_after_detection": None}
    tab = read_ticks(out["log_path"])
    assert tab.num_rows == 1000  # fast pace logs every tick (no drops)
    eps = tab.column("true_eps").to_numpy()
    assert eps[0] > 0.05 and abs(eps[380] - 0.01) < 0.003  # heated from 5.5 % to the 1 % reference
    assert Path(out["log_path"]).parent == tmp_path


def test_run_scene_gripper_grasp_on_sim_reports_its_metrics(tmp_path):
    """The gripper protocol through ``orca-ctrl run`` (its plant on the sim rig, fast pace), the
    release cut short by --duration: the grasp's metrics beside the service summary."""
    r = cli(
        "run",
        "--scene",
        "gripper-grasp",
        "--pace",
        "fast",
        "--duration",
        "14",
        "--no-zenoh",
        "--json",
        "--log",
        str(tmp_path),
    )
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["scene"] == "gripper-grasp" and out["faults"] == []
    m = out["metrics"]
    assert abs(m["time_to_target_s"] - 6.0) < 0.011  # the calibrated current: 1 N in 6 s
    assert 0.0 < m["holding_rms_error_N"] < 0.1 and m["metrics_on"] == "true force (plant)"
    assert m["energy_J"] > 0.0 and m["release_time_s"] is None  # cut 2 s after power off
    tab = read_ticks(out["log_path"])
    assert tab.num_rows == out["ticks"] == 2800
    assert abs(tab.column("y").to_numpy()[1199] - 1.0) < 0.05  # y is the load cell's force


def test_run_with_injected_fault_reports_it_and_exits_1(tmp_path):
    r = cli(
        "run",
        "--pace",
        "fast",
        "--duration",
        "3",
        "--no-zenoh",
        "--json",
        "--log",
        str(tmp_path),
        "--inject",
        "nan@1.5",
    )
    assert r.returncode == 1, r.stderr
    out = json.loads(r.stdout)
    assert [f["fault"] for f in out["faults"]] == ["invalid_reading"]
    assert 1.5 <= out["faults"][0]["t"] <= 1.6
    assert out["safe_state"]["reached"] is True and out["safe_state"]["ticks_after_detection"] <= 2
    u = read_ticks(out["log_path"]).column("u").to_numpy()
    assert u[int(1.6 / 0.005) :].max() == 0.0


def test_plot_from_the_run_log(tmp_path):
    r = cli("run", "--pace", "fast", "--duration", "4", "--no-zenoh", "--json", "--log", str(tmp_path))
    log = json.loads(r.stdout)["log_path"]
    png = tmp_path / "run.png"
    r = cli("plot", log, "-o", str(png), "--json")
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert res["ticks"] == 800 and res["energy_J"] > 1.0
    assert png.stat().st_size > 20_000
    r = cli("plot", str(tmp_path / "nope"), "-o", str(png))
    assert r.returncode == 2 and "LOGFILE" in r.stderr


def test_telemetry_port_in_use_is_a_clear_exit_2(tmp_path):
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        r = cli(
            "run",
            "--pace",
            "fast",
            "--duration",
            "1",
            "--json",
            "--log",
            str(tmp_path),
            "--listen",
            f"tcp/127.0.0.1:{port}",
        )
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    assert f"telemetry.listen = 'tcp/127.0.0.1:{port}'" in r.stderr and r.stdout == ""


def test_fast_pace_only_on_the_sim_rig():
    r = cli("run", "--rig", "hil", "--pace", "fast", "--duration", "1", "--no-zenoh")
    assert r.returncode == 2 and "loop.pace" in r.stderr and "rig.kind" in r.stderr


def test_several_injections_after_one_flag_and_stray_arguments_rejected(tmp_path):
    r = cli(
        "run",
        "--pace",
        "fast",
        "--duration",
        "3",
        "--no-zenoh",
        "--json",
        "--log",
        str(tmp_path),
        "--inject",
        "nan@1",
        "stale@2",
    )
    assert r.returncode == 1  # the first injected fault ends the run armed=off
    assert json.loads(r.stdout)["faults"][0]["fault"] == "invalid_reading"
    r = cli("run", "--pace", "fast", "--duration", "1", "--no-zenoh", "bogus")
    assert r.returncode == 2 and "bogus" in r.stderr
