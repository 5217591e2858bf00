"""``orca-ctrl export RUN_DIR --mcap OUT``: a real run folder (fast sim run with an injected
fault) written as MCAP and read back with the ``mcap`` reader: every tick and event, the
configuration and summary, the JSON schemas (and the messages valid against them)."""

import json
import subprocess
import sys
from pathlib import Path

import jsonschema
import numpy as np
import pytest

from orca_ctrl.mcap_export import export_run, read_mcap
from orca_ctrl.runlog import read_events, read_ticks

ROOT = Path(__file__).resolve().parents[1]


def values(msgs, name, sub=None):
    """A field of every message as floats (JSON null, the log's NaN, back to NaN)."""
    return np.array([np.nan if v is None else v for v in ((m[sub] if sub else m)[name] for m in msgs)], dtype=float)


def cli(*args, timeout=180):
    return subprocess.run(
        [sys.executable, "-m", "orca_ctrl", *args],
        check=False,
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
    )


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("runs")
    r = cli(
        "run", "--pace", "fast", "--duration", "3", "--no-zenoh", "--json", "--log", str(tmp), "--inject", "nan@1.5"
    )
    assert r.returncode == 1, r.stderr  # the injected fault: exit 1, run folder complete
    return Path(json.loads(r.stdout)["log_path"])


@pytest.fixture(scope="module")
def exported(run_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("mcap") / "run.mcap"
    r = cli("export", str(run_dir), "--mcap", str(out), "--json")
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout), read_mcap(out)


def test_round_trip_every_tick_and_event(run_dir, exported):
    res, back = exported
    ticks = read_ticks(run_dir)
    events = read_events(run_dir)
    st = back["messages"]["/orca/sim/state"]
    ev = back["messages"]["/orca/sim/event"]
    assert res["ticks"] == len(st) == ticks.num_rows == 600
    assert res["events"] == len(ev) == len(events) > 3
    assert ev == events  # events unchanged, in order
    for name in ("t", "y", "u", "ref", "T1", "sigma", "h", "V", "I"):
        np.testing.assert_array_equal(values(st, name), ticks.column(name).to_numpy())
    for name in ("T1", "sigma", "h", "eps"):
        np.testing.assert_array_equal(values(st, name, "true"), ticks.column("true_" + name).to_numpy())
    assert np.isnan(ticks.column("y").to_numpy()).any()  # the injected NaN readings: null in JSON
    assert [m["tick"] for m in st] == ticks.column("tick").to_pylist()
    # the fault's tick carries its name, the ticks before it none
    fault_ev = next(e for e in events if e["kind"] == "fault")
    assert fault_ev["fault"] == "invalid_reading"
    faulted = [m for m in st if m["fault"] is not None]
    assert faulted and {m["fault"] for m in faulted} == {"invalid_reading"}
    assert all(m["fault"] is None for m in st if m["tick"] < fault_ev["tick"])
    assert st[-1]["armed"] is False and st[0]["armed"] is True


def test_config_summary_metadata_attachment(run_dir, exported):
    _, back = exported
    assert back["messages"]["/orca/sim/config"] == [json.loads((run_dir / "config.json").read_text())]
    assert back["messages"]["/orca/sim/summary"] == [json.loads((run_dir / "summary.json").read_text())]
    assert back["attachments"]["config.toml"] == (run_dir / "config.toml").read_bytes()
    versions = json.loads((run_dir / "versions.json").read_text())
    assert back["metadata"]["versions"]["numpy"] == versions["numpy"]
    assert back["metadata"]["run"]["rig"] == "sim" and back["metadata"]["run"]["time_base_from"] == "started event"


