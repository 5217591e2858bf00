"""AimTTi CPX400DP driver (one output channel) and its I/O worker thread.

Owns the CPX400DP command set of ``shared/spec/rig.md``: identification, interface
lock, independent mode, protection limits (programmed before the output is enabled),
set points with strict range checks (raise, never clamp), readback parsing, limit
status and error registers, and the switch-off-and-unlock at stop by any path.

Threading contract:
- ``CPX400DP`` is used by one thread at a time: its owner during ``start``/``stop``,
  the ``SupplyWorker`` thread in between.
- ``SupplyWorker.set``, ``request_off``, ``latest``, ``stats`` and ``faulted`` are
  called from the loop thread; they never block on I/O and take no lock the I/O
  thread holds across I/O (the one Event is only held for a flag flip).
"""

from __future__ import annotations

import math
import re
import threading
import time
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np

from drivers.interface import DRIVE_CURRENT, DRIVE_VOLTAGE
from drivers.transport import (
    DriverError,
    InstrumentError,
    ReplyError,
    SetpointRangeError,
    TransportClosed,
    TransportTimeout,
    VisaTransport,
    strict_range,
)

__all__ = [
    "CPX400DP",
    "SupplyWorker",
    "Readback",
    "LimitStatus",
    "DriverError",
    "InstrumentError",
    "ReplyError",
    "SetpointRangeError",
    "TransportClosed",
    "TransportTimeout",
    "decode_eer",
    "decode_esr",
    "measure_supply",
    "open_cpx400dp",
]

# Instrument ranges (CPX400DP data sheet / manual; verify on the instrument).
V_MAX = 60.0  # V, set point range [0, 60]
I_MAX = 20.0  # A, set point range [0, 20]
OVP_RANGE = (1.0, 66.0)  # V
OCP_RANGE = (0.1, 22.0)  # A
# Setting resolution is 10 mV / 10 mA: read-back set points may differ by that much.
V_TOL = 0.0101
I_TOL = 0.0101

# Limit status register bits (LSR<n>?).
LSR_CV = 0x01
LSR_CC = 0x02
LSR_OVP = 0x04
LSR_OCP = 0x08
LSR_UNREG = 0x10
LSR_HARD_TRIP = 0x40
LSR_TRIPS = LSR_OVP | LSR_OCP | LSR_HARD_TRIP

_NUM = r"([-+]?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?)"
_INT = re.compile(r"^[-+]?\d+$")

_EER_TEXT = {
    0: "no error",
    100: "range error (numeric value out of range)",
    104: "command not valid with the output on",
    200: "interface locked by another interface",
}


def decode_eer(code: int) -> str:
    """Text of an execution error register value (EER?)."""
    if code in _EER_TEXT:
        return _EER_TEXT[code]
    if 1 <= code <= 9:
        return f"hardware error {code} (contact the manufacturer)"
    return f"unknown execution error {code}"


def decode_esr(value: int) -> list[str]:
    """Names of the bits set in the standard event status register (*ESR?)."""
    names = {0x04: "query error", 0x08: "verify timeout", 0x10: "execution error", 0x20: "command error"}
    return [n for b, n in names.items() if value & b]


class LimitStatus(NamedTuple):
    """Decoded limit status register of one output."""

    raw: int

    @property
    def cv(self) -> bool:
        return bool(self.raw & LSR_CV)

    @property
    def cc(self) -> bool:
        return bool(self.raw & LSR_CC)

    @property
    def ovp_trip(self) -> bool:
        return bool(self.raw & LSR_OVP)

    @property
    def ocp_trip(self) -> bool:
        return bool(self.raw & LSR_OCP)

    @property
    def unregulated(self) -> bool:
        return bool(self.raw & LSR_UNREG)

    @property
    def hard_trip(self) -> bool:
        return bool(self.raw & LSR_HARD_TRIP)

    @property
    def tripped(self) -> bool:
        return bool(self.raw & LSR_TRIPS)

    def describe(self) -> str:
        parts = [
            n
            for ok, n in (
                (self.cv, "CV"),
                (self.cc, "CC"),
                (self.ovp_trip, "OVP trip"),
                (self.ocp_trip, "OCP trip"),
                (self.unregulated, "unregulated"),
                (self.hard_trip, "trip needing front-panel reset"),
            )
            if ok
        ]
        return ", ".join(parts) or "none"


