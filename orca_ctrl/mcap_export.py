"""A run folder written as MCAP (JSON messages with JSON schemas) for Foxglove and other
robotics tools, and read back.

Channels, with ``<rig>`` the run's ``rig.id``:
  ``/orca/<rig>/state``   one message per logged tick: the live stream's state message
                          (``orca.state.v1``: t, ref, y, u, the estimated state, zone names,
                          V, I, armed, lateness, ``true`` on sim/hil) plus the log-only
                          columns ``valid``, ``compute_us``, ``fault`` (name or null)
  ``/orca/<rig>/event``   every line of events.jsonl, unchanged (``orca.event.v1``)
  ``/orca/<rig>/config``  the resolved configuration (config.json), once, at the start;
                          its schema is the configuration model's own JSON schema
  ``/orca/<rig>/summary`` summary.json, once, at the end (when the run closed cleanly)
plus metadata records ``versions`` (versions.json) and ``run`` (folder, rig, time base),
and config.toml as an attachment.

Time: a message's log time is the run's start on the wall clock (the ``started`` event's
``wall``) plus its run time ``t``, so ticks and events share one timeline also for a
``fast`` run (whose simulated seconds pass faster than wall seconds); an event without
``t`` is placed at its own ``wall``.  Publish time is the wall time when it is known.
Messages are written in log-time order across channels (ticks and events interleaved).
"""

from __future__ import annotations

import heapq
import json
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from orca_ctrl.runlog import EVENTS_FILE, TICKS_FILE, read_events, read_ticks

STATE_SCHEMA_NAME = "orca.state.v1"
EVENT_SCHEMA_NAME = "orca.event.v1"
CONFIG_SCHEMA_NAME = "orca.config.v1"
SUMMARY_SCHEMA_NAME = "orca.summary.v1"
PROFILE = ""  # no ROS profile: plain JSON channels

_NUM = {"type": ["number", "null"]}
_INT = {"type": ["integer", "null"]}


class ExportError(ValueError):
    """The run folder cannot be exported (message names RUN_DIR or the file)."""


def state_schema() -> dict:
    from orca_ctrl.interfaces import CONTROLLER_ZONE_NAMES, ZONE_NAMES
    from orca_ctrl.loop import STATE_COLS

    est = {name: dict(_NUM) for name in STATE_COLS}
    props: dict[str, Any] = {
        "schema": {"type": "string", "const": STATE_SCHEMA_NAME},
        "tick": {"type": "integer"},
        "t": {"type": "number", "description": "run time, s"},
        "ref": _NUM,
        "y": {**_NUM, "description": "measurement (strain, force N or resistance Ω)"},
        "u": {**_NUM, "description": "command, V (or A in current drive)"},
        **est,
        "zone": {"type": ["string", "null"], "enum": [*ZONE_NAMES, None]},
        "controller_zone": {"type": ["string", "null"], "enum": [*CONTROLLER_ZONE_NAMES, None]},
        "V": _NUM,
        "I": _NUM,
        "armed": {"type": "boolean"},
        "lateness_us": _NUM,
        "true": {
            "type": "object",
            "properties": {name: dict(_NUM) for name in STATE_COLS},
            "additionalProperties": False,
            "description": "the simulated plant's values (sim/hil)",
        },
        "valid": {"type": ["boolean", "null"]},
        "compute_us": _NUM,
        "fault": {"type": ["string", "null"], "description": "fault raised on this tick"},
    }
    return {
        "title": STATE_SCHEMA_NAME,
        "type": "object",
        "properties": props,
        "required": ["tick", "t", "ref", "y", "u", *STATE_COLS, "zone", "controller_zone", "armed"],
        "additionalProperties": False,
    }


def event_schema() -> dict:
    return {
        "title": EVENT_SCHEMA_NAME,
        "type": "object",
        "properties": {"kind": {"type": "string"}, "t": _NUM, "wall": _NUM},
        "required": ["kind"],
        "additionalProperties": True,
    }


def config_schema() -> dict:
    from orca_ctrl.config import OrcaConfig

    return {"title": CONFIG_SCHEMA_NAME, **OrcaConfig.model_json_schema()}


def summary_schema() -> dict:
    return {
        "title": SUMMARY_SCHEMA_NAME,
        "type": "object",
        "properties": {
            "ticks": _INT,
            "missed_deadlines": _INT,
            "faults": {"type": "array"},
            "log_path": {"type": ["string", "null"]},
        },
        "required": ["ticks"],
        "additionalProperties": True,
    }


