"""The zenoh side of the dashboard: a client session to the service.

zenoh calls our callbacks on its own threads; they only copy the payload and two
times into a deque and, when none is pending, ask the asyncio loop to drain
(``call_soon_threadsafe`` writes a byte to a non-blocking self-pipe).  They never
parse, wait or call zenoh, so a busy page cannot hold up zenoh's dispatch.  State
waits in a bounded deque (the oldest dropped and counted when the loop is behind);
events wait in an unbounded one, since they must not be lost.

Without ``rig`` the dashboard follows the first rig it hears of (liveliness token or
first sample) and lists the others it sees.

The dashboard may start before the service: ``connect`` retries opening the client
session (zenoh's client mode fails at once when nothing listens) every
``CONNECT_RETRY_S`` until ``wait_s`` has passed.  Once open, zenoh's client session
reconnects to a restarted service by itself.
"""

from __future__ import annotations

import asyncio
import json
import logging
import time
from collections import deque
from typing import Any

from orca_ctrl.dashboard.hub import Hub

log = logging.getLogger("orca_ctrl.dashboard")

STATUS_POLL_S = 1.0
QUERY_TIMEOUT_S = 1.0
CONNECT_RETRY_S = 0.25


class ServiceUnreachable(RuntimeError):
    """No zenoh session could be opened to the endpoint within the wait."""


def publish_time(sample) -> float | None:
    """The publisher's wall time of a sample (epoch s), when its session stamps samples
    (zenoh ``timestamping/enabled``); None otherwise."""
    ts = sample.timestamp
    if ts is None:
        return None
    return ts.get_time_as_ntp64().as_secs_f64()


def rig_of(key: str) -> str:
    """``orca/<rig>/...`` -> ``<rig>``."""
    parts = key.split("/")
    return parts[1] if len(parts) >= 3 and parts[0] == "orca" else ""


