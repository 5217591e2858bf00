"""Run folder: contents, readability by pyarrow/polars-style readers, and crash safety under SIGKILL."""

import json
import signal
import subprocess
import sys
import time
import tomllib
from collections import deque
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest

from orca_ctrl.config import OrcaConfig, to_json, to_toml
from orca_ctrl.loop import COL, COLUMNS, RecordRing
from orca_ctrl.runlog import RunLog, make_run_dir, read_events, read_ticks
from orca_ctrl.runtime.injection import fill_disk

ROOT = Path(__file__).resolve().parents[1]


def fill(ring, n, start=0):
    for k in range(start, start + n):
        row = ring.buf[ring.written % ring.capacity]
        row[:] = k
        row[COL["tick"]] = k
        row[COL["t"]] = k * 0.005
        ring.written += 1


def test_run_folder_contents_and_round_trip(tmp_path):
    ring = RecordRing(256)
    events = deque()
    d = make_run_dir(tmp_path, "sim")
    assert d.name.endswith("-sim")
    cfg = OrcaConfig()
    log = RunLog(d, ring, events, flush_s=0.2)
    log.write_static(to_toml(cfg), to_json(cfg))
    log.start()
    fill(ring, 100)
    events.append({"kind": "started", "t": 0.0})
    time.sleep(0.5)
    fill(ring, 50, 100)
    events.append({"kind": "stopped", "t": 0.75, "x": np.float64(1.5)})
    log.close({"ticks": 150})
    tab = read_ticks(d)
    assert tab.column_names == list(COLUMNS)
    assert tab.num_rows == 150 and log.batches >= 2
    assert tab.column("tick").to_pylist() == list(range(150))
    assert tab.schema.field("tick").type == pa.int64() and tab.schema.field("u").type == pa.float64()
    # the plain pyarrow stream reader reads it too (what pandas/polars use underneath)
    with pa.OSFile(str(d / "ticks.arrows")) as f:
        assert pa.ipc.open_stream(f).read_all().num_rows == 150
    assert [e["kind"] for e in read_events(d)] == ["started", "stopped"]
    assert OrcaConfig.model_validate(tomllib.loads((d / "config.toml").read_text())) == cfg
    v = json.loads((d / "versions.json").read_text())
    assert {"python", "numpy", "numba", "zenoh", "pyarrow", "orca-ctrl"} <= set(v)
    assert json.loads((d / "summary.json").read_text())["log_rows"] == 150


def test_lagging_writer_drops_oldest_and_counts(tmp_path):
    ring = RecordRing(64)
    log = RunLog(make_run_dir(tmp_path, "x"), ring, deque(), flush_s=1.0, queue_size=32)
    fill(ring, 100)  # nobody drained: only the newest 32 survive
    log.flush()
    log.close()
    tab = read_ticks(log.dir)
    assert tab.column("tick").to_pylist() == list(range(68, 100))
    assert log.dropped == 68


def test_flush_interval_is_validated(tmp_path):
    with pytest.raises(ValueError, match="flush_s"):
        RunLog(tmp_path, RecordRing(16), deque(), flush_s=2.0)


def test_sigkill_loses_at_most_about_one_second(tmp_path):
    conf = tmp_path / "standin.toml"  # the loop and log under test, not the EKF
    conf.write_text('[estimator]\nkind = "passthrough"\n[controller]\nkind = "pi"\n')
    cmd = [
        sys.executable,
        "-m",
        "orca_ctrl",
        "run",
        "--duration",
        "0",
        "--no-zenoh",
        "--json",
        "--log",
        str(tmp_path / "runs"),
        "--config",
        str(conf),
    ]
    p = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 60
        ticks = None
        while time.monotonic() < deadline and ticks is None:
            found = list(tmp_path.glob("runs/*/ticks.arrows"))
            if found and found[0].stat().st_size > 30_000:
                ticks = found[0]
            time.sleep(0.05)
        assert ticks is not None, "the run never started logging"
        time.sleep(2.3)
        kill_wall = time.time()
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=10)
    finally:
        if p.poll() is None:
            p.kill()
        p.stdout.close()
        p.stderr.close()
    assert p.returncode == -signal.SIGKILL
    run_dir = ticks.parent
    tab = read_ticks(run_dir)  # no end-of-stream marker: still readable
    assert ticks.read_bytes()[-8:] != b"\xff\xff\xff\xff\x00\x00\x00\x00"
    started = next(e for e in read_events(run_dir) if e["kind"] == "started")
    t = tab.column("t").to_numpy()
    assert np.all(np.diff(t) > 0)
    run_time_at_kill = kill_wall - started["wall"]
    lost_s = run_time_at_kill - t[-1]
    assert tab.num_rows > 400
    assert -0.05 < lost_s <= 1.1, f"lost {lost_s:.3f} s of ticks"
    # the folder is usable as it is: config and versions were written up front
    assert (run_dir / "config.toml").exists() and (run_dir / "versions.json").exists()


