"""A virtual AimTTi CPX400DP: the command set of ``shared/spec/rig.md`` over a loopback TCP socket.

Owns the instrument model (set points, protection, CV/CC against a resistive load,
trips, limit status, error registers, interface lock) and a threaded TCP server
speaking it like the LAN port (port 9221 on the real instrument): commands end in
``\\n``, replies in ``\\r\\n``, set commands get no reply.

Output model per output: ``V_out = min(V_set, I_set * R)``, ``I_out = V_out / R``,
with ``R`` from ``load()`` (ohms; output 1 only, output 2 is open circuit).  The
``on_output(V_out, I_out, enabled)`` hook is called after every change of output 1 so
that a simulated plant can follow it; ``output()`` gives the same values on demand
(the load changes as the wire heats, so a plant should poll it every step).

The whole command set of the instrument is answered, the IEEE 488.2 common commands
included (``*IDN?``, ``*RST``, ``*CLS``, ``*ESR?``, ``*ESE``/``*ESE?``, ``*SRE``/``*SRE?``,
``*STB?``, ``*IST?``, ``*PRE``/``*PRE?``, ``*OPC``/``*OPC?``, ``*WAI``, ``*TST?``, ``*TRG``),
and the instrument's own: set points with step sizes (``DELTAV<n>``, ``INCV<n>``...),
``SAV``/``RCL`` stores, ``LSE<n>`` limit status enables, ``RATIO``, ``ADDRESS?``.
Reply formats of the less used queries follow the manual's pattern (verify on the
instrument).

Fault injection for tests: ``inject("mute" | "garbage" | "partial" | "late", ...)``
spoils the next reply; ``fault(kind)`` sets a lasting fault (``timeout``: no replies;
``garbage``: every reply garbage; ``trip_ovp`` / ``trip_ocp``: the protection trips;
``open_wire`` / ``short``: the load opens or shorts; ``clear``); ``kill()`` drops every
connection and stops listening, like a pulled cable.

The TCP side bounds what a client can do: a line longer than ``MAX_LINE`` bytes drops
that client (the buffer is never re-scanned: only new bytes are searched for the
terminator), as do more than ``MAX_LINES_PER_S`` lines in a second on one connection (new
connections are then refused for ``flood_refuse_s``, a second by default: a flooder that
reconnects gets no fresh allowance; a connected client is not affected), and at most
``MAX_CLIENTS`` connections are served.

The refusal cannot tell the flooder from anyone else (every client comes from loopback):
a real driver that reconnects within the window -- its resynchronisation after a timeout
or garbage reply reopens the link -- is refused too, its resync fails and its rig faults.
The driver switches the output off before it reopens (``CPX400DP.off_before_resync``), so
the refusal costs the run, never the safe state; a test that needs a reconnect soon after a
flood sets ``flood_refuse_s`` shorter.
"""

from __future__ import annotations

import math
import socket
import socketserver
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

IDN = "THURLBY THANDAR, CPX400DP, 0, 1.00-4.00"

V_MAX, I_MAX = 60.0, 20.0
OVP_RANGE, OCP_RANGE = (1.0, 66.0), (0.1, 22.0)

LSR_CV, LSR_CC, LSR_OVP, LSR_OCP = 0x01, 0x02, 0x04, 0x08
ESR_OPC, ESR_QUERY, ESR_EXEC, ESR_CMD = 0x01, 0x04, 0x10, 0x20
EER_RANGE, EER_OUTPUT_ON, EER_LOCKED = 100, 104, 200
STB_LIM1, STB_LIM2, STB_MAV, STB_ESB, STB_MSS = 0x01, 0x02, 0x10, 0x20, 0x40
N_STORES = 10  # SAV<n>/RCL<n> 0..9

MAX_LINE = 256  # bytes; the longest command is about 20
MAX_LINES_PER_S = 2000  # per connection; the driver's worker sends a few hundred
MAX_CLIENTS = 4

FAULTS = ("timeout", "garbage", "trip_ovp", "trip_ocp", "open_wire", "short", "clear")


