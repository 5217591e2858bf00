"""Zenoh telemetry and commands (runtime.md "Telemetry and commands").

One thread (``orca-telemetry``) does all zenoh work: it drains the loop's
RecordRing (its cursor drops the oldest rows beyond ``queue_size`` and counts
them), publishes ``orca/<rig>/state`` (JSON, congestion DROP, express) and
``orca/<rig>/event`` (JSON, BLOCK), polls the command subscribers and the
queryables.  Those are declared with zenoh ring/FIFO channels, so zenoh's single
dispatch thread never runs Python code of ours and never waits on us.  Commands are
validated with pydantic here; valid ones are appended to the loop's command deque
(applied at the top of the next tick), everything else is rejected with an event.
The loop never calls zenoh.
"""

from __future__ import annotations

import json
import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from orca_ctrl.interfaces import CONTROLLER_ZONE_NAMES, ZONE_NAMES
from orca_ctrl.runtime.records import COL, STATE_COLS, RecordRing

log = logging.getLogger("orca_ctrl.runtime.telemetry")

STATE_SCHEMA = "orca.state.v1"
EVENT_SCHEMA = "orca.event.v1"
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"

MAX_COMMAND_BYTES = 1024  # a command is a few dozen bytes; larger payloads are refused unread
# what the service's own session accepts in one message (zenoh's default is 1 GiB): a client
# sending more loses its link before the payload reaches us
SESSION_RX_MAX_MESSAGE_BYTES = 64 * 1024
COMMAND_RATE_HZ = 20.0  # per command key, sustained
COMMAND_BURST = 10  # per command key, back to back
REJECTION_EVENTS_PER_S = 5  # beyond this, rejections in a second are reported as one count


# --- commands ---------------------------------------------------------------------------
class _Cmd(BaseModel):
    # strict: false is not 0, "0.03" is not a number, 1 is not true
    model_config = ConfigDict(extra="forbid", strict=True)


class ReferenceCmd(_Cmd):
    value: float = Field(description="strain reference, plain fraction")


class ArmCmd(_Cmd):
    confirm: bool = Field(description="must be given, and true (JSON true, not 1)")

    @field_validator("confirm")
    @classmethod
    def _true(cls, v: bool) -> bool:
        # a Literal[True] field takes 1 as well (1 == True): the type is checked strictly above
        if v is not True:
            raise ValueError("must be true to re-arm")
        return v


class StopCmd(_Cmd):
    reason: str = Field("remote stop", max_length=200)


def validate_command(kind: str, payload: bytes, ref_min: float, ref_max: float) -> dict:
    """Parse and validate one command; raises ValueError with a message naming field and range.

    The payload is size-checked before it is decoded or parsed; arm needs an explicit
    ``{"confirm": true}``; stop may be empty; reference is ``{"value": x}`` or a bare number."""
    if len(payload) > MAX_COMMAND_BYTES:
        raise ValueError(f"cmd/{kind}: payload of {len(payload)} bytes; allowed size [0, {MAX_COMMAND_BYTES}] bytes")
    try:
        text = payload.decode("utf-8", errors="strict") if payload else ""
    except UnicodeDecodeError as e:
        raise ValueError(f"cmd/{kind}: payload is not UTF-8 text (byte {payload[e.start]:#04x} at {e.start})") from None
    if kind == "stop" and text.strip() == "":
        data: Any = {}
    elif kind == "arm" and text.strip() == "":
        raise ValueError('cmd/arm: empty payload; re-arming needs {"confirm": true}')
    else:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as e:
            raise ValueError(f"cmd/{kind}: payload is not JSON ({e.msg})") from None
        except RecursionError:
            raise ValueError(f"cmd/{kind}: payload nested too deeply; a command is a flat JSON object") from None
        if kind == "reference" and type(data) in (int, float):
            data = {"value": data}
        if not isinstance(data, dict):
            want = '{"confirm": true}' if kind == "arm" else "a JSON object"
            raise ValueError(f"cmd/{kind}: payload must be {want} (got a JSON {type(data).__name__})")
    model = {"reference": ReferenceCmd, "arm": ArmCmd, "stop": StopCmd}[kind]
    try:
        cmd = model.model_validate(data)
    except ValidationError as e:
        parts = []
        for err in e.errors():
            loc = ".".join(str(p) for p in err["loc"]) or "<root>"
            parts.append(f"{loc} = {err.get('input')!r}: {err['msg']}")
        raise ValueError(f"cmd/{kind}: " + "; ".join(parts)) from None
    if kind == "reference":
        v = cmd.value
        if not (math.isfinite(v) and ref_min <= v <= ref_max):  # JSON NaN/Infinity too
            raise ValueError(
                f"cmd/reference: value = {v!r} out of range [{ref_min}, {ref_max}] (strain, plain fraction)"
            )
        return {"kind": "reference", "value": float(v)}
    if kind == "stop":
        return {"kind": "stop", "reason": cmd.reason}
    return {"kind": "arm"}


