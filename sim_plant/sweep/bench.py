"""Sweep benchmarks: the full thesis grid on 2 and 1 workers, and the accuracy of the
sweep's mesh and step against the 32-cell 5 ms reference.

``python -m sim_plant.sweep.bench grid --out DIR`` and ``... accuracy``; each prints
one JSON object.  Cluster start and compile are timed apart from the sweep itself.
"""

from __future__ import annotations

import argparse
import json
import math
import random
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from .grid import SCENE_GRIDS, thesis_grid
from .runner import Settings, WarmupPlugin, run_batch, run_sweep, start_cluster

REFERENCE = (32, 0.005)
# Temperatures are compared in degC (absolute): a relative error of a temperature
# in degC depends on where zero is.  Energies and times: relative error.
_ABS_METRICS = ("T2_after_activation_C", "T2_after_holding_C", "T2_after_deactivation_C")


def bench_grid(
    workers_list=(2, 1),
    out_dir: str | Path | None = None,
    n_sheath: int | None = None,
    dt: float | None = None,
    limit: int | None = None,
    progress: bool = False,
    repeat: int = 1,
) -> dict[str, Any]:
    """Full thesis grid per worker count (``repeat`` times, alternating), each from an empty
    table.  The load average is recorded: on a shared machine a worker can wait for a core,
    which ``worker_cpu_s`` against ``wall_s * workers`` shows."""
    import os

    kw = {k: v for k, v in (("n_sheath", n_sheath), ("dt", dt)) if v is not None}
    s = Settings(**kw)
    pts = thesis_grid().points()[: limit or None]
    out_dir = Path(out_dir or tempfile.mkdtemp(prefix="orca-sweep-bench-"))
    rows = []
    for _ in range(repeat):
        for w in workers_list:
            out = out_dir / f"bench-{w}w.parquet"
            out.unlink(missing_ok=True)
            load0 = os.getloadavg()[0]
            r = run_sweep(pts, s, out, workers=w, progress=progress)
            rows.append(
                {
                    "workers": w,
                    "runs": r.ran,
                    "failed": r.failed,
                    "wall_s": r.wall_s,
                    "runs_per_s": r.runs_per_s,
                    "cluster_start_s": r.cluster_start_s,
                    "compile_s": r.compile_s,
                    "consolidate_s": r.consolidate_s,
                    "total_s": r.total_s,
                    "worker_cpu_s": r.extra.get("worker_cpu_s"),
                    "batch_size": r.batch_size,
                    "loadavg_1min_before": load0,
                    "loadavg_1min_after": os.getloadavg()[0],
                    "out": str(out),
                }
            )
    by = {}
    for r in rows:  # best of the repeats per worker count
        if r["workers"] not in by or r["wall_s"] < by[r["workers"]]["wall_s"]:
            by[r["workers"]] = r
    scaling = (by[1]["wall_s"] / by[2]["wall_s"]) if 1 in by and 2 in by else None
    return {
        "n_sheath": s.n_sheath,
        "dt_s": s.dt,
        "runs": len(pts),
        "cpus": os.cpu_count(),
        "repeat": repeat,
        "rows": rows,
        "best": {
            w: {k: r[k] for k in ("wall_s", "runs_per_s", "cluster_start_s", "compile_s", "worker_cpu_s")}
            for w, r in by.items()
        },
        "speedup_2_over_1": scaling,
        "efficiency_2": scaling / 2 if scaling else None,
    }


def sample_points(n: int, seed: int = 0) -> list[dict[str, float]]:
    pts = thesis_grid().points()
    return random.Random(seed).sample(pts, n)