@dataclass
class _Output:
    V_set: float = 0.0
    I_set: float = 0.0
    ovp: float = OVP_RANGE[1]
    ocp: float = OCP_RANGE[1]
    enabled: bool = False
    trip: int = 0  # latched LSR_OVP / LSR_OCP bits, cleared by TRIPRST
    dV: float = 0.01  # DELTAV step, V
    dI: float = 0.01  # DELTAI step, A
    lse: int = 0  # limit status enable register


@dataclass
class _Injection:
    kind: str
    data: bytes = b""
    delay_s: float = 0.0


class VirtualCPX400DP:
    """The instrument model; thread-safe (one lock, never held while calling out)."""

    def __init__(
        self,
        load: Callable[[], float] | None = None,
        on_output: Callable[[float, float, bool], None] | None = None,
        idn: str = IDN,
    ) -> None:
        self.load = load or (lambda: 1.0)
        self.on_output = on_output
        self.idn = idn
        self._lock = threading.Lock()
        self.out = {1: _Output(), 2: _Output()}
        self.config = 2
        self.lock_owner: object | None = None
        self.esr = 0
        self.ese = 0
        self.sre = 0
        self.pre = 0
        self.eer = 0
        self.qer = 0
        self.ratio = 100
        self.stores: dict[tuple[int, int], tuple[float, float]] = {}
        self.received: deque[str] = deque(maxlen=10000)
        self.commands_seen = 0
        self._injections: list[_Injection] = []
        self.lasting: str | None = None  # fault(): timeout | garbage
        self.load_fault: str | None = None  # fault(): open_wire | short

    # model --------------------------------------------------------------------
    def _resistance(self, ch: int) -> float:
        if ch != 1 or self.load_fault == "open_wire":
            return math.inf
        if self.load_fault == "short":
            return 1e-6
        R = float(self.load())
        # A zero or broken load is a short: keep the arithmetic finite.
        return R if math.isfinite(R) and R > 1e-6 else 1e-6

    def _evaluate(self, ch: int) -> tuple[float, float, int]:
        """(V_out, I_out, mode bits), applying OVP/OCP trips; call with the lock held."""
        o = self.out[ch]
        if not o.enabled or o.trip:
            return 0.0, 0.0, 0
        R = self._resistance(ch)
        if o.V_set <= o.I_set * R:
            V, mode = o.V_set, LSR_CV
        else:
            V, mode = o.I_set * R, LSR_CC
        I = V / R if math.isfinite(R) else 0.0
        trip = (LSR_OVP if V > o.ovp else 0) | (LSR_OCP if I > o.ocp else 0)
        if trip:
            o.trip |= trip
            o.enabled = False
            return 0.0, 0.0, 0
        return V, I, mode

    def output(self, ch: int = 1) -> tuple[float, float, bool]:
        """(V_out, I_out, enabled) now, against the present load."""
        with self._lock:
            V, I, _ = self._evaluate(ch)
            return V, I, self.out[ch].enabled

    def _notify(self) -> None:
        if self.on_output is not None:
            V, I, en = self.output(1)
            self.on_output(V, I, en)

    # injection ----------------------------------------------------------------
    def inject(self, kind: str, data: bytes = b"", delay_s: float = 0.0) -> None:
        """Spoil the next reply: ``mute`` (none), ``garbage`` (``data`` instead), ``partial``
        (first half, no terminator), ``late`` (sent after ``delay_s``)."""
        if kind not in ("mute", "garbage", "partial", "late"):
            raise ValueError(f"kind: {kind!r}; allowed values mute, garbage, partial, late")
        with self._lock:
            self._injections.append(_Injection(kind, data, delay_s))

    def take_injection(self) -> _Injection | None:
        with self._lock:
            if self._injections:
                return self._injections.pop(0)
            if self.lasting == "timeout":
                return _Injection("mute")
            if self.lasting == "garbage":
                return _Injection("garbage", b"\x15#?\r\n")
            return None

    def fault(self, kind: str) -> None:
        """A lasting fault until ``fault("clear")``: ``timeout`` (no replies), ``garbage``
        (every reply garbage), ``trip_ovp`` / ``trip_ocp`` (output 1 trips as the protection
        would: off, LSR bit latched until TRIPRST), ``open_wire`` / ``short`` (the load)."""
        if kind not in FAULTS:
            raise ValueError(f"kind: {kind!r}; allowed values {', '.join(FAULTS)}")
        with self._lock:
            if kind == "clear":
                self.lasting = self.load_fault = None
            elif kind in ("timeout", "garbage"):
                self.lasting = kind
            elif kind in ("open_wire", "short"):
                self.load_fault = kind
            else:
                o = self.out[1]
                o.trip |= LSR_OVP if kind == "trip_ovp" else LSR_OCP
                o.enabled = False
        self._notify()

    # protocol -----------------------------------------------------------------
    def handle(self, line: str, conn: object) -> str | None:
        """Execute one command line from connection ``conn``; return the reply or None."""
        line = line.strip()
        if not line:
            return None
        with self._lock:
            self.received.append(line)
            self.commands_seen += 1
            reply, changed = self._dispatch(line, conn)
        if changed:
            self._notify()
        return reply

    def release(self, conn: object) -> None:
        """A connection closed: its interface lock goes with it."""
        with self._lock:
            if self.lock_owner is conn:
                self.lock_owner = None

    def _locked_out(self, conn: object) -> bool:
        if self.lock_owner is not None and self.lock_owner is not conn:
            self.eer = EER_LOCKED
            self.esr |= ESR_EXEC
            return True
        return False

    def _number(self, text: str, lo: float, hi: float) -> float | None:
        try:
            v = float(text)
        except ValueError:
            self.esr |= ESR_CMD
            return None
        if not math.isfinite(v) or v < lo or v > hi:
            self.eer = EER_RANGE
            self.esr |= ESR_EXEC
            return None
        return v

    def _dispatch(self, line: str, conn: object) -> tuple[str | None, bool]:
        head, _, arg = line.partition(" ")
        head = head.upper()
        arg = arg.strip()
        # Queries ------------------------------------------------------------
        if head == "*IDN?":
            return self.idn, False
        if head == "*ESR?":
            v, self.esr = self.esr, 0
            return str(v), False
        if head == "EER?":
            v, self.eer = self.eer, 0
            return str(v), False
        if head == "QER?":
            v, self.qer = self.qer, 0
            return str(v), False
        if head == "*OPC?":
            return "1", False
        if head == "*STB?":
            return str(self._stb()), False
        if head == "*ESE?":
            return str(self.ese), False
        if head == "*SRE?":
            return str(self.sre), False
        if head == "*PRE?":
            return str(self.pre), False
        if head == "*IST?":
            return ("1" if self._stb() & self.pre else "0"), False
        if head == "*TST?":
            return "0", False
        if head == "ADDRESS?":
            return "11", False
        if head == "RATIO?":
            return str(self.ratio), False
        if head == "CONFIG?":
            return str(self.config), False
        if head == "IFLOCK?":
            return ("1" if self.lock_owner is conn else "0" if self.lock_owner is None else "-1"), False
        if head == "IFLOCK":
            if self.lock_owner is None or self.lock_owner is conn:
                self.lock_owner = conn
                return "1", False
            return "-1", False
        if head == "IFUNLOCK":
            if self.lock_owner is conn:
                self.lock_owner = None
                return "0", False
            self.eer = EER_LOCKED
            self.esr |= ESR_EXEC
            return "-1", False
        for ch in (1, 2):
            o = self.out[ch]
            if head == f"V{ch}?":
                return f"V{ch} {o.V_set:.3f}", False
            if head == f"I{ch}?":
                return f"I{ch} {o.I_set:.3f}", False
            if head == f"OVP{ch}?":
                return f"VP{ch} {o.ovp:.3f}", False
            if head == f"OCP{ch}?":
                return f"CP{ch} {o.ocp:.3f}", False
            if head == f"V{ch}O?":
                return f"{self._evaluate(ch)[0]:.3f}V", False
            if head == f"I{ch}O?":
                return f"{self._evaluate(ch)[1]:.3f}A", False
            if head == f"OP{ch}?":
                self._evaluate(ch)
                return ("1" if o.enabled else "0"), False
            if head == f"LSR{ch}?":
                _, _, mode = self._evaluate(ch)
                return str(mode | o.trip), False
            if head == f"LSE{ch}?":
                return str(o.lse), False
            if head == f"DELTAV{ch}?":
                return f"DELTAV{ch} {o.dV:.3f}", False
            if head == f"DELTAI{ch}?":
                return f"DELTAI{ch} {o.dI:.3f}", False
        if head.endswith("?"):
            self.esr |= ESR_CMD
            return None, False
        # Commands (no reply) ---------------------------------------------------
        if head in ("*CLS",):
            self.esr = self.eer = self.qer = 0
            return None, False
        if head in ("LOCAL", "*WAI", "*TRG"):
            return None, False
        if head == "*OPC":
            self.esr |= ESR_OPC
            return None, False
        for reg in ("*ESE", "*SRE", "*PRE"):
            if head == reg:
                v = self._number(arg, 0, 255)
                if v is not None:
                    setattr(self, reg[1:].lower(), int(v))
                return None, False
        if self._locked_out(conn):
            return None, False
        if head == "*RST":
            self.out = {1: _Output(), 2: _Output()}
            return None, True
        if head == "RATIO":
            v = self._number(arg, 0, 100)
            if v is not None:
                self.ratio = int(v)
            return None, False
        if head == "TRIPRST":
            for o in self.out.values():
                o.trip = 0
            return None, True
        if head == "CONFIG":
            if any(o.enabled for o in self.out.values()):
                self.eer = EER_OUTPUT_ON
                self.esr |= ESR_EXEC
                return None, False
            v = self._number(arg, 0, 3)
            if v is not None:
                self.config = int(v)
            return None, False
        if head == "OPALL":
            if arg not in ("0", "1"):
                self.esr |= ESR_CMD
                return None, False
            for ch in (1, 2):
                self._set_output(ch, arg == "1")
            return None, True
        for ch in (1, 2):
            o = self.out[ch]
            if head in (f"V{ch}", f"V{ch}V"):
                v = self._number(arg, 0.0, V_MAX)
                if v is not None:
                    o.V_set = v
                    self._evaluate(ch)
                return None, v is not None
            if head == f"I{ch}":
                v = self._number(arg, 0.0, I_MAX)
                if v is not None:
                    o.I_set = v
                    self._evaluate(ch)
                return None, v is not None
            if head == f"OVP{ch}":
                v = self._number(arg, *OVP_RANGE)
                if v is not None:
                    o.ovp = v
                    self._evaluate(ch)
                return None, v is not None
            if head == f"OCP{ch}":
                v = self._number(arg, *OCP_RANGE)
                if v is not None:
                    o.ocp = v
                    self._evaluate(ch)
                return None, v is not None
            if head == f"OP{ch}":
                if arg not in ("0", "1"):
                    self.esr |= ESR_CMD
                    return None, False
                self._set_output(ch, arg == "1")
                return None, True
            if head in (f"DELTAV{ch}", f"DELTAI{ch}"):
                v = self._number(arg, 0.0, V_MAX if head[5] == "V" else I_MAX)
                if v is not None:
                    if head[5] == "V":
                        o.dV = v
                    else:
                        o.dI = v
                return None, False
            for verb, sign in (("INC", 1.0), ("DEC", -1.0)):
                if head in (f"{verb}V{ch}", f"{verb}V{ch}V"):
                    o.V_set = min(V_MAX, max(0.0, o.V_set + sign * o.dV))
                    self._evaluate(ch)
                    return None, True
                if head == f"{verb}I{ch}":
                    o.I_set = min(I_MAX, max(0.0, o.I_set + sign * o.dI))
                    self._evaluate(ch)
                    return None, True
            if head == f"LSE{ch}":
                v = self._number(arg, 0, 255)
                if v is not None:
                    o.lse = int(v)
                return None, False
            if head in (f"SAV{ch}", f"RCL{ch}"):
                v = self._number(arg, 0, N_STORES - 1)
                if v is None:
                    return None, False
                key = (ch, int(v))
                if head.startswith("SAV"):
                    self.stores[key] = (o.V_set, o.I_set)
                    return None, False
                if key not in self.stores:
                    self.eer = 116  # the store is empty
                    self.esr |= ESR_EXEC
                    return None, False
                o.V_set, o.I_set = self.stores[key]
                self._evaluate(ch)
                return None, True
        self.esr |= ESR_CMD
        return None, False

    def _stb(self) -> int:
        """Status byte: LIM1/LIM2 (limit status and its enable), ESB (event status and its
        enable), MSS (any of them enabled by the service request enable)."""
        b = 0
        for ch, bit in ((1, STB_LIM1), (2, STB_LIM2)):
            _, _, mode = self._evaluate(ch)
            if (mode | self.out[ch].trip) & self.out[ch].lse:
                b |= bit
        if self.esr & self.ese:
            b |= STB_ESB
        if b & self.sre:
            b |= STB_MSS
        return b

    def _set_output(self, ch: int, on: bool) -> None:
        o = self.out[ch]
        if on and o.trip:
            # A latched trip keeps the output off until TRIPRST.
            return
        o.enabled = on
        if on:
            self._evaluate(ch)


