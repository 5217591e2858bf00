"""Line transport to message-based instruments over pyvisa, and the driver error types.

Owns: framing (write terminator, read terminator checked byte for byte), timeout
mapping, reopen after a timeout (so a late reply to an abandoned query can never be
taken for the answer to the next one), and the strict range validator shared by the
drivers.  Device knowledge lives in the device modules (``cpx400dp.py``), not here:
PyMeasure's split of adapter and instrument.

Threading contract: a transport is not thread-safe; exactly one thread uses it at a
time (the driver's owner during start/stop, its I/O worker in between).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

from drivers.interface import RigFault


# Errors --------------------------------------------------------------------
class DriverError(RigFault):
    """Any failure of an instrument driver: the loop puts the rig in the safe state."""


class TransportTimeout(DriverError):
    """No complete reply within the timeout."""


class TransportClosed(DriverError):
    """The connection is gone (peer closed, cable pulled, cannot reopen)."""


class ReplyError(DriverError):
    """A reply that is garbage, truncated, or not in the format the command produces."""


class InstrumentError(DriverError):
    """The instrument reported an error (error registers, refused lock, trip)."""


class SetpointRangeError(DriverError, ValueError):
    """A setting outside its allowed range.  Raised, never clamped.

    Both a ``ValueError`` (bad input) and a ``RigFault`` (so that a loop handing an
    out-of-range command to a rig goes to the safe state rather than carrying on).
    """


def strict_range(field: str, value: Any, lo: float, hi: float, unit: str) -> float:
    """Return ``value`` as float if ``lo <= value <= hi``, else raise naming field and range.

    Booleans and non-finite numbers are rejected: ``True`` as 1 A is a bug, not a setpoint.
    """
    numeric = isinstance(value, (int, float)) or hasattr(value, "__float__")
    if isinstance(value, bool) or isinstance(value, str) or not numeric:
        raise SetpointRangeError(f"{field}: {value!r} is not a number; allowed range [{lo:g}, {hi:g}] {unit}")
    v = float(value)
    if not math.isfinite(v) or v < lo or v > hi:
        raise SetpointRangeError(f"{field}: {v!r} {unit} is out of range; allowed range [{lo:g}, {hi:g}] {unit}")
    return v


# Transport -----------------------------------------------------------------
LOOPBACK = "127.0.0.1"


def socket_resource(port: int, host: str = LOOPBACK) -> str:
    """The VISA resource of a raw TCP socket instrument (the CPX400DP's LAN port, or a virtual one)."""
    return f"TCPIP0::{host}::{int(port)}::SOCKET"


def is_serial_resource(resource_name: str) -> bool:
    return resource_name.upper().startswith("ASRL")


def default_opener(backend: str = "@py") -> Callable[[str, float], Any]:
    """An opener using a pyvisa ResourceManager (created lazily, kept for reopen)."""
    state: dict[str, Any] = {}

    def open_resource(resource_name: str, timeout_s: float) -> Any:
        import pyvisa

        if "rm" not in state:
            state["rm"] = pyvisa.ResourceManager(backend)
        rm = state["rm"]
        kwargs: dict[str, Any] = {}
        if is_serial_resource(resource_name):
            from pyvisa import constants

            # The CPX400DP's USB port is a CDC virtual COM port: 9600 8N1 with XON/XOFF.
            kwargs.update(
                baud_rate=9600,
                data_bits=8,
                parity=constants.Parity.none,
                stop_bits=constants.StopBits.one,
                flow_control=constants.ControlFlow.xon_xoff,
            )
        return rm.open_resource(resource_name, timeout=int(round(timeout_s * 1000)), **kwargs)

    return open_resource


def _set_tcp_nodelay(res: Any) -> bool:
    """Switch Nagle off on a pyvisa SOCKET resource; True if it worked.

    Without TCP_NODELAY a set command followed by a query waits for the peer's
    delayed ACK: about 40 ms per round trip instead of well under 1 ms.  pyvisa-py
    0.8.1 rejects VI_ATTR_TCPIP_NODELAY on SOCKET sessions ("Unknown attribute"), so
    fall back to its session's socket.
    """
    import socket

    try:
        from pyvisa import constants

        res.set_visa_attribute(constants.ResourceAttribute.tcpip_nodelay, constants.VI_TRUE)
        return True
    except Exception:
        pass
    try:
        sock = res.visalib.sessions[res.session].interface
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        return True
    except Exception:
        return False  # simulators and fakes have no socket; they need no NODELAY


class VisaTransport:
    """One line out, one line back, over a pyvisa message-based resource.

    ``opener(resource_name, timeout_s)`` returns an opened resource; the default uses
    pyvisa-py (``"@py"``).  Tests inject a scripted resource or a pyvisa-sim manager
    through it.
    """

    def __init__(
        self,
        resource_name: str,
        timeout_s: float = 0.5,
        *,
        write_termination: str = "\n",
        read_termination: str = "\r\n",
        opener: Callable[[str, float], Any] | None = None,
        reopen_settle_s: float = 0.0,
    ) -> None:
        strict_range("timeout_s", timeout_s, 0.001, 60.0, "s")
        strict_range("reopen_settle_s", reopen_settle_s, 0.0, 10.0, "s")
        self.resource_name = resource_name
        self.timeout_s = float(timeout_s)
        self.write_termination = write_termination
        self.read_termination = read_termination
        self._term = read_termination.encode("ascii")
        self._opener = opener or default_opener()
        self._settle_s = reopen_settle_s
        self._res: Any = None
        self.reopens = 0
        self.timeouts = 0

    # lifecycle
    @property
    def is_open(self) -> bool:
        return self._res is not None

    def open(self) -> None:
        if self._res is not None:
            return
        try:
            res = self._opener(self.resource_name, self.timeout_s)
        except Exception as e:  # pyvisa raises VisaIOError, ValueError, OSError...
            raise TransportClosed(f"cannot open {self.resource_name}: {e}") from e
        res.write_termination = self.write_termination
        # The low-level termchar is the last byte of the terminator; the full
        # terminator is checked in read_line so that a bare "\n" is caught.
        res.read_termination = self.read_termination
        if self.resource_name.upper().endswith("::SOCKET"):
            _set_tcp_nodelay(res)
            try:
                from pyvisa import constants

                # pyvisa-py then hands over a line cut short when the socket goes
                # quiet, instead of dropping it on timeout: read_line can say
                # "partial line" rather than a bare timeout.
                res.set_visa_attribute(constants.ResourceAttribute.suppress_end_enabled, constants.VI_FALSE)
            except Exception:
                pass
        self._res = res

    def close(self) -> None:
        res, self._res = self._res, None
        if res is not None:
            try:
                res.close()
            except Exception:
                pass  # closing a dead link must not mask the fault being handled

    def reopen(self) -> None:
        """Close and open again: drops anything buffered, here or in the OS socket."""
        self.close()
        if self._settle_s:
            # Serial links: let a late reply finish arriving on the old handle.
            time.sleep(self._settle_s)
        self.reopens += 1
        self.open()
        self.clear()

    def clear(self) -> None:
        """Discard pending input (best effort; some backends do not implement it)."""
        if self._res is None:
            return
        try:
            self._res.clear()
        except Exception:
            pass

    # I/O
    def _require(self) -> Any:
        if self._res is None:
            raise TransportClosed(f"{self.resource_name}: not open")
        return self._res

    def write(self, cmd: str) -> None:
        res = self._require()
        try:
            res.write(cmd)
        except AssertionError:
            raise  # a test double's failure must not be disguised as an instrument fault
        except Exception as e:
            raise self._map(e, f"write {cmd!r}") from e

    def read_line(self, context: str = "read") -> str:
        """Read one reply line; the terminator must be exactly ``read_termination``.

        pyvisa-py returns what it has when a socket goes quiet for half the timeout,
        so reads are repeated until the terminator arrives or the deadline passes.
        """
        res = self._require()
        deadline = time.monotonic() + self.timeout_s
        buf = b""
        while True:
            try:
                chunk = res.read_raw()
            except AssertionError:
                raise
            except Exception as e:
                err = self._map(e, context)
                if isinstance(err, TransportTimeout) and buf:
                    raise ReplyError(
                        f"{self.resource_name}: partial line {buf!r} for {context} "
                        f"(no {self.read_termination!r} within {self.timeout_s:g} s)"
                    ) from e
                raise err from e
            buf += bytes(chunk)
            if buf.endswith(self._term):
                break
            if self._term[-1:] and buf.endswith(self._term[-1:]):
                # Terminated by the last byte only: a wrong terminator, not a slow link.
                raise ReplyError(
                    f"{self.resource_name}: reply {buf!r} for {context} ends without {self.read_termination!r}"
                )
            if not chunk or time.monotonic() >= deadline:
                self.timeouts += 1
                if not buf:
                    raise TransportTimeout(f"{self.resource_name}: no reply within {self.timeout_s:g} s for {context}")
                raise ReplyError(
                    f"{self.resource_name}: partial line {buf!r} for {context} "
                    f"(no {self.read_termination!r} within {self.timeout_s:g} s)"
                )
        body = buf[: -len(self._term)]
        if self._term in body or b"\n" in body:
            raise ReplyError(f"{self.resource_name}: several lines {buf!r} for {context}")
        try:
            text = body.decode("ascii")
        except UnicodeDecodeError as e:
            raise ReplyError(f"{self.resource_name}: non-ASCII reply {buf!r} for {context}") from e
        if not text.isprintable():
            raise ReplyError(f"{self.resource_name}: control characters in reply {buf!r} for {context}")
        return text

    def query(self, cmd: str) -> str:
        self.write(cmd)
        return self.read_line(context=f"reply to {cmd!r}")

    def _map(self, e: Exception, context: str) -> DriverError:
        if isinstance(e, DriverError):
            return e
        code = getattr(e, "error_code", None)
        try:
            from pyvisa import constants

            if code == constants.StatusCode.error_timeout:
                self.timeouts += 1
                return TransportTimeout(f"{self.resource_name}: timeout after {self.timeout_s:g} s on {context}")
            if code in (
                constants.StatusCode.error_connection_lost,
                constants.StatusCode.error_io,
                constants.StatusCode.error_invalid_object,
            ):
                return TransportClosed(f"{self.resource_name}: connection lost on {context}: {e}")
        except ImportError:  # pragma: no cover - pyvisa is a dependency
            pass
        if isinstance(e, (TimeoutError,)):
            self.timeouts += 1
            return TransportTimeout(f"{self.resource_name}: timeout after {self.timeout_s:g} s on {context}")
        if isinstance(e, (OSError, EOFError)):
            return TransportClosed(f"{self.resource_name}: connection lost on {context}: {e}")
        return DriverError(f"{self.resource_name}: {type(e).__name__} on {context}: {e}")


# Scripted fake resource ------------------------------------------------------
class ScriptError(AssertionError):
    """The driver did something the script did not expect."""


TIMEOUT = object()  # reply: the read times out (VI_ERROR_TMO)
DROP = object()  # reply: the connection drops (VI_ERROR_CONN_LOST); link dead until reopened
REOPEN = ("<reopen>",)  # step: the transport closes and opens the resource again
REOPEN_FAIL = ("<reopen-fail>",)  # step: the reopen is attempted and fails


class ScriptedResource:
    """A pyvisa-like resource that must be driven through ``script`` exactly (PyMeasure style).

    ``script`` is a list of steps: ``(command, reply)`` where reply is None (no reply),
    a str (one line, ``\\r\\n`` appended), a list of str (several lines, e.g. a stale
    reply before the fresh one), bytes (sent as is: garbage, partial line, wrong
    terminator), ``TIMEOUT`` or ``DROP``; or the markers ``REOPEN`` / ``REOPEN_FAIL``.
    Use ``opener`` as the transport's opener; call ``assert_done()`` at the end.
    Failures are also recorded in ``failures`` because drivers deliberately swallow
    errors on their output-off path.
    """

    def __init__(self, script: list) -> None:
        self.script = list(script)
        self.done: list = []
        self.failures: list[str] = []
        self._pending = b""
        self._expect_read = False
        self._timeout_next = False
        self._dead = False
        self.opened = 0
        self.closed = 0
        self.write_termination = "\n"
        self.read_termination = "\r\n"

    def _fail(self, msg: str) -> ScriptError:
        self.failures.append(msg)
        return ScriptError(msg)

    def _visa_error(self, code_name: str) -> Exception:
        from pyvisa import constants, errors

        return errors.VisaIOError(getattr(constants.StatusCode, code_name))

    def opener(self, resource_name: str, timeout_s: float) -> "ScriptedResource":
        self.opened += 1
        if self.opened == 1:
            return self
        step = self.script[0] if self.script else None
        if step is REOPEN:
            self.done.append(self.script.pop(0))
            self._pending, self._expect_read, self._timeout_next, self._dead = b"", False, False, False
            return self
        if step is REOPEN_FAIL:
            self.done.append(self.script.pop(0))
            raise ConnectionRefusedError(111, "Connection refused")
        raise self._fail(f"unexpected reopen; next expected step {step!r}")

    def write(self, cmd: str) -> int:
        if self._dead:
            raise self._visa_error("error_connection_lost")
        if not self.script:
            raise self._fail(f"unexpected write {cmd!r}: script exhausted")
        step = self.script[0]
        if step in (REOPEN, REOPEN_FAIL) or step[0] != cmd:
            raise self._fail(f"wrote {cmd!r}, script expected {step!r} (after {len(self.done)} steps)")
        self.done.append(self.script.pop(0))
        reply = step[1]
        self._timeout_next = False
        self._expect_read = reply is not None
        if reply is None:
            pass
        elif reply is TIMEOUT:
            self._timeout_next = True
        elif reply is DROP:
            self._dead = True
        elif isinstance(reply, bytes):
            self._pending += reply
        elif isinstance(reply, str):
            self._pending += (reply + "\r\n").encode("ascii")
        else:
            self._pending += b"".join((r + "\r\n").encode("ascii") for r in reply)
        return len(cmd) + 1

    def read_raw(self, size: int | None = None) -> bytes:
        if self._dead:
            raise self._visa_error("error_connection_lost")
        if self._timeout_next:
            self._timeout_next = False
            raise self._visa_error("error_timeout")
        if not self._pending:
            if not self._expect_read:
                raise self._fail("read with no reply due (a command without reply was treated as a query)")
            raise self._visa_error("error_timeout")
        # One line at a time, like a termchar-terminated VISA read.
        i = self._pending.find(b"\n")
        if i < 0:
            out, self._pending = self._pending, b""
        else:
            out, self._pending = self._pending[: i + 1], self._pending[i + 1 :]
        return out

    def clear(self) -> None:
        self._pending = b""

    def close(self) -> None:
        self.closed += 1

    def assert_done(self) -> None:
        if self.failures:
            raise ScriptError("; ".join(self.failures))
        if self.script:
            raise ScriptError(f"{len(self.script)} expected steps not consumed, next {self.script[0]!r}")
