"""The dashboard's web application (aiohttp): one page, one Server-Sent Events stream.

Routes:
  ``GET /``               the page (static/index.html)
  ``GET /static/...``     its script, style and the vendored uPlot (shipped in the package)
  ``GET /api/stream``     SSE: ``hello``, the current ``alive``/``status``/``config``, every
                          event kept, ``history`` (the last window of state); then
                          ``alive``/``status``/``config`` when they change,
                          ``event`` (with ``id:`` = sequence number, so a reconnecting
                          browser resumes after the last one it saw), ``state`` (a JSON
                          array of throttled state samples)
  ``GET /api/events``     every event kept, as JSON (the list the page shows, in full)
  ``GET /api/stats``      counters of the bridge and the hub
  ``POST /api/cmd/{kind}`` arm | reference | stop, only with ``controls`` on and only while
                          the service reports ``commands_enabled``; validated here with the
                          service's own validator, then put on ``orca/<rig>/cmd/<kind>``
                          where the service validates it again.

SSE rather than WebSocket: the stream is one-way, ``EventSource`` reconnects by itself
and sends ``Last-Event-ID``, which is what makes the event list lossless across a
dropped connection; the few commands are plain POSTs.
"""

from __future__ import annotations

import asyncio
import json
import logging
import os
import time
from importlib import resources
from pathlib import Path

from aiohttp import web

from orca_ctrl.dashboard.bridge import Bridge
from orca_ctrl.dashboard.hub import Hub
from orca_ctrl.interfaces import CONTROLLER_ZONE_NAMES, ZONE_NAMES

log = logging.getLogger("orca_ctrl.dashboard")

STATIC = Path(str(resources.files("orca_ctrl.dashboard") / "static"))
KEEPALIVE_S = 15.0
# tells a reconnecting page whether it reached the same dashboard process (same event numbering)
BOOT = f"{time.time():.6f}-{os.getpid()}"
COMMAND_KINDS = ("arm", "reference", "stop")

HUB_KEY = web.AppKey("hub", Hub)
BRIDGE_KEY = web.AppKey("bridge", Bridge)
OPTS_KEY = web.AppKey("opts", dict)


def _sse(name: str, data: str, event_id: int | None = None) -> str:
    head = f"id: {event_id}\n" if event_id is not None else ""
    return f"{head}event: {name}\ndata: {data}\n\n"


async def index(request: web.Request) -> web.FileResponse:
    return web.FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-cache"})


async def no_icon(request: web.Request) -> web.Response:
    return web.Response(status=204)


async def stream(request: web.Request) -> web.StreamResponse:
    hub = request.app[HUB_KEY]
    bridge = request.app[BRIDGE_KEY]
    opts = request.app[OPTS_KEY]
    raw_last = request.headers.get("Last-Event-ID") or request.query.get("last_event_id")
    try:
        last_id = int(raw_last) if raw_last not in (None, "") else None
    except ValueError:
        raise web.HTTPBadRequest(text=f"Last-Event-ID = {raw_last!r}: must be an integer event id") from None
    resp = web.StreamResponse(
        headers={"Content-Type": "text/event-stream", "Cache-Control": "no-cache", "X-Accel-Buffering": "no"}
    )
    await resp.prepare(request)
    client, events, states = hub.attach(last_id)
    try:
        hello = {
            "rig": bridge.rig,
            "controls": opts["controls"],
            "rate_hz": hub.rate_hz,
            "window_s": hub.window_s,
            "zone_names": list(ZONE_NAMES),
            "controller_zone_names": list(CONTROLLER_ZONE_NAMES),
            "server_wall": time.time(),
            "server_boot": BOOT,
            "resumed_after": last_id,
        }
        # retry: EventSource reconnects after 1 s (its default is about 3 s)
        parts = ["retry: 1000\n\n", _sse("hello", json.dumps(hello))]
        parts += [_sse(name, text) for name, text in client.take_info().items()]
        parts += [_sse("event", text, seq) for seq, text in events]
        # the last window of state, apart from live ``state`` so the page does not count it
        # in its publish-to-page latency
        parts.append(_sse("history", "[" + ",".join(states) + "]"))
        await resp.write("".join(parts).encode())
        while not client.closed:
            try:
                await asyncio.wait_for(client.wake.wait(), KEEPALIVE_S)
            except TimeoutError:
                await resp.write(b": keepalive\n\n")
                continue
            client.wake.clear()
            if client.overflow or client.closed:
                break  # the browser reconnects and resumes from the log
            info, events, states = client.take()
            parts = [_sse(name, text) for name, text in info.items()]
            parts += [_sse("event", text, seq) for seq, text in events]
            if states:
                parts.append(_sse("state", "[" + ",".join(states) + "]"))
            if parts:
                await resp.write("".join(parts).encode())
    except (ConnectionResetError, ConnectionError):
        pass
    finally:
        hub.detach(client)
    return resp


async def events_json(request: web.Request) -> web.Response:
    hub = request.app[HUB_KEY]
    body = "[" + ",".join(text for _, text in hub.event_log) + "]"
    return web.Response(text=body, content_type="application/json")


