"""A run that cannot record is a fault: with the file size limited (as a full disk or a quota
would stop it) the service takes the safe state, ends the run, exits 1 and still prints its
JSON summary, and every row of the batches written before the failure is readable."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from orca_ctrl.runtime.runlog import read_events, read_ticks

ROOT = Path(__file__).resolve().parents[1]
CHILD = textwrap.dedent("""
    import resource, signal, sys
    limit = int(sys.argv[2])
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)       # a write past the limit fails (EFBIG)
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    from orca_ctrl.cli import app
    sys.argv = ["orca-ctrl", "run", "--pace", sys.argv[3], "--duration", sys.argv[4], "--no-zenoh", "--json",
                "--log", sys.argv[1]]
    app()
""")


# bytes a file may grow to: a few of the fast pace's ~1.2 MB batches (drained inline by the
# loop), or of the real-time writer thread's ~30 kB half-second batches
@pytest.mark.timeout(120)
@pytest.mark.parametrize("pace, LIMIT, duration", [("fast", 3_000_000, 120), ("realtime", 100_000, 8)])
def test_a_log_that_cannot_be_written_is_a_fault_with_the_rows_before_it_kept(tmp_path, pace, LIMIT, duration):
    r = subprocess.run(
        [sys.executable, "-c", CHILD, str(tmp_path), str(LIMIT), pace, str(duration)],
        capture_output=True,
        text=True,
        timeout=110,
        cwd=ROOT,
    )
    assert r.returncode == 1, r.stderr
    assert "Traceback" not in r.stderr
    out = json.loads(r.stdout)  # exactly one JSON object, still printed
    assert [f["fault"] for f in out["faults"]] == ["log_write_failed"]
    f = out["faults"][0]
    assert "cannot record" in f["detail"] and "File too large" in f["detail"]
    assert out["safe_state"] == {"reached": True, "ticks_after_detection": 0}
    assert out["ticks"] < duration * 200 - 100  # the run ended at the failure
    run = Path(out["log_path"])
    summary = json.loads((run / "summary.json").read_text())
    assert summary["log_failed"] and summary["stop_reason"] == "fault"
    # nothing recorded before the failure is lost: every acknowledged row reads back, in order
    tab = read_ticks(run)
    assert tab.num_rows == summary["log_rows"] > 0
    assert (tab.column("tick").to_numpy() == range(summary["log_rows"])).all()
    assert f["tick"] >= summary["log_rows"]
    assert (run / "ticks.arrows").stat().st_size <= LIMIT
    # the rows the loop produced after the failure are counted, not silently gone
    assert summary["log_rows"] + summary["log_rows_lost"] + summary["dropped_log"] == out["ticks"]
    assert summary["log_rows_lost"] > 0
    assert "started" in [e["kind"] for e in read_events(run)]


# the disk fills after the last tick: the run log meets it only at its close (the final flush
# of the queued rows, the end-of-stream marker, the last events)
CLOSE_CHILD = textwrap.dedent("""
    import sys
    from orca_ctrl.runtime.injection import fill_disk
    from orca_ctrl.runtime.loop import ControlLoop
    from orca_ctrl.cli import app
    log_dir, which, pace, duration, config, rig, when = sys.argv[1:8]
    run = ControlLoop.run

    def run_then_fill_disk(self, duration_s):
        out = run(self, duration_s)
        for c in self.backpressure:
            if getattr(c, "path", None) is None:
                continue
            fill_disk(c.dir / which)
            if when == "flush":
                c.flush()  # the writer's flush meets it after the last tick, before the close
        self.events.emit("notice", self.t, message="the disk is full")  # an event queued at close
        return out

    ControlLoop.run = run_then_fill_disk
    sys.argv = ["orca-ctrl", "run", "--pace", pace, "--duration", duration, "--no-zenoh", "--json",
                "--log", log_dir, "--config", config, "--rig", rig]
    app()
