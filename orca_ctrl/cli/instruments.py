"""``orca-ctrl instruments`` and ``orca-ctrl serve-virtual-supply``.

``instruments`` lists what this machine can reach: serial ports (as VISA ``ASRL``
resources, the CPX400DP's USB virtual COM port among them), resources named with
``--resource`` (e.g. a LAN socket), each identified with ``*IDN?`` under a short
timeout, and NI-DAQmx devices.  It does not broadcast on the network unless
``--discover`` asks for pyvisa-py's VXI-11/hislip discovery.

``serve-virtual-supply`` runs the virtual CPX400DP alone on a fixed resistive load
until SIGINT/SIGTERM.
"""

from __future__ import annotations

import signal
import threading

import typer

from orca_ctrl.cli.common import EXIT_FAULT, bad_input, emit, log


def _serial_resources() -> tuple[list[str], list[str]]:
    """VISA names of the serial ports pyserial sees (no VISA discovery: it broadcasts)."""
    try:
        from serial.tools import list_ports
    except ImportError as e:  # pragma: no cover - pyserial is a dependency
        return [], [f"pyserial missing, serial ports not listed: {e}"]
    names = sorted(f"ASRL{p.device}::INSTR" for p in list_ports.comports())
    return names, []


def _discover_visa(messages: list[str]) -> list[str]:
    import warnings

    import pyvisa

    rm = pyvisa.ResourceManager("@py")
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            found = list(rm.list_resources("?*::INSTR"))
        messages.extend(f"pyvisa-py: {w.message}" for w in caught)
        return found
    finally:
        rm.close()


def identify(resource: str, timeout_s: float) -> dict:
    """``{resource, idn}`` or ``{resource, error}``: *IDN? with a short timeout."""
    from drivers.transport import DriverError, VisaTransport

    t = VisaTransport(resource, timeout_s)
    try:
        t.open()
        return {"resource": resource, "idn": t.query("*IDN?")}
    except DriverError as e:
        return {"resource": resource, "error": str(e)}
    except Exception as e:  # a port busy or of the wrong kind must not end the listing
        return {"resource": resource, "error": f"{type(e).__name__}: {e}"}
    finally:
        t.close()


def list_instruments(resources: list[str], timeout_s: float, discover: bool) -> dict:
    from drivers.ni_daq import list_ni_devices

    messages: list[str] = []
    names, msgs = _serial_resources()
    messages += msgs
    if discover:
        names += _discover_visa(messages)
    for r in resources:
        if r not in names:
            names.append(r)
    visa = [identify(r, timeout_s) for r in names]
    if not visa:
        messages.append(
            "No VISA resources found: no serial ports seen. Connect the CPX400DP by USB "
            "(it appears as /dev/ttyACM*; add your user to the dialout group) or name a LAN "
            "supply with --resource TCPIP0::<ip>::9221::SOCKET."
        )
    elif not any("idn" in v for v in visa):
        messages.append(
            "No resource answered *IDN?: check cables, that the supply is on, and the "
            "interface settings (9600 baud, XON/XOFF on USB)."
        )
    ni_runtime, ni_devices, ni_msg = list_ni_devices()
    if ni_msg:
        messages.append(ni_msg)
    return {"visa_resources": visa, "ni_devices": ni_devices, "ni_runtime": ni_runtime, "messages": messages}


def serve_virtual_supply(
    host: str, port: int, resistance: float, ready: threading.Event | None = None, stop: threading.Event | None = None
) -> int:
    """Serve until ``stop`` is set (or SIGINT/SIGTERM when run from the CLI); returns the exit code."""
    from sim_plant.virtual.cpx400dp_server import VirtualSupplyServer

    stop = stop or threading.Event()
    try:
        srv = VirtualSupplyServer(lambda: resistance, host=host, port=port).start()
    except OSError as e:
        log(f"error: cannot listen on {host}:{port}: {e}")
        return EXIT_FAULT
    log(f"virtual CPX400DP listening on {srv.resource} (load {resistance:g} ohm); stop with Ctrl-C")
    if ready is not None:
        ready.set()
    try:
        while not stop.wait(0.2):
            pass
    finally:
        srv.stop()
        log(f"virtual CPX400DP stopped after {srv.instrument.commands_seen} commands")
    return 0


def register(app: typer.Typer, scene_app: typer.Typer) -> None:
    @app.command("instruments")
    def instruments(
        json_out: bool = typer.Option(False, "--json", help="Print one JSON object."),
        resource: list[str] = typer.Option(
            [],
            "--resource",
            help="Also identify this VISA resource (repeatable), e.g. TCPIP0::192.168.1.50::9221::SOCKET.",
        ),
        discover: bool = typer.Option(False, "--discover", help="Also run pyvisa-py's network discovery (broadcasts)."),
        timeout_s: float = typer.Option(0.3, "--timeout", help="*IDN? timeout per resource, s, [0.01, 10]."),
    ) -> None:
        """List and identify VISA resources and NI-DAQmx devices."""
        if not 0.01 <= timeout_s <= 10.0:
            raise bad_input(f"--timeout: {timeout_s!r} s is out of range; allowed range [0.01, 10] s")
        result = list_instruments(list(resource), timeout_s, discover)
        lines = ["VISA resources:"]
        lines += [
            f"  {v['resource']}: {v.get('idn') or 'error: ' + v.get('error', '')}" for v in result["visa_resources"]
        ] or ["  (none)"]
        lines.append(f"NI-DAQmx runtime: {'yes' if result['ni_runtime'] else 'no'}")
        lines += [f"  {d.get('name')}: {d.get('product_type')}" for d in result["ni_devices"]]
        lines += [f"note: {m}" for m in result["messages"]]
        emit(result, json_out, "\n".join(lines))

    @app.command("serve-virtual-supply")
    def serve(
        port: int = typer.Option(..., "--port", help="TCP port, [0, 65535] (0: any free port, printed)."),
        host: str = typer.Option("127.0.0.1", "--host", help="Address to listen on (keep loopback)."),
        resistance: float = typer.Option(1.0, "--resistance", help="Load resistance, ohm, (0, 1e6]."),
    ) -> None:
        """Run the virtual CPX400DP alone on a fixed resistive load until SIGINT/SIGTERM."""
        if not 0 <= port <= 65535:
            raise bad_input(f"--port: {port!r} is out of range; allowed range [0, 65535]")
        if not (0.0 < resistance <= 1e6):
            raise bad_input(f"--resistance: {resistance!r} ohm is out of range; allowed range (0, 1e6] ohm")
        if host not in ("127.0.0.1", "localhost", "::1"):
            log(f"warning: --host {host} exposes the virtual supply beyond this machine")
        stop = threading.Event()

        def on_signal(signum: int, frame: object) -> None:
            stop.set()

        signal.signal(signal.SIGINT, on_signal)
        signal.signal(signal.SIGTERM, on_signal)
        code = serve_virtual_supply(host, port, resistance, stop=stop)
        if code:
            raise typer.Exit(code)
