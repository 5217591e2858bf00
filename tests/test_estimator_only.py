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
        "body_consistency",
        "q_mismatch",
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


def test_only_needs_json_and_a_base_with_every_study_kept(tmp_path, capsys):
    assert B.main(["--from-json", str(EST_JSON), "--only", "q"]) == 2
    assert "--only needs --json" in capsys.readouterr().err
    base = json.loads(EST_JSON.read_text())
    del base["ladder"]
    partial = tmp_path / "partial.json"
    partial.write_text(json.dumps(base))
    assert B.main(["--from-json", str(partial), "--only", "q", "--json", str(tmp_path / "o.json")]) == 2
    assert "no results of ladder (rerun them)" in capsys.readouterr().err


def _fast(published, change):
    def fast_check():
        d = json.loads(json.dumps(published["fast_check"]))
        change(d)
        return d

    return fast_check


def test_a_fast_check_that_moved_refuses_to_keep_the_other_studies(tmp_path, monkeypatch, capsys):
    """Rerun on its own, the fast check guards the studies kept: if the code moved one of its
    published parts, those studies are stale and nothing is written."""
    published = json.loads(EST_JSON.read_text())
    out = tmp_path / "estimator.json"

    monkeypatch.setattr(B, "fast_check", _fast(published, lambda d: d.update(twin_20s=1e-3)))
    assert B.main(["--from-json", str(EST_JSON), "--only", "fast_check", "--json", str(out)]) == 1
    assert "the fast check moved (twin_20s)" in capsys.readouterr().err
    assert not out.exists()
    # refused before the other studies named run (the check takes seconds, a study up to an hour)
    ran = []
    monkeypatch.setattr(B, "q_study", lambda *a, **k: ran.append("q") or published["q"])
    assert B.main(["--from-json", str(EST_JSON), "--only", "fast_check,q", "--json", str(out)]) == 1
    assert ran == [] and not out.exists()
    assert "the fast check moved (twin_20s)" in capsys.readouterr().err
    # a part only added (a new study's) keeps the others
    monkeypatch.setattr(B, "fast_check", _fast(published, lambda d: d.update(new_part_1s=1.0)))
    assert B.main(["--from-json", str(EST_JSON), "--only", "fast_check", "--json", str(out)]) == 0
    assert json.loads(out.read_text())["fast_check"]["new_part_1s"] == 1.0
    # so is a figure added to a part, its published figures unchanged
    out.unlink()
    monkeypatch.setattr(B, "fast_check", _fast(published, lambda d: d["mismatch_radial_140s"].update(new_max=2.0)))
    assert B.main(["--from-json", str(EST_JSON), "--only", "fast_check", "--json", str(out)]) == 0
    assert json.loads(out.read_text())["fast_check"]["mismatch_radial_140s"]["new_max"] == 2.0
    # a part whose studies are all rerun with it guards nothing kept: its move is the rerun's
    out.unlink()
    monkeypatch.setattr(B, "stochastic_twin", lambda *a, **k: published["stochastic_twin"])
    monkeypatch.setattr(
        B, "fast_check", _fast(published, lambda d: d.update(stochastic_twin_1_seed_60s={"moved": True}))
    )
    assert B.main(["--from-json", str(EST_JSON), "--only", "fast_check,stochastic_twin", "--json", str(out)]) == 0
    assert json.loads(out.read_text())["fast_check"]["stochastic_twin_1_seed_60s"] == {"moved": True}
    out.unlink()
    assert B.main(["--from-json", str(EST_JSON), "--only", "fast_check", "--json", str(out)]) == 1
    assert "the fast check moved (stochastic_twin_1_seed_60s)" in capsys.readouterr().err
    assert not out.exists()
    # the consistency part guards the hour too (the same path, the same default filter)
    monkeypatch.setattr(B, "consistency", lambda *a, **k: published["consistency"][0]["result"])
    monkeypatch.setattr(B, "fast_check", _fast(published, lambda d: d.update(consistency_1_seed_60s={"moved": True})))
    assert B.main(["--from-json", str(EST_JSON), "--only", "fast_check,consistency", "--json", str(out)]) == 1
    assert "the fast check moved (consistency_1_seed_60s)" in capsys.readouterr().err
    assert not out.exists()
    # the Q study runs its candidates, not the default: its own part guards it, and the default's
    # parts do not
    monkeypatch.setattr(B, "consistency_hour", lambda *a, **k: published["consistency_hour"])
    # and the learnt wire's table, whose default row is that filter's (kept, it is refused)
    partial = "fast_check,consistency,consistency_hour"
    assert B.main(["--from-json", str(EST_JSON), "--only", partial, "--json", str(out)]) == 1
    assert "the fast check moved (consistency_1_seed_60s)" in capsys.readouterr().err
    monkeypatch.setattr(B, "wire_learnt", lambda *a, **k: published["wire_learnt"])
    only = "fast_check,consistency,consistency_hour,wire_learnt"
    assert B.main(["--from-json", str(EST_JSON), "--only", only, "--json", str(out)]) == 0
    out.unlink()

    def q_moved(d):
        w = d["q_candidate_60s"]["wrong_start_30s"]
        w["converge_s"] += 1.0

    monkeypatch.setattr(B, "fast_check", _fast(published, q_moved))
    assert B.main(["--from-json", str(EST_JSON), "--only", only, "--json", str(out)]) == 1
    assert "the fast check moved (q_candidate_60s)" in capsys.readouterr().err
    assert not out.exists()
    monkeypatch.setattr(B, "q_study", lambda *a, **k: published["q"])
    # the candidates' part guards their mismatch study too: rerun with the Q study, or refused
    assert B.main(["--from-json", str(EST_JSON), "--only", "fast_check,q", "--json", str(out)]) == 1
    assert "the fast check moved (q_candidate_60s)" in capsys.readouterr().err
    monkeypatch.setattr(B, "q_mismatch", lambda *a, **k: published["q_mismatch"])
    assert B.main(["--from-json", str(EST_JSON), "--only", "fast_check,q,q_mismatch", "--json", str(out)]) == 0
    out.unlink()
    # and a published figure of a part that moved is a move, nothing written
    monkeypatch.setattr(
        B,
        "fast_check",
        _fast(
            published,
            lambda d: d["mismatch_radial_140s"]["T1"].update(mean=d["mismatch_radial_140s"]["T1"]["mean"] * 1.01),
        ),
    )
    assert B.main(["--from-json", str(EST_JSON), "--only", "fast_check", "--json", str(out)]) == 1
    assert "the fast check moved (mismatch_radial_140s)" in capsys.readouterr().err
    assert not out.exists()
