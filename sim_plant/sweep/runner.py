"""Run a grid on dask.distributed and write one resumable Parquet table.

Runs go to workers in batches (one task = many runs, so scheduling overhead stays
small next to the few milliseconds a run takes).  Workers return rows; the client
writes each finished batch as one Parquet part file in ``<out>.parts/`` (written to
a temporary name and renamed, so a killed sweep leaves only whole parts) and at the
end consolidates the parts and any earlier table into ``<out>``.  Each run has a
stable id, a hash of its scene, parameters and settings, so a rerun skips every run
already in a part or in the table.  A run that raises is a row with its error
string; a batch lost with its worker becomes error rows too: no row is ever lost.

Workers need nothing shared with the client but the installed package: no shared
filesystem, so ``--scheduler`` can point at any cluster.
"""

from __future__ import annotations

import logging
import math
import os
import shutil
import time
import uuid
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from .grid import SCENE_GRIDS, run_id

# The reference mesh (32 uniform sheath cells) at a 4x coarser step: 6-7x cheaper, metric
# errors of a few % at most (bench.accuracy; figures in docs/design-study.md).
DEFAULT_N_SHEATH = 32
DEFAULT_DT = 0.02
DEFAULT_T_MAX = 1800.0
DEFAULT_T_MAX_CYCLES = (
    36000.0  # s, simulated time of a whole wire-cycles run (a 15 mm sheath in still air settles over ~1e4 s)
)
PARAM_COLS_ORDER = ("scene", "model", "n_sheath", "dt_s", "error", "run_id", "wall_s", "finished")


@dataclass(frozen=True)
class Settings:
    """What, besides the parameters, changes a run's result (so it is part of the run id)."""

    scene: str = "wire-cycle"
    model: str = "radial"
    n_sheath: int = DEFAULT_N_SHEATH
    dt: float = DEFAULT_DT
    t_max: float = DEFAULT_T_MAX
    tol_C: float = 0.01  # wire-cycles: periodic steady state tolerance

    def key(self) -> dict[str, Any]:
        k = {"model": self.model, "n_sheath": int(self.n_sheath), "dt": float(self.dt), "t_max": float(self.t_max)}
        if self.scene == "wire-cycles":
            k["tol_C"] = float(self.tol_C)
        return k


# -- one run -----------------------------------------------------------------


def _actuator(params: dict[str, float]):
    from ..actuator import Actuator

    return Actuator(
        k_matrix=params["k_matrix"],
        R_c=params["rc"],
        h=params["h"],
        thickness_mm=params["thickness_mm"],
        sigma=params["sigma"],
    )


def run_point(params: dict[str, float], s: Settings) -> dict[str, Any]:
    """Metrics of one run, plus ``model`` (the one used) and ``finished``."""
    if s.scene == "wire-cycle":
        from ..scenes.wire_cycle import wire_cycle

        r = wire_cycle(
            _actuator(params),
            params["hold_s"],
            params["t0"],
            model=s.model,
            dt=s.dt,
            n_sheath=s.n_sheath,
            t_max=s.t_max,
            record_every=0,
        )
        return {
            **{m: r[m] for m in SCENE_GRIDS["wire-cycle"].metrics},
            "model": r["model"],
            "finished": bool(r["finished"]),
        }
    if s.scene == "wire-cycles":
        from ..scenes.wire_cycles import wire_cycles

        r = wire_cycles(
            _actuator(params),
            params["hold_s"],
            params["period"],
            model=s.model,
            dt=s.dt,
            n_sheath=s.n_sheath,
            t_max=s.t_max,
            tol_C=s.tol_C,
            per_cycle=False,
        )
        first = r["first"]
        out = {m: r.get(m) for m in SCENE_GRIDS["wire-cycles"].metrics if not m.startswith("first_")}
        out.update(
            {
                "first_energy_per_cycle_J": first["energy_per_cycle_J"],
                "first_deactivation_time_s": first["deactivation_time_s"],
                "first_T2_max_C": first["T2_max_C"],
            }
        )
        return {**out, "model": r["model"], "finished": bool(r["converged"])}
    if s.scene == "wire-pulse":
        from ..scenes.wire_pulse import wire_pulse

        r = wire_pulse(
            _actuator(params), params["voltage"], model=s.model, t_max=min(s.t_max, 600.0), dt=s.dt, n_sheath=s.n_sheath
        )
        return {
            **{m: r[m] for m in SCENE_GRIDS["wire-pulse"].metrics},
            "model": r["model"],
            "finished": r["cooling_time_s"] is not None,
        }
    raise ValueError(f"scene: must be one of {sorted(SCENE_GRIDS)} (got {s.scene!r})")