# --- state records -----------------------------------------------------------------------
def _f(v: float):
    return float(v) if v == v and v not in (math.inf, -math.inf) else None


def _name(names: tuple, v: float):
    if v != v:
        return None
    i = int(v)
    return names[i] if 0 <= i < len(names) else str(i)


def state_message(row: np.ndarray, with_truth: bool) -> dict:
    """The JSON object published on orca/<rig>/state for one ring row."""
    msg = {
        "schema": STATE_SCHEMA,
        "tick": int(row[COL["tick"]]),
        "t": _f(row[COL["t"]]),
        "ref": _f(row[COL["ref"]]),
        "y": _f(row[COL["y"]]),
        "u": _f(row[COL["u"]]),
    }
    for name in STATE_COLS:
        msg[name] = _f(row[COL[name]])
    msg["zone"] = _name(ZONE_NAMES, row[COL["zone"]])
    msg["controller_zone"] = _name(CONTROLLER_ZONE_NAMES, row[COL["controller_zone"]])
    msg["V"] = _f(row[COL["V"]])
    msg["I"] = _f(row[COL["I"]])
    msg["armed"] = bool(row[COL["armed"]] == 1.0)
    msg["lateness_us"] = _f(row[COL["lateness_us"]])
    if with_truth:
        msg["true"] = {name: _f(row[COL["true_" + name]]) for name in STATE_COLS}
    return msg


def own_keys_acl(rig_id: str) -> dict:
    """Access control of the service's own session: nothing that arrives from another node may
    publish, answer or declare liveliness under the service's keys (state, event, alive,
    status, config); everything else (commands, subscriptions, queries) is allowed.  Every
    local subscriber connects through this session, so a fake fault event, state or
    liveliness token from another process reaches no one."""
    keys = [f"orca/{rig_id}/{k}" for k in ("state", "event", "alive", "status", "config")]
    return {
        "enabled": True,
        "default_permission": "allow",
        "rules": [
            {
                "id": "service-keys",
                "messages": ["put", "delete", "declare_queryable", "reply", "liveliness_token"],
                "flows": ["ingress"],
                "permission": "deny",
                "key_exprs": keys,
            }
        ],
        "subjects": [{"id": "anyone"}],
        "policies": [{"rules": ["service-keys"], "subjects": ["anyone"]}],
    }


def make_zenoh_config(
    listen: str = DEFAULT_ENDPOINT,
    config_file: str | None = None,
    mode: str = "peer",
    connect: list[str] | None = None,
    rig_id: str | None = None,
):
    """The service's session config: a JSON5 file overrides everything; otherwise peer mode,
    listening only on ``listen`` (zenoh's own default listens on all interfaces), scouting off,
    and (with ``rig_id``) :func:`own_keys_acl`."""
    import zenoh

    if config_file:
        conf = zenoh.Config.from_file(config_file)
        bound_rx(conf)
        return conf
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("listen/endpoints", json.dumps([listen] if listen else []))
    conf.insert_json5("connect/endpoints", json.dumps(connect or []))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    conf.insert_json5("transport/link/rx/max_message_size", str(SESSION_RX_MAX_MESSAGE_BYTES))
    if rig_id is not None:
        conf.insert_json5("access_control", json.dumps(own_keys_acl(rig_id)))
    return conf


