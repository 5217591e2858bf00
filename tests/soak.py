"""The 24 simulated-hour soak: ``orca-ctrl run --pace fast --duration 86400 --json --no-zenoh``
run once as a child process, its memory sampled from /proc while it runs, its run log read
back in full afterwards; the figures go to docs/soak.json (docs/runtime.md quotes them).

    python -m tests.soak --write          # run it, publish docs/soak.json + docs/runtime.md "Soak"
    python -m tests.soak --duration 60    # a short one, printed only

RSS: ``start`` the first sample after the loop's first tick was logged (the run folder's
ticks file appeared), ``peak`` the child's high-water mark (getrusage of the children),
``end`` the last sample; ``growth`` the RSS of the last tenth of the samples over that of
the first tenth (a leak grows with the run, the ring and the preallocated statistics
do not).  ``non_finite_rows``: rows of the log with a NaN or infinite estimate, reference,
measurement or command.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CHECKED = ("T1", "T2", "xi_S", "xi_T", "eps", "R_el", "sigma", "h", "ref", "y", "u")


def _rss_kb(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def scan_log(run_dir: Path) -> dict:
    """Rows, tick continuity and non-finite values of the run log, batch by batch."""
    import numpy as np
    import pyarrow as pa

    rows = bad = 0
    contiguous = True
    with pa.OSFile(str(run_dir / "ticks.arrows"), "rb") as f:
        reader = pa.ipc.open_stream(f)
        names = [c for c in CHECKED if c in reader.schema.names]
        for batch in reader:
            tick = batch.column("tick").to_numpy()
            if len(tick) and (tick[0] != rows or (np.diff(tick) != 1).any()):
                contiguous = False
            ok = np.ones(len(tick), dtype=bool)
            for c in names:
                ok &= np.isfinite(batch.column(c).to_numpy(zero_copy_only=False))
            bad += int((~ok).sum())
            rows += len(tick)
    return {"rows": rows, "ticks_contiguous": contiguous, "non_finite_rows": bad, "columns_checked": names}


def soak(duration_s: float, log_parent: Path, sample_s: float = 0.5) -> dict:
    cmd = [
        sys.executable,
        "-m",
        "orca_ctrl",
        "run",
        "--pace",
        "fast",
        "--duration",
        f"{duration_s:g}",
        "--json",
        "--no-zenoh",
        "--log",
        str(log_parent),
    ]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    t0 = time.perf_counter()
    child = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT, env=env)
    samples: list[tuple[float, int]] = []
    started = None
    while child.poll() is None:
        kb = _rss_kb(child.pid)
        if started is None and any(log_parent.glob("*/ticks.arrows")):
            started = time.perf_counter() - t0
        if kb is not None and started is not None:
            samples.append((time.perf_counter() - t0, kb))
        time.sleep(sample_s)
    out, err = child.communicate()
    wall = time.perf_counter() - t0
    peak_kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    summary = json.loads(out)
    tenth = max(len(samples) // 10, 1)
    first = sum(kb for _, kb in samples[:tenth]) / tenth
    last = sum(kb for _, kb in samples[-tenth:]) / tenth
    run_dir = Path(summary["log_path"])
    log = scan_log(run_dir)
    full = json.loads((run_dir / "summary.json").read_text())  # the service's own figures
    return {
        "command": f"orca-ctrl run --pace fast --duration {duration_s:g} --json --no-zenoh --log DIR",
        "exit": child.returncode,
        "duration_s": duration_s,
        "wall_s": round(wall, 1),
        "loop_wall_s": round(full["wall_s"], 1),
        "realtime_factor": round(full["realtime_factor"], 1),
        "ticks": summary["ticks"],
        "missed_deadlines": summary["missed_deadlines"],
        "faults": summary["faults"],
        "safe_state": summary["safe_state"],
        "rss_MB": {
            "start": round(samples[0][1] / 1024, 1) if samples else None,
            "peak": round(peak_kb / 1024, 1),
            "end": round(samples[-1][1] / 1024, 1) if samples else None,
            "first_tenth_mean": round(first / 1024, 1),
            "last_tenth_mean": round(last / 1024, 1),
            "growth": round(last / first, 4) if first else None,
            "samples": len(samples),
            "sample_s": sample_s,
        },
        "log": {
            **log,
            "log_rows": full.get("log_rows"),
            "dropped_log": full.get("dropped_log"),
            "log_failed": full.get("log_failed"),
        },
        "tracebacks": err.count("Traceback"),
    }


SOAK_JSON = ROOT / "docs" / "soak.json"
RUNTIME_MD = ROOT / "docs" / "runtime.md"
BEGIN, END = "<!-- soak:begin (python -m tests.soak --write) -->", "<!-- soak:end -->"


def soak_text(res: dict) -> str:
    """The figures docs/runtime.md quotes, from the soak's JSON."""
    r, log = res["rss_MB"], res["log"]
    faults = (
        "; ".join(f"{f['fault']} at t = {f['t']:.1f} s (tick {f['tick']}): {f['detail']}" for f in res["faults"])
        or "none"
    )
    return "\n".join(
        [
            "| figure | value |",
            "|---|---|",
            f"| command | `{res['command']}` |",
            f"| simulated time | {res['duration_s']:g} s ({res['duration_s'] / 3600:g} h) |",
            f"| ticks | {res['ticks']} |",
            f"| wall time | {res['wall_s']:g} s (the ticks: {res['loop_wall_s']:g} s, {res['realtime_factor']:g}x real time) |",
            f"| exit status | {res['exit']} |",
            f"| faults | {faults}; safe state reached: {str(res['safe_state']['reached']).lower()} |",
            f"| missed deadlines | {res['missed_deadlines']} |",
            f"| RSS start / peak / end | {r['start']:g} / {r['peak']:g} / {r['end']:g} MB |",
            (
                f"| RSS mean, first / last tenth of the run | {r['first_tenth_mean']:g} / {r['last_tenth_mean']:g} MB "
                f"(ratio {r['growth']:g}; {r['samples']} samples every {r['sample_s']:g} s) |"
            ),
            (
                f"| run log | {log['rows']} rows read back, ticks contiguous: {str(log['ticks_contiguous']).lower()}, "
                f"dropped {log['dropped_log']}, write failure: {log['log_failed'] or 'none'} |"
            ),
            f"| rows with a NaN or infinite value | {log['non_finite_rows']} (columns {', '.join(log['columns_checked'])}) |",
            f"| tracebacks on stderr | {res['tracebacks']} |",
        ]
    )


def publish(res: dict) -> None:
    SOAK_JSON.write_text(json.dumps(res, indent=2) + "\n")
    text = RUNTIME_MD.read_text()
    head, rest = text.split(BEGIN, 1)
    RUNTIME_MD.write_text(head + BEGIN + "\n" + soak_text(res) + "\n" + END + rest.split(END, 1)[1])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=86400.0)
    ap.add_argument("--out", default=None, help="write the JSON here (default: print only)")
    ap.add_argument("--write", action="store_true", help="publish docs/soak.json and docs/runtime.md's figures")
    ap.add_argument("--publish", default=None, metavar="JSON", help="publish an earlier run's JSON (no run)")
    a = ap.parse_args(argv)
    if a.publish:
        res = json.loads(Path(a.publish).read_text())
    else:
        with tempfile.TemporaryDirectory(prefix="orca-soak-") as d:
            res = soak(a.duration, Path(d))  # the run folder (GBs for 24 h) goes with it
    if a.out:
        Path(a.out).write_text(json.dumps(res, indent=2) + "\n")
    if a.write or a.publish:
        publish(res)
    print(json.dumps(res, indent=2))
    return 0 if res["exit"] == 0 and not res["faults"] and res["log"]["non_finite_rows"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
