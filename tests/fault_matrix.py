"""The fault matrix: every fault kind on every rig where it applies, through the real CLI.

    python -m tests.fault_matrix            # run it, print the table
    python -m tests.fault_matrix --write    # and publish it: docs/fault-matrix.json + docs/faults.md

Each case is one ``orca-ctrl run --rig R --inject KIND@T --json --no-zenoh --log DIR`` child
process (the sim rig in the fast pace; the HIL rig in real time, one case at a time, every
limit generous but the one under test -- ``hil_config`` -- so that a loaded host cannot
cause another fault first).  What is recorded, all read back from the run rather than
assumed:

- the fault event of the run log (events.jsonl): its fault and whether its detail names the
  true cause (CAUSES); where the run log itself failed, it records nothing after the failure,
  and the fault is the one the JSON summary (and summary.json) reports;
- ticks from the injection to detection (the inject event's tick to the fault's) and from
  detection to output off (the summary's ``ticks_after_detection``, and the first row of the
  run log at or after the fault tick that records the output disarmed at zero);
- the exit status, ``safe_state`` of the JSON summary;
- the run log intact up to the fault: its rows read back, ticks 0.. without a gap, past the
  fault tick (a failed log: every row it acknowledged before the failure);
- on the HIL rig, whether the supply confirmed its output off (``rig.output_off_confirmed``
  of the JSON summary, after the stop).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

if __package__:  # python -m tests.fault_matrix
    from tests.helpers import GENEROUS_SAFETY
else:  # imported by the suite, tests/ on the path
    from helpers import GENEROUS_SAFETY

ROOT = Path(__file__).resolve().parents[1]
MATRIX_JSON = ROOT / "docs" / "fault-matrix.json"
FAULTS_MD = ROOT / "docs" / "faults.md"
BEGIN, END = "<!-- fault-matrix:begin (python -m tests.fault_matrix --write) -->", "<!-- fault-matrix:end -->"

INJECT_AT_S = {"sim": 0.5, "hil": 0.75}  # hil: past the start-up's first log flush and supply polls
# hil: 1.25 s after the injection, for the slowest detection (the log writer's next 0.5 s
# flush, a supply silent for 0.5 s) on a loaded host, and the rows after it
DURATION_S = {"sim": 2.0, "hil": 2.0}

# The HIL rig runs in real time on a shared host.  Every limit but the one under test is
# generous (tests/helpers.py GENEROUS_SAFETY, a supply reply timeout and readback gap of
# 2 s, the V/I window 5 s), so a host that starves the process for a while causes no other
# fault first; the kind's own limit stays tight (a host stall is then 1.25 x 0.3 s, a deadline
# streak 30 missed deadlines, a frozen reading 0.2 s old, a supply without readback 0.5 s,
# an open or shorted wire the V/I window's default 0.25 s).
HIL_GENEROUS = {**GENEROUS_SAFETY, "vi_window_s": 5.0}
HIL_SUPPLY_TIMEOUT_S = 2.0
HIL_UNDER_TEST = {
    "host_stall": {"max_tick_gap_s": 0.3},
    "deadline": {"missed_deadline_streak": 30},
    "loadcell_stale": {"stale_s": 0.2},
    "open_wire": {"vi_window_s": 0.25},
    "shorted_wire": {"vi_window_s": 0.25},
}
SUPPLY_KINDS = ("supply_timeout", "supply_garbage", "supply_disconnect", "supply_trip", "supply_trip_ovp")
# the supply cannot confirm its output off: it does not answer, answers garbage, is gone
OFF_UNCONFIRMABLE = ("supply_timeout", "supply_garbage", "supply_disconnect")


def hil_config(kind: str) -> str:
    """The configuration file of a HIL case: generous limits but the kind's own."""
    safety = {**HIL_GENEROUS, **HIL_UNDER_TEST.get(kind, {})}
    timeout = 0.5 if kind in SUPPLY_KINDS else HIL_SUPPLY_TIMEOUT_S
    return f"[rig]\nsupply_timeout_s = {timeout}\n[safety]\n" + "".join(f"{k} = {v}\n" for k, v in safety.items())


# aliases of kinds listed under their own names (sim: nan, stale; hil: nan, stale)
ALIASES = ("nan", "stale")

# kind -> (the fault the event names, words its detail must hold); per rig where they differ
CAUSES = {
    "host_stall": ("host_stall", "host stall"),
    "log_write_failure": ("log_write_failed", "No space left on device"),
    "estimator_divergence": ("estimator_diverged", "divergence"),
    "overtemp": ("overtemp_T1", "estimated T1"),
    "deadline": ("deadline_streak", "missed deadlines in a row"),
    "reading_nan": ("invalid_reading", "strain=nan"),
    "reading_spike": ("invalid_reading", "strain=1."),
    "reading_stale": ("stale", "sample age"),
    "loadcell_stale": ("stale", "sample age"),
    "open_wire": ("implausible_vi", "open wire"),
    "shorted_wire": ("implausible_vi", "shorted wire"),
    "rigfault": ("rig_fault", "injected"),
    "supply_timeout": ("rig_fault", "reply to"),
    "supply_garbage": ("rig_fault", "reply"),
    "supply_disconnect": ("rig_fault", "supply"),
    "supply_trip": ("rig_fault", "OCP trip"),
    "supply_trip_ovp": ("rig_fault", "OVP trip"),
}


