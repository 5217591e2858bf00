"""The published design study is what the code makes of the committed tables: the summary,
the page's generated blocks, the index and the front table regenerate byte for byte; the
summary's figures equal values computed here straight from the tables; its verdicts follow
the data; the tables' rows are what the scenes compute today."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from sim_plant.actuator import Actuator
from sim_plant.scenes.wire_cycle import wire_cycle
from sim_plant.scenes.wire_cycles import wire_cycles
from sim_plant.sweep import grid as G
from sim_plant.sweep import report as R
from sim_plant.sweep import summary as S
from sim_plant.sweep.bench_report import load_bench
from sim_plant.sweep.figures import index_markdown, load, map_jobs
from sim_plant.sweep.runner import (
    DEFAULT_DT,
    DEFAULT_N_SHEATH,
    DEFAULT_T_MAX,
    DEFAULT_T_MAX_CYCLES,
    Settings,
)

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs" / "design-study"
THESIS, CYCLES, REF = (
    DOCS / "data" / "thesis.parquet",
    DOCS / "data" / "cycles.parquet",
    DOCS / "reference_cycling.json",
)
PAGE = ROOT / "docs" / "design-study.md"


@pytest.fixture(scope="module")
def tables():
    return load(THESIS), load(CYCLES)


def test_published_text_regenerates_from_the_tables(tables):
    thesis, cycles = tables
    assert (DOCS / "summary.md").read_text() == S.summary_markdown(thesis, cycles)
    ref = json.loads(REF.read_text())
    page = PAGE.read_text()
    bench = load_bench(DOCS)
    assert set(bench) == {"accuracy", "grid"}  # the benchmark tables are generated too
    new = R.blocks(thesis, cycles, ref, "design-study", bench)
    assert {"mesh-step", "bench-grid"} <= set(new)
    assert R.fill_page(page, new) == page
    jobs = {"wire-cycle": map_jobs(thesis, DOCS, {}), "wire-cycles": map_jobs(cycles, DOCS, {}, prefix="cycles__")}
    index = (DOCS / "index.md").read_text()
    assert index == index_markdown(
        jobs,
        DOCS,
        intro=("Also: [the energy / cycle-rate front](front.png) ([table](front.md)) and the [summary](summary.md)."),
    )
    listed = set(re.findall(r"\(([^)]+\.png)\)", index))
    on_disk = {p.name for p in DOCS.glob("*.png")}
    assert listed == on_disk, listed ^ on_disk  # every map published, none unindexed
    assert len(listed) == sum(len(j) for j in jobs.values()) + 1  # + the front figure
    for name in re.findall(r"\(design-study/([^)]+\.png)\)", page):
        assert (DOCS / name).exists(), name


def test_tables_are_the_published_grids_at_the_published_settings(tables):
    thesis, cycles = tables
    s = Settings(n_sheath=DEFAULT_N_SHEATH, dt=DEFAULT_DT, t_max=DEFAULT_T_MAX)
    assert set(thesis["run_id"]) == {G.run_id("wire-cycle", p, s.key()) for p in G.thesis_grid().points()}
    sc = Settings(scene="wire-cycles", n_sheath=DEFAULT_N_SHEATH, dt=DEFAULT_DT, t_max=DEFAULT_T_MAX_CYCLES)
    assert set(cycles["run_id"]) == {G.run_id("wire-cycles", p, sc.key()) for p in G.cycles_grid().points()}


def _band(c):
    return np.isin(c["rc"], [1e-3, 2e-3, 4e-3])


def _med(a):
    a = a[np.isfinite(a)]
    return float(np.median(a))


def test_summary_figures_equal_the_tables():
    """Computed here from the raw columns, not through the summary's code."""
    text = (DOCS / "summary.md").read_text()
    c = {
        k: np.array([np.nan if v is None else v for v in col], dtype=float)
        if k not in ("error", "scene", "model", "run_id")
        else col
        for k, col in pq.read_table(THESIS).to_pydict().items()
    }
    band, cold, warm = _band(c), c["t0"] == 25.0, c["t0"] == 56.0
    rows = {}
    for line in text.splitlines():
        m = re.match(r"\| (2|4|15) \| (.*) \|$", line)
        if m:
            rows[float(m.group(1))] = m.group(2).split(" | ")
    assert sorted(rows) == [2.0, 4.0, 15.0]
    for t, cells in rows.items():
        mt = band & (c["thickness_mm"] == t)
        expect = [
            _med(c["activation_energy_J"][mt & cold]),
            _med(c["activation_time_s"][mt & cold]),
            _med(c["activation_time_s"][mt & warm]),
            _med(c["T2_after_activation_C"][mt & cold]),
            _med(c["holding_energy_J"][mt & cold & (c["hold_s"] == 10.0)]),
            _med(c["deactivation_time_s"][mt & cold]),
            _med(c["reset_time_s"][mt & cold]),
            _med(c["deactivation_time_s"][mt & warm]),
            float(np.nanmax(c["T2_after_holding_C"][mt & cold])),
        ]
        assert cells == [f"{v:.3g}" for v in expect], t
    # the plateau, stated and judged against the source's 14 J
    top = c["rc"] == 0.07
    e = c["activation_energy_J"][top & cold]
    assert f"is {e.mean():.4g} J for every k_m" in text
    # the source's proxy for cycling: deactivation from 56 degC, ranked by thickness
    d56 = {t: _med(c["deactivation_time_s"][band & warm & (c["thickness_mm"] == t)]) for t in (2.0, 4.0, 15.0)}
    order = sorted(d56, key=d56.get)
    assert " < ".join(f"{t:g} mm ({d56[t]:.3g} s)" for t in order) in text
    # overheating from 25 degC
    hot = cold & (c["T2_after_holding_C"] >= Actuator().M_f_star)
    assert f"{int(hot.sum())} of {int(cold.sum())} runs do" in text
    # the periodic steady state, ranked by thickness per duty
    y = pq.read_table(CYCLES).to_pydict()
    y = {
        k: np.array([np.nan if v is None else v for v in col], dtype=float)
        if k in ("rc", "thickness_mm", "hold_s", "h", "min_period_s", "period")
        else col
        for k, col in y.items()
    }
    conv = np.array([v is True for v in y["converged"]])
    for hold in (0.0, 6.0):
        for h in (5.0, 15.0):
            m = conv & _band(y) & (y["hold_s"] == hold) & (y["h"] == h) & (y["period"] == 0.0)
            per = {t: _med(y["min_period_s"][m & (y["thickness_mm"] == t)]) for t in (2.0, 4.0, 15.0)}
            order = sorted(per, key=per.get)
            assert (
                "shortest sustainable period in the realistic band ranks "
                + " < ".join(f"{t:g} mm ({per[t]:.3g} s)" for t in order)
            ) in text, (hold, h)


