"""``orca-ctrl dashboard``: live strip charts of a running service in a browser.

Its own process, a zenoh client of the service (the service never waits on it), serving
one page on ``http://HOST:PORT/`` (loopback by default).  Ctrl-C / SIGTERM stop it.
"""
from __future__ import annotations

import asyncio
import logging
import signal
import sys

import typer

from orca_ctrl.cli.common import bad_input

_RIG_CHARS = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_-")


def dashboard_cmd(
    connect: str = typer.Option("tcp/127.0.0.1:7447", "--connect", help="zenoh endpoint of the service"),
    port: int = typer.Option(8080, "--port", help="HTTP port of the page [0, 65535] (0 = any free port)"),
    host: str = typer.Option("127.0.0.1", "--host", help="HTTP address to serve on (default loopback only)"),
    rig: str | None = typer.Option(None, "--rig", help="rig id to show (default: the first one heard of)"),
    controls: bool = typer.Option(False, "--controls",
                                  help="offer arm / reference / stop on the page (the service must accept commands)"),
    rate_hz: float = typer.Option(30.0, "--rate-hz", help="state points sent to the page per second [1, 200]"),
    window_s: float = typer.Option(60.0, "--window-s", help="seconds of history on the charts [1, 3600]"),
) -> None:
    """Serve a live dashboard of the service's zenoh stream (charts, status, events)."""
    if not 0 <= port <= 65535:
        raise bad_input(f"--port = {port}: allowed range [0, 65535]")
    if rig is not None and not (1 <= len(rig) <= 64 and set(rig) <= _RIG_CHARS):
        raise bad_input(f"--rig = {rig!r}: allowed 1-64 letters, digits, _ or - (the service's rig.id)")
    if not 1.0 <= rate_hz <= 200.0:
        raise bad_input(f"--rate-hz = {rate_hz}: allowed range [1, 200] Hz")
    if not 1.0 <= window_s <= 3600.0:
        raise bad_input(f"--window-s = {window_s}: allowed range [1, 3600] s")
    logging.basicConfig(level=logging.INFO, stream=sys.stderr, format="%(levelname)s %(name)s: %(message)s")
    logging.getLogger("aiohttp.access").setLevel(logging.WARNING)     # a line per request drowns the log
    import zenoh

    from orca_ctrl.dashboard.server import serve

    async def main() -> None:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)

        def ready(info: dict) -> None:
            # one line on stderr that scripts (and the tests) wait for
            print(f"dashboard: serving {info['url']} (zenoh {connect}, rig {rig or 'first heard of'}, "
                  f"controls {'on' if controls else 'off'})", file=sys.stderr, flush=True)

        await serve(connect, host, port, rig, controls, rate_hz, window_s, ready=ready, stop=stop)

    try:
        asyncio.run(main())
    except zenoh.ZError as e:
        raise bad_input(f"--connect = {connect!r}: cannot open a zenoh session ({e})") from None
    except OSError as e:
        raise bad_input(f"--host/--port = {host}:{port}: cannot serve there ({e.strerror or e})") from None


def register(app: typer.Typer, scene_app: typer.Typer) -> None:
    app.command("dashboard")(dashboard_cmd)