class _Setting:
    """A numeric setting: ``set_fmt`` writes it, ``get_cmd`` reads it back as ``<prefix> <value>``.

    Values outside ``[lo, hi]`` raise ``SetpointRangeError`` naming the field and the range.
    """

    def __init__(
        self, field: str, set_fmt: str, get_cmd: str, prefix: str, unit: str, lo: float, hi: float, doc: str
    ) -> None:
        self.field, self.set_fmt, self.get_cmd, self.prefix = field, set_fmt, get_cmd, prefix
        self.unit, self.lo, self.hi = unit, lo, hi
        self.__doc__ = f"{doc}\n\nUnit: {unit}. Range: [{lo:g}, {hi:g}] {unit}; outside it raises."

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name
        # Reply patterns per channel, compiled once (the worker polls these).
        self._pat = {ch: re.compile(rf"^{self.prefix.format(ch=ch)} {_NUM}$") for ch in (1, 2)}

    def __get__(self, obj: "CPX400DP | None", owner: type) -> Any:
        if obj is None:
            return self
        ch = obj.channel
        return obj._query_float(self.get_cmd.format(ch=ch), self._pat[ch], f"{self.prefix.format(ch=ch)} 1.000")

    def __set__(self, obj: "CPX400DP", value: float) -> None:
        v = strict_range(self.field, value, self.lo, self.hi, self.unit)
        obj._write(self.set_fmt.format(ch=obj.channel, v=v))


class _Measurement:
    """A read-only output measurement replied as ``<value><unit>`` (e.g. ``12.000V``)."""

    def __init__(self, get_cmd: str, suffix: str, unit: str, doc: str) -> None:
        self.get_cmd, self.suffix, self.unit = get_cmd, suffix, unit
        self._pat = re.compile(rf"^{_NUM}{suffix}$")
        self.__doc__ = f"{doc}\n\nUnit: {unit}. Read only."

    def __get__(self, obj: "CPX400DP | None", owner: type) -> Any:
        if obj is None:
            return self
        return obj._query_float(self.get_cmd.format(ch=obj.channel), self._pat, f"1.000{self.suffix}")

    def __set__(self, obj: Any, value: Any) -> None:
        raise AttributeError(f"{self.get_cmd} is a measurement and cannot be set")