def run_batch(points: list[dict[str, Any]], s: Settings) -> list[dict[str, Any]]:
    """Worker task: one row per point (``points`` carry their ``run_id``); never raises for a run."""
    metrics = SCENE_GRIDS[s.scene].metrics
    rows = []
    for pt in points:
        params = {k: v for k, v in pt.items() if k != "run_id"}
        t = time.perf_counter()
        try:
            r = run_point(params, s)
            err = None
        except Exception as e:  # noqa: BLE001 -- a failed run is a row with its error, never a lost row
            r = {m: None for m in metrics} | {"model": None, "finished": False}
            err = f"{type(e).__name__}: {e}"
        rows.append(_row(pt, r, s, err, time.perf_counter() - t))
    return rows


def _row(pt: dict[str, Any], r: dict[str, Any], s: Settings, err: str | None, wall: float) -> dict:
    radial = r.get("model") == "radial" or (r.get("model") is None and s.model != "lumped")
    return {
        **pt,
        **r,
        "scene": s.scene,
        "n_sheath": int(s.n_sheath) if radial else None,
        "dt_s": float(s.dt),
        "error": err,
        "wall_s": float(wall),
    }


def schema(scene: str) -> pa.Schema:
    g = SCENE_GRIDS[scene]
    fields = [pa.field(a, pa.float64()) for a in g.axes]
    fields += [pa.field(m, pa.bool_() if m in g.bool_metrics else pa.float64()) for m in g.metrics]
    fields += [
        pa.field("scene", pa.string()),
        pa.field("model", pa.string()),
        pa.field("n_sheath", pa.int32()),
        pa.field("dt_s", pa.float64()),
        pa.field("error", pa.string()),
        pa.field("run_id", pa.string()),
        pa.field("wall_s", pa.float64()),
        pa.field("finished", pa.bool_()),
    ]
    return pa.schema(fields)


# -- warm-up -------------------------------------------------------------------


def warm(s: Settings) -> float:
    """Compile (or load from numba's cache) the kernels a run uses; returns seconds."""
    t = time.perf_counter()
    g = SCENE_GRIDS[s.scene]()
    run_point(g.points()[0], Settings(**{**s.__dict__, "t_max": 2.0 if s.scene != "wire-cycles" else 30.0}))
    return time.perf_counter() - t


try:
    from distributed.diagnostics.plugin import WorkerPlugin
except ImportError:  # pragma: no cover - distributed is a dependency
    WorkerPlugin = object  # type: ignore[misc,assignment]


class WarmupPlugin(WorkerPlugin):
    """Warms every worker, including ones that join later, before it takes a task."""

    name = "orca-sweep-warmup"

    def __init__(self, settings: Settings):
        self.settings = settings

    def setup(self, worker):
        worker.orca_sweep_compile_s = warm(self.settings)


def _compile_seconds(dask_worker=None) -> float:
    return float(getattr(dask_worker, "orca_sweep_compile_s", math.nan))


# -- the sweep -------------------------------------------------------------------


@dataclass
class SweepResult:
    rows: int = 0
    failed: int = 0
    ran: int = 0
    skipped: int = 0
    wall_s: float = 0.0
    runs_per_s: float | None = None
    cluster_start_s: float = 0.0
    compile_s: float = 0.0
    consolidate_s: float = 0.0
    total_s: float = 0.0
    workers: int = 0
    batch_size: int = 0
    out: str = ""
    extra: dict = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        return {
            "rows": self.rows,
            "failed": self.failed,
            "wall_s": self.wall_s,
            "runs_per_s": self.runs_per_s,
            "out": self.out,
            "ran": self.ran,
            "skipped": self.skipped,
            "resumed": self.skipped > 0,
            "cluster_start_s": self.cluster_start_s,
            "compile_s": self.compile_s,
            "consolidate_s": self.consolidate_s,
            "total_s": self.total_s,
            "workers": self.workers,
            "batch_size": self.batch_size,
            **self.extra,
        }


class TableConflict(ValueError):
    """The output already holds runs of another grid or other settings."""


def parts_dir(out: Path) -> Path:
    return out.with_name(out.name + ".parts")


def done_ids(out: Path, retry_failed: bool = False) -> set[str]:
    """Run ids already in the table or in whole part files."""
    done: set[str] = set()
    files = ([out] if out.exists() else []) + sorted(parts_dir(out).glob("part-*.parquet"))
    for f in files:
        t = pq.read_table(f, columns=["run_id", "error"])
        ids = t.column("run_id").to_pylist()
        if retry_failed:
            errs = t.column("error").to_pylist()
            ids = [i for i, e in zip(ids, errs) if e is None]
        done.update(ids)
    return done


