"""Scene wire-track: metric definitions, every controller zone and latch in the 1-3 %
test, self-sensing, the CLI contract (options, JSON keys, exit 2, plot)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from orca_ctrl.interfaces import (
    CONTROLLER_ZONE_NAMES,
    CZ_A,
    CZ_A100,
    CZ_AH,
    CZ_FC,
    CZ_FH,
    CZ_M,
    CZ_MH,
    X_EPS,
)
from orca_ctrl.scenes.wire_track import _segment, run_wire_track, validate_params


def test_segment_metrics_follow_scenes_md():
    t = np.arange(0.0, 2.0, 0.005)
    # contraction 3 % -> 1 %: exponential approach with 0.2 % undershoot at 0.5 s
    eps = 0.01 + 0.02 * np.exp(-t / 0.1)
    eps[(t > 0.5) & (t < 0.6)] = 0.008
    m = _segment(t, eps, 0.01, 0.03, 0.0, 2.0)
    # band 5 % of the 2 % step = 0.1 %: last outside at the undershoot (t < 0.6)
    assert m["rise_time_s"] == pytest.approx(0.6, abs=0.006)
    assert m["overshoot"] == pytest.approx(0.002)
    assert m["steady_error"] == pytest.approx(np.mean(np.abs(0.01 - eps[t >= 1.5])))
    # never settles: null
    m = _segment(t, 0.03 - 0.005 * t, 0.01, 0.03, 0.0, 2.0)
    assert m["rise_time_s"] is None and m["overshoot"] == 0.0
    # extension: overshoot is above the new reference
    m = _segment(t, np.minimum(0.01 + 0.04 * t, 0.031), 0.03, 0.01, 0.0, 2.0)
    assert m["overshoot"] == pytest.approx(0.001)


def _spans(cz):
    """(zone, start, end) runs of the controller zone."""
    edges = np.nonzero(np.diff(cz))[0] + 1
    starts = np.concatenate(([0], edges))
    ends = np.concatenate((edges, [len(cz)]))
    return [(int(cz[a]), a, b) for a, b in zip(starts, ends)]


def test_vpi_reaches_and_leaves_every_zone_and_latch_in_the_1_3_test():
    run = run_wire_track({"controller": "vpi", "low": 1.0, "high": 3.0, "cycles": 3})
    spans = _spans(run.czone.astype(int))
    n = len(run.czone)
    left = {z for z, a, b in spans if b < n}
    for z in (CZ_FH, CZ_FC, CZ_A, CZ_M, CZ_AH, CZ_MH):
        assert z in left, f"{CONTROLLER_ZONE_NAMES[z]} not reached and left"
    # the latches: A_H set inside a contraction segment and released by the step up;
    # M_H set in an extension segment and released by the step down
    ref = run.ref
    for z, a, b in spans:
        if z == CZ_AH:
            assert np.all(ref[a:b] == 0.01)
        if z == CZ_MH:
            assert np.all(ref[a:b] == 0.03)
    # A_100 needs full austenite, which 1 % never asks for (xi ~ 0.1 there) ...
    assert CZ_A100 not in {z for z, _, _ in spans}
    # ... a 0.3 % contraction does (elastic strain of austenite at 200 MPa is 0.54 %,
    # less the thermal term: reachable only fully austenitic and hot)
    run = run_wire_track({"controller": "vpi", "low": 0.3, "high": 3.0, "cycles": 2})
    spans = _spans(run.czone.astype(int))
    assert CZ_A100 in {z for z, a, b in spans if b < len(run.czone)}
    # the source's qualitative result: tracking at both ends
    c = run.metrics["cycles"][-1]
    assert c["cooling"]["rise_time_s"] is not None and c["cooling"]["steady_error"] < 5e-4


def test_spi_and_vpi_track_and_report_every_metric():
    for ctl in ("spi", "vpi"):
        m = run_wire_track({"controller": ctl, "cycles": 3}).metrics
        assert len(m["cycles"]) == 3
        for c in m["cycles"][1:]:
            for seg in ("heating", "cooling"):
                assert c[seg]["rise_time_s"] is not None and c[seg]["rise_time_s"] < 15.0
                assert c[seg]["steady_error"] < 5e-4
                assert c[seg]["overshoot"] < 2e-3
            assert 0.0 < c["energy_J"] < 60.0
            assert c["T2_max_C"] < c["T1_max_C"] < 100.0
        assert m["energy_J"] == pytest.approx(sum(c["energy_J"] for c in m["cycles"]), rel=1e-9)
        # no estimator errors before 120 s
        assert m["estimator"]["wrong_zone_share"] is None


def test_self_sensing_resistance_tracks_without_a_strain_sensor():
    run = run_wire_track({"controller": "spi", "cycles": 2, "sensing": "resistance", "delay": 120.0, "period": 20.0})
    m = run.metrics
    st = m["estimator"]["stats"]
    assert st["measurement"] == "resistance" and st["corrected"] > 0.9 * st["updates"]
    assert m["estimator"]["eps"]["mean_abs"] < 1e-3
    # a 2 % stroke held to within 0.5 % at both ends, no strain sensor.  The first cooling hold
    # depends on the readback-noise realisation: over seeds 0-7 its steady error spans 0.05-0.39 %
    # (seed 0: 0.31 %), the others stay below 0.07 %
    for c in m["cycles"]:
        assert c["heating"]["steady_error"] < 5e-3 and c["cooling"]["steady_error"] < 5e-3
    assert np.all(run.u >= 0.1)  # the probe floor keeps a reading


def test_radial_truth_with_the_lumped_filter_still_tracks():
    """Model mismatch: the plant radial, the filter lumped; the filter absorbs the
    difference in h and sigma and the loop still holds both ends."""
    run = run_wire_track({"controller": "spi", "cycles": 2, "model": "radial"})
    m = run.metrics
    assert m["model"] == "radial"
    c = m["cycles"][-1]
    assert c["heating"]["steady_error"] < 5e-4 and c["cooling"]["steady_error"] < 5e-4
    assert np.mean(np.abs(run.x_hat[:, X_EPS] - run.truth[:, X_EPS])) < 2e-4


def test_true_strain_not_the_noisy_measurement_drives_the_metrics():
    from orca_ctrl.scenes.wire_track import _segment

    run = run_wire_track({"cycles": 1, "noise": 5e-4, "seed": 3})
    p = run.params
    lo, hi = p.low / 100.0, p.high / 100.0
    ta, t1 = p.delay + p.activation, p.delay + p.period
    eps = run.truth[:, X_EPS]
    got = run.metrics["cycles"][0]["cooling"]
    assert got == _segment(run.t, eps, hi, lo, ta, t1)  # exactly the plant-strain metric
    noisy = eps + np.random.default_rng(3).normal(0.0, 5e-4, eps.size)
    on_noisy = _segment(run.t, noisy, hi, lo, ta, t1)
    assert on_noisy["steady_error"] > 2 * got["steady_error"]  # what a measurement-based metric would say


def test_validation_names_field_and_range():
    with pytest.raises(ValueError, match=r"noise.*\[0.0, 0.01\]"):
        validate_params({"noise": 1.0})
    with pytest.raises(ValueError, match="low"):
        validate_params({"low": 4.0, "high": 3.0})
    with pytest.raises(ValueError, match="activation"):
        validate_params({"activation": 30.0, "period": 20.0})
    with pytest.raises(ValueError, match="sensing"):
        validate_params({"sensing": "force"})
    # an open lower end is printed open
    with pytest.raises(ValueError, match=r"period.*\(0\.0, 3600\.0\]"):
        validate_params({"period": 0.0})


def test_a_reference_above_the_cold_wires_strain_is_refused():
    # heating only shortens the wire: at 200 MPa it starts at 5.55 %, so 8 % cannot be reached
    # (else the 2.35 % shortfall would read as an overshoot)
    with pytest.raises(ValueError, match=r"high \(8\.0 %\) is above the cold wire's strain.*5\.553"):
        validate_params({"low": 7.9, "high": 8.0})
    validate_params({"low": 1.0, "high": 5.5})


@pytest.mark.parametrize(
    "data, what",
    [
        ({"cycles": 1, "activation": 19.999}, "activation"),  # a cooling segment with no tick
        ({"period": 0.005, "activation": 0.001}, "activation"),
        ({"delay": 0.001}, "delay"),
        ({"cycles": 1000, "period": 3600.0}, "at most 20000 s"),  # 7.2e8 recorded ticks would not fit in memory
    ],
)
def test_segments_hold_a_tick_and_runs_fit_in_memory(data, what):
    with pytest.raises(ValueError, match=what):
        validate_params(data)
    validate_params({"cycles": 1, "activation": 19.995, "delay": 0.005})


def test_cli_json_contract_exit_codes_and_plot(tmp_path):
    from orca_ctrl.cli import app

    r = CliRunner().invoke(
        app,
        [
            "scene",
            "wire-track",
            "--json",
            "--cycles",
            "1",
            "--delay",
            "125",
            "--sigma0-estimate",
            "190",
            "--h0-estimate",
            "20",
            "--plot",
            str(tmp_path / "t.png"),
        ],
    )
    assert r.exit_code == 0, r.output
    line = [ln for ln in r.stdout.splitlines() if ln.startswith("{")]
    m = json.loads(line[0])
    assert set(m) >= {"cycles", "energy_J", "estimator"}
    c = m["cycles"][0]
    assert set(c) == {"heating", "cooling", "energy_J", "T1_max_C", "T2_max_C"}
    assert set(c["heating"]) == {"rise_time_s", "overshoot", "steady_error"}
    e = m["estimator"]
    for k in ("T1", "T2", "sigma", "h", "eps"):
        assert set(e[k]) == {"mean_abs", "max_abs"} and e[k]["mean_abs"] is not None
    assert 0.0 <= e["wrong_zone_share"] <= 1.0
    assert (tmp_path / "t.png").stat().st_size > 10_000
    r = CliRunner().invoke(app, ["scene", "wire-track", "--h", "0.5", "--json"])
    assert r.exit_code == 2
    assert "h" in r.output and "[1.0, 200.0]" in r.output
    r = CliRunner().invoke(app, ["scene", "wire-track", "--controller", "pid", "--json"])
    assert r.exit_code == 2 and "controller" in r.output


def test_the_scene_and_orca_ctrl_run_are_one_path():
    """``scene wire-track`` and ``run --scene wire-track`` on the default configuration run the
    same protocol through the same service: the same metrics, bit for bit, but for the last
    cycle's energy (the scene records one closing tick for it, the run ends with the protocol)."""
    from orca_ctrl.config import load_config
    from orca_ctrl.loop import run_service
    from orca_ctrl.protocols import make_protocol

    scene = run_wire_track({}).metrics
    cfg = load_config(None, {"loop": {"pace": "fast"}, "telemetry": {"enabled": False}, "logging": {"enabled": False}})
    run = run_service(cfg, protocol=make_protocol("wire-track"), install_signals=False)
    assert run["ticks"] == 12000 and run["scene"] == "wire-track"
    got = run["metrics"]
    for a, b in zip(scene["cycles"], got["cycles"], strict=True):
        assert a["heating"] == b["heating"] and a["cooling"] == b["cooling"]
        assert (a["T1_max_C"], a["T2_max_C"]) == (b["T1_max_C"], b["T2_max_C"])
    assert [c["energy_J"] for c in scene["cycles"][:-1]] == [c["energy_J"] for c in got["cycles"][:-1]]
    assert scene["cycles"][-1]["energy_J"] > got["cycles"][-1]["energy_J"]  # one more step of the last
    assert {k: v for k, v in scene["estimator"].items() if k != "stats"} == {
        k: v for k, v in got["estimator"].items() if k != "stats"
    }