def bound_rx(conf) -> int:
    """Cap the session's received message size at SESSION_RX_MAX_MESSAGE_BYTES on top of
    whatever a configuration file says (a smaller bound in the file is kept): the transport
    drops an oversized put before the command handler sees it -- a first line only, as zenoh
    lets some larger messages through (tests/test_telemetry.py); the handler refuses them by
    their length (MAX_COMMAND_BYTES).  Returns the bound in force."""
    try:
        given = json.loads(conf.get_json("transport/link/rx/max_message_size"))
    except Exception:  # noqa: BLE001 - a file without the key: zenoh's default (1 GB)
        given = None
    bound = (
        given if isinstance(given, int) and 0 < given <= SESSION_RX_MAX_MESSAGE_BYTES else SESSION_RX_MAX_MESSAGE_BYTES
    )
    conf.insert_json5("transport/link/rx/max_message_size", str(bound))
    return bound


def check_command_exposure(conf, source: str | None) -> None:
    """Commands on a session listening beyond loopback need access control in its config:
    raises ValueError naming the file and the endpoints otherwise."""
    from orca_ctrl.config import is_loopback_endpoint

    try:
        endpoints = json.loads(conf.get_json("listen/endpoints"))
    except Exception:  # noqa: BLE001 - a config without the key listens on zenoh's default
        endpoints = None
    if isinstance(endpoints, dict):  # per-mode form {router: [...], peer: [...]}
        endpoints = [e for v in endpoints.values() for e in (v or [])]
    exposed = (
        ["<zenoh default: all interfaces>"]
        if endpoints is None
        else [e for e in endpoints if not is_loopback_endpoint(e)]
    )
    if not exposed:
        return
    try:
        acl = json.loads(conf.get_json("access_control"))
    except Exception:  # noqa: BLE001
        acl = {}
    if not (acl.get("enabled") and acl.get("default_permission") == "deny"):
        raise ValueError(
            f"telemetry.zenoh_config = {source!r} listens on {', '.join(exposed)} with "
            "telemetry.commands_enabled = true but without access control: allowed only with "
            "access_control {enabled: true, default_permission: 'deny'} (deploy/zenoh-remote.json5) "
            "or loopback endpoints"
        )


class TokenBucket:
    """``rate_hz`` sustained, ``burst`` back to back; ``take(now)`` False when over."""

    def __init__(self, rate_hz: float, burst: int):
        self.rate = float(rate_hz)
        self.burst = float(burst)
        self.tokens = float(burst)
        self.t = -math.inf

    def take(self, now: float) -> bool:
        if self.t == -math.inf:
            self.t = now
        self.tokens = min(self.burst, self.tokens + (now - self.t) * self.rate)
        self.t = now
        if self.tokens >= 1.0:
            self.tokens -= 1.0
            return True
        return False


