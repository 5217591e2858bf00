"""The ``hil`` rig: the real driver stack against virtual instruments backed by a digital twin.

Owns the assembly (runtime.md "Rig interface"):
- a virtual CPX400DP (``sim_plant.virtual.cpx400dp_server``) on a free 127.0.0.1
  port, whose load is the twin's wire resistance plus its leads;
- the digital twin: a plant (``sim_plant.gripper.GripperPlant`` or a
  ``sim_plant.plant.WirePlant``) stepped in real time by its own thread from the
  supply's output (current or voltage, as the plant is driven);
- a virtual load cell (``sim_plant.virtual.load_cell``) reading the twin's force
  through the load cell's 5 Hz RC channel, and the supply current and voltage;
- the REAL rig: ``drivers.hardware_rig.HardwareRig(kind="hil")`` with the CPX400DP
  driver over ``TCPIP0::127.0.0.1::<port>::SOCKET`` (pyvisa-py ``@py``).

Thin adapter (``HilRig``, here rather than in the drivers): ``HardwareRig.read`` sets
S_STRAIN to NaN (a real rig has no strain sensor); the twin's true strain is
exposed as S_STRAIN through a virtual strain sensor sampled at the load cell's
rate, so the wire-track default scene runs on HIL.  A WirePlant twin has no force:
its load cell reads 0 N (an unloaded cell).  ``truth`` gives the twin's state.

Threading: the twin thread wakes every ``dt`` on absolute deadlines, polls the
supply model's output (the load changes as the wire heats: the ``on_output``
hook alone would miss that) and steps the plant (a few microseconds in a numba
kernel).  If it falls behind it catches up by at most ``max_catchup`` steps and
counts the rest as lost.  The loop thread only reads floats from the twin.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Any

import numpy as np

from drivers.interface import DRIVE_CURRENT, DRIVE_VOLTAGE, S_AGE, S_FORCE, S_STRAIN, S_T, RigFault
from drivers.transport import LOOPBACK, socket_resource

# What a real rig suffers, injectable on the HIL rig (``HilRig.inject(kind)``): the supply's
# faults happen in the virtual instrument (the real driver meets them on the socket), the
# readings' faults in the virtual sensors.  "nan" and "stale" are the short names the loop's
# --inject also takes for reading_nan and loadcell_stale; "rigfault" makes read raise.
HIL_FAULTS = {
    "supply_timeout": "the supply stops answering (every query times out)",
    "supply_garbage": "the supply answers garbage to every query",
    "supply_disconnect": "the supply's connection drops and it stops listening (a pulled cable)",
    "supply_trip": "the supply's over-current protection trips (output off, LSR OCP bit)",
    "supply_trip_ovp": "the supply's over-voltage protection trips (output off, LSR OVP bit)",
    "open_wire": "the wire opens: no current whatever the set point",
    "shorted_wire": "the wire is shorted at the supply: about zero volts at the current limit",
    "loadcell_stale": "the load cell (and strain sensor) readings stop updating",
    "reading_nan": "the force and strain readings are NaN",
    "reading_spike": "the force and strain readings jump out of range and stay there",
    "nan": "= reading_nan",
    "stale": "= loadcell_stale",
    "rigfault": "the rig raises RigFault on read",
}
SPIKE_FORCE_N = 1000.0
SPIKE_STRAIN = 1.0


class DigitalTwin:
    """A plant stepped in real time from a ``VirtualCPX400DP``'s output 1."""

    def __init__(self, plant: Any, *, dt: float | None = None, max_catchup: int = 20):
        from sim_plant.gripper import LoadCellChannel

        self.plant = plant
        self.dt = float(dt if dt is not None else plant.dt)
        if not (1e-4 <= self.dt <= 0.05):
            raise ValueError(f"dt: {self.dt!r} s; allowed range [1e-4, 0.05] s")
        self.current_drive = getattr(plant, "drive", "voltage") == "current"
        self.has_force = hasattr(plant, "F")
        self.cell = LoadCellChannel(dt=self.dt)
        self.instrument = None
        if not (isinstance(max_catchup, int) and 1 <= max_catchup <= 1_000_000):
            raise ValueError(f"max_catchup: {max_catchup!r} steps; allowed range [1, 1000000]")
        self.max_catchup = max_catchup
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.steps = 0
        self.lost_steps = 0
        self.outputs_seen = 0
        self.enabled = False
        self.fault: str | None = None

    # what the instruments read --------------------------------------------------
    def load(self) -> float:
        """Ohm, the supply's load: wire + leads."""
        p = self.plant
        if hasattr(p, "R_load"):
            return p.R_load
        from sim_plant.physics import layout as L

        return p.R_el + float(p.p[L.P_R_LEADS])

    def force(self) -> float:
        return self.cell.y if self.has_force else 0.0

    def _load_fault(self) -> str | None:
        return self.instrument.load_fault if self.instrument is not None else None

    # the shunt is in series with the wire and the voltage taps across it: an open wire draws
    # nothing and shows the supply's voltage, a short carries the supply's current at ~0 V
    def current(self) -> float:
        if self._load_fault() is not None:
            return 0.0 if self._load_fault() == "open_wire" else self.instrument.output(1)[1]
        return float(self.plant.I)

    def voltage(self) -> float:
        if self._load_fault() is not None:
            return self.instrument.output(1)[0]
        return float(self.plant.V)

    def strain(self) -> float:
        return float(self.plant.eps)

    def on_output(self, V: float, I: float, enabled: bool) -> None:
        """Supply hook: counts output changes (the step itself polls the output)."""
        self.outputs_seen += 1
        self.enabled = enabled

    # stepping ------------------------------------------------------------------
    def step_once(self) -> None:
        V, I, en = self.instrument.output(1)
        # an open or shorted wire carries no current through the wire itself
        u = (I if self.current_drive else V) if en and self._load_fault() is None else 0.0
        self.plant.step(u)
        if self.has_force:
            self.cell.update(self.plant.F)
        self.steps += 1

    def _run(self) -> None:
        # Absolute deadlines: the plant time advances by exactly dt per deadline passed,
        # so the twin keeps the wall clock (no drift from early or late wake-ups).
        next_t = time.monotonic() + self.dt
        try:
            while not self._stop.is_set():
                now = time.monotonic()
                if now < next_t:
                    self._stop.wait(next_t - now)
                    continue
                due = int((now - next_t) / self.dt) + 1
                n = min(due, self.max_catchup)
                if due > n:
                    self.lost_steps += due - n  # skip ahead rather than burst
                next_t += due * self.dt
                for _ in range(n):
                    self.step_once()
        except Exception as e:  # the twin must not die silently: the rig reports it
            self.fault = f"{type(e).__name__}: {e}"

    def start(self, instrument) -> None:
        self.instrument = instrument
        if self._thread is not None:
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="hil-twin", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
        self._thread = None

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def stats(self) -> dict:
        return {
            "steps": self.steps,
            "lost_steps": self.lost_steps,
            "plant_t_s": float(self.plant.t),
            "outputs_seen": self.outputs_seen,
            "fault": self.fault,
            "alive": self.alive,
        }


