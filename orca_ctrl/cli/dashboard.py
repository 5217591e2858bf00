"""``orca-ctrl dashboard``: live strip charts of a running service in a browser.

Its own process, a zenoh client of the service (the service never waits on it), serving
one page on ``http://HOST:PORT/`` (loopback by default).  Ctrl-C / SIGTERM stop it.
"""

from __future__ import annotations

import asyncio
import ipaddress
import logging
import signal
import sys

import typer

from orca_ctrl.cli.common import bad_input

_RIG_CHARS = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_-")
PORT_RANGE = (0, 65535)
WAIT_S_RANGE = (0.0, 86400.0)


def is_loopback(host: str) -> bool:
    """Is ``host`` a loopback address (127.0.0.0/8, ::1, or the name localhost)?  Any other
    name or address, the wildcards included, reaches beyond the rig PC."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def option_error(
    *,
    port: int,
    host: str,
    rig: str | None,
    controls: bool,
    rate_hz: float,
    window_s: float,
    wait_s: float,
    max_events: int,
    allow_remote_controls: bool,
) -> str | None:
    """What is wrong with the options (the message names the option and its allowed range), or None."""
    from orca_ctrl.dashboard.hub import MAX_EVENTS_RANGE, RATE_HZ_RANGE, WINDOW_S_RANGE

    if not PORT_RANGE[0] <= port <= PORT_RANGE[1]:
        return f"--port = {port}: allowed range [0, 65535]"
    if rig is not None and not (1 <= len(rig) <= 64 and set(rig) <= _RIG_CHARS):
        return f"--rig = {rig!r}: allowed 1-64 letters, digits, _ or - (the service's rig.id)"
    if not RATE_HZ_RANGE[0] <= rate_hz <= RATE_HZ_RANGE[1]:
        return f"--rate-hz = {rate_hz}: allowed range [1, 200] Hz"
    if not WINDOW_S_RANGE[0] <= window_s <= WINDOW_S_RANGE[1]:
        return f"--window-s = {window_s}: allowed range [1, 3600] s"
    if not WAIT_S_RANGE[0] <= wait_s <= WAIT_S_RANGE[1]:
        return f"--wait-s = {wait_s}: allowed range [0, 86400] s"
    if not MAX_EVENTS_RANGE[0] <= max_events <= MAX_EVENTS_RANGE[1]:
        return f"--max-events = {max_events}: allowed range [1, 10000000]"
    if controls and not is_loopback(host) and not allow_remote_controls:
        return (
            f"--host = {host!r}: --controls on a non-loopback address gives every viewer on the network the "
            "arm/reference/stop buttons; allowed: a loopback --host (127.0.0.1, ::1, localhost), or add "
            "--allow-remote-controls"
        )
    return None


def dashboard_cmd(
    connect: str = typer.Option("tcp/127.0.0.1:7447", "--connect", help="zenoh endpoint of the service"),
    port: int = typer.Option(8080, "--port", help="HTTP port of the page [0, 65535] (0 = any free port)"),
    host: str = typer.Option("127.0.0.1", "--host", help="HTTP address to serve on (default loopback only)"),
    rig: str | None = typer.Option(None, "--rig", help="rig id to show (default: the first one heard of)"),
    controls: bool = typer.Option(
        False, "--controls", help="offer arm / reference / stop on the page (the service must accept commands)"
    ),
    rate_hz: float = typer.Option(30.0, "--rate-hz", help="state points sent to the page per second [1, 200]"),
    window_s: float = typer.Option(60.0, "--window-s", help="seconds of history on the charts [1, 3600]"),
    wait_s: float = typer.Option(
        30.0,
        "--wait-s",
        help="seconds to keep retrying the --connect endpoint at start [0, 86400] "
        "(0: one attempt); the page is served meanwhile",
    ),
    max_events: int = typer.Option(
        10000, "--max-events", help="events kept for pages that open or reconnect later [1, 10000000]"
    ),
    allow_remote_controls: bool = typer.Option(
        False, "--allow-remote-controls", help="allow --controls with a --host beyond loopback"
    ),
) -> None:
    """Serve a live dashboard of the service's zenoh stream (charts, status, events)."""
    why = option_error(
        port=port,
        host=host,
        rig=rig,
        controls=controls,
        rate_hz=rate_hz,
        window_s=window_s,
        wait_s=wait_s,
        max_events=max_events,
        allow_remote_controls=allow_remote_controls,
    )
    if why is not None:
        raise bad_input(why)
    logging.basicConfig(level=logging.INFO, stream=sys.stderr, format="%(levelname)s %(name)s: %(message)s")
    logging.getLogger("aiohttp.access").setLevel(logging.WARNING)  # a line per request drowns the log
    import zenoh

    from orca_ctrl.dashboard.bridge import ServiceUnreachable
    from orca_ctrl.dashboard.server import serve

    async def main() -> None:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)

        def ready(info: dict) -> None:
            # one line on stderr that scripts (and the tests) wait for
            print(
                f"dashboard: serving {info['url']} (zenoh {connect}, rig {rig or 'first heard of'}, "
                f"controls {'on' if controls else 'off'})",
                file=sys.stderr,
                flush=True,
            )

        await serve(
            connect,
            host,
            port,
            rig,
            controls,
            rate_hz,
            window_s,
            ready=ready,
            stop=stop,
            wait_s=wait_s,
            max_events=max_events,
        )

    try:
        asyncio.run(main())
    except ServiceUnreachable as e:
        raise bad_input(str(e)) from None
    except zenoh.ZError as e:
        raise bad_input(f"--connect = {connect!r}: cannot open a zenoh session ({e})") from None
    except OSError as e:
        raise bad_input(f"--host/--port = {host}:{port}: cannot serve there ({e.strerror or e})") from None


def register(app: typer.Typer, scene_app: typer.Typer) -> None:
    app.command("dashboard")(dashboard_cmd)
