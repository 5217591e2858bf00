"""``orca-ctrl serve-virtual-rig``: the virtual supply and the plant twin (with its load cell
and strain sensor) as a process of their own, reached by the service exactly as it reaches
instruments (rig.kind = "hil", rig.hil_external = true, rig.hil_port = PORT): the CPX400DP
protocol on PORT, the twin's sensors on PORT + 1 (``--port 0``: a free pair is picked, and
both are reported in the ready line, so a caller never races another process for a port
it probed).  A killed or hung service is then
observable from outside: the supply's output stays as the service left it until
``orca-ctrl safe-off`` switches it off.  Runs until SIGINT/SIGTERM.
"""

from __future__ import annotations

import signal
import threading

import typer

from orca_ctrl.cli.common import EXIT_FAULT, bad_input, emit, log


def _listen(twin, port: int, attempts: int = 50):
    """The supply server on ``port`` and the sensors on the next; ``port`` 0: the system picks
    the supply's port, tried again while the next one is taken."""
    from orca_ctrl.hil import LOOPBACK, SensorServer
    from sim_plant.virtual.cpx400dp_server import VirtualSupplyServer

    for _ in range(attempts if port == 0 else 1):
        supply = VirtualSupplyServer(twin.load, host=LOOPBACK, port=port, on_output=twin.on_output).start()
        if supply.port >= 65535:
            supply.stop()
            continue
        try:
            return supply, SensorServer(twin, LOOPBACK, supply.port + 1).start()
        except OSError:
            supply.stop()
            if port != 0:
                raise
    raise OSError(f"no free port pair after {attempts} attempts")


def register(app: typer.Typer, scene_app: typer.Typer) -> None:
    @app.command("serve-virtual-rig")
    def serve_virtual_rig(
        port: int = typer.Option(
            ..., "--port", help="TCP port of the virtual supply, [0, 65534] (0: a free pair); sensors at PORT + 1"
        ),
        config: str | None = typer.Option(
            None, "--config", help="TOML configuration (actuator, plant, controller drive)"
        ),
        as_json: bool = typer.Option(False, "--json", help="print one JSON object when serving"),
    ) -> None:
        """Serve the virtual CPX400DP and the plant twin on loopback until SIGINT/SIGTERM."""
        from orca_ctrl.config import ConfigError, load_config
        from orca_ctrl.hil import LOOPBACK, DigitalTwin
        from sim_plant.rig import make_plant

        if not 0 <= port <= 65534:
            raise bad_input(f"--port = {port!r}: allowed range [0, 65534] (0: a free pair; the sensors use PORT + 1)")
        try:
            cfg = load_config(config)
        except ConfigError as e:
            raise bad_input(str(e)) from None
        plant = make_plant(cfg)
        warm = getattr(plant, "warm", None)
        if callable(warm):
            warm()
        twin = DigitalTwin(plant)
        stop = threading.Event()
        signal.signal(signal.SIGINT, lambda *a: stop.set())
        signal.signal(signal.SIGTERM, lambda *a: stop.set())
        try:
            supply, sensors = _listen(twin, port)
        except OSError as e:
            log(f"error: cannot listen on {LOOPBACK}:{port or 'any'} and the port after it: {e}")
            raise typer.Exit(EXIT_FAULT) from None
        twin.start(supply.instrument)
        info = {
            "supply_resource": supply.resource,
            "supply_port": supply.port,
            "sensor_port": sensors.port,
            "twin_dt_s": twin.dt,
            "drive": "current" if twin.current_drive else "voltage",
        }
        emit(
            info,
            as_json,
            f"virtual rig: supply {supply.resource}, sensors tcp {LOOPBACK}:{sensors.port}; stop with Ctrl-C",
        )
        try:
            while not stop.wait(0.2):
                if twin.fault:
                    log(f"error: twin failed: {twin.fault}")
                    break
        finally:
            twin.stop()
            sensors.stop()
            supply.stop()
            log(f"virtual rig stopped after {supply.instrument.commands_seen} supply commands")
        if twin.fault:
            raise typer.Exit(EXIT_FAULT)
