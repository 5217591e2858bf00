"""``python -m orca_ctrl.bench.estimator --from-json J --only STUDY``: the named studies rerun,
every other result kept from J as published, the doc's sections rendered from the merge; bad
study names and a missing --from-json refused naming what is allowed."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from orca_ctrl.bench import estimator as B

EST_JSON = Path(__file__).resolve().parent.parent / "docs" / "figures" / "estimator.json"


def test_only_reruns_the_named_study_and_keeps_the_others(tmp_path, monkeypatch):
    published = json.loads(EST_JSON.read_text())
    rerun = [
        dict(r, label=f"rerun {i}", radial_T1_mean=0.5, radial_sigma_mean=1.5) for i, r in enumerate(published["q"])
    ]
    calls = []
    monkeypatch.setattr(B, "q_study", lambda workers=1: calls.append(workers) or rerun)
    for name in (
        "fast_check",
        "twin",
        "ladder",
        "wrong_starts",
        "long_run",
        "mismatch",
        "consistency",
        "stochastic_twin",
    ):
        monkeypatch.setattr(B, name, lambda *a, _n=name, **k: pytest.fail(f"{_n} ran"))
    doc = tmp_path / "control.md"
    doc.write_text((EST_JSON.parent.parent / "control.md").read_text())
    out = tmp_path / "estimator.json"
    assert (
        B.main(["--from-json", str(EST_JSON), "--only", "q", "--json", str(out), "--write", str(doc), "--workers", "2"])
        == 0
    )
    assert calls == [2]
    merged = json.loads(out.read_text())
    assert merged["q"] == rerun
    assert {k: v for k, v in merged.items() if k != "q"} == {k: v for k, v in published.items() if k != "q"}
    text = doc.read_text()
    assert "| rerun 0 |" in text and B.render(merged)["estimator-q"] in text


@pytest.mark.parametrize(
    "argv, words",
    [
        (["--only", "q"], "--only needs --from-json"),
        (["--from-json", str(EST_JSON), "--only", "q,bogus"], "allowed a comma list of: fast_check, twin"),
        (["--from-json", str(EST_JSON), "--only", ","], "allowed a comma list of"),
    ],
)
def test_bad_only_is_refused_naming_what_is_allowed(argv, words, capsys):
    assert B.main(argv) == 2
    assert words in capsys.readouterr().err


def test_run_all_refuses_an_unknown_study():
    with pytest.raises(ValueError, match="study 'day': allowed one of: fast_check"):
        B.run_all(only=("day",))
