"""The deadman: the virtual rig in its own process (``serve-virtual-rig``), the service reaching
it as it reaches instruments; SIGKILL the service while it heats, and the supply's output
stays on (the instrument has no watchdog) until ``safe-off``, run as systemd's
ExecStopPost= would run it, switches it off -- checked through the virtual supply."""
from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from drivers.transport import VisaTransport

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.timeout(120)


def free_port_pair() -> int:
    for _ in range(50):
        with socket.socket() as a:
            a.bind(("127.0.0.1", 0))
            p = a.getsockname()[1]
        if p >= 65534:
            continue
        try:
            with socket.socket() as b:
                b.bind(("127.0.0.1", p + 1))
            return p
        except OSError:
            continue
    raise RuntimeError("no free port pair")


def cli(*args, **kw):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen([sys.executable, "-m", "orca_ctrl", *args], cwd=ROOT, env=env, text=True, **kw)


def wait_until(pred, timeout_s):
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        v = pred()
        if v:
            return v
        time.sleep(0.05)
    return None


def test_sigkill_leaves_the_output_on_and_safe_off_switches_it_off(tmp_path):
    port = free_port_pair()
    cfg = tmp_path / "orca.toml"
    cfg.write_text(f'[rig]\nkind = "hil"\nhil_external = true\nhil_port = {port}\n'
                   f'[logging]\ndir = "{tmp_path / "runs"}"\n')
    rig = cli("serve-virtual-rig", "--port", str(port), "--config", str(cfg), "--json",
              stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    svc = None
    try:
        ready = json.loads(rig.stdout.readline())
        assert ready["supply_resource"] == f"TCPIP0::127.0.0.1::{port}::SOCKET"
        svc = cli("run", "--config", str(cfg), "--duration", "0", "--no-zenoh", "--json",
                  stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        probe = VisaTransport(ready["supply_resource"], 1.0)
        probe.open()

        def heating():
            try:
                return probe.query("OP1?") == "1" and float(probe.query("V1O?").rstrip("V")) > 0.05
            except Exception:     # noqa: BLE001 - the service may still be starting
                return False

        assert wait_until(heating, 60.0), "the service never heated the wire"
        svc.send_signal(signal.SIGKILL)
        svc.wait(10)
        time.sleep(0.3)
        assert probe.query("OP1?") == "1"            # a killed process switches nothing off
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        r = subprocess.run([sys.executable, "-m", "orca_ctrl", "safe-off", "--config", str(cfg), "--json"],
                           cwd=ROOT, env=env, capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr[-2000:]
        out = json.loads(r.stdout)
        assert out["found"]["output_on"] is True and out["output_off_confirmed"] is True
        assert "CPX400DP" in out["idn"] and float(out["found"]["V"].rstrip("V")) > 0.05
        assert probe.query("OP1?") == "0" and probe.query("V1O?") == "0.000V"
        probe.close()
        # run again: nothing on, still confirmed off, exit 0
        r = subprocess.run([sys.executable, "-m", "orca_ctrl", "safe-off", "--config", str(cfg), "--json"],
                           cwd=ROOT, env=env, capture_output=True, text=True, timeout=60)
        assert r.returncode == 0 and json.loads(r.stdout)["found"]["output_on"] is False
    finally:
        if svc is not None and svc.poll() is None:
            svc.kill()
        rig.send_signal(signal.SIGTERM)
        try:
            rig.wait(10)
        except subprocess.TimeoutExpired:
            rig.kill()


def test_safe_off_without_a_reachable_supply_exits_1_naming_it(tmp_path):
    port = free_port_pair()
    cfg = tmp_path / "orca.toml"
    cfg.write_text(f'[rig]\nkind = "hil"\nhil_external = true\nhil_port = {port}\nsupply_timeout_s = 0.2\n')
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    r = subprocess.run([sys.executable, "-m", "orca_ctrl", "safe-off", "--config", str(cfg), "--json"],
                       cwd=ROOT, env=env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 1
    out = json.loads(r.stdout)
    assert out["output_off_confirmed"] is False and str(port) in out["resource"] and out["error"]
    r = subprocess.run([sys.executable, "-m", "orca_ctrl", "safe-off", "--json"], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and json.loads(r.stdout)["output_off_confirmed"] is None     # sim rig
    r = subprocess.run([sys.executable, "-m", "orca_ctrl", "safe-off", "--channel", "3"], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--channel" in r.stderr