""")


@pytest.mark.timeout(120)
@pytest.mark.parametrize(
    "rig, pace, compiled, which, duration, when",
    [
        ("sim", "fast", True, "ticks.arrows", 60, "close"),
        ("sim", "fast", False, "ticks.arrows", 30, "close"),
        ("sim", "realtime", True, "ticks.arrows", 3, "close"),
        ("sim", "realtime", False, "events.jsonl", 3, "close"),
        ("sim", "fast", True, "events.jsonl", 60, "close"),
        ("hil", "realtime", False, "ticks.arrows", 3, "close"),  # instruments: stage by stage
        ("sim", "realtime", True, "ticks.arrows", 3, "flush"),
    ],
)
def test_a_log_that_fails_only_at_its_close_is_a_fault(tmp_path, rig, pace, compiled, which, duration, when):
    conf = tmp_path / "orca.toml"
    conf.write_text(f"[loop]\ncompiled_tick = {str(compiled).lower()}\n")
    r = subprocess.run(
        [sys.executable, "-c", CLOSE_CHILD, str(tmp_path / "runs"), which, pace, str(duration), str(conf), rig, when],
        capture_output=True,
        text=True,
        timeout=110,
        cwd=ROOT,
    )
    assert r.returncode == 1, r.stderr
    assert "Traceback" not in r.stderr
    out = json.loads(r.stdout)
    assert [f["fault"] for f in out["faults"]] == ["log_write_failed"]
    f = out["faults"][0]
    # found by the close, or by a flush after the last tick: too late for the loop to take it (in
    # real time the writer thread's own flush may find it between the loop's exit and the close)
    found = ("at close: ", "OSError: ") if pace == "realtime" else ("at close: " if when == "close" else "OSError: ",)
    assert any(f"cannot record ({w}" in f["detail"] for w in found), f
    assert "No space left on device" in f["detail"], f
    # the output went off at the loop's exit, before the close found the failure
    assert out["safe_state"] == {"reached": True, "ticks_after_detection": 0}
    assert f["tick"] == out["ticks"]
    run = Path(out["log_path"])
    summary = json.loads((run / "summary.json").read_text())
    assert summary["faults"] == out["faults"] and summary["stop_reason"] == "duration reached"
    assert summary["tick"] == ("compiled" if compiled else "stages")
    if pace == "fast":  # in real time the writer thread's flush may be the one that finds it
        assert summary["log_failed"].startswith("at close: ") == (when == "close")
    assert "No space left on device" in summary["log_failed"]
    if rig == "hil":  # the instrument's own word that its output is off
        assert out["rig"]["output_off_confirmed"] is True
    # every row is written or counted lost, and every written one reads back in order
    assert summary["log_rows"] + summary["log_rows_lost"] + summary["dropped_log"] == out["ticks"] > 0
    tab = read_ticks(run)
    assert tab.num_rows == summary["log_rows"] > 0
    assert (tab.column("tick").to_numpy() == range(summary["log_rows"])).all()
    kinds = [e["kind"] for e in read_events(run)]
    assert "started" in kinds
    if which == "events.jsonl":
        assert summary["log_rows_lost"] == 0 and summary["log_events_lost"] >= 1  # the notice, the fault
        assert "fault" not in kinds
    else:
        assert summary["log_events_lost"] >= 0


# the run folder moved away mid-run and a file put in its place (a stick pulled and another
# mounted, a cleanup script): the open files record on, the summary cannot be written
MOVE_CHILD = textwrap.dedent("""
    import os, sys, threading, time
    from pathlib import Path
    from orca_ctrl.cli import app
    log_dir = Path(sys.argv[1])

    def move_the_folder():
        while True:
            found = [p for p in log_dir.glob("*/ticks.arrows") if p.stat().st_size > 0]
            if found:
                break
            time.sleep(0.02)
        run = found[0].parent
        run.rename(log_dir / "moved")
        run.write_text("not a folder")

    threading.Thread(target=move_the_folder, daemon=True).start()
    sys.argv = ["orca-ctrl", "run", "--duration", "3", "--no-zenoh", "--json", "--log", str(log_dir)]
    app()
""")


@pytest.mark.timeout(120)
def test_a_log_folder_that_becomes_unwritable_mid_run_is_a_fault_at_close(tmp_path):
    runs = tmp_path / "runs"
    runs.mkdir()
    r = subprocess.run(
        [sys.executable, "-c", MOVE_CHILD, str(runs)], capture_output=True, text=True, timeout=110, cwd=ROOT
    )
    assert r.returncode == 1, r.stderr
    assert "Traceback" not in r.stderr
    out = json.loads(r.stdout)
    assert [f["fault"] for f in out["faults"]] == ["log_write_failed"]
    assert "at close: summary.json not written: NotADirectoryError" in out["faults"][0]["detail"]
    assert out["safe_state"] == {"reached": True, "ticks_after_detection": 0}
    moved = runs / "moved"
    assert not (moved / "summary.json").exists()
    tab = read_ticks(moved)  # every tick recorded through the files opened before the move
    assert tab.num_rows == out["ticks"] > 0
    assert [e["kind"] for e in read_events(moved)][-1] == "stopped"
