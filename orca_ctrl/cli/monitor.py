"""``orca-ctrl monitor``: a zenoh subscriber showing the live state (rich table) or JSON lines.

Connects in client mode to the service's endpoint (default tcp/127.0.0.1:7447).
Samples arrive through a ring channel (zenoh's dispatch thread never waits on the
display); the table is redrawn at most 10 times a second.
"""

from __future__ import annotations

import json
import sys
import time

import typer

from orca_ctrl.cli.common import EXIT_FAULT, bad_input

_FIELDS = (
    "t",
    "ref",
    "y",
    "u",
    "T1",
    "T2",
    "xi_S",
    "xi_T",
    "eps",
    "R_el",
    "sigma",
    "h",
    "zone",
    "controller_zone",
    "V",
    "I",
    "armed",
)


def _table(last: dict, events: list, key: str):
    from rich.table import Table

    tab = Table(title=f"orca-ctrl monitor  {key}", show_header=True, header_style="bold")
    tab.add_column("field")
    tab.add_column("estimate / value", justify="right")
    tab.add_column("true (sim)", justify="right")
    true = last.get("true") or {}
    for f in _FIELDS:
        v = last.get(f)
        tv = true.get(f)
        fmt = lambda x: "—" if x is None else (f"{x:.6g}" if isinstance(x, float) else str(x))
        tab.add_row(f, fmt(v), fmt(tv) if f in true else "")
    for ev in events[-5:]:
        tab.add_row(
            "event",
            str(ev.get("kind")),
            json.dumps({k: v for k, v in ev.items() if k not in ("kind", "schema", "wall")})[:60],
        )
    return tab


def monitor_cmd(
    key: str = typer.Option("orca/*/state", "--key", help="key expression to subscribe to (events: orca/*/event)"),
    count: int = typer.Option(0, "--count", help="stop after N samples (0 = until Ctrl-C)"),
    connect: str = typer.Option("tcp/127.0.0.1:7447", "--connect", help="zenoh endpoint of the service"),
    timeout: float = typer.Option(
        0.0, "--timeout", help="s; give up (exit 1) if nothing arrives for this long (0 = wait)"
    ),
    as_json: bool = typer.Option(False, "--json", help="one JSON object per sample on stdout"),
) -> None:
    """Show the live state published by ``orca-ctrl run``."""
    if count < 0:
        raise bad_input(f"--count = {count}: allowed range [0, inf)")
    if timeout < 0:
        raise bad_input(f"--timeout = {timeout}: allowed range [0, inf) s")
    import zenoh

    from orca_ctrl.runtime.telemetry import client_config

    try:
        session = zenoh.open(client_config(connect))
    except zenoh.ZError as e:
        raise bad_input(f"--connect = {connect!r}: cannot open a zenoh session ({e})") from None
    n = 0
    last_rx = time.monotonic()
    with session:
        sub = session.declare_subscriber(key, zenoh.handlers.RingChannel(256))
        ev_sub = None
        if not as_json and key.endswith("/state"):
            ev_sub = session.declare_subscriber(key[: -len("state")] + "event", zenoh.handlers.RingChannel(64))
        last: dict = {}
        events: list = []
        live = None
        if not as_json:
            from rich.live import Live

            live = Live(_table(last, events, key), refresh_per_second=10, transient=False)
            live.start()
        try:
            while count == 0 or n < count:
                sample = sub.try_recv()
                if sample is None:
                    if ev_sub is not None:
                        while (ev := ev_sub.try_recv()) is not None:
                            try:
                                events.append(json.loads(ev.payload.to_string()))
                            except json.JSONDecodeError:
                                pass
                    if timeout and time.monotonic() - last_rx > timeout:
                        print(f"monitor: nothing on {key!r} for {timeout} s", file=sys.stderr)
                        raise typer.Exit(EXIT_FAULT)
                    time.sleep(0.01)
                    continue
                last_rx = time.monotonic()
                n += 1
                text = sample.payload.to_string()
                if as_json:
                    try:
                        obj = json.loads(text)
                    except json.JSONDecodeError:
                        obj = {"raw": text}
                    obj["_key"] = str(sample.key_expr)
                    sys.stdout.write(json.dumps(obj) + "\n")
                    sys.stdout.flush()
                else:
                    try:
                        last = json.loads(text)
                    except json.JSONDecodeError:
                        continue
                    live.update(_table(last, events, str(sample.key_expr)))
        except KeyboardInterrupt:
            pass
        finally:
            if live is not None:
                live.stop()


def register(app: typer.Typer, scene_app: typer.Typer) -> None:
    app.command("monitor")(monitor_cmd)
