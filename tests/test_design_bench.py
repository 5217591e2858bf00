"""The benchmark JSONs the design-study page is written from are the commands' output: the
accuracy table's worst errors recompute from their points at the published settings, the
sample is the command's sample, the grid benchmark ran the whole thesis grid at the defaults;
the page's tables are what the code makes of the JSONs (test_design_docs checks the blocks)."""

from __future__ import annotations

from pathlib import Path

import pytest

from sim_plant.sweep import bench as B
from sim_plant.sweep import bench_report as BR
from sim_plant.sweep.grid import SCENE_GRIDS, thesis_grid
from sim_plant.sweep.runner import DEFAULT_DT, DEFAULT_N_SHEATH, Settings, run_batch

DOCS = Path(__file__).resolve().parent.parent / "docs" / "design-study"


@pytest.fixture(scope="module")
def bench():
    return BR.load_bench(DOCS)


def test_accuracy_worst_points_recompute_at_the_default(bench):
    assert "accuracy" in bench, f"{BR.ACCURACY_FILE} not published"
    acc = bench["accuracy"]
    assert (acc["reference"]["n_sheath"], acc["reference"]["dt_s"]) == B.REFERENCE
    row = next(r for r in acc["rows"] if (r["n_sheath"], r["dt_s"]) == (DEFAULT_N_SHEATH, DEFAULT_DT))
    sample = B.sample_points(acc["points"], acc["seed"])
    ref_s, def_s = (
        Settings(n_sheath=B.REFERENCE[0], dt=B.REFERENCE[1]),
        Settings(n_sheath=DEFAULT_N_SHEATH, dt=DEFAULT_DT),
    )
    cache: dict[str, tuple[dict, dict]] = {}
    checked = 0
    for m in SCENE_GRIDS["wire-cycle"].metrics:
        key = m + ("_abs_C" if m in B._ABS_METRICS else "_rel")
        worst = row[key]["worst_point"]
        if worst is None:
            continue
        pt = {k: v for k, v in worst.items() if k != "run_id"}
        assert pt in sample, m  # the command's seeded sample
        rid = worst["run_id"]
        if rid not in cache:
            cache[rid] = (run_batch([worst], ref_s)[0], run_batch([worst], def_s)[0])
        r_ref, r_def = cache[rid]
        assert B.metric_error(m, r_def[m], r_ref[m]) == pytest.approx(row[key]["max"], rel=1e-9, abs=1e-12), m
        checked += 1
    assert checked >= 6


def test_grid_benchmark_ran_the_thesis_grid_at_the_defaults(bench):
    assert "grid" in bench, f"{BR.GRID_FILE} not published"
    g = bench["grid"]
    n = len(thesis_grid().points())
    assert (g["runs"], g["n_sheath"], g["dt_s"]) == (n, DEFAULT_N_SHEATH, DEFAULT_DT)
    assert {r["workers"] for r in g["rows"]} == {1, 2}
    for r in g["rows"]:
        assert r["runs"] == n and r["failed"] == 0
        assert r["runs_per_s"] == pytest.approx(n / r["wall_s"], rel=1e-9)


def test_the_grid_sentence_follows_the_target():
    rows = [
        {
            "workers": w,
            "wall_s": t,
            "runs_per_s": 100.0,
            "worker_cpu_s": 27.0,
            "cluster_start_s": 1.0,
            "compile_s": 1.0,
            "loadavg_1min_before": 1.0,
        }
        for w, t in ((2, 20.0), (1, 30.0))
    ]
    b = {"runs": 6048, "n_sheath": 32, "dt_s": 0.02, "cpus": 2, "rows": rows, "speedup_2_over_1": 1.5}
    assert "within the 60 s target" in BR.grid_markdown(b)
    rows[1]["wall_s"] = float(BR.TARGET_S) + 0.5
    text = BR.grid_markdown(b)
    assert "over the 60 s target" in text and "1.5×" in text
