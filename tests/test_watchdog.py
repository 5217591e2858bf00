"""systemd's watchdog from the loop: READY=1 at the first tick, WATCHDOG=1 at least every half
interval, over the NOTIFY_SOCKET datagram; nothing outside systemd."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

from helpers import generous_safety_toml

from orca_ctrl.watchdog import Watchdog, from_env

ROOT = Path(__file__).resolve().parents[1]


def listener(tmp_path):
    path = str(tmp_path / "notify.sock")
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind(path)
    s.settimeout(0.2)
    return s, path


def drain(s):
    got = []
    while True:
        try:
            got.append(s.recv(4096).decode())
        except (TimeoutError, BlockingIOError):
            return got


def test_kick_sends_ready_then_watchdog_every_half_interval(tmp_path):
    s, path = listener(tmp_path)
    clock = {"t": 0.0}
    wd = Watchdog(path, 2.0, clock=lambda: clock["t"])
    for k in range(1000):  # 10 s of ticks at 100 Hz
        clock["t"] = k * 0.01
        wd.kick()
    msgs = drain(s)
    assert msgs[0].startswith("READY=1") and "WATCHDOG=1" in msgs[0]
    assert msgs[1:] == ["WATCHDOG=1"] * 9  # at t = 1, 2, ..., 9 s: every half interval
    wd.stopping()
    assert drain(s) == ["STOPPING=1"]


def test_from_env():
    assert from_env({}) is None
    wd = from_env({"NOTIFY_SOCKET": "@orca-test", "WATCHDOG_USEC": "2000000"})
    assert wd.interval_s == 2.0 and wd.address == "\0orca-test"
    assert from_env({"NOTIFY_SOCKET": "/x", "WATCHDOG_USEC": "5", "WATCHDOG_PID": "1"}).interval_s is None
    gone = Watchdog("/nonexistent/socket", 1.0)
    gone.kick()  # never raises: counted
    assert gone.errors == 1


def test_the_service_notifies_systemd_from_its_loop(tmp_path):
    import threading

    s, path = listener(tmp_path)
    interval_s = 1.0  # a kick every 0.5 s: the 10-deep datagram queue never fills
    env = {**os.environ, "PYTHONPATH": str(ROOT), "NOTIFY_SOCKET": path, "WATCHDOG_USEC": str(int(interval_s * 1e6))}
    conf = tmp_path / "orca.toml"
    conf.write_text(generous_safety_toml())  # a host pause is not what this tests
    msgs: list[str] = []
    done = threading.Event()

    def read():  # as systemd does: the datagram queue is short (net.unix.max_dgram_qlen)
        while not done.is_set():
            msgs.extend(drain(s))

    th = threading.Thread(target=read, daemon=True)
    th.start()
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "orca_ctrl",
            "run",
            "--duration",
            "4",
            "--no-zenoh",
            "--json",
            "--config",
            str(conf),
            "--log",
            str(tmp_path / "runs"),
        ],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    done.set()
    th.join(2)
    msgs.extend(drain(s))
    assert r.returncode == 0, r.stderr[-2000:]
    assert msgs and msgs[0].startswith("READY=1") and "WATCHDOG=1" in msgs[0]
    kicks = sum(m == "WATCHDOG=1" for m in msgs)
    run = Path(json.loads(r.stdout)["log_path"])
    wall_s = json.loads((run / "summary.json").read_text())["wall_s"]  # the ticks, first to last
    half = interval_s / 2
    # never more often than every half interval; at most one kick per half interval lost to
    # the loop's tick grid, and a host pause costs the kicks it spans (the fake-clock test
    # above checks the exact cadence)
    assert 0.5 * wall_s / half <= kicks <= wall_s / half + 1, (kicks, wall_s)
    assert not any(m.startswith("READY") for m in msgs[1:])
