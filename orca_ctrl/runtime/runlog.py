"""The run folder (runtime.md "Run data").

``runs/<timestamp>-<rig>/`` holds ``config.toml`` + ``config.json`` (resolved),
``versions.json``, ``events.jsonl`` (one JSON object a line) and ``ticks.arrows``:
the per-tick records as an Arrow IPC *stream*, one record batch per flush.  Each
batch is serialised in memory and handed to the OS in a single write, so a SIGKILL
loses at most the rows since the last flush (``flush_s`` <= 1 s); a stream without
its end-of-stream marker is still read by pyarrow, pandas (via pyarrow) and polars
(``pl.read_ipc_stream``).  :func:`read_ticks` also tolerates a torn last batch.

The writer runs in its own thread and drains the loop's RecordRing; it sleeps
between flushes so it barely touches the GIL.

A write that fails -- during the run or only at the close, after the last tick (the last
rows, the end-of-stream marker, the last events, summary.json) -- is the run's failure to
record: ``failed`` names it ("at close: ..." for the latter), and the rows and events it
kept out of the files are counted in the summary (``log_rows_lost``, ``log_events_lost``).
"""

from __future__ import annotations

import datetime as _dt
import json
import logging
import platform
import sys
import threading
from collections import deque
from pathlib import Path

import numpy as np
import pyarrow as pa

from orca_ctrl.runtime.records import COLUMNS, RecordRing

log = logging.getLogger("orca_ctrl.runlog")

TICKS_FILE = "ticks.arrows"
EVENTS_FILE = "events.jsonl"

_INT_COLS = {"tick", "zone", "controller_zone", "fault"}
SCHEMA = pa.schema(
    [(c, pa.int64() if c in _INT_COLS else pa.float64()) for c in COLUMNS], metadata={"orca.schema": "ticks.v1"}
)


def versions() -> dict:
    out = {"python": sys.version.split()[0], "platform": platform.platform()}
    for name, _mod in (
        ("numpy", "numpy"),
        ("numba", "numba"),
        ("pyarrow", "pyarrow"),
        ("pydantic", "pydantic"),
        ("zenoh", "zenoh"),
    ):
        try:
            from importlib.metadata import version

            out[name] = version({"zenoh": "eclipse-zenoh"}.get(name, name))
        except Exception:  # noqa: BLE001 - a missing package is recorded, not fatal
            out[name] = None
    try:
        from importlib.metadata import version

        out["orca-ctrl"] = version("orca-ctrl")
    except Exception:  # noqa: BLE001
        from orca_ctrl import __dict__ as _d

        out["orca-ctrl"] = _d.get("__version__", "0.1.0+src")
    return out


def make_run_dir(parent: str | Path, rig_id: str) -> Path:
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    base = Path(parent) / f"{stamp}-{rig_id}"
    p = base
    n = 1
    while p.exists():
        p = Path(f"{base}-{n}")
        n += 1
    p.mkdir(parents=True)
    return p


def _json_default(o):
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


# one encoder for every event line: json.dumps(..., default=...) builds a new one per call,
# which cost several times the encoding of a small event (a fast run writes thousands)
_EVENT_ENCODER = json.JSONEncoder(default=_json_default)


