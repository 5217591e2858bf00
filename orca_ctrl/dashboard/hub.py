"""Fan-out from one zenoh stream to many browsers (runs on the server's asyncio loop).

State arrives at the loop rate (200 Hz) and is throttled to ``rate_hz`` for the page: a
sample goes out at once when the last one left at least a period ago, otherwise it waits
as the *pending* sample (replaced by newer ones) until the period is up, so what a
browser gets is never more than one input interval old.  The last ``window_s`` seconds
of throttled state are kept for a browser that opens the page later.

Events (lifecycle, faults, zone changes, commands) are never thinned: each gets a
sequence number, is kept in a log of the last ``max_events`` and is queued to every client
(a browser reconnecting after more than ``max_events`` newer events misses the oldest:
``events_dropped_from_log`` counts them; the run log has all).  A
client that falls more than ``client_backlog`` events behind is closed; its browser
reconnects with ``Last-Event-ID`` and gets what it missed from the log.  A slow client
loses old state points (``client_states``), never events.

Each message is encoded to JSON once, not once per client.  A state message carries
``_out``, the hub's clock when it went out (seconds, the ``clock``'s timeline): successive
ones are at least one period apart, which the page can check end to end.

The clock and the timer are the asyncio loop's unless given (``clock``, ``call_at``): a
test drives the throttle with a fake clock and exact counts.
"""

from __future__ import annotations

import asyncio
import json
from collections import deque
from collections.abc import Callable
from typing import Any

INFO_NAMES = ("alive", "status", "config")
RATE_HZ_RANGE = (1.0, 200.0)
WINDOW_S_RANGE = (1.0, 3600.0)
MAX_EVENTS_RANGE = (1, 10_000_000)


def _dumps(obj: Any) -> str:
    # allow_nan=False: a NaN would make the page's JSON.parse fail; the service sends null
    return json.dumps(obj, separators=(",", ":"), allow_nan=False, default=str)


class Client:
    """One browser's queues, drained by its SSE writer."""

    def __init__(self, client_states: int):
        self.events: deque[tuple[int, str]] = deque()
        self.states: deque[str] = deque(maxlen=client_states)
        self.info: dict[str, str] = {}
        self.wake = asyncio.Event()
        self.overflow = False
        self.closed = False
        self.states_lost = 0

    def take_info(self) -> dict[str, str]:
        info, self.info = self.info, {}
        return info

    def take(self) -> tuple[dict[str, str], list[tuple[int, str]], list[str]]:
        info, self.info = self.info, {}
        events = list(self.events)
        self.events.clear()
        states = list(self.states)
        self.states.clear()
        return info, events, states