def cases() -> list[tuple[str, str]]:
    """(rig, kind): every kind --inject accepts on each rig, aliases aside."""
    from orca_ctrl.runtime.injection import kinds_for

    return [(rig, k) for rig in ("sim", "hil") for k in kinds_for(rig) if k not in ALIASES]


def run_case(rig: str, kind: str, workdir: Path) -> dict:
    import numpy as np

    from orca_ctrl.runtime.runlog import read_events, read_ticks

    d = Path(tempfile.mkdtemp(prefix=f"{rig}-{kind}-", dir=workdir))
    cmd = [
        sys.executable,
        "-m",
        "orca_ctrl",
        "run",
        "--rig",
        rig,
        "--inject",
        f"{kind}@{INJECT_AT_S[rig]:g}",
        "--duration",
        f"{DURATION_S[rig]:g}",
        "--json",
        "--no-zenoh",
        "--log",
        str(d),
    ]
    if rig == "sim":
        cmd += ["--pace", "fast"]
    else:
        conf = d / "hil.toml"
        conf.write_text(hil_config(kind))
        cmd += ["--config", str(conf)]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    r = subprocess.run(cmd, check=False, capture_output=True, text=True, timeout=240, cwd=ROOT, env=env)
    row = {"rig": rig, "kind": kind, "exit": r.returncode}
    try:
        out = json.loads(r.stdout)
    except json.JSONDecodeError:
        row["error"] = f"no JSON summary: {r.stderr[-800:]}"
        return row
    run = Path(out["log_path"])
    events = read_events(run)
    faults = [e for e in events if e["kind"] == "fault"]
    inject = [e for e in events if e["kind"] == "inject"]
    want, words = CAUSES[kind]
    f = faults[0] if faults else {}
    source = "log"
    if kind == "log_write_failure" and not f and out["faults"]:
        # a run log that cannot write records no more events: its fault is the summary's
        f, source = out["faults"][0], "summary"
    row.update(
        {
            "fault": f.get("fault"),
            "fault_event_in": source,
            "detail": f.get("detail"),
            "cause_named": f.get("fault") == want and words in (f.get("detail") or ""),
            "faults": len(out["faults"]),
            "safe_state": out.get("safe_state"),
            "tracebacks": r.stderr.count("Traceback"),
        }
    )
    fault_tick = f.get("tick")
    ss = out.get("safe_state") or {}
    row["ticks_detect_to_off"] = ss.get("ticks_after_detection")
    # the run log: rows 0.. in order, the output recorded off from the fault tick
    tab = read_ticks(run)
    ticks = tab.column("tick").to_numpy()
    # the injection fires at the start of the first tick at or after its time (real time skips
    # ticks: counted from the log's times, not the rate); a failed log lost its inject event
    t_col = tab.column("t").to_numpy()
    inject_tick = (
        int(ticks[np.searchsorted(t_col, inject[0]["t"])])
        if inject and len(t_col) and inject[0]["t"] <= t_col[-1]
        else None
    )
    row["ticks_inject_to_detect"] = (
        (fault_tick - inject_tick) if fault_tick is not None and inject_tick is not None else None
    )
    n = len(ticks)
    summary = json.loads((run / "summary.json").read_text())
    contiguous = bool((ticks == np.arange(n)).all())
    if kind == "log_write_failure":
        intact = contiguous and n == summary["log_rows"] > 0 and fault_tick is not None and fault_tick >= n
        off_in_log = None  # the rows after the failure cannot be recorded
    else:
        intact = contiguous and fault_tick is not None and n > fault_tick
        off_in_log = None
        if intact:
            armed, u = tab.column("armed").to_numpy(), tab.column("u").to_numpy()
            later = np.nonzero((armed[fault_tick:] == 0.0) & (u[fault_tick:] == 0.0))[0]
            off_in_log = int(later[0]) if len(later) else None
    row["log_rows"] = n
    row["log_intact"] = intact
    row["ticks_detect_to_off_in_log"] = off_in_log
    if rig != "sim":
        rb = out.get("rig") or {}
        row["output_off_confirmed"] = rb.get("output_off_confirmed")
    return row


def run_matrix(workers: int = 2, only: list[tuple[str, str]] | None = None) -> list[dict]:
    """Every case (or those in ``only``): the sim rig's ``workers`` child processes at a time
    (the first alone: it may fill the numba cache, which the others then load), then the HIL
    rig's one at a time -- beside another child (its start-up imports and loads compiled
    kernels) a real-time run on two shared cores was starved for up to 2 s, long enough for
    a natural host stall, supply readback gap or a log flush after the end to come first."""
    todo = [c for c in cases() if only is None or c in only]
    sim = [c for c in todo if c[0] == "sim"]
    rows = []
    with tempfile.TemporaryDirectory(prefix="orca-faults-") as d:
        work = Path(d)
        if sim:
            rows.append(run_case(*sim[0], work))
            with ThreadPoolExecutor(workers) as ex:
                rows += list(ex.map(lambda c: run_case(*c, work), sim[1:]))
        rows += [run_case(*c, work) for c in todo if c[0] != "sim"]
    return rows


