"""``orca-ctrl safe-off``: the deadman.  Connects to the configured supply, switches the
output off (the first thing it sends), confirms it with ``OP<n>?`` (each output with
``--all``), then reports what it found (identity, set points, readback, limit status).

Run by systemd after any exit of the service (``ExecStopPost=``), a kill or a watchdog
timeout included: the instrument has no watchdog of its own.  Exit 0 when the output
is confirmed off (or there is no instrument to switch: the sim rig, or an in-process
virtual supply that died with the service), 1 when it could not be confirmed, 2 on bad
arguments or configuration.
"""

from __future__ import annotations

import typer

from orca_ctrl.cli.common import EXIT_FAULT, bad_input, emit


def supply_resource(cfg) -> str | None:
    """The resource safe-off switches: the hardware supply, or an external virtual rig's."""
    from drivers.transport import socket_resource

    r = cfg.rig
    if r.kind == "hardware":
        return r.supply_resource
    if r.kind == "hil" and r.hil_external:
        return socket_resource(r.hil_port)
    return None


def safe_off(resource: str, channel: int, timeout_s: float, all_outputs: bool = False) -> dict:
    """Switch the output off, then confirm and report; never raises.

    The off command is the first thing sent after connecting: nothing the instrument
    fails to answer (a muted ``*IDN?``, a frozen readback) can keep it from being sent.
    A set command has no reply, so an instrument that answers nothing still takes it;
    the off is then unconfirmed (exit 1).  ``found`` is what the instrument reports once
    off: its set points (what the service left), readback, limit status, lock.  Each
    query is tried on its own: one that fails is reported as None with its error.
    """
    from drivers.transport import VisaTransport

    outputs = (1, 2) if all_outputs else (channel,)
    out: dict = {
        "resource": resource,
        "channel": channel,
        "idn": None,
        "found": None,
        "output_off_confirmed": False,
        "outputs_off": {},
        "error": None,
    }
    errors: list[str] = []
    t = VisaTransport(resource, timeout_s)

    def ask(cmd: str) -> str | None:
        try:
            return t.query(cmd)
        except Exception as e:  # noqa: BLE001 - a deadman reports, it does not crash
            errors.append(f"{cmd}: {e}")
            return None

    try:
        t.open()
        t.write("OPALL 0" if all_outputs else f"OP{channel} 0")
        for n in outputs:
            out["outputs_off"][str(n)] = ask(f"OP{n}?") == "0"
        out["output_off_confirmed"] = all(out["outputs_off"].values())
        out["idn"] = ask("*IDN?")
        out["found"] = {
            key: ask(cmd)
            for key, cmd in (
                ("V_set", f"V{channel}?"),
                ("I_set", f"I{channel}?"),
                ("V", f"V{channel}O?"),
                ("I", f"I{channel}O?"),
                ("lsr", f"LSR{channel}?"),
                ("lock", "IFLOCK?"),
            )
        }
        if not out["output_off_confirmed"]:
            eer = ask("EER?")
            errors.insert(
                0,
                f"output(s) {[n for n, ok in out['outputs_off'].items() if not ok]} not confirmed "
                f"off after {'OPALL 0' if all_outputs else f'OP{channel} 0'} (EER? {eer}: 200 = "
                "locked by another interface)",
            )
    except Exception as e:  # noqa: BLE001 - a deadman reports, it does not crash
        errors.insert(0, f"{type(e).__name__}: {e}" if not str(e) else str(e))
    finally:
        try:
            t.close()
        except Exception:  # noqa: BLE001
            pass
    out["error"] = "; ".join(errors) or None
    return out


def register(app: typer.Typer, scene_app: typer.Typer) -> None:
    @app.command("safe-off")
    def safe_off_cmd(
        config: str | None = typer.Option(None, "--config", help="TOML configuration file (rig section)"),
        resource: str | None = typer.Option(None, "--resource", help="VISA resource (overrides the configuration)"),
        channel: int | None = typer.Option(
            None, "--channel", help="output number, 1 or 2 (default rig.supply_channel)"
        ),
        all_outputs: bool = typer.Option(False, "--all", help="switch both outputs off (OPALL 0)"),
        timeout_s: float | None = typer.Option(
            None, "--timeout", help="I/O timeout, s, (0, 10] (default rig.supply_timeout_s)"
        ),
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
            emit(
                {
                    "resource": None,
                    "channel": ch,
                    "rig": cfg.rig.kind,
                    "output_off_confirmed": None,
                    "note": f"rig.kind = {cfg.rig.kind!r}: no instrument outlives the service",
                },
                as_json,
                f"rig.kind = {cfg.rig.kind!r}: no instrument outlives the service; nothing to switch off",
            )
            return
        result = safe_off(res, ch, timeout_s or cfg.rig.supply_timeout_s, all_outputs)
        found = result["found"] or {}
        emit(
            result,
            as_json,
            f"{res} output{'s 1, 2' if all_outputs else f' {ch}'}: set points {found.get('V_set')}, "
            f"{found.get('I_set')}, LSR {found.get('lsr')}; "
            f"off confirmed: {result['output_off_confirmed']}" + (f"; {result['error']}" if result["error"] else ""),
        )
        if not result["output_off_confirmed"]:
            raise typer.Exit(EXIT_FAULT)
