"""Maps an engineer can read: physical names with units, one colour range per quantity across
every figure, the overheating contour on every map it bears on, labelled band edges, log
colour bars with several labelled values."""

from __future__ import annotations

import itertools
import math
import re
from pathlib import Path

import numpy as np

from sim_plant.sweep import figures as FG
from sim_plant.sweep.figures import colour_ranges, load, map_jobs

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs" / "design-study"


def _jobs(tmp_path):
    thesis, cycles = load(DOCS / "data" / "thesis.parquet"), load(DOCS / "data" / "cycles.parquet")
    ranges = colour_ranges([thesis, cycles])
    return ranges, map_jobs(thesis, tmp_path, ranges) + map_jobs(cycles, tmp_path, ranges, prefix="cycles__")


def test_one_colour_range_per_quantity_and_the_contour_where_it_bears(tmp_path):
    _, jobs = _jobs(tmp_path)
    by_quantity: dict[str, set] = {}
    for j in jobs:
        name, unit, quantity = FG.METRICS[j["metric"]]
        # physical names with a unit, not column names (symbols such as t_H or M_f* are fine)
        assert not re.search(r"[a-z]{2,}_[a-z]{2,}", name) and name != j["metric"] and unit, j["metric"]
        by_quantity.setdefault(quantity, set()).add((j["lo"], j["hi"]))
        # every value drawn lies inside its quantity's range
        z = j["Z"][np.isfinite(j["Z"])]
        assert z.min() >= j["lo"] - 1e-12 and z.max() <= j["hi"] + 1e-12
        after_hold = j["metric"] not in FG.NOT_AFFECTED
        assert (j["hot"] is not None) == after_hold, j["path"]
        assert j["plateau"] == (
            j["metric"] in ("activation_energy_J", "activation_time_s") and j["scene"] == "wire-cycle"
        )
    assert all(len(v) == 1 for v in by_quantity.values()), by_quantity
    # deactivation time is one quantity in both tables: the single cycle and the steady one share a scale
    assert {j["scene"] for j in jobs if j["metric"] == "deactivation_time_s"} == {"wire-cycle", "wire-cycles"}
    assert len(jobs) == 43 + 15


def test_log_colour_bars_label_several_values(tmp_path):
    """Every log colour range of the published maps, on a one-panel map (the bar is the same)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ranges, jobs = _jobs(tmp_path)
    logs = {(lo, hi) for lo, hi in ranges.values() if lo > 0 and hi / lo > 20}
    assert len(logs) >= 3
    j0 = jobs[0]
    for lo, hi in sorted(logs):
        job = {
            **j0,
            "Z": j0["Z"][:1, :1],
            "rows_v": j0["rows_v"][:1],
            "cols_v": j0["cols_v"][:1],
            "hot": None,
            "plateau": False,
            "lo": lo,
            "hi": hi,
            "dpi": 30,
        }
        fig = FG.figure(job)
        try:
            fig.canvas.draw()
            cax = fig.axes[-1]
            ticks = [
                t
                for t, lab in zip(cax.get_yticks(), cax.get_yticklabels())
                if lo * (1 - 1e-9) <= t <= hi * (1 + 1e-9) and lab.get_text()
            ]
        finally:
            plt.close(fig)
        assert len(ticks) >= 2 * math.log10(hi / lo), (lo, hi, ticks)  # two or more labelled values a decade
        assert all(b / a > 1.2 for a, b in itertools.pairwise(ticks))  # no two labels on top of each other


def _hot(T2_of):
    """A one-panel hot field over 3 R_c (log) x 3 k_m from T2_of(rc, k)."""
    xs, ys = np.array([0.2, 0.6, 1.4]), np.array([1e-4, 1e-3, 1e-2])
    return np.array([[[[T2_of(y, x) for x in xs] for y in ys]]]), xs, ys


def test_the_overheating_note_reads_its_side_from_the_data():
    mf = 56.4
    hot, xs, ys = _hot(lambda rc, k: 50 + 3 * k - 2 * math.log10(rc))  # hottest at low R_c, high k_m
    assert FG._hot_side(hot, xs, ys, mf) == "overheating on its low-R_c, high-k_m side"
    hot, xs, ys = _hot(lambda rc, k: 50 - 3 * k + 2 * math.log10(rc) + 12)  # the other corner
    assert FG._hot_side(hot, xs, ys, mf) == "overheating on its high-R_c, low-k_m side"
    hot, xs, ys = _hot(lambda rc, k: 50 + 10 * k)  # k_m only
    assert FG._hot_side(hot, xs, ys, mf) == "overheating on its high-k_m side"
    hot, xs, ys = _hot(lambda rc, k: 40.0)
    assert FG._hot_side(hot, xs, ys, mf) == "no design on this map reaches it"
    hot, xs, ys = _hot(lambda rc, k: 60.0)
    assert FG._hot_side(hot, xs, ys, mf) == "every design on this map reaches it"
    hot[0, 0, 0, 0] = np.nan  # a cell without a value counts for neither side
    assert FG._hot_side(hot, xs, ys, mf) == "every design on this map reaches it"


def test_a_map_draws_with_its_band_labels(tmp_path):
    _, jobs = _jobs(tmp_path)
    j = next(j for j in jobs if j["metric"] == "T2_after_holding_C" and j["facet"] == {"hold_s": 10.0, "t0": 25.0})
    j = {**j, "dpi": 40}
    import matplotlib

    matplotlib.use("Agg")
    from unittest import mock

    import matplotlib.axes

    texts = []
    real = matplotlib.axes.Axes.text

    def spy(self, x, y, s, *a, **k):
        texts.append(s)
        return real(self, x, y, s, *a, **k)

    with mock.patch.object(matplotlib.axes.Axes, "text", spy):
        path = FG._draw(j)
    assert Path(path).stat().st_size > 5000
    assert sum("low edge" in t for t in texts) == 3 and sum("high edge" in t for t in texts) == 3
    # the band-edge rows' cell values are printed: 7 k_m values x 2 rows x 9 panels
    assert sum(t.replace(".", "", 1).isdigit() for t in texts) == 7 * 2 * 9
