"""docs/control.md's estimator and controller tables are what the code gives.

Two links, each of which fails on its own: every generated section of the doc is exactly what
its published JSON renders to (a hand edit, or a JSON from another run, fails), and the JSON's
fast-check figures -- short runs through the code paths of the studies and of the controller
table -- are what the code computes now (a change of the filter, the plant or the controller
that moves the published numbers moves these, and fails until the tables are regenerated with
``python -m orca_ctrl.bench.estimator --write docs/control.md ...``, docs/control.md §6).
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "control.md"
EST_JSON = ROOT / "docs" / "figures" / "estimator.json"
TRACK_JSON = ROOT / "docs" / "figures" / "track_table.json"


def _section(text: str, name: str) -> str:
    m = re.search(rf"<!-- {name}:begin -->\n(.*?)<!-- {name}:end -->", text, re.DOTALL)
    assert m, f"markers of {name} missing in docs/control.md"
    return m.group(1)


def _close(a, b, path=""):
    if isinstance(a, dict):
        assert set(a) == set(b), path
        for k in a:
            _close(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            _close(x, y, f"{path}[{i}]")
    elif isinstance(a, float) or isinstance(b, float):
        assert a is not None and b is not None and math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12), (
            f"{path}: published {b!r}, code {a!r}"
        )
    else:
        assert a == b, f"{path}: published {b!r}, code {a!r}"


def test_every_estimator_section_is_what_the_published_json_renders():
    from orca_ctrl.bench.estimator import SECTIONS, render

    res = json.loads(EST_JSON.read_text())
    text = DOC.read_text()
    md = render(res)
    for name in SECTIONS:
        assert _section(text, name) == md[name], name


def test_the_controller_table_is_what_its_published_rows_render():
    from orca_ctrl.scenes.track_table import markdown

    d = json.loads(TRACK_JSON.read_text())
    assert _section(DOC.read_text(), "track-table") == markdown(
        d["rows"], d["source_test"], d["mismatch"], d["radial_filter"]
    )


@pytest.fixture(scope="module")
def fast_now():
    from orca_ctrl.bench.estimator import fast_check

    return json.loads(json.dumps(fast_check()))  # as published: through JSON


@pytest.mark.parametrize(
    "part",
    [
        "default_scene_40s",
        "twin_20s",
        "wrong_start_30s",
        "track_row_2_cycles",
        "long_60s",
        "mismatch_radial_140s",
        "mismatch_load_rise_140s",
        "consistency_1_seed_60s",
        "stochastic_twin_1_seed_60s",
        "body_1_seed_60s",
        "long_360s",
        "q_candidate_60s",
        "wire_learnt_c_a_low_140s",
    ],
)
def test_the_code_still_gives_the_published_fast_check(part, fast_now):
    published = json.loads(EST_JSON.read_text())["fast_check"]
    _close(fast_now[part], published[part], part)