class CPX400DP:
    """One output of an AimTTi CPX400DP over a line transport.

    Use as a context manager, or call ``start`` and ``stop`` (idempotent) yourself::

        with CPX400DP(VisaTransport("TCPIP0::127.0.0.1::9221::SOCKET")) as psu:
            psu.start(ovp_V=12, ocp_A=3, voltage_V=10, current_A=0)
            psu.current_setpoint = 1.5

    ``start`` leaves the output on with the given set points; ``stop`` (also on
    ``__exit__`` and on any exception from ``start``) switches it off and releases the
    interface lock.
    """

    IDN_MARKER = "CPX400"

    voltage_setpoint = _Setting(
        "voltage_setpoint",
        "V{ch} {v:.3f}",
        "V{ch}?",
        "V{ch}",
        "V",
        0.0,
        V_MAX,
        "Output voltage set point (in current drive: the compliance voltage).",
    )
    current_setpoint = _Setting(
        "current_setpoint",
        "I{ch} {v:.3f}",
        "I{ch}?",
        "I{ch}",
        "A",
        0.0,
        I_MAX,
        "Output current limit set point (in current drive: the commanded current).",
    )
    ovp = _Setting(
        "ovp",
        "OVP{ch} {v:.3f}",
        "OVP{ch}?",
        "VP{ch}",
        "V",
        *OVP_RANGE,
        "Over-voltage protection trip point; programmed before the output is enabled.",
    )
    ocp = _Setting(
        "ocp",
        "OCP{ch} {v:.3f}",
        "OCP{ch}?",
        "CP{ch}",
        "A",
        *OCP_RANGE,
        "Over-current protection trip point; programmed before the output is enabled.",
    )
    voltage = _Measurement("V{ch}O?", "V", "V", "Output voltage readback.")
    current = _Measurement("I{ch}O?", "A", "A", "Output current readback.")

    def __init__(self, transport: VisaTransport, channel: int = 1) -> None:
        if channel not in (1, 2):
            raise SetpointRangeError(f"channel: {channel!r} is not an output; allowed values {{1, 2}}")
        self.transport = transport
        self.channel = channel
        self.idn: str | None = None
        self.locked = False
        self.started = False
        self._stopped = False
        self.writes = 0
        self.queries = 0
        self.errors = 0
        self.resyncs = 0
        self.stale_discarded = 0
        self.last_error: str | None = None
        self.last_query_s = math.nan
        self._resyncing = False
        # the query awaiting its reply (None between queries), and since when (monotonic):
        # read from the loop thread to name why the readback stopped
        self.in_flight: str | None = None
        # a failed query switches the output off before the link is resynchronised (set by
        # owners for which every driver error is a fault: SupplyWorker)
        self.off_before_resync = False
        self.in_flight_since = math.nan
        # the outcome of the latest safe_off (None: none yet): the instrument's last word on
        # whether its output is off, whoever asked (the worker, or stop on the owner thread)
        self.off_confirmed: bool | None = None

    # context manager ---------------------------------------------------------
    def __enter__(self) -> "CPX400DP":
        self.transport.open()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop()

    # low level ---------------------------------------------------------------
    def _fail(self, e: DriverError) -> DriverError:
        self.errors += 1
        self.last_error = str(e)
        return e

    def _write(self, cmd: str) -> None:
        try:
            self.transport.write(cmd)
        except DriverError as e:
            self._fail(e)
            raise
        self.writes += 1

    def _query(self, cmd: str) -> str:
        """Send a query, return its reply line; resynchronise the link on any failure.

        A timeout or garbage reply leaves the link in an unknown state (a late reply
        may still arrive), so the link is reopened and proven in sync with *IDN?
        before the error propagates: the next query can never read a stale reply.
        """
        t0 = time.perf_counter()
        self.in_flight, self.in_flight_since = cmd, time.monotonic()
        try:
            reply = self.transport.query(cmd)
        except (TransportTimeout, ReplyError) as e:
            self._fail(e)
            self._off_first()
            self._try_resync(e)
            raise
        except DriverError as e:
            self._fail(e)
            raise
        finally:
            # whatever happened, no reply is awaited any more: a stale in_flight would make
            # the next hang's report name this command and time it from this query's start
            self.in_flight = None
        self.last_query_s = time.perf_counter() - t0
        self.queries += 1
        return reply

    def _off_first(self) -> None:
        """With ``off_before_resync``: send OP<n> 0 before resynchronising.  A set command
        needs no reply, so the instrument takes it even while the link is out of step; the
        resynchronisation (a reopen and a *IDN? that may time out too) would otherwise
        delay the off by another timeout.  The caller's safe_off confirms it later."""
        if not self.off_before_resync:
            return
        try:
            self.transport.write(f"OP{self.channel} 0")
        except Exception:  # noqa: BLE001 - the confirmed off comes after; this one is a head start
            pass

    def _garbage(self, cmd: str, reply: str, example: str) -> ReplyError:
        e = ReplyError(
            f"{self.transport.resource_name}: unexpected reply {reply!r} to {cmd!r} (expected like {example!r})"
        )
        self._fail(e)
        self._off_first()
        self._try_resync(e)
        return e

    def _query_float(self, cmd: str, pat: re.Pattern[str], example: str) -> float:
        reply = self._query(cmd)
        m = pat.match(reply)
        if not m:
            raise self._garbage(cmd, reply, example)
        return float(m.group(1))

    def _query_int(self, cmd: str, example: str = "0") -> int:
        reply = self._query(cmd)
        if not _INT.match(reply):
            raise self._garbage(cmd, reply, example)
        return int(reply)

    @property
    def resyncing(self) -> bool:
        """Whether the link is being reopened and proven in sync after a failed query."""
        return self._resyncing

    def _try_resync(self, cause: Exception) -> None:
        if self._resyncing:
            return  # a failure inside resync is reported by resync itself
        self._resyncing = True
        try:
            self.resync()
        except DriverError as e:
            # Keep the original error as the one raised; note why recovery failed.
            cause.add_note(f"resynchronisation failed: {e}")
        finally:
            self._resyncing = False

    def resync(self) -> None:
        """Reopen the link and prove it in sync: send *IDN? and discard lines until it answers.

        Any line before the identification reply is a stale reply to an abandoned query.
        """
        self.resyncs += 1
        self.transport.reopen()
        self.transport.write("*IDN?")
        for _ in range(4):
            line = self.transport.read_line(context="resync *IDN?")
            if self.idn is not None and line == self.idn or self.idn is None and self.IDN_MARKER in line:
                break
            self.stale_discarded += 1
        else:
            raise ReplyError(f"{self.transport.resource_name}: link not in sync after reopen")
        if self.locked:
            # The lock belongs to the interface connection; a new socket must ask again.
            self.locked = False
            self.lock()

    # identification, lock, status -------------------------------------------
    def identify(self) -> str:
        """``*IDN?``; raises InstrumentError unless the reply names a CPX400."""
        idn = self._query("*IDN?")
        if self.IDN_MARKER not in idn.upper():
            raise self._fail(InstrumentError(f"{self.transport.resource_name}: *IDN? replied {idn!r}, not a CPX400DP"))
        self.idn = idn
        return idn

    def lock(self) -> None:
        """``IFLOCK``: take the interface lock (1 granted, -1 refused -> InstrumentError)."""
        r = self._query_int("IFLOCK", "1")
        if r != 1:
            raise self._fail(
                InstrumentError(
                    f"{self.transport.resource_name}: IFLOCK refused ({r}); another interface holds the lock"
                )
            )
        self.locked = True

    def unlock(self) -> None:
        """``IFUNLOCK``: release the lock (0 released, -1 not ours)."""
        r = self._query_int("IFUNLOCK", "0")
        self.locked = False
        if r != 0:
            raise self._fail(InstrumentError(f"{self.transport.resource_name}: IFUNLOCK failed ({r})"))

    def lock_status(self) -> int:
        """``IFLOCK?``: 1 locked by us, 0 free, -1 locked by another interface."""
        return self._query_int("IFLOCK?", "1")

    def clear_status(self) -> None:
        """``*CLS``: clear the status and error registers."""
        self._write("*CLS")

    def config_independent(self) -> None:
        """``CONFIG 2``: independent outputs (needs the outputs off)."""
        self._write("CONFIG 2")

    def execution_error(self) -> int:
        """``EER?``: query and clear the execution error register (0 none)."""
        return self._query_int("EER?")

    def query_error(self) -> int:
        """``QER?``: query and clear the query error register (0 none)."""
        return self._query_int("QER?")

    def check_errors(self) -> None:
        """Read EER? and QER?; raise InstrumentError naming any error."""
        eer = self.execution_error()
        qer = self.query_error()
        if eer or qer:
            msg = []
            if eer:
                msg.append(f"EER {eer}: {decode_eer(eer)}")
            if qer:
                msg.append(f"QER {qer}: query error")
            raise self._fail(InstrumentError(f"{self.transport.resource_name}: " + "; ".join(msg)))

    def limit_status(self) -> LimitStatus:
        """``LSR<n>?``: limit status (CV/CC mode, OVP/OCP trips), 0..255."""
        v = self._query_int(f"LSR{self.channel}?", "2")
        if not 0 <= v <= 255:
            raise self._garbage(f"LSR{self.channel}?", str(v), "2")
        return LimitStatus(v)

    def trip_reset(self) -> None:
        """``TRIPRST``: try to clear OVP/OCP trips (the cause must be gone)."""
        self._write("TRIPRST")

    # output ----------------------------------------------------------------
    @property
    def output_enabled(self) -> bool:
        """Output state (``OP<n>?`` -> 0|1). Set with True/False only."""
        v = self._query_int(f"OP{self.channel}?", "1")
        if v not in (0, 1):
            raise self._garbage(f"OP{self.channel}?", str(v), "0")
        return bool(v)

    @output_enabled.setter
    def output_enabled(self, on: bool) -> None:
        if not isinstance(on, bool):
            raise SetpointRangeError(f"output_enabled: {on!r} is not a bool; allowed values {{True, False}}")
        self._write(f"OP{self.channel} {int(on)}")

    def set_drive(self, drive: int, value: float) -> None:
        """Send one set point: current (A) in current drive, voltage (V) in voltage drive."""
        if drive == DRIVE_CURRENT:
            self.current_setpoint = value
        elif drive == DRIVE_VOLTAGE:
            self.voltage_setpoint = value
        else:
            raise SetpointRangeError(f"drive: {drive!r}; allowed values {{DRIVE_VOLTAGE, DRIVE_CURRENT}}")

    def safe_off(self) -> bool:
        """Switch the output off and confirm with OP<n>?; reopen once if the link is bad.

        Never raises (it is called while handling other faults); returns True when
        the instrument confirmed the output off.
        """
        for attempt in range(2):
            try:
                if attempt:
                    self.transport.reopen()
                self._write(f"OP{self.channel} 0")
                if self.transport.query(f"OP{self.channel}?") == "0":
                    self.off_confirmed = True
                    return True
            except DriverError as e:
                self._fail(e)
            except Exception as e:  # a bug must not stop the output-off attempt
                self._fail(DriverError(f"safe_off: {type(e).__name__}: {e}"))
        self.off_confirmed = False
        return False

    # lifecycle ----------------------------------------------------------------
    def start(self, *, ovp_V: float, ocp_A: float, voltage_V: float, current_A: float, enable: bool = True) -> None:
        """Identify, lock, independent mode, OVP/OCP, set points, check, then OP<n> 1.

        ovp_V: V in [1, 66]; ocp_A: A in [0.1, 22]; voltage_V: V in [0, 60] and below
        ovp_V; current_A: A in [0, 20] and below ocp_A.  Everything is validated before
        anything is sent.  On any failure the output is switched off, the lock
        released and the error re-raised.
        """
        ovp_V = strict_range("ovp_V", ovp_V, *OVP_RANGE, "V")
        ocp_A = strict_range("ocp_A", ocp_A, *OCP_RANGE, "A")
        voltage_V = strict_range("voltage_V", voltage_V, 0.0, min(V_MAX, ovp_V), "V")
        current_A = strict_range("current_A", current_A, 0.0, min(I_MAX, ocp_A), "A")
        if voltage_V >= ovp_V:
            raise SetpointRangeError(
                f"voltage_V: {voltage_V:g} V must be below ovp_V = {ovp_V:g} V; allowed range [0, {ovp_V:g}) V"
            )
        if current_A >= ocp_A:
            raise SetpointRangeError(
                f"current_A: {current_A:g} A must be below ocp_A = {ocp_A:g} A; allowed range [0, {ocp_A:g}) A"
            )
        self._stopped = False
        try:
            self.transport.open()
            self.identify()
            self.lock()
            self.clear_status()
            # Known state first: CONFIG is refused with the output on (EER 104).
            self.output_enabled = False
            self.config_independent()
            # Protection before anything can be enabled: the supply's own limits are
            # the last line of defence if this process dies.
            self.ovp = ovp_V
            self.ocp = ocp_A
            self.voltage_setpoint = voltage_V
            self.current_setpoint = current_A
            self._verify(ovp_V, ocp_A, voltage_V, current_A)
            self.check_errors()
            lsr = self.limit_status()
            if lsr.tripped:
                raise self._fail(
                    InstrumentError(
                        f"{self.transport.resource_name}: output {self.channel} tripped before enable "
                        f"({lsr.describe()}); clear the cause and press the front-panel reset or send TRIPRST"
                    )
                )
            if enable:
                self.output_enabled = True
                if not self.output_enabled:
                    raise self._fail(
                        InstrumentError(f"{self.transport.resource_name}: output {self.channel} did not switch on")
                    )
        except BaseException:
            self.stop()
            raise
        self.started = True

    def _verify(self, ovp_V: float, ocp_A: float, voltage_V: float, current_A: float) -> None:
        """Read every programmed value back; stop at the first one the instrument did not take."""
        for name, want, tol, unit in (
            ("ovp", ovp_V, V_TOL, "V"),
            ("ocp", ocp_A, I_TOL, "A"),
            ("voltage_setpoint", voltage_V, V_TOL, "V"),
            ("current_setpoint", current_A, I_TOL, "A"),
        ):
            got = getattr(self, name)
            if abs(got - want) > tol:
                raise self._fail(
                    InstrumentError(
                        f"{self.transport.resource_name}: {name} reads back {got:g} {unit}, sent {want:g} {unit}"
                    )
                )

    def stop(self) -> None:
        """Output off, release the lock, close the link.  Idempotent, never raises."""
        if self._stopped:
            return
        self._stopped = True
        self.started = False
        if self.transport.is_open:
            self.safe_off()
            if self.locked:
                try:
                    self.unlock()
                except DriverError:
                    self.locked = False
        self.transport.close()