class _Handler(socketserver.BaseRequestHandler):
    server: "_TCPServer"

    def handle(self) -> None:
        sock: socket.socket = self.request
        srv = self.server
        with srv.clients_lock:
            if len(srv.clients) >= MAX_CLIENTS or time.monotonic() < srv.flood_until:
                srv.dropped_clients += 1
                sock.close()
                return
            srv.clients.add(sock)
        buf = bytearray()
        window_t, window_n = time.monotonic(), 0
        try:
            while True:
                try:
                    data = sock.recv(4096)
                except OSError:
                    return
                if not data:
                    return
                start = len(buf)
                buf += data
                lines = []
                # search only the new bytes for the terminator: a stream without one costs
                # each byte once, and is cut at MAX_LINE
                k = buf.find(b"\n", start)
                while k >= 0:
                    lines.append(bytes(buf[:k]))
                    del buf[: k + 1]
                    k = buf.find(b"\n")
                if len(buf) > srv.max_pending:
                    srv.max_pending = len(buf)
                if len(buf) > MAX_LINE or any(len(x) > MAX_LINE for x in lines):
                    srv.dropped_clients += 1
                    return  # a line no instrument command is that long: drop it
                now = time.monotonic()
                if now - window_t >= 1.0:
                    window_t, window_n = now, 0
                window_n += len(lines)
                if window_n > MAX_LINES_PER_S:
                    srv.dropped_clients += 1
                    srv.flood_until = now + srv.flood_refuse_s  # and no new connection for a while
                    return
                for raw in lines:
                    try:
                        line = raw.decode("ascii").strip("\r")
                    except UnicodeDecodeError:
                        srv.instrument.esr |= ESR_CMD
                        continue
                    reply = srv.instrument.handle(line, sock)
                    if reply is None:
                        continue
                    if srv.reply_delay_s:
                        time.sleep(srv.reply_delay_s)
                    if not self._send(sock, reply):
                        return
        finally:
            srv.instrument.release(sock)
            with srv.clients_lock:
                srv.clients.discard(sock)

    def _send(self, sock: socket.socket, reply: str) -> bool:
        inj = self.server.instrument.take_injection()
        payload = (reply + "\r\n").encode("ascii")
        try:
            if inj is None:
                sock.sendall(payload)
            elif inj.kind == "mute":
                pass
            elif inj.kind == "garbage":
                sock.sendall(inj.data)
            elif inj.kind == "partial":
                sock.sendall(payload[: max(1, len(reply) // 2)])
            elif inj.kind == "late":
                # Answer after the client has given up: the reply a naive driver
                # would read as the answer to its next query.
                def later() -> None:
                    time.sleep(inj.delay_s)
                    try:
                        sock.sendall(payload)
                    except OSError:
                        pass

                threading.Thread(target=later, daemon=True).start()
        except OSError:
            return False
        return True


class _TCPServer(socketserver.ThreadingTCPServer):
    daemon_threads = True
    allow_reuse_address = True
    instrument: VirtualCPX400DP
    reply_delay_s: float

    def __init__(self, addr: tuple[str, int]) -> None:
        self.clients: set[socket.socket] = set()
        self.clients_lock = threading.Lock()
        self.dropped_clients = 0
        self.max_pending = 0  # the longest unterminated input held, bytes
        self.flood_until = 0.0  # monotonic time until which new connections are refused
        self.flood_refuse_s = 1.0  # how long after a flood

        super().__init__(addr, _Handler)

    def server_bind(self) -> None:
        # Replies are single short lines: send them now, not after Nagle's delay.
        self.socket.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        super().server_bind()

    def process_request(self, request: socket.socket, client_address: tuple) -> None:
        request.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        super().process_request(request, client_address)


class VirtualSupplyServer:
    """Serve a ``VirtualCPX400DP`` on ``host:port`` (port 0 picks a free one).

    Usable as a context manager.  ``resource`` is the VISA resource name to give the
    real driver (``TCPIP0::127.0.0.1::<port>::SOCKET``).
    """

    def __init__(
        self,
        load: Callable[[], float] | None = None,
        *,
        host: str = "127.0.0.1",
        port: int = 0,
        on_output: Callable[[float, float, bool], None] | None = None,
        reply_delay_s: float = 0.0,
        instrument: VirtualCPX400DP | None = None,
        flood_refuse_s: float = 1.0,
    ) -> None:
        if not 0 <= int(port) <= 65535:
            raise ValueError(f"port: {port!r}; allowed range [0, 65535]")
        if not 0.0 <= flood_refuse_s <= 3600.0:
            raise ValueError(f"flood_refuse_s: {flood_refuse_s!r} s; allowed range [0, 3600] s")
        self.flood_refuse_s = float(flood_refuse_s)
        if not 0.0 <= reply_delay_s <= 10.0:
            raise ValueError(f"reply_delay_s: {reply_delay_s!r} s; allowed range [0, 10] s")
        self.instrument = instrument or VirtualCPX400DP(load, on_output)
        self.host = host
        self._port = int(port)
        self.reply_delay_s = reply_delay_s
        self._server: _TCPServer | None = None
        self._thread: threading.Thread | None = None

    @property
    def port(self) -> int:
        if self._server is None:
            return self._port
        return self._server.server_address[1]

    @property
    def resource(self) -> str:
        from drivers.transport import socket_resource

        return socket_resource(self.port, self.host)

    def start(self) -> "VirtualSupplyServer":
        if self._server is not None:
            return self
        srv = _TCPServer((self.host, self._port))
        srv.instrument = self.instrument
        srv.reply_delay_s = self.reply_delay_s
        srv.flood_refuse_s = self.flood_refuse_s
        self._server = srv
        self._thread = threading.Thread(
            target=srv.serve_forever, kwargs={"poll_interval": 0.05}, name="virtual-cpx400dp", daemon=True
        )
        self._thread.start()
        return self

    def _drop_clients(self) -> None:
        srv = self._server
        if srv is None:
            return
        with srv.clients_lock:
            clients = list(srv.clients)
        for s in clients:
            try:
                s.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            try:
                s.close()
            except OSError:
                pass

    def kill(self) -> None:
        """Drop every connection and stop listening (the instrument vanished)."""
        self.stop()

    def stop(self) -> None:
        srv = self._server
        if srv is None:
            return
        srv.shutdown()  # no new connections
        self._drop_clients()  # existing ones see EOF / reset
        self._server = None
        srv.server_close()
        if self._thread is not None:
            self._thread.join(2.0)

    def __enter__(self) -> "VirtualSupplyServer":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