async def stats_json(request: web.Request) -> web.Response:
    app = request.app
    return web.json_response(
        {"hub": app[HUB_KEY].stats(), "bridge": app[BRIDGE_KEY].stats(), "controls": app[OPTS_KEY]["controls"]}
    )


def _error(status: int, msg: str) -> web.Response:
    return web.json_response({"error": msg}, status=status)


async def command(request: web.Request) -> web.Response:
    from orca_ctrl.runtime.telemetry import validate_command

    kind = request.match_info["kind"]
    bridge = request.app[BRIDGE_KEY]
    if kind not in COMMAND_KINDS:
        return _error(404, f"command = {kind!r}: allowed one of {', '.join(COMMAND_KINDS)}")
    if not request.app[OPTS_KEY]["controls"]:
        return _error(403, "controls are off: start the dashboard with --controls")
    # A page from another site may POST here from the operator's browser: only a JSON body
    # (which a cross-origin form cannot send without a CORS preflight we never answer) and
    # a same-origin Origin header are accepted.  Browsers send Origin on every POST, so a
    # request without one is not from a page: a script (or a proxy stripping the header)
    # is refused too, rather than trusted.
    if request.content_type != "application/json":
        return _error(415, f"Content-Type = {request.content_type!r}: must be application/json")
    origin = request.headers.get("Origin")
    if origin is None:
        return _error(403, "Origin header missing: commands are accepted only from this dashboard's own page")
    if origin != f"{request.scheme}://{request.host}":
        return _error(403, f"Origin = {origin!r}: commands are accepted only from this dashboard's own page")
    status = bridge.last_status or {}
    if not bridge.alive.get(bridge.rig, False):
        return _error(409, f"rig {bridge.rig!r} is not alive: no service to command")
    if status.get("commands_enabled") is not True:
        return _error(409, "the service does not accept commands (telemetry.commands_enabled = false)")
    tel = (bridge.config or {}).get("telemetry") or {}
    ref_min, ref_max = tel.get("ref_min"), tel.get("ref_max")
    if not isinstance(ref_min, (int, float)) or not isinstance(ref_max, (int, float)):
        return _error(409, "the service's configuration (telemetry.ref_min/ref_max) is not known yet")
    body = await request.read()
    try:
        cmd = validate_command(kind, body, float(ref_min), float(ref_max))
    except (ValueError, UnicodeDecodeError) as e:
        return _error(422, str(e))
    payload = {
        "reference": lambda: {"value": cmd.get("value")},
        "arm": lambda: {"confirm": True},
        "stop": lambda: {"reason": cmd.get("reason")},
    }[kind]()
    text = json.dumps(payload)
    key = await bridge.send_command(kind, text)
    log.info("dashboard: sent %s %s", key, text)
    return web.json_response({"sent": key, "payload": payload}, status=202)


def make_app(hub: Hub, bridge: Bridge, controls: bool = False) -> web.Application:
    app = web.Application()
    app[HUB_KEY] = hub
    app[BRIDGE_KEY] = bridge
    app[OPTS_KEY] = {"controls": bool(controls)}
    app.router.add_get("/", index)
    app.router.add_get("/favicon.ico", no_icon)
    app.router.add_get("/api/stream", stream)
    app.router.add_get("/api/events", events_json)
    app.router.add_get("/api/stats", stats_json)
    app.router.add_post("/api/cmd/{kind}", command)
    app.router.add_static("/static", STATIC, show_index=False)

    async def on_shutdown(app: web.Application) -> None:
        app[HUB_KEY].close_all()  # SSE writers leave their loops

    app.on_shutdown.append(on_shutdown)
    return app


async def serve(
    connect: str,
    host: str,
    port: int,
    rig: str | None,
    controls: bool,
    rate_hz: float,
    window_s: float,
    ready=None,
    stop: asyncio.Event | None = None,
    wait_s: float = 0.0,
    max_events: int = 10000,
) -> None:
    """Serve the page, open the zenoh session (retrying for ``wait_s``: the page says "service
    gone" meanwhile), serve until ``stop`` is set (or the task is cancelled).  Raises
    ``ServiceUnreachable`` when no session opened within ``wait_s``."""
    hub = Hub(rate_hz=rate_hz, window_s=window_s, max_events=max_events)
    bridge = Bridge(hub, connect, rig)
    app = make_app(hub, bridge, controls)
    runner = web.AppRunner(app, shutdown_timeout=2.0)
    await runner.setup()
    opener = stopper = None
    try:
        site = web.TCPSite(runner, host, port)
        await site.start()
        bound = runner.addresses[0][1] if runner.addresses else port
        if ready is not None:
            ready({"url": f"http://{host}:{bound}/", "port": bound})
        stop = stop or asyncio.Event()
        opener = asyncio.create_task(bridge.open(wait_s))
        stopper = asyncio.create_task(stop.wait())
        done, _ = await asyncio.wait({opener, stopper}, return_when=asyncio.FIRST_COMPLETED)
        if opener in done:
            opener.result()  # ServiceUnreachable propagates
            await stopper
    finally:
        for task in (opener, stopper):
            if task is not None and not task.done():
                task.cancel()
                try:
                    await task
                except asyncio.CancelledError:
                    pass
        await runner.cleanup()
        await bridge.close()