def client_config(connect: str = DEFAULT_ENDPOINT):
    """A subscriber on the same machine: client mode to the service's endpoint."""
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([connect]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    return conf


class Telemetry:
    """The zenoh side of one run."""

    def __init__(
        self,
        tcfg,
        rig_id: str,
        ring: RecordRing,
        events: deque,
        commands: deque,
        status: Callable[[], dict],
        config_json: str,
        with_truth: bool,
        publish_events=None,
        poll_s: float = 0.01,
        state_congestion: str = "drop",
        waiter=None,
        emit: Callable[..., Any] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ):
        """``emit``: the run's event bus (``EventBus.emit``): rejected commands go there, so the
        run log records them and this thread publishes them with the other events; without
        it they are published here only."""
        self.cfg = tcfg
        self.rig_id = rig_id
        self.prefix = f"orca/{rig_id}"
        self.ring = ring
        self.cursor = ring.consumer(tcfg.queue_size)
        self.events = events
        self.commands = commands
        self.status_fn = status
        self.config_json = config_json
        self.with_truth = with_truth
        self.poll_s = poll_s
        self._wait = waiter or (lambda s, ev: ev.wait(s))
        self.state_congestion = state_congestion
        self.published = 0
        self.events_published = 0
        self.rejected = 0
        self.accepted = 0
        self.put_errors = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.session = None
        self._cmd_subs: dict[str, Any] = {}
        self._queryables: dict[str, Any] = {}
        self._emit = emit
        self._clock = clock
        self._buckets = {k: TokenBucket(COMMAND_RATE_HZ, COMMAND_BURST) for k in ("reference", "arm")}
        self._rej_window = -math.inf
        self._rej_in_window = 0
        self._rej_suppressed: dict[str, int] = {}

    # -- lifecycle -------------------------------------------------------------------------
    def open(self) -> None:
        import zenoh

        conf = make_zenoh_config(self.cfg.listen, self.cfg.zenoh_config, rig_id=self.rig_id)
        if self.cfg.commands_enabled:
            check_command_exposure(conf, self.cfg.zenoh_config)
        self.session = zenoh.open(conf)
        s = self.session
        cc = zenoh.CongestionControl.DROP if self.state_congestion == "drop" else zenoh.CongestionControl.BLOCK
        self._state_pub = s.declare_publisher(
            f"{self.prefix}/state",
            encoding=zenoh.Encoding.APPLICATION_JSON.with_schema(STATE_SCHEMA),
            congestion_control=cc,
            express=True,
        )
        self._event_pub = s.declare_publisher(
            f"{self.prefix}/event",
            encoding=zenoh.Encoding.APPLICATION_JSON.with_schema(EVENT_SCHEMA),
            congestion_control=zenoh.CongestionControl.BLOCK,
        )
        for kind in ("reference", "arm", "stop"):
            # Ring channel: zenoh's dispatch thread enqueues (dropping the oldest), never waits.
            self._cmd_subs[kind] = s.declare_subscriber(f"{self.prefix}/cmd/{kind}", zenoh.handlers.RingChannel(16))
        for name in ("status", "config"):
            self._queryables[name] = s.declare_queryable(f"{self.prefix}/{name}", zenoh.handlers.RingChannel(16))
        self._token = s.liveliness().declare_token(f"{self.prefix}/alive")
        self._zenoh = zenoh

    def start(self) -> None:
        if self.session is None:
            self.open()
        self._thread = threading.Thread(target=self._run, name="orca-telemetry", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        if self.session is not None:
            try:
                self._pump()  # last rows and the final events
            except Exception as e:  # noqa: BLE001 - closing must go on
                log.warning("telemetry: final publish failed: %s", e)
            try:
                self._token.undeclare()
            except Exception:  # noqa: BLE001
                pass
            self.session.close()
            self.session = None

    @property
    def dropped(self) -> int:
        return self.cursor.dropped

    # -- the thread ------------------------------------------------------------------------
    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self._pump()
            except Exception as e:  # noqa: BLE001 - telemetry must never take the service down
                self.put_errors += 1
                log.warning("telemetry error: %s", e)
            self._wait(self.poll_s, self._stop)

    def _pump(self) -> None:
        self._poll_commands()
        self._poll_queries()
        self._publish_events()
        rows = self.cursor.take()
        dec = self.cfg.decimation
        dumps = json.dumps
        for row in rows:
            if dec > 1 and int(row[0]) % dec:
                continue
            self._state_pub.put(dumps(state_message(row, self.with_truth)))
            self.published += 1

    def _publish_events(self) -> None:
        while self.events:
            ev = self.events.popleft()
            payload = dict(ev)
            payload["schema"] = EVENT_SCHEMA
            self._event_pub.put(json.dumps(payload, default=str))
            self.events_published += 1

    def _poll_commands(self) -> None:
        for kind, sub in self._cmd_subs.items():
            while (sample := sub.try_recv()) is not None:
                self.handle_command(kind, sample.payload)
        self._flush_suppressed()

    def handle_command(self, kind: str, payload: Any) -> dict | None:
        """One received command (``payload``: bytes or a zenoh ZBytes): accepted onto the
        loop's command deque, or rejected with its reason.  Returns the accepted command."""
        n = len(payload)
        if n > MAX_COMMAND_BYTES:  # refused before it is copied, decoded or parsed
            self._reject(kind, b"", f"cmd/{kind}: payload of {n} bytes; allowed size [0, {MAX_COMMAND_BYTES}] bytes")
            return None
        raw = payload if isinstance(payload, bytes) else payload.to_bytes()
        if not self.cfg.commands_enabled:
            self._reject(kind, raw, "commands are disabled (telemetry.commands_enabled = false)")
            return None
        try:
            cmd = validate_command(kind, raw, self.cfg.ref_min, self.cfg.ref_max)
        except ValueError as e:
            self._reject(kind, raw, str(e))
            return None
        # Only a valid command takes a token (junk must not use up an operator's allowance),
        # and a stop is never refused: it only takes the output towards off.
        if kind != "stop" and not self._buckets[kind].take(self._clock()):
            self._reject(
                kind,
                raw,
                f"cmd/{kind}: rate limit, more than {COMMAND_BURST} commands back to back "
                f"or {COMMAND_RATE_HZ:g} per second",
            )
            return None
        self.accepted += 1
        self.commands.append(cmd)
        return cmd

    def _reject(self, kind: str, raw: bytes, reason: str) -> None:
        """Every rejection is counted; up to REJECTION_EVENTS_PER_S a second each is logged and
        published with its reason, the rest of that second as one count per reason (a flood
        of bad commands must not become a flood of events)."""
        self.rejected += 1
        now = self._clock()
        if now - self._rej_window >= 1.0:
            self._flush_suppressed(force=True)
            self._rej_window, self._rej_in_window = now, 0
        self._rej_in_window += 1
        if self._rej_in_window > REJECTION_EVENTS_PER_S:
            key = reason.split(":", 2)[1].strip() if reason.count(":") >= 2 else reason
            self._rej_suppressed[f"cmd/{kind}: {key}"] = self._rej_suppressed.get(f"cmd/{kind}: {key}", 0) + 1
            return
        self._publish_rejection({"command": kind, "payload": raw[:200].decode("utf-8", "replace"), "reason": reason})
        log.warning("rejected cmd/%s: %s", kind, reason)

    def _flush_suppressed(self, force: bool = False) -> None:
        if not self._rej_suppressed or not (force or self._clock() - self._rej_window >= 1.0):
            return
        for what, count in self._rej_suppressed.items():
            self._publish_rejection(
                {
                    "command": what.split(":", 1)[0][4:],
                    "count": count,
                    "reason": f"{count} more rejected within a second ({what})",
                }
            )
            log.warning("rejected %d more commands within a second (%s)", count, what)
        self._rej_suppressed = {}

    def _publish_rejection(self, fields: dict) -> None:
        if self._emit is not None:
            self._emit("command_rejected", None, **fields)  # the bus: run log and this thread
            return
        self._event_pub.put(
            json.dumps({"schema": EVENT_SCHEMA, "kind": "command_rejected", **fields, "wall": time.time()})
        )
        self.events_published += 1

    def _poll_queries(self) -> None:
        for name, q in self._queryables.items():
            while (query := q.try_recv()) is not None:
                try:
                    if name == "status":
                        body = json.dumps(
                            {
                                "schema": "orca.status.v1",
                                **self.status_fn(),
                                "published": self.published,
                                "dropped_telemetry": self.dropped,
                                "commands_enabled": self.cfg.commands_enabled,
                                "commands_accepted": self.accepted,
                                "commands_rejected": self.rejected,
                            },
                            default=str,
                        )
                    else:
                        body = self.config_json
                    query.reply(query.key_expr, body, encoding=self._zenoh.Encoding.APPLICATION_JSON)
                finally:
                    query.drop()