class Bridge:
    def __init__(self, hub: Hub, connect: str, rig: str | None = None, state_inbox: int = 4096):
        self.hub = hub
        self.connect = connect
        self.rig = rig
        self.fixed_rig = rig is not None
        self.alive: dict[str, bool] = {}
        self._states: deque = deque(maxlen=state_inbox)
        self._events: deque = deque()
        self._scheduled = False
        self.states_rx = 0
        self.states_dropped = 0
        self.events_rx = 0
        self.bad_payloads = 0
        self.session = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._subs: list = []
        self._poll_task: asyncio.Task | None = None
        self._config_for: str | None = None
        self.last_status: dict | None = None
        self.config: dict | None = None
        self.connect_attempts = 0
        self.first_state_pub: float | None = None

    # -- lifecycle (loop thread) -----------------------------------------------------------
    async def open(self, wait_s: float = 0.0, clock=time.monotonic) -> None:
        """Open the client session, retrying until ``wait_s`` seconds have passed (0: once);
        raises ServiceUnreachable naming the endpoint and the wait."""
        import zenoh

        from orca_ctrl.runtime.telemetry import client_config

        self._loop = asyncio.get_running_loop()
        self._zenoh = zenoh
        t_end = clock() + wait_s
        while True:
            self.connect_attempts += 1
            try:
                self.session = await asyncio.to_thread(zenoh.open, client_config(self.connect))
                break
            except zenoh.ZError as e:
                if clock() >= t_end:
                    raise ServiceUnreachable(
                        f"--connect = {self.connect!r}: cannot open a zenoh session within --wait-s = {wait_s:g} s "
                        f"({self.connect_attempts} attempts; last: {e})"
                    ) from None
                if self.connect_attempts == 1:
                    log.info("dashboard: nothing at %s yet; retrying for up to %g s", self.connect, wait_s)
                await asyncio.sleep(CONNECT_RETRY_S)
        log.info("dashboard: zenoh session open to %s", self.connect)
        pre = f"orca/{self.rig or '*'}"
        s = self.session
        # events before state: the routing of the two declarations follows their order, so
        # once a state sample arrives, every event published after it arrives too
        self._subs = [
            s.declare_subscriber(f"{pre}/event", self._on_event),
            s.declare_subscriber(f"{pre}/state", self._on_state),
            s.liveliness().declare_subscriber(f"{pre}/alive", self._on_alive, history=True),
        ]
        self._poll_task = self._loop.create_task(self._poll())

    async def close(self) -> None:
        if self._poll_task is not None:
            self._poll_task.cancel()
            try:
                await self._poll_task
            except asyncio.CancelledError:
                pass
        for sub in self._subs:
            try:
                sub.undeclare()
            except Exception as e:  # noqa: BLE001 - closing must go on
                log.debug("dashboard: undeclare failed: %s", e)
        self._subs = []
        if self.session is not None:
            await asyncio.to_thread(self.session.close)
            self.session = None

    # -- zenoh threads: copy, enqueue, wake -----------------------------------------------------
    def _on_state(self, sample) -> None:
        q = self._states
        if len(q) == q.maxlen:
            self.states_dropped += 1
        q.append((str(sample.key_expr), sample.payload.to_bytes(), publish_time(sample), time.time()))
        self._kick()

    def _on_event(self, sample) -> None:
        self._events.append((str(sample.key_expr), sample.payload.to_bytes(), publish_time(sample), time.time()))
        self._kick()

    def _on_alive(self, sample) -> None:
        alive = sample.kind == self._zenoh.SampleKind.PUT
        self._events.append(("alive", str(sample.key_expr), alive, time.time()))
        self._kick()

    def _kick(self) -> None:
        if not self._scheduled and self._loop is not None:
            self._scheduled = True
            try:
                self._loop.call_soon_threadsafe(self._drain)
            except RuntimeError:  # the loop is closed: the dashboard is shutting down
                pass

    # -- loop thread ------------------------------------------------------------------------
    def _adopt(self, rig: str) -> bool:
        """Is ``rig`` the one shown?  Adopts the first one heard of when none was given."""
        if self.rig is None and rig:
            self.rig = rig
            log.info("dashboard: following rig %r", rig)
        return rig == self.rig

    def _drain(self) -> None:
        # reset before taking: an append after this either is taken below or schedules again
        self._scheduled = False
        ev_q, st_q = self._events, self._states
        while ev_q:
            item = ev_q.popleft()
            if item[0] == "alive":
                self._alive_changed(rig_of(item[1]), item[2], item[3])
                continue
            key, raw, pub, rx = item
            if not self._adopt(rig_of(key)):
                continue
            obj = self._parse(raw)
            if obj is None:
                continue
            self.events_rx += 1
            obj["_pub"] = pub
            obj["_rx"] = rx
            self.hub.on_event(obj)
        while st_q:
            key, raw, pub, rx = st_q.popleft()
            if not self._adopt(rig_of(key)):
                continue
            obj = self._parse(raw)
            if obj is None:
                continue
            self.states_rx += 1
            if self.first_state_pub is None:
                self.first_state_pub = pub
            obj["_pub"] = pub
            obj["_rx"] = rx
            self.hub.on_state(obj)

    def _parse(self, raw: bytes) -> dict | None:
        try:
            obj = json.loads(raw)
        except (json.JSONDecodeError, UnicodeDecodeError):
            self.bad_payloads += 1
            return None
        if not isinstance(obj, dict):
            self.bad_payloads += 1
            return None
        return obj

    def _alive_changed(self, rig: str, alive: bool, wall: float) -> None:
        self.alive[rig] = alive
        self._adopt(rig)
        if alive and rig == self.rig:
            self._config_for = None  # a (re)started service: fetch its configuration again
        self._publish_alive(wall)

    def _publish_alive(self, wall: float | None = None) -> None:
        self.hub.set_info(
            "alive",
            {
                "rig": self.rig,
                "alive": bool(self.alive.get(self.rig, False)),
                "rigs": {k: v for k, v in sorted(self.alive.items())},
                "wall": wall if wall is not None else time.time(),
            },
        )

    # -- queryables ---------------------------------------------------------------------------
    def _get(self, key: str) -> Any:
        for reply in self.session.get(key, timeout=QUERY_TIMEOUT_S):
            if reply.ok is not None:
                try:
                    return json.loads(reply.ok.payload.to_bytes())
                except json.JSONDecodeError:
                    self.bad_payloads += 1
        return None

    async def _poll(self) -> None:
        while True:
            rig = self.rig
            if rig is not None and self.alive.get(rig, False):
                try:
                    if self._config_for != rig:
                        conf = await asyncio.to_thread(self._get, f"orca/{rig}/config")
                        if conf is not None:
                            self.config = conf
                            self._config_for = rig
                            self.hub.set_info("config", conf)
                    status = await asyncio.to_thread(self._get, f"orca/{rig}/status")
                    if status is not None:
                        self.last_status = status
                        self.hub.set_info("status", status)
                except Exception as e:  # noqa: BLE001 - a failed query is retried next period
                    log.warning("dashboard: query failed: %s", e)
            await asyncio.sleep(STATUS_POLL_S)

    # -- commands --------------------------------------------------------------------------
    async def send_command(self, kind: str, payload: str) -> str:
        if self.session is None:
            raise ServiceUnreachable(f"--connect = {self.connect!r}: no zenoh session yet")
        z = self._zenoh
        key = f"orca/{self.rig}/cmd/{kind}"
        await asyncio.to_thread(
            self.session.put,
            key,
            payload,
            encoding=z.Encoding.APPLICATION_JSON,
            congestion_control=z.CongestionControl.BLOCK,
        )
        return key

    def stats(self) -> dict:
        return {
            "rig": self.rig,
            "alive": self.alive.get(self.rig, False) if self.rig else False,
            "states_rx": self.states_rx,
            "states_dropped": self.states_dropped,
            "events_rx": self.events_rx,
            "bad_payloads": self.bad_payloads,
            "connected": self.session is not None,
            "connect_attempts": self.connect_attempts,
            "first_state_pub": self.first_state_pub,
        }
