"""The fault matrix (docs/faults.md): every fault kind on every rig where it applies, through
the real CLI -- the output off within 2 ticks of detection, safe_state in the JSON summary,
exit 1, the true cause in the fault event, the run log intact up to the fault; the published
table is the code's, and a kind that does not apply to a rig is refused naming both."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
from fault_matrix import (
    CAUSES,
    FAULTS_MD,
    HIL_GENEROUS,
    HIL_SUPPLY_TIMEOUT_S,
    HIL_UNDER_TEST,
    MATRIX_JSON,
    SUPPLY_KINDS,
    cases,
    docs_section,
    hil_config,
    must_show,
    run_matrix,
    stable,
    table,
)

from drivers.interface import S_I, S_STRAIN, S_V, new_sample
from orca_ctrl.runtime.injection import (
    LOOP_FAULTS,
    all_kinds,
    kinds_for,
    parse_injections,
)

ROOT = Path(__file__).resolve().parents[1]


def _published() -> list[dict]:
    return json.loads(MATRIX_JSON.read_text())


def test_the_docs_table_is_the_published_matrix_of_every_kind_on_every_rig():
    rows = _published()
    assert [(r["rig"], r["kind"]) for r in rows] == cases()
    assert docs_section(FAULTS_MD.read_text()) == table(rows)
    for r in rows:
        assert must_show(r) == [], (r["rig"], r["kind"], must_show(r))
        assert (r["fault"], CAUSES[r["kind"]][1] in r["detail"]) == (CAUSES[r["kind"]][0], True)


def test_must_show_fails_a_row_that_misses_any_of_it():
    good = next(r for r in _published() if r["rig"] == "sim" and r["kind"] == "reading_nan")
    assert must_show(good) == []
    for change in (
        {"exit": 0},
        {"ticks_detect_to_off": 3},
        {"ticks_detect_to_off": None},
        {"ticks_detect_to_off_in_log": 3},
        {"safe_state": {"reached": False}},
        {"cause_named": False},
        {"log_intact": False},
        {"tracebacks": 1},
    ):
        assert must_show({**good, **change}), change
    assert must_show({**good, "ticks_detect_to_off": 2}) == []
    # on the HIL rig the supply's own word: confirmed off, or honestly not where it cannot answer
    rows = {r["kind"]: r for r in _published() if r["rig"] == "hil"}
    for kind, confirmed in (("reading_nan", True), ("supply_timeout", False), ("supply_disconnect", False)):
        assert must_show(rows[kind]) == []
        for wrong in (not confirmed, None):
            assert must_show({**rows[kind], "output_off_confirmed": wrong}), (kind, wrong)


def test_the_hil_cases_keep_every_limit_generous_but_the_one_under_test():
    for rig, kind in cases():
        if rig != "hil":
            continue
        c = tomllib.loads(hil_config(kind))
        assert c["safety"] == {**HIL_GENEROUS, **HIL_UNDER_TEST.get(kind, {})}
        # the supply link is under test for the supply's kinds: its default timeout there
        assert c["rig"]["supply_timeout_s"] == (0.5 if kind in SUPPLY_KINDS else HIL_SUPPLY_TIMEOUT_S)
        tight = {k: v for k, v in c["safety"].items() if v != HIL_GENEROUS[k]}
        assert len(tight) <= 1 and all(v < HIL_GENEROUS[k] for k, v in tight.items()), (kind, tight)


def test_the_docs_kinds_table_names_every_kind_and_its_rigs():
    text = FAULTS_MD.read_text().split("## Kinds", 1)[1].split("\n## ", 1)[0]
    listed: dict[str, set[str]] = {}
    for line in text.splitlines():
        if line.startswith("| `"):
            cells = [c.strip() for c in line.strip("|").split("|")]
            for k in cells[0].split(","):
                listed[k.strip().strip("`")] = {x.strip() for x in cells[1].split(",")}
    aliases = {"nan", "stale"}
    code = {k: {rig for rig in ("sim", "hil") if k in kinds_for(rig)} for k in all_kinds() if k not in aliases}
    assert listed == code


@pytest.mark.parametrize("rig, kind", [("sim", "supply_timeout"), ("sim", "loadcell_stale"), ("hil", "reading_stale")])
def test_a_kind_that_does_not_apply_to_the_rig_is_refused_with_exit_2_naming_it(tmp_path, rig, kind):
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "orca_ctrl",
            "run",
            "--rig",
            rig,
            "--inject",
            f"{kind}@1",
            "--json",
            "--no-zenoh",
            "--log",
            str(tmp_path),
        ],
        check=False,
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    assert r.returncode == 2, r.stderr
    msg = r.stdout + r.stderr
    assert f"'{kind}'" in msg and f"on the {rig} rig" in msg
    assert ", ".join(kinds_for(rig)) in msg.replace("\n", " ")
    assert not list(tmp_path.iterdir())  # refused before a run folder was made


def test_which_kinds_apply_where():
    sim, hil = set(kinds_for("sim")), set(kinds_for("hil"))
    assert set(LOOP_FAULTS) <= sim & hil
    assert {"reading_nan", "reading_spike", "reading_stale", "open_wire", "shorted_wire"} <= sim
    assert not {k for k in sim if k.startswith("supply_")} and "loadcell_stale" not in sim
    assert {
        "supply_timeout",
        "supply_garbage",
        "supply_disconnect",
        "supply_trip",
        "loadcell_stale",
        "reading_nan",
        "reading_spike",
        "open_wire",
        "shorted_wire",
    } <= hil
    assert kinds_for("hardware") == ()
    assert set(kinds_for("hil", external=True)) == set(LOOP_FAULTS)
    assert parse_injections(["host_stall@0.5"], rig="sim")[0].at_s == 0.5
    with pytest.raises(ValueError, match="does not apply on the hardware rig"):
        parse_injections(["host_stall@0.5"], rig="hardware")
    with pytest.raises(ValueError, match="allowed on the hil rig \\(external\\): host_stall"):
        parse_injections(["open_wire@1"], rig="hil", external=True)


def test_log_and_filter_kinds_need_a_log_and_the_ekf(tmp_path):
    conf = tmp_path / "c.toml"
    conf.write_text('[logging]\nenabled = false\n[estimator]\nkind = "passthrough"\n[controller]\nkind = "pi"\n')
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    for kind, words in (("log_write_failure", "logging.enabled"), ("estimator_divergence", "estimator.kind")):
        r = subprocess.run(
            [
                sys.executable,
                "-m",
                "orca_ctrl",
                "run",
                "--pace",
                "fast",
                "--config",
                str(conf),
                "--inject",
                f"{kind}@1",
                "--json",
                "--no-zenoh",
            ],
            check=False,
            capture_output=True,
            text=True,
            timeout=60,
            cwd=ROOT,
            env=env,
        )
        assert r.returncode == 2 and words in r.stdout + r.stderr, r.stderr


def _sim_rig(drive: str):
    from orca_ctrl.config import config_from_dict
    from sim_plant.rig import make_sim_rig

    cfg = config_from_dict({"controller": {"drive": drive}, "plant": {"noise_strain_std": 0.0}})
    rig = make_sim_rig(cfg)
    rig.warm()
    rig.start()
    return rig, cfg


@pytest.mark.parametrize("drive, u", [("voltage", 1.5), ("current", 4.0)])
def test_the_sim_rigs_open_and_shorted_wire_read_back_as_the_supply_would_and_carry_nothing(drive, u):
    s = new_sample()
    rig, cfg = _sim_rig(drive)
    lim_I, comp_V = 0.95 * cfg.safety.max_current_A, 0.9 * cfg.safety.max_voltage_V
    tick = 0

    def ticks(n):
        nonlocal tick
        for _ in range(n):
            rig.write(u)
            rig.advance(tick * rig.period_s, rig.period_s)
            rig.read(s)
            tick += 1

    for kind, (V_want, I_want) in (
        ("open_wire", ((comp_V if drive == "current" else u), 0.0)),
        ("shorted_wire", ((u if drive == "current" else lim_I) * 1e-6, u if drive == "current" else lim_I)),
    ):
        rig.inject(kind)
        steps, E0 = rig.steps, rig.plant.energy_in
        ticks(20)
        assert rig.steps > steps
        assert (s[S_V], s[S_I]) == pytest.approx((V_want, I_want), rel=1e-12, abs=1e-15)
        assert rig.plant.energy_in == E0  # the wire carries nothing
        assert math.isfinite(s[S_STRAIN])
        rig.inject(kind, on=False)
        ticks(3)
        assert s[S_I] > 0.1 and rig.plant.energy_in > E0  # back: the plant is heated again
        rig.inject("reading_spike")
        rig.read(s)
        spiked = s[S_STRAIN]
        rig.inject("reading_spike", on=False)
        rig.read(s)
        assert spiked - s[S_STRAIN] == pytest.approx(1.0, abs=1e-3)
    rig.stop()


@pytest.mark.timeout(600)
def test_the_fault_matrix_through_the_cli_is_the_published_one():
    """Every kind on every rig through the real CLI (~27 short runs): the must-show of every
    row, and the rows as published on every field a run must reproduce -- the sim rig's (fast
    pace: deterministic) all of them, the HIL rig's (real time, every limit generous but the
    one under test: fault_matrix.hil_config) all but the tick counts the host's timing moves,
    with the supply's own confirmation of its output off."""
    rows = run_matrix(workers=2)
    bad = {f"{r['rig']}/{r['kind']}": must_show(r) for r in rows if must_show(r)}
    assert not bad, bad
    published = _published()
    assert [(r["rig"], r["kind"]) for r in rows] == [(r["rig"], r["kind"]) for r in published] == cases()
    diff = {
        f"{a['rig']}/{a['kind']}": {k: (v, stable(b)[k]) for k, v in stable(a).items() if v != stable(b)[k]}
        for a, b in zip(rows, published)
        if stable(a) != stable(b)
    }
    assert not diff, diff  # (this run, published)
    assert np.all([r["ticks_detect_to_off"] <= 2 for r in rows])
