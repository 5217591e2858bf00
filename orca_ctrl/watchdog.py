"""systemd's service watchdog, spoken directly (sd_notify over the NOTIFY_SOCKET datagram).

Under ``Type=notify`` with ``WatchdogSec=``, systemd sets NOTIFY_SOCKET and WATCHDOG_USEC;
the loop calls :meth:`Watchdog.kick` every tick: the first kick says ``READY=1`` (the
service has warmed up and is ticking, which also starts the watchdog), later ones send
``WATCHDOG=1`` at most every half interval.  A loop that stops ticking (hung in I/O, a
stall) stops kicking: systemd kills the service and ``ExecStopPost=`` runs ``orca-ctrl
safe-off``.  A kick costs one clock read; a send, one datagram (a few µs).  Outside
systemd (no NOTIFY_SOCKET) :func:`from_env` gives None and nothing is sent.
"""

from __future__ import annotations

import os
import socket
import time


class Watchdog:
    def __init__(self, address: str, interval_s: float | None, clock=time.monotonic):
        # an abstract socket is named with a leading '@' (a NUL byte on the wire)
        self.address = "\0" + address[1:] if address.startswith("@") else address
        self.interval_s = interval_s
        self.clock = clock
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
        self.sock.setblocking(False)
        self.ready = False
        self.next_s = -1.0
        self.sent = 0
        self.errors = 0

    def notify(self, message: str) -> bool:
        """One sd_notify message; never raises (a full or gone socket is counted)."""
        try:
            self.sock.sendto(message.encode("ascii"), self.address)
        except OSError:
            self.errors += 1
            return False
        self.sent += 1
        return True

    def kick(self) -> None:
        """Call every tick: READY=1 the first time, then WATCHDOG=1 every half interval."""
        now = self.clock()
        if now < self.next_s:
            return
        if not self.ready:
            self.ready = True
            self.notify("READY=1\nSTATUS=ticking\nWATCHDOG=1" if self.interval_s else "READY=1\nSTATUS=ticking")
        elif self.interval_s:
            self.notify("WATCHDOG=1")
        self.next_s = now + (0.5 * self.interval_s if self.interval_s else float("inf"))

    def stopping(self) -> None:
        self.notify("STOPPING=1")

    def close(self) -> None:
        self.sock.close()


def from_env(environ=os.environ) -> Watchdog | None:
    """The watchdog systemd asked for (NOTIFY_SOCKET, WATCHDOG_USEC, WATCHDOG_PID), or None."""
    addr = environ.get("NOTIFY_SOCKET")
    if not addr:
        return None
    usec = environ.get("WATCHDOG_USEC")
    pid = environ.get("WATCHDOG_PID")
    interval = None
    if usec and (not pid or pid == str(os.getpid())):
        try:
            interval = int(usec) / 1e6
        except ValueError:
            interval = None
        if interval is not None and interval <= 0:
            interval = None
    return Watchdog(addr, interval)
