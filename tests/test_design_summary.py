"""The summary's words on crafted tables: where the overheating region lies, which band edge
comes closest to it, and rankings that say "≈" for figures the summary counts as the same."""

from __future__ import annotations

import numpy as np

from sim_plant.actuator import Actuator
from sim_plant.sweep import summary as S
from sim_plant.sweep.grid import REALISTIC_RC

MF = Actuator().M_f_star
LO, HI = REALISTIC_RC


def _table(T2h: dict[tuple[float, float], float]) -> dict[str, np.ndarray]:
    """A wire-cycle table from 25 degC: T2 after holding per (thickness, R_c)."""
    keys = list(T2h)
    n = len(keys)
    return {
        "error": np.array([None] * n, dtype=object),
        "rc": np.array([k[1] for k in keys]),
        "t0": np.full(n, 25.0),
        "thickness_mm": np.array([k[0] for k in keys]),
        "k_matrix": np.full(n, 1.0),
        "sigma": np.full(n, 200.0),
        "T2_after_holding_C": np.array([T2h[k] for k in keys]),
    }


def _overheating(T2h):
    f = S._overheating(S.Tables(_table(T2h)))
    return f, f.text


def test_nothing_overheats_is_said_so():
    f, text = _overheating(
        {
            (2.0, 1e-4): MF - 5,
            (2.0, LO): MF - 3,
            (2.0, HI): MF - 8,
            (4.0, 1e-4): MF - 4,
            (4.0, LO): MF - 2,
            (4.0, HI): MF - 6,
        }
    )
    assert f.values["hot_cold"] == 0
    assert "No run from 25 °C overheats" in text
    assert "partly inside" not in text and "inside the band" not in text
    assert f.values["closer_edge"] == "low" and f"the band's low edge (R_c {LO:g}) comes closest" in text


def test_region_below_inside_and_the_high_edge():
    _below, t = _overheating({(2.0, 1e-4): MF + 1, (2.0, LO): MF - 3, (2.0, HI): MF - 8})
    assert "The region lies below the band" in t
    inside, t = _overheating({(2.0, 1e-4): MF + 1, (2.0, LO): MF + 0.5, (2.0, HI): MF - 8})
    assert inside.values["band_hot"] == 1 and "The region reaches into the band" in t
    high, t = _overheating({(2.0, LO): MF - 9, (2.0, HI): MF - 1, (4.0, LO): MF - 7, (4.0, HI): MF - 2})
    assert high.values["closer_edge"] == "high"
    assert f"the band's high edge (R_c {HI:g}) comes closest" in t
    assert S.g(MF - 1) + " °C at 2 mm" in t and "(the other edge: " + S.g(MF - 9) + " °C" in t


def test_either_edge_names_both_and_neither_alone():
    f, t = _overheating({(2.0, LO): MF - 2, (2.0, HI): MF - 6, (4.0, LO): MF - 7, (4.0, HI): MF - 1})
    assert f.values["closer_edge"] == "either"
    assert "comes closest, its" not in t and "neither edge comes closest at every thickness" in t
    assert f"{S.g(MF - 2)} / {S.g(MF - 6)} °C at 2 mm" in t and f"{S.g(MF - 7)} / {S.g(MF - 1)} °C at 4 mm" in t


def test_ranking_says_approximately_within_the_same_tolerance_as_more():
    a = 10.0
    edge = a / (1 - S.SAME_REL)  # differs from a by exactly 1 % of itself, the larger
    just_in, just_out = edge * (1 - 1e-12), edge * (1 + 1e-12)
    order, text = S.ranking({2.0: just_in, 4.0: a, 15.0: 20.0}, "s")
    assert order == [4.0, 2.0, 15.0]
    assert text == f"4 mm (10 s) ≈ 2 mm ({S.g(just_in)} s) < 15 mm (20 s)"
    assert S._more(just_in, a, "more", "less") == "changes nothing"
    _, text = S.ranking({2.0: just_out, 4.0: a}, "s")
    assert " < " in text and "≈" not in text
    assert S._more(just_out, a, "more", "less") == "more"