def test_a_disk_that_fills_before_the_close_fails_the_close_and_counts_the_rows_queued(tmp_path):
    ring = RecordRing(256)
    events = deque([{"kind": "started", "t": 0.0}])
    log = RunLog(make_run_dir(tmp_path, "sim"), ring, events, flush_s=1.0)
    failures = []
    log.on_failure = failures.append
    fill(ring, 100)
    log.flush()  # 100 rows recorded
    fill(ring, 60, 100)  # 60 queued when the disk fills
    events.append({"kind": "stopped", "t": 0.8})
    fill_disk(log.path)
    summary = {"ticks": 160}
    log.close(summary)
    assert failures == [log.failed] and log.failed.startswith("at close: ")
    assert "No space left on device" in log.failed
    assert summary["log_failed"] == log.failed
    assert summary["log_rows"] == 100 and summary["log_rows_lost"] == 60 and summary["dropped_log"] == 0
    # the event drained with the failed batch is lost with it, and counted
    assert summary["log_events_lost"] == 1
    assert json.loads((log.dir / "summary.json").read_text())["log_rows_lost"] == 60
    tab = read_ticks(log.dir)  # the rows before the failure read back, in order
    assert tab.column("tick").to_pylist() == list(range(100))
    assert [e["kind"] for e in read_events(log.dir)] == ["started"]


def test_a_close_that_fails_only_on_the_end_of_stream_marker_is_a_failure_with_no_row_lost(tmp_path):
    ring = RecordRing(256)
    log = RunLog(make_run_dir(tmp_path, "sim"), ring, deque(), flush_s=1.0)
    fill(ring, 50)
    log.flush()
    fill_disk(log.path)  # nothing queued: only the end-of-stream marker is left to write
    summary = {"ticks": 50}
    log.close(summary)
    assert summary["log_failed"].startswith("at close: ") and "No space left on device" in summary["log_failed"]
    assert summary["log_rows"] == 50 and summary["log_rows_lost"] == 0
    assert read_ticks(log.dir).num_rows == 50


def test_events_that_cannot_be_written_at_close_fail_the_close(tmp_path):
    ring = RecordRing(256)
    events = deque([{"kind": "started", "t": 0.0}])
    log = RunLog(make_run_dir(tmp_path, "sim"), ring, events, flush_s=1.0)
    fill(ring, 20)
    log.flush()
    fill_disk(log.dir / "events.jsonl")
    events.extend([{"kind": "stopped", "t": 0.1}, {"kind": "notice", "t": 0.1}])
    summary = {"ticks": 20}
    log.close(summary)
    assert summary["log_failed"].startswith("at close: ") and "No space left on device" in summary["log_failed"]
    assert summary["log_rows"] == 20 and summary["log_rows_lost"] == 0 and summary["log_events_lost"] == 2
    assert read_ticks(log.dir).num_rows == 20
    assert [e["kind"] for e in read_events(log.dir)] == ["started"]


def test_a_summary_that_cannot_be_written_fails_the_close(tmp_path):
    ring = RecordRing(16)
    d = make_run_dir(tmp_path, "sim")
    log = RunLog(d, ring, deque(), flush_s=1.0)
    fill(ring, 5)
    (d / "summary.json").mkdir()  # where the summary goes, something it cannot replace
    summary = {"ticks": 5}
    log.close(summary)
    assert summary["log_failed"].startswith("at close: summary.json not written: IsADirectoryError")
    assert summary["log_rows"] == 5 and read_ticks(d).num_rows == 5


def test_a_clean_close_loses_nothing(tmp_path):
    ring = RecordRing(64)
    log = RunLog(make_run_dir(tmp_path, "sim"), ring, deque([{"kind": "started", "t": 0.0}]), flush_s=1.0)
    fill(ring, 30)
    summary = {"ticks": 30}
    log.close(summary)
    assert summary["log_failed"] is None
    assert (summary["log_rows"], summary["log_rows_lost"], summary["log_events_lost"]) == (30, 0, 0)


def test_the_ticks_file_closes_first_and_a_later_events_failure_still_reaches_the_summary(tmp_path):
    ring = RecordRing(64)
    events = deque([{"kind": "started", "t": 0.0}])
    log = RunLog(make_run_dir(tmp_path, "sim"), ring, events, flush_s=1.0)
    fill(ring, 10)
    log.close_ticks()
    assert log.failed is None and read_ticks(log.dir).num_rows == 10  # closed clean: readable now
    fill_disk(log.dir / "events.jsonl")
    events.append({"kind": "fault", "t": 0.05})  # emitted after the ticks file closed
    log.close_events()
    assert log.failed.startswith("at close: ") and "No space left on device" in log.failed
    summary = {"ticks": 10}
    log.close(summary)
    saved = json.loads((log.dir / "summary.json").read_text())
    assert saved["log_failed"] == log.failed and saved["log_events_lost"] == 1 and saved["log_rows_lost"] == 0


def test_the_first_batch_imports_nothing(tmp_path):
    """pyarrow imports parts of numpy on its first conversion (70 ms; 0.3 s beside a real-time
    loop, whose writer thread then held the run's first batch): the run log's set-up makes that
    conversion, so its first batch in a fresh process loads no module."""
    child = (
        "import sys, collections, numpy as np\n"
        "from pathlib import Path\n"
        "from orca_ctrl.loop import RecordRing\n"
        "from orca_ctrl.runlog import RunLog\n"
        "log = RunLog(Path(sys.argv[1]), RecordRing(64), collections.deque())\n"
        "ring = log.ring\n"
        "for k in range(10):\n"
        "    ring.buf[k][:] = k\n"
        "ring.written = 10\n"
        "before = set(sys.modules)\n"
        "log.flush()\n"
        "assert log.rows_written == 10, log.rows_written\n"
        "print(sorted(set(sys.modules) - before))\n"
    )
    r = subprocess.run([sys.executable, "-c", child, str(tmp_path)], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]", r.stdout
