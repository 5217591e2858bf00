"""The deadman: the virtual rig in its own process (``serve-virtual-rig``), the service reaching
it as it reaches instruments; SIGKILL the service while it heats, and the supply's output
stays on (the instrument has no watchdog) until ``safe-off``, run as systemd's
ExecStopPost= would run it, switches it off -- checked through the virtual supply."""

from __future__ import annotations

import json
import signal
import subprocess

import pytest
from helpers import cli, cli_popen, generous_safety_toml, readline_within, wait_until

from drivers.transport import VisaTransport, socket_resource
from orca_ctrl.cli.safe_off import safe_off
from sim_plant.virtual.cpx400dp_server import VirtualSupplyServer

pytestmark = pytest.mark.timeout(120)


def _volts(reply: str) -> float:
    """``V1 5.250`` (a set point) or ``5.250V`` (a readback) -> 5.25."""
    return float(reply.split()[-1].rstrip("V"))


def test_sigkill_leaves_the_output_on_and_safe_off_switches_it_off(tmp_path):
    # the virtual rig picks its own free port pair and says which: no port is probed here
    # and then raced for
    rig = cli_popen("serve-virtual-rig", "--port", "0", "--json", stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    svc = None
    try:
        ready = json.loads(readline_within(rig.stdout, 60.0, rig))
        port = ready["supply_port"]
        assert ready["sensor_port"] == port + 1 and ready["supply_resource"] == socket_resource(port)
        cfg = tmp_path / "orca.toml"
        cfg.write_text(
            f'[rig]\nkind = "hil"\nhil_external = true\nhil_port = {port}\n'
            f'[logging]\ndir = "{tmp_path / "runs"}"\n' + generous_safety_toml()
        )
        svc = cli_popen(
            "run",
            "--config",
            str(cfg),
            "--duration",
            "0",
            "--no-zenoh",
            "--json",
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
        )
        probe = VisaTransport(ready["supply_resource"], 1.0)
        probe.open()

        def heating():
            try:
                return probe.query("OP1?") == "1" and _volts(probe.query("V1O?")) > 0.05
            except Exception:  # noqa: BLE001 - the service may still be starting
                return False

        wait_until(heating, 60.0, procs=(svc, rig), what="the service heating the wire")
        assert svc.poll() is None, "the service ended before it was killed"
        svc.send_signal(signal.SIGKILL)
        svc.wait(10)
        assert svc.returncode == -signal.SIGKILL
        assert probe.query("OP1?") == "1"  # a killed process switches nothing off
        r = cli("safe-off", "--config", str(cfg), "--json", timeout=60)
        assert r.returncode == 0, r.stderr[-2000:]
        out = json.loads(r.stdout)
        assert out["output_off_confirmed"] is True and out["outputs_off"] == {"1": True}
        assert "CPX400DP" in out["idn"] and _volts(out["found"]["V_set"]) > 0.05  # what the service left
        assert out["found"]["V"] == "0.000V" and out["error"] is None
        assert probe.query("OP1?") == "0" and probe.query("V1O?") == "0.000V"
        probe.close()
        # run again: still confirmed off, exit 0
        r = cli("safe-off", "--config", str(cfg), "--json", timeout=60)
        assert r.returncode == 0 and json.loads(r.stdout)["output_off_confirmed"] is True, r.stderr
    finally:
        if svc is not None and svc.poll() is None:
            svc.kill()
        rig.send_signal(signal.SIGTERM)
        try:
            rig.wait(10)
        except subprocess.TimeoutExpired:
            rig.kill()


@pytest.fixture
def supply():
    with VirtualSupplyServer(lambda: 2.0) as srv:
        link = VisaTransport(srv.resource, 0.5)
        link.open()
        for n in (1, 2):
            link.write(f"V{n} 3.000")
            link.write(f"I{n} 0.500")
            link.write(f"OP{n} 1")
        assert link.query("OP1?") == "1" and link.query("OP2?") == "1"
        link.close()
        yield srv


def test_safe_off_switches_off_first_even_when_the_supply_answers_nothing(supply):
    # a supply that replies to nothing (its *IDN? muted too) still takes the off command:
    # the output is off at the instrument, reported unconfirmed (exit 1 from the CLI)
    supply.instrument.fault("timeout")
    out = safe_off(supply.resource, 1, 0.2)
    assert supply.instrument.output(1)[2] is False
    assert supply.instrument.output(2)[2] is True  # only the channel asked for
    assert out["output_off_confirmed"] is False and out["outputs_off"] == {"1": False}
    assert out["idn"] is None and "OP1?" in out["error"] and "*IDN?" in out["error"]
    assert list(supply.instrument.received)[8] == "OP1 0"  # the first thing sent (after the set-up)


def test_safe_off_reports_each_query_on_its_own(supply):
    supply.instrument.inject("mute")  # the first reply (the confirmation) is lost
    out = safe_off(supply.resource, 2, 0.2)
    assert supply.instrument.output(2)[2] is False
    assert out["outputs_off"] == {"2": False} and out["output_off_confirmed"] is False
    assert "CPX400DP" in out["idn"] and out["found"]["V_set"] == "V2 3.000"  # the rest still asked


def test_safe_off_all_confirms_every_output(supply):
    out = safe_off(supply.resource, 1, 0.5, all_outputs=True)
    assert out["outputs_off"] == {"1": True, "2": True} and out["output_off_confirmed"] is True
    assert supply.instrument.output(1)[2] is False and supply.instrument.output(2)[2] is False
    # one output that does not go off makes the whole unconfirmed
    link = VisaTransport(supply.resource, 0.5)
    link.open()
    link.write("OP2 1")
    assert link.query("OP2?") == "1"
    link.close()
    real = supply.instrument._set_output

    def output_2_stuck(ch, on):
        if ch != 2:
            real(ch, on)

    supply.instrument._set_output = output_2_stuck
    out = safe_off(supply.resource, 1, 0.5, all_outputs=True)
    assert out["outputs_off"] == {"1": True, "2": False} and out["output_off_confirmed"] is False
    assert "['2'] not confirmed off after OPALL 0" in out["error"]


def test_safe_off_without_a_reachable_supply_exits_1_naming_it(tmp_path):
    with VirtualSupplyServer() as srv:  # a port that was free a moment ago: nothing listens
        port = srv.port
    cfg = tmp_path / "orca.toml"
    cfg.write_text(f'[rig]\nkind = "hil"\nhil_external = true\nhil_port = {port}\nsupply_timeout_s = 0.2\n')
    r = cli("safe-off", "--config", str(cfg), "--json", timeout=60)
    assert r.returncode == 1
    out = json.loads(r.stdout)
    assert out["output_off_confirmed"] is False and str(port) in out["resource"] and out["error"]
    r = cli("safe-off", "--json", timeout=60)
    assert r.returncode == 0 and json.loads(r.stdout)["output_off_confirmed"] is None  # sim rig
    r = cli("safe-off", "--channel", "3", timeout=60)
    assert r.returncode == 2 and "--channel" in r.stderr
