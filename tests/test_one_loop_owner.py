"""One loop owner: outside ``orca_ctrl/runtime/`` no code of the service steps a rig or a plant
(scenes describe protocols and metrics; the runtime ticks).  The HIL twin (``orca_ctrl/hil.py``)
is exempt: it is the instrument side of the HIL rig, stepping its plant on the wall clock."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
EXEMPT = {ROOT / "orca_ctrl" / "hil.py"}
TICKING = {"advance", "step"}


def ticking_calls(path: Path) -> list[str]:
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        # a call or a bound method taken for a hot loop (``step = plant.step``) alike
        if isinstance(node, ast.Attribute) and node.attr in TICKING:
            out.append(f"{path.relative_to(ROOT)}:{node.lineno}: .{node.attr}")
    return out


def test_no_tick_loop_outside_the_runtime():
    runtime = ROOT / "orca_ctrl" / "runtime"
    found = [
        c
        for f in sorted((ROOT / "orca_ctrl").rglob("*.py"))
        if runtime not in f.parents and f not in EXEMPT
        for c in ticking_calls(f)
    ]
    assert found == []
    # and the runtime does tick (the check sees what it looks for)
    assert any(c.endswith(".advance") for f in runtime.rglob("*.py") for c in ticking_calls(f))


def test_the_check_finds_a_hand_built_loop(tmp_path):
    f = tmp_path / "scene.py"
    f.write_text(
        "def simulate(rig, plant):\n    for k in range(3):\n        rig.advance(0.0, 0.005)\n        plant.step(1.0)\n"
    )
    global ROOT
    saved, ROOT = ROOT, tmp_path
    try:
        assert ticking_calls(f) == ["scene.py:3: .advance", "scene.py:4: .step"]
    finally:
        ROOT = saved