def _clean(obj: Any) -> Any:
    """Strict JSON: NaN/inf -> null (json.dumps would write NaN, which JSON readers reject)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_clean(v) for v in obj]
    return obj


def _dumps(obj: Any) -> bytes:
    return json.dumps(_clean(obj), separators=(",", ":"), allow_nan=False).encode()


def _ns(seconds: float) -> int:
    return round(seconds * 1e9)


def _state_rows(table) -> Iterator[np.ndarray]:
    """Rows in the loop's column order as floats, the log's -1 for 'none' back to NaN."""
    import pyarrow as pa

    from orca_ctrl.loop import COLUMNS

    for batch in table.to_batches():
        cols = []
        for name in COLUMNS:
            i = batch.schema.get_field_index(name)
            a = batch.column(i).to_numpy(zero_copy_only=False).astype(np.float64)
            if pa.types.is_integer(batch.schema.field(i).type) and name != "tick":
                a = np.where(a < 0, np.nan, a)
            cols.append(a)
        yield from np.column_stack(cols) if cols and len(cols[0]) else ()


def export_run(run_dir: str | Path, out: str | Path, compression: str = "zstd") -> dict:
    """Write ``run_dir`` as MCAP to ``out``; returns what was written (counts, times, size)."""
    from mcap.writer import CompressionType, Writer

    from orca_ctrl.loop import COL, STATE_COLS
    from orca_ctrl.runtime.safety import FAULT_NAMES
    from orca_ctrl.runtime.telemetry import state_message

    rd = Path(run_dir)
    if not rd.is_dir():
        raise ExportError(f"RUN_DIR = {str(rd)!r}: not a folder (a run folder runs/<stamp>-<rig>/)")
    if not (rd / TICKS_FILE).is_file() and not (rd / EVENTS_FILE).is_file():
        raise ExportError(f"RUN_DIR = {str(rd)!r}: not a run folder (neither {TICKS_FILE} nor {EVENTS_FILE} in it)")
    comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}.get(compression)
    if comp is None:
        raise ExportError(f"compression = {compression!r}: allowed one of zstd, lz4, none")

    def load_json(name: str) -> Any:
        p = rd / name
        if not p.is_file():
            return None
        try:
            return json.loads(p.read_text(encoding="utf-8"))
        except json.JSONDecodeError as e:
            raise ExportError(f"{p}: not JSON ({e.msg} at line {e.lineno})") from None

    config = load_json("config.json")
    summary = load_json("summary.json")
    versions = load_json("versions.json")
    events = read_events(rd) if (rd / EVENTS_FILE).is_file() else []
    table = read_ticks(rd) if (rd / TICKS_FILE).is_file() else None
    rig = ((config or {}).get("rig") or {}).get("id") or rd.name.rsplit("-", 1)[-1]
    started = next((e for e in events if e.get("kind") == "started" and e.get("wall") is not None), None)
    if started is not None:
        base = float(started["wall"]) - float(started.get("t") or 0.0)
        base_from = "started event"
    else:
        base = (rd / (TICKS_FILE if table is not None else EVENTS_FILE)).stat().st_mtime
        base_from = "file time (no started event)"
    with_truth = False
    if table is not None and table.num_rows:
        truth = table.column("true_T1").to_numpy(zero_copy_only=False)
        with_truth = bool(np.isfinite(truth).any())

    topics = {k: f"/orca/{rig}/{k}" for k in ("state", "event", "config", "summary")}
    counts = {t: 0 for t in topics.values()}
    first_ns: int | None = None
    last_ns: int | None = None

    out_p = Path(out)
    out_p.parent.mkdir(parents=True, exist_ok=True)
    with open(out_p, "wb") as fh:
        w = Writer(fh, compression=comp)
        w.start(profile=PROFILE, library="orca-ctrl export (mcap-python)")
        sid = {
            name: w.register_schema(name=name, encoding="jsonschema", data=json.dumps(schema).encode())
            for name, schema in (
                (STATE_SCHEMA_NAME, state_schema()),
                (EVENT_SCHEMA_NAME, event_schema()),
                (CONFIG_SCHEMA_NAME, config_schema()),
                (SUMMARY_SCHEMA_NAME, summary_schema()),
            )
        }
        ch = {
            "state": w.register_channel(topics["state"], "json", sid[STATE_SCHEMA_NAME]),
            "event": w.register_channel(topics["event"], "json", sid[EVENT_SCHEMA_NAME]),
            "config": w.register_channel(topics["config"], "json", sid[CONFIG_SCHEMA_NAME]),
            "summary": w.register_channel(topics["summary"], "json", sid[SUMMARY_SCHEMA_NAME]),
        }
        seq = {k: 0 for k in ch}

        base_ns = _ns(base)

        def put(kind: str, ln: int, obj: Any, pub_s: float | None = None) -> None:
            # integer ns from the base: epoch seconds as a float resolve only ~0.25 µs
            nonlocal first_ns, last_ns
            w.add_message(
                ch[kind], log_time=ln, data=_dumps(obj), publish_time=_ns(pub_s) if pub_s else ln, sequence=seq[kind]
            )
            seq[kind] += 1
            counts[topics[kind]] += 1
            first_ns = ln if first_ns is None else min(first_ns, ln)
            last_ns = ln if last_ns is None else max(last_ns, ln)

        def event_msgs() -> list[tuple[int, str, Any, float | None]]:
            out = []
            for ev in events:
                t = ev.get("t")
                wall = ev.get("wall")
                if isinstance(t, (int, float)) and math.isfinite(t):
                    ln = base_ns + _ns(float(t))
                elif isinstance(wall, (int, float)):
                    ln = _ns(float(wall))
                else:
                    ln = base_ns
                out.append((ln, "event", ev, wall if isinstance(wall, (int, float)) else None))
            # stable: events at one time keep the log's order
            out.sort(key=lambda m: m[0])
            return out

        def state_msgs() -> Iterator[tuple[int, str, Any, None]]:
            if table is None:
                return
            c_valid, c_comp, c_fault, c_t = COL["valid"], COL["compute_us"], COL["fault"], COL["t"]
            for row in _state_rows(table):
                msg = state_message(row, with_truth)
                v = row[c_valid]
                msg["valid"] = None if math.isnan(v) else bool(v == 1.0)
                cu = row[c_comp]
                msg["compute_us"] = None if math.isnan(cu) else float(cu)
                f = row[c_fault]
                msg["fault"] = None if (math.isnan(f) or int(f) == 0) else FAULT_NAMES.get(int(f), str(int(f)))
                yield base_ns + _ns(float(row[c_t])), "state", msg, None

        # One timeline in the file: readers that stream in file order (and the summary
        # index's chunk times) see ticks and events interleaved by log time, as they happened.
        # Ticks stream from the table; merge keeps the earlier source first on equal times.
        config_msgs = [(base_ns, "config", config, None)] if config is not None else []
        t_end = base_ns
        for ln, kind, obj, pub in heapq.merge(config_msgs, event_msgs(), state_msgs(), key=lambda m: m[0]):
            put(kind, ln, obj, pub)
            if kind == "state":
                t_end = ln
        if summary is not None:
            put("summary", max(t_end, last_ns if last_ns is not None else base_ns), summary)
        if versions is not None:
            w.add_metadata(
                "versions", {str(k): json.dumps(v) if not isinstance(v, str) else v for k, v in versions.items()}
            )
        w.add_metadata(
            "run",
            {
                "run_dir": rd.name,
                "rig": str(rig),
                "time_base_s": repr(base),
                "time_base_from": base_from,
                "state_columns": ",".join(STATE_COLS),
            },
        )
        toml = rd / "config.toml"
        if toml.is_file():
            w.add_attachment(
                create_time=_ns(toml.stat().st_mtime),
                log_time=base_ns,
                name="config.toml",
                media_type="application/toml",
                data=toml.read_bytes(),
            )
        w.finish()
    return {
        "mcap": str(out_p),
        "run_dir": str(rd),
        "rig": rig,
        "messages": counts,
        "ticks": counts[topics["state"]],
        "events": counts[topics["event"]],
        "start_ns": first_ns,
        "end_ns": last_ns,
        "bytes": out_p.stat().st_size,
        "compression": compression,
        "time_base_from": base_from,
        "with_truth": with_truth,
    }


def read_mcap(path: str | Path) -> dict:
    """Read an MCAP file back: ``{"messages": {topic: [decoded JSON, ...]}, "schemas":
    {name: (encoding, parsed schema)}, "log_times": {topic: [ns, ...]}, "file_order": [(topic, ns),
    ...] (every message as written), "metadata": {name: dict}, "attachments": {name: bytes}}``."""
    from mcap.reader import make_reader

    msgs: dict[str, list] = {}
    times: dict[str, list] = {}
    schemas: dict[str, tuple] = {}
    order: list[tuple[str, int]] = []
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if schema is not None and schema.name not in schemas:
                schemas[schema.name] = (schema.encoding, json.loads(schema.data))
            msgs.setdefault(channel.topic, []).append(json.loads(message.data))
            times.setdefault(channel.topic, []).append(message.log_time)
            order.append((channel.topic, message.log_time))
        fh.seek(0)
        reader = make_reader(fh)
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        fh.seek(0)
        reader = make_reader(fh)
        attachments = {a.name: bytes(a.data) for a in reader.iter_attachments()}
    return {
        "messages": msgs,
        "schemas": schemas,
        "log_times": times,
        "file_order": order,
        "metadata": metadata,
        "attachments": attachments,
    }