class Hub:
    def __init__(
        self,
        rate_hz: float = 30.0,
        window_s: float = 60.0,
        max_events: int = 10000,
        client_backlog: int = 5000,
        client_states: int = 300,
        clock: Callable[[], float] | None = None,
        call_at: Callable[[float, Callable[[], None]], Any] | None = None,
    ):
        """``clock``: seconds (monotonic); ``call_at(when, fn)``: run ``fn`` once the clock reaches
        ``when``, returning a handle with ``cancel()``.  Both default to the running asyncio loop's."""
        if not RATE_HZ_RANGE[0] <= rate_hz <= RATE_HZ_RANGE[1]:
            raise ValueError(f"rate_hz = {rate_hz}: allowed range [1, 200] Hz")
        if not WINDOW_S_RANGE[0] <= window_s <= WINDOW_S_RANGE[1]:
            raise ValueError(f"window_s = {window_s}: allowed range [1, 3600] s")
        if (
            isinstance(max_events, bool)
            or not isinstance(max_events, int)
            or not MAX_EVENTS_RANGE[0] <= max_events <= MAX_EVENTS_RANGE[1]
        ):
            raise ValueError(f"max_events = {max_events!r}: allowed an integer in [1, 10000000]")
        self.period = 1.0 / rate_hz
        self.rate_hz = rate_hz
        self.window_s = window_s
        self.client_backlog = client_backlog
        self.client_states = client_states
        self.max_events = max_events
        self.seq = 0
        self.event_log: deque[tuple[int, str]] = deque(maxlen=max_events)
        self.history: deque[tuple[float, str]] = deque()
        self.info: dict[str, str] = {}
        self.clients: set[Client] = set()
        self.states_in = 0
        self.states_out = 0
        self.events_in = 0
        self.events_dropped_from_log = 0
        self._last_out = -1e300
        self._last_t: float | None = None
        self._pending: dict | None = None
        self._timer: Any = None
        self._clock = clock
        self._call_at = call_at

    # -- input (called on the loop thread) ---------------------------------------------------
    def _bind_loop(self) -> None:
        loop = asyncio.get_running_loop()
        self._clock = self._clock or loop.time
        self._call_at = self._call_at or loop.call_at

    def on_state(self, msg: dict) -> None:
        self.states_in += 1
        if self._clock is None or self._call_at is None:
            self._bind_loop()
        now = self._clock()
        if now - self._last_out >= self.period:
            if self._timer is not None:
                self._timer.cancel()
                self._timer = None
            self._pending = None
            self._emit_state(msg, now)
            return
        self._pending = msg
        if self._timer is None:
            self._timer = self._call_at(self._last_out + self.period, self._flush)

    def _flush(self) -> None:
        self._timer = None
        msg, self._pending = self._pending, None
        if msg is not None:
            self._emit_state(msg, self._clock())

    def _emit_state(self, msg: dict, now: float) -> None:
        self._last_out = now
        t = msg.get("t")
        if t is None:
            return
        if self._last_t is not None and t < self._last_t:
            self.history.clear()  # the service restarted: its clock began again
        self._last_t = t
        text = _dumps({**msg, "_out": now})
        h = self.history
        h.append((t, text))
        while h and h[0][0] < t - self.window_s:
            h.popleft()
        self.states_out += 1
        for c in self.clients:
            if len(c.states) == c.states.maxlen:
                c.states_lost += 1
            c.states.append(text)
            c.wake.set()

    def on_event(self, ev: dict) -> int:
        self.events_in += 1
        self.seq += 1
        ev = {**ev, "_seq": self.seq}
        text = _dumps(ev)
        if len(self.event_log) == self.max_events:
            self.events_dropped_from_log += 1
        self.event_log.append((self.seq, text))
        for c in self.clients:
            c.events.append((self.seq, text))
            if len(c.events) > self.client_backlog:
                c.overflow = True
            c.wake.set()
        return self.seq

    def set_info(self, name: str, obj: Any) -> None:
        if name not in INFO_NAMES:
            raise ValueError(f"info name = {name!r}: allowed one of {INFO_NAMES}")
        text = _dumps(obj)
        if self.info.get(name) == text:
            return
        self.info[name] = text
        for c in self.clients:
            c.info[name] = text
            c.wake.set()

    # -- clients -------------------------------------------------------------------------------
    def attach(self, last_event_id: int | None = None) -> tuple[Client, list[tuple[int, str]], list[str]]:
        """A new client and its snapshot: events after ``last_event_id`` (all kept ones when
        None) and the state history.  The client's info starts as the current info."""
        c = Client(self.client_states)
        c.info = dict(self.info)
        events = [e for e in self.event_log if last_event_id is None or e[0] > last_event_id]
        states = [text for _, text in self.history]
        self.clients.add(c)
        return c, events, states

    def detach(self, c: Client) -> None:
        c.closed = True
        self.clients.discard(c)

    def close_all(self) -> None:
        for c in list(self.clients):
            c.closed = True
            c.wake.set()

    def stats(self) -> dict:
        return {
            "states_in": self.states_in,
            "states_out": self.states_out,
            "events_in": self.events_in,
            "events_kept": len(self.event_log),
            "max_events": self.max_events,
            "events_dropped_from_log": self.events_dropped_from_log,
            "clients": len(self.clients),
            "rate_hz": self.rate_hz,
            "window_s": self.window_s,
            "history_points": len(self.history),
            "client_states_lost": sum(c.states_lost for c in self.clients),
        }