class RunLog:
    """Writer thread for one run folder."""

    def __init__(
        self,
        run_dir: Path,
        ring: RecordRing,
        events: deque,
        flush_s: float = 0.5,
        queue_size: int | None = None,
        waiter=None,
    ):
        if not 0.0 < flush_s <= 1.0:
            raise ValueError(f"flush_s = {flush_s}: allowed range (0, 1] s")
        self.dir = Path(run_dir)
        self.ring = ring
        self.cursor = ring.consumer(queue_size)
        self.events = events
        self.flush_s = flush_s
        # waiter(seconds, stop_event) -> stopped: the loop's quiet_wait keeps us between ticks
        self._wait = waiter or (lambda s, ev: ev.wait(s))
        self.rows_written = 0
        self.batches = 0
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        # OSFile writes straight to the file descriptor (no user-space buffer): what
        # write_batch returned from is in the kernel and survives a SIGKILL.
        self._fh = pa.OSFile(str(self.dir / TICKS_FILE), "wb")
        self._writer = pa.ipc.new_stream(self._fh, SCHEMA)
        self._ev = open(self.dir / EVENTS_FILE, "a", encoding="utf-8")
        # the first conversion imports what pyarrow loads lazily (numpy.ma: 70 ms, 0.3 s beside a
        # real-time loop): done here, in the set-up, it does not delay the first batch of the run
        self._batch(np.zeros((1, len(COLUMNS))))
        self.closed = False
        # a write that failed (disk full, quota, file size limit): nothing more is written, and
        # ``on_failure(detail)`` tells the loop, which takes the safe state -- a run that cannot
        # record is a fault; the rows of the batches written before stay readable
        self.failed: str | None = None
        self.on_failure = None
        # what a failure kept out of the files, counted (never lost silently): the rows of the
        # batch that failed and those queued after it, the events likewise
        self.rows_lost = 0
        self.events_lost = 0
        # a failure once close() has begun (the loop has ended): its detail says "at close"
        self._closing = False
        self._ticks_closed = False

    @property
    def path(self) -> Path:
        return self.dir / TICKS_FILE

    def write_static(self, config_toml: str, config_json: str, extra_versions: dict | None = None) -> None:
        (self.dir / "config.toml").write_text(config_toml, encoding="utf-8")
        (self.dir / "config.json").write_text(config_json, encoding="utf-8")
        v = versions()
        if extra_versions:
            v.update(extra_versions)
        (self.dir / "versions.json").write_text(json.dumps(v, indent=2), encoding="utf-8")

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="orca-runlog", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        # flush_s minus a little so phase alignment never stretches the interval past flush_s
        while not self._wait(max(self.flush_s - 0.01, 0.001), self._stop):
            self.flush()
        self.flush()

    def flush(self) -> None:
        """Append everything the loop produced since the last flush (batch + events)."""
        with self._lock:
            if self._ticks_closed or self.failed is not None:
                return
            rows = None
            try:
                rows = self.cursor.take()
                if len(rows):
                    self._write_rows(rows)
                rows = None
                self._drain_events()
            except Exception as e:  # noqa: BLE001 - OSError, pyarrow's IOError: whatever stops the write
                if rows is not None:
                    self.rows_lost += len(rows)  # the batch that failed (a torn one is not read back)
                self._fail(e)

    def _fail(self, e: BaseException | str) -> None:
        what = e if isinstance(e, str) else f"{type(e).__name__}: {e}"
        self.failed = f"at close: {what}" if self._closing else what
        log.error("run log %s: cannot record (%s); %d rows recorded before", self.dir, self.failed, self.rows_written)
        if self.on_failure is not None:
            self.on_failure(self.failed)

    @staticmethod
    def _batch(rows: np.ndarray) -> pa.RecordBatch:
        arrays = []
        for i, name in enumerate(COLUMNS):
            col = rows[:, i]
            if name in _INT_COLS:
                arrays.append(pa.array(np.nan_to_num(col, nan=-1).astype(np.int64)))
            else:
                arrays.append(pa.array(col))
        return pa.RecordBatch.from_arrays(arrays, schema=SCHEMA)

    def _write_rows(self, rows: np.ndarray) -> None:
        self._writer.write_batch(self._batch(rows))
        self.rows_written += len(rows)
        self.batches += 1

    def _drain_events(self) -> None:
        encode = _EVENT_ENCODER.encode
        pending = 0  # written to the file object, not yet flushed to the OS
        try:
            while self.events:
                ev = self.events.popleft()
                pending += 1
                self._ev.write(encode(ev) + "\n")
            if pending:
                self._ev.flush()
        except BaseException:
            self.events_lost += pending
            raise

    def close_ticks(self) -> None:
        """Stop the writer thread, write what is queued and close the ticks file.  Separate
        from :meth:`close` so that a failure found here (the disk full at the end of the run)
        is taken as the run's fault before the events and the summary are closed."""
        if self._ticks_closed:
            return
        self._closing = True
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        self.flush()
        with self._lock:
            for step in (self._writer.close, self._fh.close):
                # the end-of-stream marker tells a clean close apart; after a failed write each
                # step may fail too: the close goes on (what was written stays readable)
                try:
                    step()
                except Exception as e:  # noqa: BLE001
                    if self.failed is None:
                        self._fail(e)
            if self.failed is not None:
                self.rows_lost += len(self.cursor.take())  # queued after the failure
            self._ticks_closed = True

    def close_events(self) -> None:
        """Write the events still queued and close the events file (after :meth:`close_ticks`)."""
        self.close_ticks()
        with self._lock:
            if self._writer is None:
                return
            if self.failed is None:
                try:
                    self._drain_events()  # those emitted since close_ticks
                except Exception as e:  # noqa: BLE001
                    self._fail(e)
            if self.failed is not None:
                self.events_lost += len(self.events)  # queued after the failure
                self.events.clear()
            for step in (self._ev.flush, self._ev.close):
                try:
                    step()
                except Exception as e:  # noqa: BLE001
                    if self.failed is None:
                        self._fail(e)
            self._writer = None

    def close(self, summary: dict | None = None) -> None:
        """Close the files and write ``summary`` (with the log's counts) as summary.json."""
        if self.closed:
            return
        self.close_events()
        if summary is not None:
            self._write_summary(summary)
        self.closed = True

    def _write_summary(self, summary: dict) -> None:
        summary["log_rows"] = self.rows_written
        summary["dropped_log"] = self.dropped
        summary["log_rows_lost"] = self.rows_lost
        summary["log_events_lost"] = self.events_lost
        summary["log_failed"] = self.failed
        path = self.dir / "summary.json"
        try:
            path.write_text(json.dumps(summary, indent=2, default=_json_default), encoding="utf-8")
        except OSError as e:
            log.error("run log %s: summary.json not written (%s: %s)", self.dir, type(e).__name__, e)
            try:
                path.unlink()  # a torn summary would read as a run without this failure
            except OSError:
                pass
            if self.failed is None:
                self._fail(f"summary.json not written: {type(e).__name__}: {e}")
                summary["log_failed"] = self.failed

    @property
    def dropped(self) -> int:
        return self.cursor.dropped


def read_ticks(path: str | Path) -> pa.Table:
    """Read a ticks file, also one cut short by a kill (a torn last batch is ignored)."""
    p = Path(path)
    if p.is_dir():
        p = p / TICKS_FILE
    batches = []
    with pa.OSFile(str(p), "rb") as f:
        reader = pa.ipc.open_stream(f)
        schema = reader.schema
        while True:
            try:
                batches.append(reader.read_next_batch())
            except StopIteration:
                break
            except (pa.ArrowInvalid, OSError) as e:
                log.warning("%s: ignoring a torn batch at the end (%s)", p, e)
                break
    return pa.Table.from_batches(batches, schema=schema)


def read_events(path: str | Path) -> list[dict]:
    p = Path(path)
    if p.is_dir():
        p = p / EVENTS_FILE
    out = []
    for line in p.read_text(encoding="utf-8").splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            break  # a torn last line after a kill
    return out