class _StrainSensor:
    """Virtual strain sensor: sample-and-hold of the twin's strain at ``rate_hz``."""

    def __init__(self, twin: DigitalTwin, rate_hz: float):
        self.twin = twin
        self.period = 1.0 / rate_hz
        self.t = -math.inf
        self.value = math.nan

    def latest(self, now: float) -> float:
        if now - self.t >= self.period:
            self.value = self.twin.strain()
            self.t = now
        return self.value


class HilRig:
    """``HardwareRig(kind="hil")`` + virtual supply server + virtual load cell + twin."""

    kind = "hil"
    fault_kinds = tuple(HIL_FAULTS)  # the names ``inject`` takes (for --inject)

    def __init__(
        self,
        plant: Any,
        *,
        drive: int | None = None,
        u_max: float | None = None,
        ovp_V: float = 6.0,
        ocp_A: float = 11.0,
        compliance_V: float = 5.0,
        current_limit_A: float = 10.0,
        poll_hz: float = 50.0,
        daq_rate_hz: float = 1000.0,
        noise_force_N: float = 0.0,
        port: int = 0,
        timeout_s: float = 0.5,
        T0: float | None = None,
        twin_max_catchup: int = 20,
    ):
        from drivers.cpx400dp import open_cpx400dp
        from drivers.hardware_rig import HardwareRig
        from sim_plant.virtual.cpx400dp_server import VirtualSupplyServer
        from sim_plant.virtual.load_cell import VirtualLoadCell

        # twin_max_catchup: twin steps taken at once after a host pause, the rest lost (a
        # comparison against the sim rig sets it high: the twin then keeps the wall clock)
        self.twin = DigitalTwin(plant, max_catchup=twin_max_catchup)
        if drive is None:
            drive = DRIVE_CURRENT if self.twin.current_drive else DRIVE_VOLTAGE
        if (drive == DRIVE_CURRENT) != self.twin.current_drive:
            raise ValueError(
                f"drive: the supply must drive the twin the way its plant is driven "
                f"({'current' if self.twin.current_drive else 'voltage'})"
            )
        self.drive = drive
        self.T0 = T0
        self.server = VirtualSupplyServer(self.twin.load, host=LOOPBACK, port=port, on_output=self.twin.on_output)
        self.cell = VirtualLoadCell(
            self.twin.force, self.twin.current, self.twin.voltage, rate_hz=daq_rate_hz, noise_force_N=noise_force_N
        )
        self.strain_sensor = _StrainSensor(self.twin, daq_rate_hz)
        self._open = open_cpx400dp
        self._HardwareRig = HardwareRig
        if u_max is None:
            u_max = 10.0 if drive == DRIVE_CURRENT else 2.0
        self._kw = hardware_rig_kw(
            drive,
            u_max,
            ovp_V=ovp_V,
            ocp_A=ocp_A,
            compliance_V=compliance_V,
            current_limit_A=current_limit_A,
            poll_hz=poll_hz,
        )
        self._kw["supply_stale_s"] = readback_gap_s(timeout_s)
        self.u_max = u_max
        self.timeout_s = timeout_s
        self.hw = None
        self._stopped = True
        self._reading_fault: str | None = None
        self._frozen = np.full(8, np.nan)

    @property
    def resource(self) -> str:
        return self.server.resource

    @property
    def port(self) -> int:
        return self.server.port

    @property
    def plant(self):
        return self.twin.plant

    # lifecycle -------------------------------------------------------------------
    def start(self) -> None:
        """Reset the twin (cold start), start server and twin, then the real driver stack."""
        if self.hw is not None and self.hw.started:
            return
        self._stopped = False
        try:
            self.twin.plant.reset(T0=self.T0) if self.T0 is not None else self.twin.plant.reset()
            warm = getattr(self.twin.plant, "warm", None)
            if callable(warm):
                warm()
            self.twin.cell.reset(0.0)
            self.server.start()
            self.twin.start(self.server.instrument)
            supply = self._open(self.server.resource, timeout_s=self.timeout_s)
            self.hw = self._HardwareRig(supply, self.cell, **self._kw)
            self.hw.start()
        except BaseException:
            self.stop()
            raise

    def stop(self) -> None:
        """Output off (real driver), twin and server stopped.  Idempotent, never raises."""
        if self._stopped:
            return
        self._stopped = True
        if self.hw is not None:
            try:
                self.hw.stop()
            except Exception:
                pass
        self.twin.stop()
        try:
            self.server.stop()
        except Exception:
            pass

    def __enter__(self) -> "HilRig":
        self.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop()

    # loop side ---------------------------------------------------------------------
    def read(self, out: np.ndarray) -> None:
        if self.hw is None:
            raise RigFault("hil rig: read before start")
        rf = self._reading_fault
        if rf == "rigfault":
            raise RigFault("hil rig: injected rig fault")
        self.hw.read(out)
        out[S_STRAIN] = self.strain_sensor.latest(time.monotonic())
        if rf is not None:
            self._spoil(out, rf)
        if self.twin.fault is not None:
            raise RigFault(f"hil rig: digital twin failed: {self.twin.fault}")

    def _spoil(self, out: np.ndarray, kind: str) -> None:
        if kind == "reading_nan":
            out[S_FORCE] = out[S_STRAIN] = math.nan
        elif kind == "reading_spike":
            out[S_FORCE] += SPIKE_FORCE_N
            out[S_STRAIN] += SPIKE_STRAIN
        elif kind == "loadcell_stale":
            # the sensors' last values, their time stamp frozen: the age grows on the loop
            # clock (the hardware rig stamps samples with time.monotonic)
            if math.isnan(self._frozen[S_T]):
                self._frozen[:] = out
            age = out[S_AGE]
            out[S_FORCE], out[S_STRAIN], out[S_T] = self._frozen[S_FORCE], self._frozen[S_STRAIN], self._frozen[S_T]
            out[S_AGE] = max(age, time.monotonic() - self._frozen[S_T])

    # fault injection ---------------------------------------------------------------
    def inject(self, kind: str, on: bool = True) -> None:
        """Start (``on``) or end one of ``HIL_FAULTS``; raises ValueError for another name."""
        if kind not in HIL_FAULTS:
            raise ValueError(f"hil fault {kind!r}; allowed one of: {', '.join(HIL_FAULTS)}")
        kind = {"nan": "reading_nan", "stale": "loadcell_stale"}.get(kind, kind)
        inst = self.server.instrument
        if kind in ("reading_nan", "reading_spike", "loadcell_stale", "rigfault"):
            self._reading_fault = kind if on else None
            self._frozen[:] = math.nan  # loadcell_stale: frozen at the next read
            return
        if not on:
            inst.fault("clear")
            return
        if kind == "supply_disconnect":
            self.server.kill()
        else:
            inst.fault(
                {
                    "supply_timeout": "timeout",
                    "supply_garbage": "garbage",
                    "supply_trip": "trip_ocp",
                    "supply_trip_ovp": "trip_ovp",
                    "open_wire": "open_wire",
                    "shorted_wire": "short",
                }[kind]
            )

    def write(self, u: float) -> None:
        if self.hw is None:
            raise RigFault("hil rig: write before start")
        self.hw.write(u)

    def advance(self, t: float, dt: float) -> None:
        """The twin steps itself in real time."""

    def safe_state(self) -> None:
        if self.hw is not None:
            self.hw.safe_state()

    def truth(self, out: np.ndarray) -> None:
        self.twin.plant.truth(out)

    def health(self) -> dict:
        h = (
            self.hw.health()
            if self.hw is not None
            else {"kind": "hil", "supply_idn": None, "supply_commands": 0, "supply_errors": 0}
        )
        h["kind"] = "hil"
        h["resource"] = self.server.resource
        h["twin"] = self.twin.stats()
        h["virtual_output"] = dict(zip(("V", "I", "enabled"), self.server.instrument.output(1)))
        return h


