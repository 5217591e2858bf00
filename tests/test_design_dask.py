"""Scale-out as documented: a scheduler and two workers started as separate processes with the
`dask scheduler` / `dask worker` command lines (run as `python -m distributed.cli.dask_scheduler` /
`dask_worker`, the modules behind those commands, so the test needs nothing on PATH; loopback
only), the sweep pointed at them with --scheduler, the table checked against direct runs, the
scheduler's task stream showing batches on both workers; every process torn down by its id."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from sim_plant.actuator import Actuator
from sim_plant.scenes.wire_cycles import wire_cycles

ROOT = Path(__file__).resolve().parent.parent
SCHEDULER = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
WORKER = [sys.executable, "-m", "distributed.cli.dask_worker"]


def _spawn(args: list[str], log: Path) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    # own session: the group (a worker's nanny and its worker process) is ended by this id alone;
    # the child keeps its own copy of the log's descriptor
    with open(log, "w") as fh:
        return subprocess.Popen(args, stdout=fh, stderr=subprocess.STDOUT, env=env, start_new_session=True, cwd=ROOT)


def _stop(p: subprocess.Popen) -> None:
    if p.poll() is None:
        try:
            os.killpg(p.pid, signal.SIGTERM)
            p.wait(timeout=15)
        except (ProcessLookupError, subprocess.TimeoutExpired):
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            p.wait(timeout=10)


def test_sweep_on_a_scheduler_and_workers_started_by_hand(tmp_path):
    sched_file = tmp_path / "scheduler.json"
    procs = []
    try:
        procs.append(
            _spawn(
                [
                    *SCHEDULER,
                    "--host",
                    "127.0.0.1",
                    "--port",
                    "0",
                    "--no-dashboard",
                    "--scheduler-file",
                    str(sched_file),
                ],
                tmp_path / "scheduler.log",
            )
        )
        deadline = time.monotonic() + 120
        while not sched_file.exists() and time.monotonic() < deadline:
            assert procs[0].poll() is None, (tmp_path / "scheduler.log").read_text()
            time.sleep(0.1)
        assert sched_file.exists(), "scheduler did not start within 120 s"
        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        for i in range(2):
            procs.append(
                _spawn(
                    [
                        *WORKER,
                        address,
                        "--nthreads",
                        "1",
                        "--nworkers",
                        "1",
                        "--no-dashboard",
                        "--host",
                        "127.0.0.1",
                        "--name",
                        f"w{i}",
                    ],
                    tmp_path / f"worker{i}.log",
                )
            )
        from distributed import Client

        with Client(address, timeout="60s") as c:
            c.wait_for_workers(2, timeout=120)
            names = {w["name"]: a for a, w in c.scheduler_info(n_workers=-1)["workers"].items()}
            assert set(names) == {"w0", "w1"}
            c.get_task_stream()  # starts the scheduler's task-stream record before the sweep

            grid = tmp_path / "g.toml"
            grid.write_text(
                'scene = "wire-cycles"\n[grid]\nk_matrix = [0.28, 1.0]\nrc = [1.5e-3]\n'
                "thickness_mm = [2, 4]\nhold_s = 0\nperiod = [0, 30]\n"
            )
            out = tmp_path / "cycles.parquet"
            code = "import sys; from orca_ctrl.cli import main; sys.argv[0] = 'orca-ctrl'; main()"
            r = subprocess.run(
                [
                    sys.executable,
                    "-c",
                    code,
                    "sweep",
                    "--grid",
                    str(grid),
                    "--scheduler",
                    address,
                    "--out",
                    str(out),
                    "--n-sheath",
                    "8",
                    "--dt",
                    "0.02",
                    "--batch-size",
                    "2",
                    "--no-progress",
                    "--json",
                ],
                capture_output=True,
                text=True,
                timeout=300,
                check=False,
                env={**os.environ, "PYTHONPATH": str(ROOT)},
            )
            # every batch the sweep submitted, by the worker that ran it
            stream = [t for t in c.get_task_stream() if str(t["key"]).startswith("run_batch")]
        assert r.returncode == 0, r.stderr
        d = json.loads(r.stdout)
        assert (d["rows"], d["failed"], d["workers"], d["scene"]) == (8, 0, 2, "wire-cycles")
        rows = pq.read_table(out).to_pylist()
        assert len(rows) == 8
        for row in rows:
            direct = wire_cycles(
                Actuator(k_matrix=row["k_matrix"], R_c=row["rc"], thickness_mm=row["thickness_mm"]),
                row["hold_s"],
                row["period"],
                dt=0.02,
                n_sheath=8,
                per_cycle=False,
            )
            assert row["energy_per_cycle_J"] == pytest.approx(direct["energy_per_cycle_J"], rel=1e-12)
            assert row["sustainable"] is direct["sustainable"] and row["converged"] is True
            assert row["error"] is None
        # the work was spread: 8 runs in batches of 2 are 4 tasks; with one thread each, the scheduler
        # hands both idle workers work at once, and a task already running is never stolen
        per_worker = {n: sum(t["worker"] == a for t in stream) for n, a in names.items()}
        assert sum(per_worker.values()) == len(stream) == 4, (per_worker, stream)
        assert all(v >= 1 for v in per_worker.values()), per_worker
        assert all(t["status"] == "OK" for t in stream)
        assert all(p.poll() is None for p in procs), "a process of the cluster died during the sweep"
    finally:
        for p in reversed(procs):
            _stop(p)
    assert all(p.poll() is not None for p in procs)
