"""``orca-ctrl safe-off``: the deadman.  Connects to the configured supply, reports what it
found (identity, output state, readback, limit status), switches the output off and
confirms it with ``OP<n>?``.

Run by systemd after any exit of the service (``ExecStopPost=``), a kill or a watchdog
timeout included: the instrument has no watchdog of its own.  Exit 0 when the output
is confirmed off (or there is no instrument to switch: the sim rig, or an in-process
virtual supply that died with the service), 1 when it could not be confirmed, 2 on bad
arguments or configuration.
"""
from __future__ import annotations

from typing import Optional

import typer

from orca_ctrl.cli.common import EXIT_FAULT, bad_input, emit


def supply_resource(cfg) -> str | None:
    """The resource safe-off switches: the hardware supply, or an external virtual rig's."""
    r = cfg.rig
    if r.kind == "hardware":
        return r.supply_resource
    if r.kind == "hil" and r.hil_external:
        return f"TCPIP0::127.0.0.1::{r.hil_port}::SOCKET"
    return None


def safe_off(resource: str, channel: int, timeout_s: float, all_outputs: bool = False) -> dict:
    """Switch the output off; never raises.  ``found`` is the state before switching."""
    from drivers.transport import DriverError, VisaTransport

    out: dict = {"resource": resource, "channel": channel, "idn": None, "found": None,
                 "output_off_confirmed": False, "error": None}
    t = VisaTransport(resource, timeout_s)
    try:
        t.open()
        out["idn"] = t.query("*IDN?")
        found: dict = {}
        for key, cmd in (("output_on", f"OP{channel}?"), ("V", f"V{channel}O?"), ("I", f"I{channel}O?"),
                         ("lsr", f"LSR{channel}?"), ("lock", "IFLOCK?")):
            try:
                found[key] = t.query(cmd)
            except DriverError as e:
                found[key] = None
                out["error"] = f"{cmd}: {e}"
        if found.get("output_on") in ("0", "1"):
            found["output_on"] = found["output_on"] == "1"
        out["found"] = found
        t.write("OPALL 0" if all_outputs else f"OP{channel} 0")
        off = t.query(f"OP{channel}?")
        out["output_off_confirmed"] = off == "0"
        if off != "0":
            eer = t.query("EER?")
            out["error"] = f"OP{channel}? replied {off!r} after OP{channel} 0 (EER? {eer}: 200 = locked by another interface)"
    except DriverError as e:
        out["error"] = str(e)
    except Exception as e:  # noqa: BLE001 - a deadman reports, it does not crash
        out["error"] = f"{type(e).__name__}: {e}"
    finally:
        try:
            t.close()
        except Exception:  # noqa: BLE001
            pass
    return out


def register(app: typer.Typer, scene_app: typer.Typer) -> None:
    @app.command("safe-off")
    def safe_off_cmd(
        config: Optional[str] = typer.Option(None, "--config", help="TOML configuration file (rig section)"),
        resource: Optional[str] = typer.Option(None, "--resource", help="VISA resource (overrides the configuration)"),
        channel: Optional[int] = typer.Option(None, "--channel", help="output number, 1 or 2 (default rig.supply_channel)"),
        all_outputs: bool = typer.Option(False, "--all", help="switch both outputs off (OPALL 0)"),
        timeout_s: Optional[float] = typer.Option(None, "--timeout", help="I/O timeout, s, (0, 10] (default rig.supply_timeout_s)"),
        as_json: bool = typer.Option(False, "--json", help="print exactly one JSON object"),
    ) -> None:
        """Switch the configured supply's output off and report what was found (the deadman)."""
        from orca_ctrl.config import ConfigError, load_config

        try:
            cfg = load_config(config)
        except ConfigError as e:
            raise bad_input(str(e)) from None
        if channel is not None and channel not in (1, 2):
            raise bad_input(f"--channel = {channel!r}: allowed one of: 1, 2")
        if timeout_s is not None and not (0.0 < timeout_s <= 10.0):
            raise bad_input(f"--timeout = {timeout_s!r}: allowed range (0, 10] s")
        res = resource or supply_resource(cfg)
        ch = channel or cfg.rig.supply_channel
        if res is None:
            emit({"resource": None, "channel": ch, "rig": cfg.rig.kind, "output_off_confirmed": None,
                  "note": f"rig.kind = {cfg.rig.kind!r}: no instrument outlives the service"}, as_json,
                 f"rig.kind = {cfg.rig.kind!r}: no instrument outlives the service; nothing to switch off")
            return
        result = safe_off(res, ch, timeout_s or cfg.rig.supply_timeout_s, all_outputs)
        found = result["found"] or {}
        emit(result, as_json,
             f"{res} output {ch}: found {'on' if found.get('output_on') else 'off'} "
             f"(V {found.get('V')}, I {found.get('I')}, LSR {found.get('lsr')}); "
             f"off confirmed: {result['output_off_confirmed']}" + (f"; {result['error']}" if result["error"] else ""))
        if not result["output_off_confirmed"]:
            raise typer.Exit(EXIT_FAULT)
