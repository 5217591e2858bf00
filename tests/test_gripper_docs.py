"""docs/gripper.md against the code: the published rows of the devices side by side and of
the release threshold are what the model computes now (regenerate with
``python -m orca_ctrl.scenes.gripper_grasp --write-docs docs/gripper.md --hil``)."""

from pathlib import Path

import pytest

from sim_plant import gripper as G
from sim_plant import gripper_calibration as C

DOC = Path(__file__).resolve().parents[1] / "docs" / "gripper.md"


def _row(label: str) -> list[str]:
    for line in DOC.read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if cells and cells[0] == label:
            return cells[1:]
    raise AssertionError(f"docs/gripper.md has no row {label!r}: regenerate it")


def _close(published: str, value: float | None, nd: int) -> None:
    assert value is not None, published
    assert float(published) == pytest.approx(value, abs=0.51 * 10**-nd), (published, value)


@pytest.mark.parametrize(
    "label,matrix", [("model, plain (own current)", "plain"), ("model, gnp5 (own current, no refit)", "gnp5")]
)
def test_side_by_side_rows_match_the_code(label, matrix):
    cells = _row(label)
    e = C.evaluate(G.GripperDevice(matrix=matrix))
    _close(cells[0], e["current_A"], 3)
    _close(cells[1], e["time_to_target_s"], 3)
    _close(cells[3], e["energy_J"], 2)
    _close(cells[4], e["release_time_s"], 2)
    _close(cells[6], e["reset_time_s"], 2)


def test_threshold_row_matches_the_code():
    cells = _row("plain: release, s")
    d = G.GripperDevice()
    r = G.source_protocol(d, G.device_current(d), thresholds=C.THRESHOLDS_N)
    assert len(cells) == len(C.THRESHOLDS_N)
    for pub, (_, t) in zip(cells, r["release_by_threshold"], strict=True):
        _close(pub, t, 2)