def open_cpx400dp(
    resource_name: str, *, channel: int = 1, timeout_s: float = 0.5, opener: Callable[[str, float], Any] | None = None
) -> CPX400DP:
    """A driver on a VISA resource (``ASRL/dev/ttyACM0::INSTR``, ``TCPIP0::host::9221::SOCKET``)."""
    # Serial links get a short settle on reopen so a late reply drains on the old handle.
    settle = 0.05 if resource_name.upper().startswith("ASRL") else 0.0
    return CPX400DP(VisaTransport(resource_name, timeout_s, opener=opener, reopen_settle_s=settle), channel)


# I/O worker ------------------------------------------------------------------
class Readback(NamedTuple):
    """Newest supply readback, published by swapping one reference (lock-free read)."""

    t: float  # s, loop clock when the current reply arrived
    V: float  # V, output voltage
    I: float  # A, output current
    lsr: int  # limit status register at t_lsr (-1: not read yet)
    t_lsr: float  # s, loop clock of the LSR reading
    setpoint: float  # V or A, newest set point sent before t


class _Ring:
    """Fixed-size ring of float samples for medians (allocated once)."""

    def __init__(self, n: int = 4096) -> None:
        self.buf = np.full(n, np.nan)
        self.n = 0

    def add(self, x: float) -> None:
        self.buf[self.n % self.buf.size] = x
        self.n += 1

    def quantiles(self) -> dict[str, float | None]:
        k = min(self.n, self.buf.size)
        if k == 0:
            return {"p50": None, "p99": None, "max": None}
        v = self.buf[:k]
        return {"p50": float(np.median(v)), "p99": float(np.quantile(v, 0.99)), "max": float(v.max())}