def build_hil_rig(cfg: Any = None, plant: Any = None, **kw: Any) -> HilRig:
    """The HIL rig for ``orca-ctrl run --rig hil`` (``cfg``: OrcaConfig) or a scene (``plant``).

    Without ``plant`` the twin is the configured simulated plant (``sim_plant.rig.make_plant``);
    drive, output limit and protection come from the configuration's controller and
    safety sections.  Extra keyword arguments go to ``HilRig``.
    """
    if cfg is not None and cfg.rig.hil_external:
        return build_external_hil_rig(cfg)
    if plant is None:
        if cfg is None:
            from sim_plant.gripper import GripperPlant

            plant = GripperPlant()
        else:
            from sim_plant.rig import make_plant

            plant = make_plant(cfg)
    if cfg is not None:
        kw.setdefault("port", cfg.rig.hil_port)
        kw.setdefault("timeout_s", cfg.rig.supply_timeout_s)
        kw.setdefault("T0", cfg.plant.T0_C)
        for k, v in supply_settings(cfg).items():
            kw.setdefault(k, v)
    return HilRig(plant, **kw)


def supply_settings(cfg: Any) -> dict:
    """Drive, output limit and protection of the HIL supply from the configuration (``HilRig``'s
    keywords): OVP/OCP at the safety limits, the compliance (current drive) or current limit
    (voltage drive) just inside them, the output limit the controller's."""
    c, s = cfg.controller, cfg.safety
    kw: dict = {"ovp_V": s.max_voltage_V, "ocp_A": s.max_current_A}
    if c.drive == "current":
        kw.update(drive=DRIVE_CURRENT, u_max=c.I_max, compliance_V=0.9 * s.max_voltage_V)
    else:
        kw.update(drive=DRIVE_VOLTAGE, u_max=c.V_sat, current_limit_A=0.95 * s.max_current_A)
    return kw


