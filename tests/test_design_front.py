"""The energy / cycle-rate front: non-dominated, complete (every other design is dominated by
one on it), and the published front is that of the committed table."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_plant.sweep import front as F
from sim_plant.sweep.figures import load

ROOT = Path(__file__).resolve().parent.parent
CYCLES = ROOT / "docs" / "design-study" / "data" / "cycles.parquet"


def _check_front(rate, energy, f):
    ok = np.isfinite(rate) & np.isfinite(energy)
    on = set(f.tolist())
    assert on <= set(np.flatnonzero(ok).tolist())
    for i in on:  # nobody dominates a point on the front
        assert not any(F.dominated_by(i, j, rate, energy) for j in np.flatnonzero(ok) if j != i), i
    for i in set(np.flatnonzero(ok).tolist()) - on:  # every point off it is dominated by one on it
        assert any(F.dominated_by(i, j, rate, energy) for j in on), i
    assert np.all(np.diff(rate[f]) <= 0)  # fastest first


values = st.floats(0.1, 20.0, allow_nan=False) | st.sampled_from([1.0, 2.0, 3.0, float("nan")])


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(values, values), min_size=1, max_size=40))
def test_front_is_non_dominated_and_complete(points):
    rate = np.array([p[0] for p in points])
    energy = np.array([p[1] for p in points])
    _check_front(rate, energy, F.pareto_front(rate, energy))


def test_front_known_case():
    rate = np.array([1.0, 2.0, 3.0, 2.0, 3.0, 0.5, np.nan])
    energy = np.array([1.0, 2.0, 5.0, 1.5, 5.0, 0.9, 0.1])
    f = F.pareto_front(rate, energy)
    # (3, 5) twice (equal points: neither dominates), (2, 1.5), (1, 1), (0.5, 0.9); (2, 2) is dominated by (2, 1.5)
    assert sorted(f.tolist()) == [0, 2, 3, 4, 5]


def test_published_front_is_the_front_of_the_committed_table():
    cols = load(CYCLES)
    for duty in F.duties(cols):
        idx = F.select(cols, duty)
        rate, energy = cols[F.RATE][idx], cols[F.ENERGY][idx]
        f = F.pareto_front(rate, energy)
        _check_front(rate, energy, f)
        rows = F.front_rows(cols, duty)
        assert [(r["k_matrix"], r["rc"], r["thickness_mm"]) for r in rows] == [
            (cols["k_matrix"][idx][i], cols["rc"][idx][i], cols["thickness_mm"][idx][i]) for i in f
        ]
        band = F.front_rows(cols, duty, band_only=True)
        assert band and all(r["in_band"] for r in band)
    assert (ROOT / "docs" / "design-study" / "front.md").read_text() == F.front_markdown(cols)


def test_sweep_figures_of_a_cycles_table_draw_the_front(tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    from sim_plant.sweep import grid as G
    from sim_plant.sweep.figures import make_figures
    from sim_plant.sweep.runner import Settings, run_batch, schema

    g = G.WireCyclesGrid(k_matrix=[0.28, 0.65], rc=[1e-3, 4e-3], thickness_mm=[2.0, 4.0], hold_s=[0.0])
    s = Settings(scene="wire-cycles", n_sheath=8, dt=0.02, t_max=36000.0)
    rows = run_batch([{**p, "run_id": G.run_id(g.scene, p, s.key())} for p in g.points()], s)
    assert all(r["error"] is None and r["converged"] for r in rows)
    pq.write_table(pa.Table.from_pylist(rows, schema=schema(g.scene)), tmp_path / "c.parquet")
    f = make_figures(tmp_path / "c.parquet", tmp_path / "fig", dpi=30, processes=1)
    assert Path(f["front_png"]).stat().st_size > 2000 and f["pngs"] == 7  # no holding map at t_H = 0
    cols = load(tmp_path / "c.parquet")
    assert Path(f["front_md"]).read_text() == F.front_markdown(cols)
    per = {t: np.median(cols["min_period_s"][cols["thickness_mm"] == t]) for t in (2.0, 4.0)}
    first, last = sorted(per, key=per.get)
    assert (
        f"ranks {first:g} mm ({per[first]:.3g} s) < {last:g} mm ({per[last]:.3g} s)" in Path(f["summary"]).read_text()
    )