class SupplyWorker:
    """I/O thread for a started ``CPX400DP``: newest set point first, readback at a lower rate.

    - ``set(u)`` (loop thread) stores the set point; older unsent ones are coalesced.
    - The thread sends it at once; every ``sync_every`` set commands without a reply
      it queries the set point back (flow control: set commands have no reply, so
      this is how the worker knows the instrument has taken them, and it checks them).
    - Every ``1/poll_hz`` s it reads V<n>O? and I<n>O?, every ``lsr_every`` polls
      LSR<n>?; a trip or any driver error is a fault: output off, thread ends (once
      the off is confirmed: below).
    - ``request_off()``: output off (confirmed by OP<n>?), later set points dropped,
      polling continues; an unconfirmed off is a fault.
    - After a fault whose off the instrument did not confirm (a link that times out,
      garbles or is gone), the thread goes on trying ``safe_off`` every
      ``off_retry_s`` until it is confirmed or the worker is stopped: a link that comes
      back while the service runs on (a supply answering again, a cable plugged back in)
      gets its output switched off then, not only at the service's end.
    - ``latest()`` returns the newest ``Readback`` without blocking.
    """

    def __init__(
        self,
        driver: CPX400DP,
        *,
        drive: int = DRIVE_CURRENT,
        max_setpoint: float,
        poll_hz: float = 10.0,
        lsr_every: int = 1,
        sync_every: int = 4,
        off_retry_s: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if drive not in (DRIVE_CURRENT, DRIVE_VOLTAGE):
            raise SetpointRangeError(f"drive: {drive!r}; allowed values {{DRIVE_VOLTAGE, DRIVE_CURRENT}}")
        self.off_retry_s = strict_range("off_retry_s", off_retry_s, 0.01, 60.0, "s")
        hi = I_MAX if drive == DRIVE_CURRENT else V_MAX
        unit = "A" if drive == DRIVE_CURRENT else "V"
        self.max_setpoint = strict_range("max_setpoint", max_setpoint, 0.0, hi, unit)
        self.poll_period = 1.0 / strict_range("poll_hz", poll_hz, 0.1, 1000.0, "Hz")
        self.lsr_every = int(strict_range("lsr_every", lsr_every, 1, 1000, "polls"))
        self.sync_every = int(strict_range("sync_every", sync_every, 1, 1000, "commands"))
        self.driver = driver
        driver.off_before_resync = True  # every driver error is a fault here: off first
        self.drive = drive
        self.unit = unit
        self.clock = clock
        # [value, sequence]: written by the loop thread with two float stores (no
        # allocation, no lock); a torn read only resends the same value once.
        self._cmd = np.array([0.0, 0.0])
        self._sent_seq = 0.0
        self._sent_value = math.nan
        self._unsynced = 0
        self._polls = 0
        self._lsr = -1
        self._t_lsr = math.nan
        self._next_poll = -math.inf
        self._latest: Readback | None = None
        self._wake = threading.Event()
        self._stop = False
        self._off_requested = False
        self.output_off_confirmed: bool | None = None
        self.off_retries = 0
        self._thread: threading.Thread | None = None
        self.fault: str | None = None
        self.commands = 0
        self.coalesced = 0
        self.polls = 0
        self.errors = 0
        self.cv_in_current_drive = 0
        self._t_first_cmd = math.nan
        self._t_last_cmd = math.nan
        self._rtt = _Ring()
        self._cmd_dt = _Ring()

    # loop-thread side ----------------------------------------------------------
    def set(self, u: float) -> None:
        """Hand over a set point (A in current drive, V in voltage drive). Never blocks.

        Range: [0, max_setpoint]; outside it raises SetpointRangeError (never clamped).
        """
        if not (0.0 <= u <= self.max_setpoint):  # also rejects NaN
            raise SetpointRangeError(
                f"setpoint: {u!r} {self.unit} is out of range; allowed range [0, {self.max_setpoint:g}] {self.unit}"
            )
        self._cmd[0] = u
        self._cmd[1] += 1.0
        self._wake.set()

    def request_off(self) -> None:
        """Ask the thread to switch the output off now (safe state). Never blocks."""
        self._off_requested = True
        self._wake.set()

    def latest(self) -> Readback | None:
        return self._latest

    @property
    def faulted(self) -> bool:
        return self.fault is not None

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def stats(self) -> dict:
        span = self._t_last_cmd - self._t_first_cmd
        rate = (self.commands - 1) / span if self.commands > 1 and span > 0 else None
        return {
            "commands": self.commands,
            "coalesced": self.coalesced,
            "polls": self.polls,
            "errors": self.errors + self.driver.errors,
            "fault": self.fault,
            "resyncs": self.driver.resyncs,
            "stale_discarded": self.driver.stale_discarded,
            "command_rate_hz": rate,
            "rtt_s": self._rtt.quantiles(),
            "command_write_s": self._cmd_dt.quantiles(),
            "cv_in_current_drive": self.cv_in_current_drive,
            "output_off_confirmed": self.output_off_confirmed,
            "off_retries": self.off_retries,
        }

    # thread side ---------------------------------------------------------------
    def start(self) -> None:
        if self._thread is not None:
            return
        self._thread = threading.Thread(target=self._run, name="cpx400dp-worker", daemon=True)
        self._thread.start()

    def stop(self, timeout_s: float = 5.0) -> None:
        """End the thread (the owner then calls ``driver.stop()``); idempotent."""
        self._stop = True
        self._wake.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            # an off retry under way ends first: its two attempts, each waiting one reply
            self._thread.join(max(timeout_s, 3.0 * getattr(self.driver.transport, "timeout_s", 0.5) + 1.0))
        if self._off_requested and self.output_off_confirmed is None and not self.alive:
            # the thread ended before it took the request (a normal stop right after
            # request_off): switch off here, so the outcome is known, not left None
            self.output_off_confirmed = self.driver.safe_off()

    def _run(self) -> None:
        while not self._stop:
            # Clear before stepping: a set() during the step re-arms the event, so no
            # wake-up is lost.
            self._wake.clear()
            delay = self.step()
            if self.faulted:
                self._retry_off()
                return
            if delay > 0:
                self._wake.wait(delay)

    def _retry_off(self) -> None:
        """After a fault: ``safe_off`` every ``off_retry_s`` until confirmed or stopped."""
        t_next = time.monotonic() + self.off_retry_s
        while not self._stop and not self.output_off_confirmed:
            now = time.monotonic()
            if now < t_next:
                self._wake.clear()
                self._wake.wait(t_next - now)  # stop() sets it
                continue
            self.off_retries += 1
            self.output_off_confirmed = self.driver.safe_off()
            t_next = time.monotonic() + self.off_retry_s

    def step(self) -> float:
        """One unit of I/O; returns seconds until the next scheduled poll (0: more work now)."""
        try:
            if self._off_requested and self.output_off_confirmed is None:
                self.output_off_confirmed = self.driver.safe_off()
                if not self.output_off_confirmed:
                    raise InstrumentError(
                        f"{self.driver.transport.resource_name}: output off not confirmed ({self.driver.last_error})"
                    )
                return 0.0
            seq = self._cmd[1]
            # After request_off set points are dropped (safe until re-armed); polling goes on
            # so that the readback shows the output really is off.
            if seq != self._sent_seq and not self._off_requested:
                value = float(self._cmd[0])
                self.coalesced += max(0, int(seq - self._sent_seq) - 1)
                self._sent_seq = seq
                if value != self._sent_value:
                    self._send(value)
                    if self._unsynced >= self.sync_every:
                        self._sync()
                    return 0.0
            now = self.clock()
            if now >= self._next_poll:
                self._poll()
                nxt = self._next_poll + self.poll_period
                # Skip ahead rather than burst polls after a stall.
                self._next_poll = nxt if nxt > now else now + self.poll_period
                return 0.0
            return self._next_poll - now
        except Exception as e:
            self._on_fault(e)
            return 0.0

    def _send(self, value: float) -> None:
        t0 = time.perf_counter()
        self.driver.set_drive(self.drive, value)
        t1 = time.perf_counter()
        self._cmd_dt.add(t1 - t0)
        self._sent_value = value
        self._unsynced += 1
        self.commands += 1
        if self.commands == 1:
            self._t_first_cmd = t1
        self._t_last_cmd = t1

    def _sync(self) -> None:
        t0 = time.perf_counter()
        got = self.driver.current_setpoint if self.drive == DRIVE_CURRENT else self.driver.voltage_setpoint
        self._rtt.add(time.perf_counter() - t0)
        self._unsynced = 0
        if abs(got - self._sent_value) > (I_TOL if self.drive == DRIVE_CURRENT else V_TOL):
            raise InstrumentError(
                f"set point not applied: sent {self._sent_value:g} {self.unit}, "
                f"instrument reads back {got:g} {self.unit}"
            )

    def _poll(self) -> None:
        t0 = time.perf_counter()
        V = self.driver.voltage
        self._rtt.add(time.perf_counter() - t0)
        I = self.driver.current
        t = self.clock()
        self._unsynced = 0
        self.polls += 1
        if self.polls % self.lsr_every == 1 or self.lsr_every == 1:
            lsr = self.driver.limit_status()
            self._lsr, self._t_lsr = lsr.raw, t
            if lsr.tripped:
                raise InstrumentError(
                    f"{self.driver.transport.resource_name}: output {self.driver.channel} tripped ({lsr.describe()})"
                )
            if self.drive == DRIVE_CURRENT and self._sent_value > 0 and not lsr.cc and not self._off_requested:
                # Compliance voltage too low for the load: the wire is not getting
                # the commanded current.  Counted; the rig decides what it means.
                self.cv_in_current_drive += 1
        sp = self._sent_value
        self._latest = Readback(t, V, I, self._lsr, self._t_lsr, sp)

    def _on_fault(self, e: Exception) -> None:
        self.errors += 1
        msg = str(e) if isinstance(e, DriverError) else f"{type(e).__name__}: {e}"
        notes = getattr(e, "__notes__", None)
        self.fault = "; ".join([msg, *notes]) if notes else msg
        # Output off on any fault, before anything else.
        self.output_off_confirmed = self.driver.safe_off()


# Measurement of what the worker achieves ------------------------------------
def measure_supply(
    driver: CPX400DP,
    *,
    duration_s: float = 2.0,
    feed_hz: float = 1000.0,
    max_current_A: float = 1.0,
    poll_hz: float = 10.0,
) -> dict:
    """Run a SupplyWorker on a started driver, feeding new set points at ``feed_hz``.

    Returns the worker's command rate and round-trip latency (median/p99/max).  The
    driver must be started in current drive with ``ocp_A > max_current_A``.
    """
    w = SupplyWorker(driver, drive=DRIVE_CURRENT, max_setpoint=max_current_A, poll_hz=poll_hz)
    w.start()
    t_end = time.monotonic() + duration_s
    k = 0
    period = 1.0 / feed_hz
    try:
        while time.monotonic() < t_end and not w.faulted:
            k += 1
            # A triangle between 0 and max so that consecutive set points differ.
            w.set(max_current_A * ((k % 100) / 100.0))
            time.sleep(period)
    finally:
        w.stop()
    s = w.stats()
    s["fed"] = k
    return s