def accuracy(
    n_points: int = 150,
    candidates=((32, 0.01), (32, 0.02), (24, 0.02), (16, 0.02), (8, 0.02), (32, 0.04)),
    seed: int = 0,
    workers: int = 2,
) -> dict[str, Any]:
    """Metric errors of cheaper (n_sheath, dt) against the 32-cell 5 ms reference on a
    random sample of thesis grid points, and each setting's cost per run."""
    from distributed import Client

    pts = sample_points(n_points, seed)
    for i, p in enumerate(pts):
        p["run_id"] = str(i)
    metrics = SCENE_GRIDS["wire-cycle"].metrics
    results, cpu = {}, {}
    with start_cluster(workers) as cluster, Client(cluster) as client:
        for ns, dt in (REFERENCE, *candidates):
            s = Settings(n_sheath=ns, dt=dt)
            client.register_plugin(WarmupPlugin(s), name=f"warm-{ns}-{dt}")
            chunks = [pts[i :: workers * 4] for i in range(workers * 4)]
            cpu0 = client.run(time.process_time)
            rows = [r for f in client.map(run_batch, chunks, s=s, pure=False) for r in f.result()]
            cpu1 = client.run(time.process_time)
            results[(ns, dt)] = {r["run_id"]: r for r in rows}
            cpu[(ns, dt)] = sum(cpu1[w] - cpu0[w] for w in cpu1) / len(pts)
    ref = results[REFERENCE]
    ref_cost = statistics.fmean(r["wall_s"] for r in ref.values())
    table = []
    for (ns, dt), rows in results.items():
        entry = {
            "n_sheath": ns,
            "dt_s": dt,
            "cost_ms_per_run": 1e3 * statistics.fmean(r["wall_s"] for r in rows.values()),
            "failed": sum(r["error"] is not None for r in rows.values()),
        }
        # CPU time per run is the cost to compare: wall time inflates when the machine is shared.
        entry["cpu_ms_per_run"] = 1e3 * cpu[(ns, dt)]
        entry["speedup_vs_reference"] = cpu[REFERENCE] / cpu[(ns, dt)]
        entry["wall_speedup_vs_reference"] = ref_cost / (entry["cost_ms_per_run"] / 1e3)
        for m in metrics:
            errs, worst, mismatch = [], (-1.0, None), 0
            for rid, rr in ref.items():
                a, b = rows[rid][m], rr[m]
                if (a is None) != (b is None):
                    mismatch += 1
                    continue
                if a is None:
                    continue
                e = metric_error(m, a, b)
                if e is not None:
                    errs.append(e)
                    worst = max(worst, (e, rid), key=lambda w: w[0])
            key = m + ("_abs_C" if m in _ABS_METRICS else "_rel")
            # the point of the largest error, so a test can recompute it from the point alone
            entry[key] = _stats(errs) | {
                "null_mismatch": mismatch,
                "worst_point": pts[int(worst[1])] if worst[1] is not None else None,
            }
            if m == "holding_energy_J":  # tiny holds (high R_c) make large relative errors
                entry[m + "_abs_J"] = _stats(
                    [
                        abs(rows[rid][m] - rr[m])
                        for rid, rr in ref.items()
                        if rr[m] is not None and rows[rid][m] is not None
                    ]
                )
        table.append(entry)
    return {
        "points": n_points,
        "seed": seed,
        "reference": {"n_sheath": REFERENCE[0], "dt_s": REFERENCE[1]},
        "rows": table,
    }


def metric_error(metric: str, a: float, b: float) -> float | None:
    """The error of ``a`` against the reference ``b``: absolute in degC for temperatures,
    relative otherwise (None where both are 0)."""
    if metric in _ABS_METRICS:
        return abs(a - b)
    if b != 0:
        return abs(a - b) / abs(b)
    return math.inf if a != 0 else None


def _stats(errs: list[float]) -> dict[str, float | None]:
    errs = sorted(errs)
    return {
        "median": errs[len(errs) // 2] if errs else None,
        "p95": errs[int(0.95 * (len(errs) - 1))] if errs else None,
        "max": errs[-1] if errs else None,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sim_plant.sweep.bench")
    sub = ap.add_subparsers(dest="what", required=True)
    g = sub.add_parser("grid")
    g.add_argument("--out", default=None)
    g.add_argument("--workers", type=int, nargs="+", default=[2, 1])
    g.add_argument("--n-sheath", type=int, default=None)
    g.add_argument("--dt", type=float, default=None)
    g.add_argument("--limit", type=int, default=None)
    g.add_argument("--repeat", type=int, default=1)
    g.add_argument("--json-out", default=None, help="also write the JSON to this file (the docs' copy)")
    a = sub.add_parser("accuracy")
    a.add_argument("--json-out", default=None, help="also write the JSON to this file (the docs' copy)")
    a.add_argument("--points", type=int, default=150)
    a.add_argument("--seed", type=int, default=0)
    a.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)
    t = time.perf_counter()
    if args.what == "grid":
        r = bench_grid(args.workers, args.out, args.n_sheath, args.dt, args.limit, repeat=args.repeat)
    else:
        r = accuracy(args.points, seed=args.seed, workers=args.workers)
    r["bench_total_s"] = time.perf_counter() - t
    text = json.dumps(r, indent=1) + "\n"
    if args.json_out:
        Path(args.json_out).write_text(text)
    sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
