"""sweep: grids, the Dask runner on a real LocalCluster (loopback only), resume after a
kill, failed runs as rows, grid file validation through the CLI, the --json summary."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import pyarrow.parquet as pq
import pytest
import typer
from typer.testing import CliRunner

from orca_ctrl.cli import sweep as sweep_cli
from sim_plant.actuator import Actuator
from sim_plant.scenes.wire_cycle import wire_cycle
from sim_plant.scenes.wire_pulse import wire_pulse
from sim_plant.sweep import grid as G
from sim_plant.sweep.figures import make_figures
from sim_plant.sweep.runner import Settings, run_sweep, start_cluster

FAST = Settings(n_sheath=8, dt=0.02)  # cheap settings: these tests check plumbing, not accuracy
METRICS = G.WireCycleGrid.metrics
REQUIRED_COLUMNS = {
    "k_matrix",
    "rc",
    "h",
    "hold_s",
    "thickness_mm",
    "t0",
    *METRICS,
    "model",
    "n_sheath",
    "dt_s",
    "error",
    "run_id",
    "wall_s",
}
SMALL = G.WireCycleGrid(k_matrix=[0.2, 1.4], rc=[1e-5, 4e-3], hold_s=[0.0, 6.0], thickness_mm=[2.0], t0=[25.0, 56.0])


@pytest.fixture(scope="module")
def client():
    from distributed import Client

    with warnings.catch_warnings():
        # distributed times the creation of its scratch folder and warns past 1 s, which
        # happens on a loaded machine; a timing remark, not a fault of the code under test.
        warnings.filterwarnings(
            "ignore", message="Creating scratch directories is taking a surprisingly long time", category=UserWarning
        )
        cluster = start_cluster(2)
    with cluster, Client(cluster) as c:
        yield c


def _rows(path) -> list[dict]:
    return pq.read_table(path).to_pylist()


def _cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    code = "import sys; from orca_ctrl.cli import main; sys.argv[0] = 'orca-ctrl'; main()"
    return subprocess.run(
        [sys.executable, "-c", code, *args], check=False, capture_output=True, text=True, timeout=timeout
    )


def _isolated_app() -> typer.Typer:
    """Only the sweep command (other commands are not under test here)."""
    app = typer.Typer()

    @app.callback()
    def _root():
        pass

    sweep_cli.register(app, typer.Typer())
    return app


# -- grids ----------------------------------------------------------------------


def test_thesis_grid_is_the_source_grid():
    g = G.thesis_grid()
    assert len(g) == 6048 == len(g.points())
    assert g.k_matrix == [0.2, 0.4, 0.6, 0.8, 1.0, 1.2, 1.4]
    assert g.rc[:4] == [1e-5, 2e-5, 4e-5, 7e-5] and g.rc[-4:] == [1e-2, 2e-2, 4e-2, 7e-2] and len(g.rc) == 16
    assert (g.h, g.hold_s, g.thickness_mm, g.t0) == ([5, 15, 35], [0, 6, 10], [2, 4, 15], [25, 56])
    ids = {G.run_id("wire-cycle", p, FAST.key()) for p in g.points()}
    assert len(ids) == 6048


def test_run_id_is_stable_and_keyed_by_settings():
    p = SMALL.points()[3]
    assert G.run_id("wire-cycle", p, FAST.key()) == G.run_id("wire-cycle", dict(reversed(p.items())), FAST.key())
    assert G.run_id("wire-cycle", p, FAST.key()) != G.run_id("wire-cycle", p, Settings(n_sheath=8, dt=0.01).key())


def test_grid_file_parses(tmp_path):
    f = tmp_path / "g.toml"
    f.write_text('scene = "wire-cycle"\n[grid]\nk_matrix = [0.2, 0.6]\nrc = [1e-3, 4e-3, 7e-3]\nthickness_mm = 4\n')
    g = G.load_grid(f)
    assert len(g) == 6 and all(p["thickness_mm"] == 4.0 and p["h"] == 15.0 for p in g.points())
    f.write_text('scene = "wire-pulse"\n[grid]\nvoltage = [1, 2]\nh = [5, 35]\n')
    assert len(G.load_grid(f)) == 4


# -- the runner --------------------------------------------------------------------


def test_results_match_direct_wire_cycle_calls(client, tmp_path):
    out = tmp_path / "small.parquet"
    res = run_sweep(SMALL.points(), FAST, out, client=client, batch_size=3, progress=False)
    assert (res.rows, res.failed, res.ran, res.skipped) == (16, 0, 16, 0)
    assert not (tmp_path / "small.parquet.parts").exists()
    rows = _rows(out)
    assert REQUIRED_COLUMNS <= set(rows[0])
    assert len({r["run_id"] for r in rows}) == 16
    for r in rows:
        act = Actuator(k_matrix=r["k_matrix"], R_c=r["rc"], h=r["h"], thickness_mm=r["thickness_mm"])
        direct = wire_cycle(act, r["hold_s"], r["t0"], model="radial", dt=0.02, n_sheath=8, record_every=0)
        for m in METRICS:
            assert r[m] == pytest.approx(direct[m], rel=1e-12, abs=0) if direct[m] is not None else r[m] is None, m
        assert (r["model"], r["n_sheath"], r["dt_s"], r["error"]) == ("radial", 8, 0.02, None)
        assert r["wall_s"] > 0
    # the reset step runs only from 25 degC (scenes.md)
    assert all((r["reset_time_s"] is None) == (r["t0"] == 56.0) for r in rows)

    figs = make_figures(out, tmp_path / "fig", dpi=40, processes=2)  # the spawned-pool path
    assert figs["pngs"] >= 8 and all(Path(p).stat().st_size > 1000 for p in figs["files"])
    text = Path(figs["summary"]).read_text()
    assert "16 runs, 0 failed" in text and "**Holding energy.**" in text


def test_wire_pulse_grid_matches_direct_calls(client, tmp_path):
    g = G.WirePulseGrid(voltage=[1.0, 3.0], thickness_mm=[1.0])
    s = Settings(scene="wire-pulse", model="auto", n_sheath=8, dt=0.01, t_max=300.0)
    res = run_sweep(g.points(), s, tmp_path / "pulse.parquet", client=client, progress=False)
    assert (res.rows, res.failed) == (2, 0)
    for r in _rows(tmp_path / "pulse.parquet"):
        d = wire_pulse(Actuator(), r["voltage"], model="auto", t_max=300.0, dt=0.01, n_sheath=8)
        assert r["model"] == d["model"] == "lumped"
        for m in G.WirePulseGrid.metrics:
            assert r[m] == pytest.approx(d[m], rel=1e-12)


def test_failing_run_is_a_row_with_its_error(client, tmp_path):
    # The grid model would reject k_matrix = -1; points handed to the runner directly are
    # not validated, so the Actuator rejects it inside the worker, as any run fault would.
    pts = SMALL.points()[:5]
    pts[2] = {**pts[2], "k_matrix": -1.0}
    out = tmp_path / "fail.parquet"
    res = run_sweep(pts, FAST, out, client=client, batch_size=2, progress=False)
    assert (res.rows, res.failed) == (5, 1)
    rows = _rows(out)
    bad = [r for r in rows if r["error"] is not None]
    assert len(bad) == 1 and bad[0]["k_matrix"] == -1.0
    assert "ValidationError" in bad[0]["error"] and "k_matrix" in bad[0]["error"]
    assert all(bad[0][m] is None for m in METRICS)
    assert all(r["activation_energy_J"] > 0 for r in rows if r["error"] is None)
    # a failed row counts as done; --retry-failed runs it again (and it fails again)
    again = run_sweep(pts, FAST, out, client=client, progress=False)
    assert (again.ran, again.skipped, again.rows) == (0, 5, 5)
    retry = run_sweep(pts, FAST, out, client=client, retry_failed=True, progress=False)
    assert (retry.ran, retry.skipped, retry.rows, retry.failed) == (1, 4, 5, 1)
    assert len({r["run_id"] for r in _rows(out)}) == 5


def test_scheduler_address_and_json_keys(client, tmp_path):
    out = tmp_path / "viasched.parquet"
    f = tmp_path / "g.toml"
    f.write_text("[grid]\nk_matrix = [0.4, 1.0]\nrc = [1e-3, 4e-3]\nthickness_mm = 4\n")
    addr = client.scheduler.address
    assert addr.startswith("tcp://127.0.0.1:")
    base = [
        "sweep",
        "--grid",
        str(f),
        "--out",
        str(out),
        "--scheduler",
        addr,
        "--n-sheath",
        "8",
        "--dt",
        "0.02",
        "--json",
        "--no-progress",
    ]
    first = CliRunner().invoke(_isolated_app(), [*base, "--limit", "1"])
    assert first.exit_code == 0, first.output
    assert json.loads(first.stdout)["rows"] == 1
    # the same table with another step: refused (exit 2), the table untouched
    other = CliRunner().invoke(_isolated_app(), [*base[:-4], "--dt", "0.01", "--json", "--no-progress"])
    assert other.exit_code == 2 and "out: " in other.stderr and "dt 0.01 s" in other.stderr, other.output
    assert len(_rows(out)) == 1 and not (tmp_path / "viasched.parquet.parts").exists()
    r = CliRunner().invoke(_isolated_app(), [*base, "--figures", str(tmp_path / "fig")])
    assert r.exit_code == 0, r.output
    lines = [ln for ln in r.stdout.splitlines() if ln.strip()]
    assert len(lines) == 1
    d = json.loads(lines[0])
    for k in ("rows", "failed", "wall_s", "runs_per_s", "out", "skipped", "resumed", "cluster_start_s", "compile_s"):
        assert k in d, k
    assert (d["rows"], d["failed"], d["ran"], d["skipped"], d["resumed"], d["out"]) == (4, 0, 3, 1, True, str(out))
    assert d["runs_per_s"] > 0 and d["wall_s"] > 0 and d["workers"] == 2
    # 8 metrics, no holding-energy map (t_H = 0 only: all zero)
    assert d["figures"]["pngs"] == 7 and (tmp_path / "fig" / "summary.md").exists()
    assert client.scheduler_info()["workers"]  # the CLI did not shut the shared cluster down


# -- the CLI: validation ------------------------------------------------------------------


@pytest.mark.parametrize(
    "body, field, expect",
    [
        ("[grid]\nrc = [1e-3, 0.5]\n", "grid.rc", "[1e-06, 0.1] K m^2/W"),
        ("[grid]\nhold_s = -1\n", "grid.hold_s", "[0, 600] s"),
        ("[grid]\nk_matrix = [0.01]\n", "grid.k_matrix", "[0.05, 5] W/(m K)"),
        ("[grid]\nthickness = [2]\n", "grid.thickness", "thickness_mm in [0.1, 30] mm"),
        ('scene = "wire-track"\n', "scene", "wire-cycle"),
        ('scene = "wire-pulse"\n[grid]\nvoltage = [0, 1]\n', "grid.voltage", "(0, 60] V"),
        ("[grid]\nrc = [1e-3, 1e-3]\n", "grid.rc", "distinct"),
        ("[grid\n", "grid", "not valid TOML"),
    ],
)
def test_bad_grid_file_exits_2_naming_field_and_range(tmp_path, body, field, expect):
    f = tmp_path / "bad.toml"
    f.write_text(body)
    out = tmp_path / "never.parquet"
    r = CliRunner().invoke(_isolated_app(), ["sweep", "--grid", str(f), "--out", str(out), "--json"])
    assert r.exit_code == 2, r.output
    assert f"error: {field}" in r.stderr and expect in r.stderr
    assert r.stdout == "" and not out.exists()


@pytest.mark.parametrize(
    "opt, value, expect",
    [
        ("--n-sheath", "0", "n_sheath: 0 is outside the allowed range [1, 512]"),
        ("--dt", "0.5", "dt: 0.5 is outside the allowed range [1e-05, 0.1] s"),
        ("--workers", "0", "workers: 0 is outside the allowed range [1, 256]"),
        ("--model", "fem", "model: must be one of radial, lumped, auto"),
        ("--scheduler", "not an address", "scheduler: expected an address"),
    ],
)
def test_bad_option_exits_2(tmp_path, opt, value, expect):
    r = CliRunner().invoke(_isolated_app(), ["sweep", "--out", str(tmp_path / "x.parquet"), opt, value])
    assert r.exit_code == 2 and expect in r.stderr, r.output


# -- resume after a kill ------------------------------------------------------------------------


def test_resume_after_kill(tmp_path):
    f = tmp_path / "g.toml"
    f.write_text(
        "[grid]\nk_matrix = [0.2, 0.6, 1.0, 1.4]\nrc = [1e-5, 1e-4, 1e-3, 1e-2, 7e-2]\n"
        "thickness_mm = [2, 15]\nhold_s = [0, 10]\n"
    )
    g = G.load_grid(f)
    n = len(g)  # 80 runs
    out = tmp_path / "resume.parquet"
    parts = tmp_path / "resume.parquet.parts"
    # Reference mesh and step: slow enough (tens of ms a run) to be killed mid-way.
    args = [
        "sweep",
        "--grid",
        str(f),
        "--out",
        str(out),
        "--workers",
        "1",
        "--batch-size",
        "4",
        "--n-sheath",
        "32",
        "--dt",
        "0.005",
        "--no-progress",
        "--json",
    ]
    code = "import sys; from orca_ctrl.cli import main; sys.argv[0] = 'orca-ctrl'; main()"
    proc = subprocess.Popen(
        [sys.executable, "-c", code, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True
    )
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and proc.poll() is None:
            if len(list(parts.glob("part-*.parquet"))) >= 3:
                break
            time.sleep(0.05)
        assert proc.poll() is None, "sweep ended before it could be killed: " + proc.stderr.read().decode()
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)  # the CLI and its cluster's worker processes
        except ProcessLookupError:
            pass
        proc.wait(timeout=30)
        proc.stdout.close()
        proc.stderr.close()
    assert not out.exists()
    before = {r["run_id"]: r for p in parts.glob("part-*.parquet") for r in _rows(p)}
    assert 12 <= len(before) < n

    r = _cli(*args)
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["resumed"] is True and d["skipped"] == len(before) and d["ran"] == n - len(before)
    assert (d["rows"], d["failed"]) == (n, 0)
    rows = _rows(out)
    ids = [x["run_id"] for x in rows]
    s = Settings(n_sheath=32, dt=0.005)
    assert len(ids) == len(set(ids)) == n
    assert set(ids) == {G.run_id("wire-cycle", p, s.key()) for p in g.points()}
    by_id = {x["run_id"]: x for x in rows}
    for rid, old in before.items():  # rows from before the kill are kept as they were
        assert by_id[rid] == old
    assert not parts.exists()