def hardware_rig_kw(
    drive: int,
    u_max: float,
    *,
    ovp_V: float,
    ocp_A: float,
    compliance_V: float = 5.0,
    current_limit_A: float = 10.0,
    poll_hz: float = 50.0,
) -> dict:
    """``HardwareRig``'s keywords for a HIL rig (in process or external): V/I from the sensors."""
    if drive == DRIVE_CURRENT:
        return dict(
            kind="hil",
            drive=drive,
            ovp_V=ovp_V,
            ocp_A=ocp_A,
            compliance_V=compliance_V,
            max_current_A=u_max,
            poll_hz=poll_hz,
            vi_source="daq",
        )
    return dict(
        kind="hil",
        drive=drive,
        ovp_V=ovp_V,
        ocp_A=ocp_A,
        current_limit_A=current_limit_A,
        max_voltage_V=u_max,
        poll_hz=poll_hz,
        vi_source="daq",
    )


def build_external_hil_rig(cfg: Any) -> "ExternalHilRig":
    """The HIL rig against ``orca-ctrl serve-virtual-rig --port rig.hil_port``: drive, output
    limit and protection from the configuration, as for the in-process virtual rig."""
    kw = supply_settings(cfg)
    drive, u_max = kw.pop("drive"), kw.pop("u_max")
    hw_kw = {**hardware_rig_kw(drive, u_max, **kw), "supply_stale_s": readback_gap_s(cfg.rig.supply_timeout_s)}
    return ExternalHilRig(cfg.rig.hil_port, drive=drive, hw_kw=hw_kw, timeout_s=cfg.rig.supply_timeout_s)