def must_show(row: dict) -> list[str]:
    """What a row fails of: output off within 2 ticks of detection, safe_state reached,
    exit 1, the true cause in the fault event, the log intact up to the fault."""
    bad = []
    if row.get("error"):
        return [row["error"]]
    if row["exit"] != 1:
        bad.append(f"exit {row['exit']}")
    if not (row["safe_state"] or {}).get("reached"):
        bad.append(f"safe_state {row['safe_state']}")
    off = row["ticks_detect_to_off"]
    if off is None or off > 2:
        bad.append(f"ticks to output off {off}")
    if row["ticks_detect_to_off_in_log"] is not None and row["ticks_detect_to_off_in_log"] > 2:
        bad.append(f"the log shows the output off {row['ticks_detect_to_off_in_log']} ticks after detection")
    if not row["cause_named"]:
        bad.append(f"cause {row['fault']}: {row['detail']}")
    if not row["log_intact"]:
        bad.append(f"log not intact ({row['log_rows']} rows)")
    if row["tracebacks"]:
        bad.append("traceback on stderr")
    if row["rig"] == "hil":
        # the supply's own word on its output: confirmed off, except where it cannot answer --
        # there the run says so (a run that claimed it would be lying)
        want = row["kind"] not in OFF_UNCONFIRMABLE
        if row.get("output_off_confirmed") is not want:
            bad.append(f"output_off_confirmed {row.get('output_off_confirmed')} (expected {want})")
    return bad


# what must come out the same in every run of the matrix (the sim rig's fast pace is
# deterministic: all of it; the HIL rig's real time moves the fault's tick)
STABLE = (
    "rig",
    "kind",
    "exit",
    "fault",
    "fault_event_in",
    "cause_named",
    "safe_state",
    "ticks_detect_to_off",
    "ticks_detect_to_off_in_log",
    "log_intact",
    "faults",
    "tracebacks",
)
STABLE_SIM = STABLE + ("ticks_inject_to_detect", "log_rows")
STABLE_HIL = STABLE + ("output_off_confirmed",)


def stable(row: dict) -> dict:
    return {k: row.get(k) for k in (STABLE_SIM if row["rig"] == "sim" else STABLE_HIL)}


def _n(v) -> str:
    return "—" if v is None else str(v)


def _yn(v) -> str:
    return "—" if v is None else ("yes" if v else "no")


def table(rows: list[dict]) -> str:
    """The markdown table docs/faults.md shows."""
    from orca_ctrl.runtime.injection import LOOP_FAULTS

    head = (
        "| rig | kind | injected by | fault event | cause named | ticks inject→detect | ticks detect→off "
        "(summary / log) | exit | safe_state | supply off confirmed | log intact (rows) |"
    )
    lines = [head, "|" + "---|" * 11]
    for r in rows:
        ss = r["safe_state"] or {}
        log_off = r["ticks_detect_to_off_in_log"]
        lines.append(
            f"| {r['rig']} | `{r['kind']}` | {'loop' if r['kind'] in LOOP_FAULTS else 'rig'} | `{r['fault']}`"
            f"{' (summary)' if r.get('fault_event_in') == 'summary' else ''} | "
            f'{_yn(r["cause_named"])}: "{CAUSES[r["kind"]][1]}" | {_n(r["ticks_inject_to_detect"])} | '
            f"{r['ticks_detect_to_off']} / {'—' if log_off is None else log_off} | {r['exit']} | "
            f"reached: {str(ss.get('reached')).lower()} | {_yn(r.get('output_off_confirmed'))} | "
            f"{_yn(r['log_intact'])} ({r['log_rows']}) |"
        )
    return "\n".join(lines)


def docs_section(text: str) -> str:
    return text.split(BEGIN, 1)[1].split(END, 1)[0].strip()


def publish(rows: list[dict]) -> None:
    MATRIX_JSON.write_text(json.dumps(rows, indent=1) + "\n")
    text = FAULTS_MD.read_text()
    head, rest = text.split(BEGIN, 1)
    FAULTS_MD.write_text(head + BEGIN + "\n" + table(rows) + "\n" + END + rest.split(END, 1)[1])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="the fault matrix (docs/faults.md)")
    ap.add_argument("--write", action="store_true", help="publish docs/fault-matrix.json and the docs table")
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args(argv)
    rows = run_matrix(a.workers)
    print(table(rows))
    failed = {f"{r['rig']}/{r['kind']}": must_show(r) for r in rows if must_show(r)}
    for k, v in failed.items():
        print(f"FAILED {k}: {'; '.join(v)}", file=sys.stderr)
    if a.write:
        publish(rows)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