def test_schemas_are_json_schema_and_messages_are_valid_against_them(exported):
    _, back = exported
    assert set(back["schemas"]) == {"orca.state.v1", "orca.event.v1", "orca.config.v1", "orca.summary.v1"}
    assert {enc for enc, _ in back["schemas"].values()} == {"jsonschema"}
    topic_schema = {
        "/orca/sim/state": "orca.state.v1",
        "/orca/sim/event": "orca.event.v1",
        "/orca/sim/config": "orca.config.v1",
        "/orca/sim/summary": "orca.summary.v1",
    }
    for topic, name in topic_schema.items():
        schema = back["schemas"][name][1]
        jsonschema.Draft202012Validator.check_schema(schema)
        v = jsonschema.Draft202012Validator(schema)
        msgs = back["messages"][topic]
        for m in msgs[:: max(1, len(msgs) // 60)]:
            v.validate(m)
    # the state schema is strict: a misspelt or extra field is caught
    v = jsonschema.Draft202012Validator(back["schemas"]["orca.state.v1"][1])
    bad = dict(back["messages"]["/orca/sim/state"][0], T3=1.0)
    assert not v.is_valid(bad)
    bad = dict(back["messages"]["/orca/sim/state"][0], zone="9")
    assert not v.is_valid(bad)


def test_log_times_share_one_timeline_from_the_start(run_dir, exported):
    _, back = exported
    events = read_events(run_dir)
    started = next(e for e in events if e["kind"] == "started")
    base_ns = round((started["wall"] - started["t"]) * 1e9)
    st_times = back["log_times"]["/orca/sim/state"]
    assert st_times == sorted(st_times)
    ts = read_ticks(run_dir).column("t").to_numpy()
    assert [ln - base_ns for ln in st_times] == [round(t * 1e9) for t in ts]  # exact to the ns
    ev_times = back["log_times"]["/orca/sim/event"]
    for e, ln in zip(events, ev_times):
        assert ln - base_ns == round(e["t"] * 1e9)
    assert back["log_times"]["/orca/sim/config"] == [base_ns]
    assert back["log_times"]["/orca/sim/summary"][0] >= st_times[-1]


def test_export_in_every_compression_reads_back_the_same(run_dir, tmp_path):
    counts = {}
    for comp in ("none", "lz4", "zstd"):
        res = export_run(run_dir, tmp_path / f"{comp}.mcap", compression=comp)
        counts[comp] = {k: len(v) for k, v in read_mcap(tmp_path / f"{comp}.mcap")["messages"].items()}
        assert counts[comp] == res["messages"]
    assert counts["none"] == counts["lz4"] == counts["zstd"]


def test_export_bad_input_is_exit_2_naming_the_argument(run_dir, tmp_path):
    r = cli("export", str(tmp_path / "nope"), "--mcap", str(tmp_path / "x.mcap"))
    assert r.returncode == 2 and "RUN_DIR" in r.stderr and "not a folder" in r.stderr
    (tmp_path / "empty").mkdir()
    r = cli("export", str(tmp_path / "empty"), "--mcap", str(tmp_path / "x.mcap"))
    assert r.returncode == 2 and "not a run folder" in r.stderr
    r = cli("export", str(run_dir), "--mcap", str(tmp_path / "x.json"))
    assert r.returncode == 2 and "--mcap" in r.stderr and ".mcap" in r.stderr
    r = cli("export", str(run_dir), "--mcap", str(tmp_path / "x.mcap"), "--compression", "gzip")
    assert r.returncode == 2 and "--compression = 'gzip'" in r.stderr
    assert not (tmp_path / "x.mcap").exists()


def test_messages_are_written_in_log_time_order_ticks_and_events_interleaved(run_dir, exported):
    _, back = exported
    order = back["file_order"]
    times = [ln for _, ln in order]
    assert times == sorted(times)  # one timeline, in the file's order
    topics = [topic for topic, _ in order]
    assert topics[0] == "/orca/sim/config" and topics[-1] == "/orca/sim/summary"
    # the fault event sits among the ticks: after every tick before its time, before the rest
    # (at its own tick's time the event comes first: events are merged ahead on equal times)
    st = back["messages"]["/orca/sim/state"]
    ev = iter(back["messages"]["/orca/sim/event"])
    kinds = [next(ev)["kind"] if topic == "/orca/sim/event" else topic for topic, _ in order]
    i_fault = kinds.index("fault")
    fault = next(e for e in read_events(run_dir) if e["kind"] == "fault")
    ticks_before = kinds[:i_fault].count("/orca/sim/state")
    assert ticks_before == sum(1 for m in st if m["t"] < fault["t"])
    assert 0 < ticks_before < len(st)