def test_verdicts_follow_the_data(tables):
    thesis, cycles = tables
    base = {f.title: f for f in S.findings(thesis, cycles)}
    assert base["The insulated-wire plateau"].verdict == "agrees"
    proxy = "Repeated cycling, the source's way (a uniform 56 °C start)"
    assert base[proxy].verdict == "agrees"
    # the same tables with the plateau 40 % higher and the warm 15 mm sheath cooling fastest
    t = {k: v.copy() for k, v in thesis.items()}
    top = t["rc"] == 0.07
    t["activation_energy_J"][top] *= 1.4
    w15 = (t["t0"] == 56.0) & (t["thickness_mm"] == 15.0)
    t["deactivation_time_s"][w15] *= 0.1
    changed = {f.title: f for f in S.findings(t, cycles)}
    assert changed["The insulated-wire plateau"].verdict == "disagrees"
    assert "19.5 J" in changed["The insulated-wire plateau"].why
    assert changed[proxy].verdict == "disagrees" and changed[proxy].values["order"][0] == 15.0
    steady = [f for f in base.values() if f.title.startswith("Repeated cycling at the periodic steady state")]
    assert len(steady) == 4
    for f in steady:  # cycled for real, the ranking is the data's
        assert f.verdict == ("agrees" if f.values["order"][0] == 4.0 and f.values["order"][-1] == 15.0 else "disagrees")


def test_published_rows_are_what_the_scenes_compute(tables):
    thesis, cycles = tables
    picks = [
        i
        for i in range(len(thesis["run_id"]))
        if thesis["thickness_mm"][i] in (2.0, 4.0)
        and thesis["rc"][i] == 2e-3
        and thesis["h"][i] == 15.0
        and thesis["k_matrix"][i] in (0.2, 1.4)
    ]
    assert len(picks) == 24
    for i in picks[::5]:
        a = Actuator(
            k_matrix=thesis["k_matrix"][i],
            R_c=thesis["rc"][i],
            h=thesis["h"][i],
            thickness_mm=thesis["thickness_mm"][i],
        )
        d = wire_cycle(
            a,
            thesis["hold_s"][i],
            thesis["t0"][i],
            dt=DEFAULT_DT,
            n_sheath=DEFAULT_N_SHEATH,
            t_max=DEFAULT_T_MAX,
            record_every=0,
        )
        for m in G.WireCycleGrid.metrics:
            v = thesis[m][i]
            assert (d[m] is None and np.isnan(v)) or d[m] == pytest.approx(v, rel=1e-9), m
    picks = [
        i
        for i in range(len(cycles["run_id"]))
        if cycles["thickness_mm"][i] == 2.0
        and cycles["h"][i] == 15.0
        and cycles["rc"][i] == 4e-3
        and cycles["k_matrix"][i] == 0.6
    ]
    assert len(picks) == 2
    for i in picks:
        d = wire_cycles(
            Actuator(k_matrix=0.6, R_c=4e-3, thickness_mm=2.0),
            cycles["hold_s"][i],
            0.0,
            dt=DEFAULT_DT,
            n_sheath=DEFAULT_N_SHEATH,
            t_max=DEFAULT_T_MAX_CYCLES,
            per_cycle=False,
        )
        assert d["energy_per_cycle_J"] == pytest.approx(cycles["energy_per_cycle_J"][i], rel=1e-9)
        assert d["min_period_s"] == pytest.approx(cycles["min_period_s"][i], rel=1e-9)
        assert d["cycles_to_steady"] == cycles["cycles_to_steady"][i]


def test_reference_cycling_table_is_what_the_scene_computes():
    ref = json.loads(REF.read_text())
    assert ref["settings"] == R.REFERENCE_SETTINGS
    row = next(
        r for r in ref["rows"] if r["thickness_mm"] == 2.0 and r["hold_s"] == 6.0 and r["period_s_requested"] == 0.0
    )
    assert row == R.reference_case(2.0, 6.0, 0.0, **R.REFERENCE_SETTINGS)
    assert R.reference_markdown(ref) in PAGE.read_text()