READBACK_GAP_S = 0.5  # the supply readback's age that is a fault, at the least


def readback_gap_s(timeout_s: float) -> float:
    """The supply readback's age that is a fault (``HardwareRig.supply_stale_s``): 0.5 s, or the
    supply's reply timeout ``rig.supply_timeout_s`` where that is longer -- a reply the
    configuration allows to take that long is no fault while it is awaited."""
    return max(READBACK_GAP_S, float(timeout_s))


def make_hil_rig(cfg: Any = None) -> HilRig:
    """The name ``orca_ctrl.rigs`` looks for."""
    return build_hil_rig(cfg)


# --- the virtual rig as its own process ------------------------------------------------------
# ``orca-ctrl serve-virtual-rig`` serves the virtual supply (CPX400DP protocol) on a port and
# the twin's sensors on the next; a service with rig.hil_external reaches both over loopback,
# so a killed or hung service can be observed from outside (the deadman test).
SENSOR_QUERY = "READ?"
SENSOR_MAX_LINE = 64
N_TRUTH = 8  # the twin's sensor line carries the eight true states (the record's first truth slots)


class SensorServer:
    """The twin's sensors on ``host:port``: ``READ?`` -> ``t F I V eps`` and the 8 true states."""

    def __init__(self, twin: DigitalTwin, host: str = LOOPBACK, port: int = 0):
        import socketserver

        twin_ref = twin
        truth = np.full(N_TRUTH, np.nan)

        class Handler(socketserver.StreamRequestHandler):
            def handle(self) -> None:
                while True:
                    line = self.rfile.readline(SENSOR_MAX_LINE + 1)
                    if not line or len(line) > SENSOR_MAX_LINE:
                        return  # closed, or a line no query is that long: drop the client
                    if line.strip().decode("ascii", "replace") != SENSOR_QUERY:
                        self.wfile.write(b"ERR\r\n")
                        continue
                    twin_ref.plant.truth(truth)
                    vals = (
                        time.monotonic(),
                        twin_ref.force(),
                        twin_ref.current(),
                        twin_ref.voltage(),
                        twin_ref.strain(),
                        *truth,
                    )
                    self.wfile.write((" ".join(repr(float(v)) for v in vals) + "\r\n").encode("ascii"))

        class Server(socketserver.ThreadingTCPServer):
            daemon_threads = True
            allow_reuse_address = True

        self._server = Server((host, port), Handler)
        self.port = self._server.server_address[1]
        self._thread = threading.Thread(
            target=self._server.serve_forever, kwargs={"poll_interval": 0.05}, name="virtual-sensors", daemon=True
        )

    def start(self) -> "SensorServer":
        self._thread.start()
        return self

    def stop(self) -> None:
        self._server.shutdown()
        self._server.server_close()


