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
    assert "started" in [e["kind"] for e in read_events(run)]