def _write_part(rows: list[dict], sch: pa.Schema, pdir: Path) -> Path:
    table = pa.Table.from_pylist(rows, schema=sch)
    name = f"part-{time.time_ns():020d}-{uuid.uuid4().hex[:8]}.parquet"
    tmp = pdir / (name + ".tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, pdir / name)  # atomic: a kill leaves whole parts only
    return pdir / name


def consolidate(out: Path, scene: str, order: list[str]) -> tuple[int, int]:
    """Merge the existing table and the parts into ``out`` (rows of ``order`` only, in that
    order, the newest row of a run id winning); remove the parts.  Returns (rows, failed)."""
    sch = schema(scene)
    pdir = parts_dir(out)
    files = ([out] if out.exists() else []) + sorted(pdir.glob("part-*.parquet"))
    latest: dict[str, tuple[int, int]] = {}
    tables = []
    for fi, f in enumerate(files):
        t = pq.read_table(f).select(sch.names).cast(sch)
        tables.append(t)
        for ri, rid in enumerate(t.column("run_id").to_pylist()):
            latest[rid] = (fi, ri)
    take = [latest[r] for r in order if r in latest]
    merged = pa.concat_tables(tables) if tables else sch.empty_table()
    offsets = [0]
    for t in tables:
        offsets.append(offsets[-1] + t.num_rows)
    result = merged.take(pa.array([offsets[fi] + ri for fi, ri in take], type=pa.int64()))
    tmp = out.with_name(out.name + ".tmp")
    pq.write_table(result, tmp, row_group_size=8192)
    os.replace(tmp, out)
    shutil.rmtree(pdir, ignore_errors=True)
    failed = sum(e is not None for e in result.column("error").to_pylist())
    return result.num_rows, failed


def default_batch_size(n_runs: int, workers: int) -> int:
    # ~24 tasks per worker: small enough to balance runs of unequal cost (a thick
    # sheath's long cool-down costs 10x a thin one), large enough that the ~1 ms of
    # scheduling per task stays well under 1 % of a task.
    return max(1, min(64, math.ceil(n_runs / max(1, workers) / 24)))


def start_cluster(workers: int):
    """A local cluster on loopback: ``workers`` processes, one thread each."""
    from distributed import LocalCluster

    return LocalCluster(
        n_workers=workers,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
        silence_logs=logging.ERROR,
    )


def run_sweep(
    points: list[dict[str, float]],
    settings: Settings,
    out: str | Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    client=None,
    batch_size: int | None = None,
    retry_failed: bool = False,
    progress: bool = True,
    on_batch: Callable[[int, int], None] | None = None,
    grid_points: list[dict[str, float]] | None = None,
) -> SweepResult:
    """Run ``points`` (parameter dicts of ``settings.scene``) and write ``out``.

    Cluster: ``client`` (an existing dask Client), else ``scheduler`` (address of a
    running scheduler), else a LocalCluster of ``workers`` processes.  ``points`` are
    not validated here (grids are validated when built); a point the scene rejects
    becomes an error row.  ``grid_points`` (default ``points``) is the whole study
    ``points`` belong to (``--limit`` runs a prefix): the table keeps its rows, in its
    order.  A table or parts folder holding runs outside it (another grid, or other
    settings) raises TableConflict rather than being merged or dropped.
    """
    from distributed import Client, as_completed

    t_all = time.perf_counter()
    out = Path(out)
    if out.suffix == "":
        out = out.with_suffix(".parquet")
    res = SweepResult(out=str(out))
    key = settings.key()
    ids = [run_id(settings.scene, p, key) for p in points]
    all_ids = ids if grid_points is None else [run_id(settings.scene, p, key) for p in grid_points]
    if len(set(ids)) != len(ids) or len(set(all_ids)) != len(all_ids):
        raise ValueError("points: duplicate parameter combinations")
    if not set(ids) <= set(all_ids):
        raise ValueError("points: must be part of grid_points")
    foreign = done_ids(out) - set(all_ids)
    if foreign:
        raise TableConflict(
            f"out: {out} already holds {len(foreign)} runs that are not in this grid with these settings "
            f"(scene {settings.scene}, model {settings.model}, n_sheath {settings.n_sheath}, dt {settings.dt:g} s, "
            f"t_max {settings.t_max:g} s); write to another --out or remove it"
        )
    out.parent.mkdir(parents=True, exist_ok=True)
    pdir = parts_dir(out)
    pdir.mkdir(exist_ok=True)
    for tmp in pdir.glob("*.tmp"):
        tmp.unlink()  # a part the kill interrupted: its runs are redone
    done = done_ids(out, retry_failed)
    todo = [{**p, "run_id": i} for p, i in zip(points, ids) if i not in done]
    res.skipped = len(points) - len(todo)
    sch = schema(settings.scene)

    cluster = own_client = None
    try:
        if todo:
            t = time.perf_counter()
            if client is None:
                if scheduler:
                    client = own_client = Client(scheduler, timeout="10s")
                else:
                    cluster = start_cluster(workers or os.cpu_count() or 1)
                    client = own_client = Client(cluster)
                client.wait_for_workers(1)
            res.cluster_start_s = time.perf_counter() - t
            t = time.perf_counter()
            client.register_plugin(WarmupPlugin(settings))
            res.compile_s = time.perf_counter() - t
            comp = [c for c in client.run(_compile_seconds).values() if math.isfinite(c)]
            res.extra["compile_s_per_worker_max"] = max(comp) if comp else None
            res.workers = len(client.scheduler_info()["workers"])
            bs = batch_size or default_batch_size(len(todo), res.workers)
            res.batch_size = bs
            cpu0 = client.run(time.process_time)
            t = time.perf_counter()
            res.ran = _execute(client, todo, settings, sch, pdir, bs, progress, on_batch, as_completed)
            res.wall_s = time.perf_counter() - t
            cpu1 = client.run(time.process_time)
            # CPU seconds the workers spent in the sweep: wall_s * workers much above this
            # means the workers waited for a core (a shared machine), not for the scheduler.
            res.extra["worker_cpu_s"] = sum(cpu1[w] - cpu0[w] for w in cpu1 if w in cpu0)
            res.runs_per_s = res.ran / res.wall_s if res.wall_s > 0 else None
    except BaseException:
        if not any(pdir.iterdir()):
            pdir.rmdir()  # nothing written: leave no empty parts folder behind
        raise
    finally:
        if own_client is not None:
            own_client.close()
        if cluster is not None:
            cluster.close()
    t = time.perf_counter()
    res.rows, res.failed = consolidate(out, settings.scene, all_ids)
    res.consolidate_s = time.perf_counter() - t
    res.total_s = time.perf_counter() - t_all
    return res


def _batches(todo: list[dict], bs: int) -> Iterable[list[dict]]:
    # Interleave (stride) so each batch mixes cheap and expensive corners of the grid.
    n = math.ceil(len(todo) / bs)
    for b in range(n):
        yield todo[b::n]


def _execute(client, todo, settings, sch, pdir, bs, progress, on_batch, as_completed) -> int:
    futures = {}
    for batch in _batches(todo, bs):
        f = client.submit(run_batch, batch, settings, pure=False)
        futures[f] = batch
    bar = _Bar(len(todo)) if progress else None
    ran = 0
    try:
        for f in as_completed(futures):
            batch = futures.pop(f)
            try:
                rows = f.result()
            except Exception as e:  # noqa: BLE001 -- the worker died with the batch: rows with the error
                err = f"batch lost: {type(e).__name__}: {e}"
                rows = [
                    _row(
                        pt,
                        {m: None for m in SCENE_GRIDS[settings.scene].metrics} | {"model": None, "finished": False},
                        settings,
                        err,
                        math.nan,
                    )
                    for pt in batch
                ]
            _write_part(rows, sch, pdir)
            ran += len(rows)
            if bar:
                bar.advance(len(rows))
            if on_batch:
                on_batch(ran, len(todo))
    finally:
        if bar:
            bar.close()
        for f in futures:
            f.cancel()
    return ran


class _Bar:
    """rich progress on stderr: runs done, rate and time left."""

    def __init__(self, total: int):
        from rich.console import Console
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            ProgressColumn,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )
        from rich.text import Text

        class Rate(ProgressColumn):
            def render(self, task):
                return Text(f"{task.speed:7.1f} runs/s" if task.speed else "    -- runs/s")

        self.p = Progress(
            TextColumn("sweep"),
            BarColumn(),
            MofNCompleteColumn(),
            Rate(),
            TextColumn("left"),
            TimeRemainingColumn(),
            TimeElapsedColumn(),
            console=Console(stderr=True),
            speed_estimate_period=10.0,
        )
        self.p.start()
        self.task = self.p.add_task("sweep", total=total)

    def advance(self, n: int) -> None:
        self.p.advance(self.task, n)

    def close(self) -> None:
        self.p.stop()