class RemoteSensors:
    """The load cell (LoadCellSource) and strain sensor of a virtual rig in another process:
    a thread polls ``READ?`` at ``rate_hz`` and keeps the newest reading (the loop never
    waits on the socket); a lost link is a fault."""

    def __init__(self, port: int, host: str = LOOPBACK, rate_hz: float = 500.0, timeout_s: float = 0.5):
        self.addr = (host, int(port))
        self.period = 1.0 / rate_hz
        self.timeout_s = timeout_s
        self.fault: str | None = None
        self.samples = 0
        self._latest = None
        self.strain = math.nan
        self.truth_values = np.full(N_TRUTH, np.nan)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        import socket

        self._sock = socket.create_connection(self.addr, timeout=self.timeout_s)
        self._file = self._sock.makefile("rwb")
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="remote-sensors", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        from drivers.ni_daq import LoadCellReading

        try:
            while not self._stop.wait(self.period):
                self._file.write(SENSOR_QUERY.encode("ascii") + b"\n")
                self._file.flush()
                line = self._file.readline(512)
                if not line:
                    raise ConnectionError("virtual rig closed the sensor link")
                v = [float(x) for x in line.split()]
                if len(v) != 5 + N_TRUTH:
                    raise ValueError(f"sensor reply {line[:80]!r}: expected {5 + N_TRUTH} numbers")
                self.strain = v[4]
                self.truth_values[:] = v[5:]
                self._latest = LoadCellReading(time.monotonic(), v[1], v[2], v[3], True)
                self.samples += 1
        except Exception as e:  # noqa: BLE001 - reported as the load cell's fault
            if not self._stop.is_set():
                self.fault = f"virtual rig sensors at {self.addr[0]}:{self.addr[1]}: {type(e).__name__}: {e}"

    def latest(self):
        return self._latest

    def tare(self, n_samples: int = 50, timeout_s: float = 5.0) -> float:
        return 0.0

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(1.0)
        try:
            self._sock.close()
        except Exception:  # noqa: BLE001
            pass

    def health(self) -> dict:
        return {"device": f"virtual rig {self.addr[0]}:{self.addr[1]}", "samples": self.samples, "fault": self.fault}


class ExternalHilRig:
    """The HIL rig against ``orca-ctrl serve-virtual-rig`` in another process: the real
    CPX400DP driver over TCP to its supply, its sensors through :class:`RemoteSensors`."""

    kind = "hil"

    def __init__(self, port: int, *, drive: int, hw_kw: dict, timeout_s: float = 0.5):
        self.port = int(port)
        self.drive = drive
        self.hw_kw = hw_kw
        self.timeout_s = timeout_s
        self.sensors = RemoteSensors(self.port + 1)
        self.hw = None

    @property
    def resource(self) -> str:
        return socket_resource(self.port)

    def start(self) -> None:
        from drivers.cpx400dp import open_cpx400dp
        from drivers.hardware_rig import HardwareRig

        try:
            self.sensors.start()
            self.hw = HardwareRig(open_cpx400dp(self.resource, timeout_s=self.timeout_s), self.sensors, **self.hw_kw)
            self.hw.start()
        except BaseException:
            self.stop()
            raise

    def stop(self) -> None:
        if self.hw is not None:
            self.hw.stop()
        else:
            self.sensors.stop()

    def read(self, out: np.ndarray) -> None:
        if self.hw is None:
            raise RigFault("hil rig: read before start")
        self.hw.read(out)
        out[S_STRAIN] = self.sensors.strain

    def write(self, u: float) -> None:
        if self.hw is None:
            raise RigFault("hil rig: write before start")
        self.hw.write(u)

    def advance(self, t: float, dt: float) -> None:
        """The virtual rig steps itself in real time."""

    def safe_state(self) -> None:
        if self.hw is not None:
            self.hw.safe_state()

    def truth(self, out: np.ndarray) -> None:
        out[:N_TRUTH] = self.sensors.truth_values
        out[N_TRUTH:] = np.nan  # zone, energy and force stay with the twin's process

    def health(self) -> dict:
        h = self.hw.health() if self.hw is not None else {"supply_idn": None, "supply_commands": 0, "supply_errors": 0}
        h["kind"] = "hil"
        h["resource"] = self.resource
        h["external"] = True
        return h
