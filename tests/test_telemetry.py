"""Telemetry and commands over a real zenoh session on loopback (a unique port per test)."""

import json
import signal
import socket
import subprocess
import sys
import threading
import time
from collections import deque
from pathlib import Path

import pytest
import zenoh
from helpers import GENEROUS_SAFETY, free_port, generous_safety_toml

from orca_ctrl.config import config_from_dict
from orca_ctrl.loop import run_service
from orca_ctrl.runtime.telemetry import client_config, validate_command

ROOT = Path(__file__).resolve().parents[1]
STATE_FIELDS = {
    "t",
    "ref",
    "y",
    "u",
    "T1",
    "T2",
    "xi_S",
    "xi_T",
    "eps",
    "R_el",
    "sigma",
    "h",
    "zone",
    "controller_zone",
    "true",
    "schema",
}
TRUE_FIELDS = {"T1", "T2", "xi_S", "xi_T", "eps", "R_el", "sigma", "h"}

SLOW_SUBSCRIBER = r"""
import json, os, sys, time, zenoh
from orca_ctrl.runtime.telemetry import client_config
port, delay, seconds = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
n = 0
def cb(sample):
    global n
    n += 1
    time.sleep(delay)          # a subscriber far slower than 200 Hz
with zenoh.open(client_config(f"tcp/127.0.0.1:{port}")) as s:
    sub = s.declare_subscriber("orca/sim/state", cb)
    print("ready", flush=True)
    time.sleep(seconds)
    print(json.dumps({"received": n}), flush=True)
    os._exit(0)                # do not wait for the backlog of slow callbacks on close
"""


def until(pred, timeout_s=15.0, what="condition", every=None):
    """pred()'s first truthy value within timeout_s (``every()`` between tries)."""
    t_end = time.monotonic() + timeout_s
    while True:
        v = pred()
        if v:
            return v
        assert time.monotonic() < t_end, f"{what}: not within {timeout_s} s"
        if every is not None:
            every()
        time.sleep(0.05)


@pytest.fixture(autouse=True)
def _restore_switch_interval():
    old = sys.getswitchinterval()
    yield
    sys.setswitchinterval(old)


def service_thread(cfg, **kw):
    """run_service in a thread (the test thread stays free); returns (thread, box)."""
    box = {"ready": threading.Event()}

    def target():
        try:
            box["summary"] = run_service(cfg, install_signals=False, on_ready=lambda info: box["ready"].set(), **kw)
        except BaseException as e:  # noqa: BLE001 - surfaced by the test
            box["error"] = e
            box["ready"].set()

    th = threading.Thread(target=target, daemon=True)
    th.start()
    assert box["ready"].wait(60), "service did not start"
    assert "error" not in box, box.get("error")
    return th, box


def cfg_for(port, **sections):
    # generous stall limits: these test telemetry, and a host pause must not end the run in a fault
    base = {
        "telemetry": {"listen": f"tcp/127.0.0.1:{port}"},
        "logging": {"enabled": False},
        "loop": {"gc_freeze": False},
        "estimator": {"kind": "passthrough"},
        "controller": {"kind": "pi"},
        "safety": dict(GENEROUS_SAFETY),
    }
    for k, v in sections.items():
        base.setdefault(k, {}).update(v)
    return config_from_dict(base)


def test_subscriber_process_receives_every_state_field_and_disabled_commands_are_rejected(tmp_path):
    port = free_port()
    conf = tmp_path / "standin.toml"  # telemetry under test, not the EKF
    conf.write_text('[estimator]\nkind = "passthrough"\n[controller]\nkind = "pi"\n' + generous_safety_toml())
    svc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "orca_ctrl",
            "run",
            "--duration",
            "0",
            "--json",
            "--config",
            str(conf),
            "--listen",
            f"tcp/127.0.0.1:{port}",
            "--log",
            str(tmp_path / "runs"),
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        t_end = time.monotonic() + 40
        while time.monotonic() < t_end:  # wait until the service listens
            try:
                socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
                break
            except OSError:
                time.sleep(0.1)
        mon = subprocess.run(
            [
                sys.executable,
                "-m",
                "orca_ctrl",
                "monitor",
                "--connect",
                f"tcp/127.0.0.1:{port}",
                "--key",
                "orca/sim/state",
                "--count",
                "40",
                "--timeout",
                "10",
                "--json",
            ],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert mon.returncode == 0, mon.stderr
        msgs = [json.loads(line) for line in mon.stdout.splitlines()]
        assert len(msgs) == 40
        for m in msgs:
            assert STATE_FIELDS <= set(m), STATE_FIELDS - set(m)
            assert set(m["true"]) == TRUE_FIELDS
            assert m["schema"] == "orca.state.v1" and m["_key"] == "orca/sim/state"
            assert m["zone"] in ("0", "1", "2", "3", "4", "5'", "5''", "5'''")
            assert isinstance(m["true"]["eps"], float) and 0.0 < m["true"]["eps"] < 0.07
        ticks = [m["tick"] for m in msgs]
        assert ticks == sorted(ticks) and len(set(ticks)) == 40
        # commands are off by default: a valid reference is rejected, with an event
        with zenoh.open(client_config(f"tcp/127.0.0.1:{port}")) as s:
            events = s.declare_subscriber("orca/sim/event", zenoh.handlers.FifoChannel(256))

            def rejection():
                while (ev := events.try_recv()) is not None:
                    e = json.loads(ev.payload.to_string())
                    if e["kind"] == "command_rejected":
                        return e
                return None

            # sent until one rejection arrives (the first may precede the subscription's route)
            got = until(
                rejection,
                what="a rejection event",
                every=lambda: s.put("orca/sim/cmd/reference", json.dumps({"value": 0.02})),
            )
            assert "disabled" in got["reason"] and got["command"] == "reference"
        svc.send_signal(signal.SIGINT)  # --duration 0 serves until SIGINT/SIGTERM
        out, err = svc.communicate(timeout=60)
    finally:
        if svc.poll() is None:
            svc.kill()
    assert svc.returncode == 0, err
    summary = json.loads(out)
    assert summary["published"] == summary["ticks"] - summary["dropped_telemetry"] > 0


def test_commands_validated_rejected_and_applied_plus_queryables_and_liveliness():
    port = free_port()
    cfg = cfg_for(port, telemetry={"commands_enabled": True})
    th, box = service_thread(cfg, duration_s=6.0)
    with zenoh.open(client_config(f"tcp/127.0.0.1:{port}")) as s:
        events = s.declare_subscriber("orca/sim/event", zenoh.handlers.FifoChannel(1024))
        states = s.declare_subscriber("orca/sim/state", zenoh.handlers.RingChannel(64))
        until(lambda: states.try_recv() is not None, what="a state sample")  # the routes are in place
        alive = until(
            lambda: [r.ok.key_expr for r in s.liveliness().get("orca/sim/alive", timeout=3) if r.ok],
            what="the service's liveliness token",
        )
        assert [str(k) for k in alive] == ["orca/sim/alive"]
        status = [json.loads(r.ok.payload.to_string()) for r in s.get("orca/sim/status", timeout=3) if r.ok]
        assert status and status[0]["armed"] is True and status[0]["commands_enabled"] is True
        conf = [json.loads(r.ok.payload.to_string()) for r in s.get("orca/sim/config", timeout=3) if r.ok]
        assert conf and conf[0]["telemetry"]["listen"] == f"tcp/127.0.0.1:{port}"
        for bad in ("not json", json.dumps({"value": 0.5}), json.dumps({"valu": 0.02}), json.dumps({"value": "x"})):
            s.put("orca/sim/cmd/reference", bad)
        s.put("orca/sim/cmd/arm", json.dumps({"confirm": False}))
        s.put("orca/sim/cmd/reference", json.dumps({"value": 0.02}))
        rejected, applied = [], []
        t_end = time.monotonic() + 15
        while time.monotonic() < t_end and not (len(rejected) >= 5 and applied):
            ev = events.try_recv()
            if ev is None:
                time.sleep(0.02)
                continue
            e = json.loads(ev.payload.to_string())
            if e["kind"] == "command_rejected":
                rejected.append(e)
            elif e["kind"] == "command_applied":
                applied.append(e)
        assert len(rejected) == 5, rejected
        reasons = " | ".join(e["reason"] for e in rejected)
        assert "not JSON" in reasons and "out of range [0.0, 0.06]" in reasons and "valu" in reasons
        assert applied and applied[0]["command"] == "reference" and applied[0]["value"] == 0.02

        def ref_applied():
            while (smp := states.try_recv()) is not None:
                if json.loads(smp.payload.to_string())["ref"] == 0.02:
                    return True
            return False

        until(ref_applied, what="a state sample with the new reference")
        s.put("orca/sim/cmd/stop", json.dumps({"reason": "test done"}))
        th.join(30)
    summary = box["summary"]
    assert summary["stop_reason"] == "stop command" and summary["faults"] == []
    assert summary["commands"] == {"accepted": 2, "rejected": 5}


def test_validate_command_unit():
    assert validate_command("reference", b"0.03", 0.0, 0.06) == {"kind": "reference", "value": 0.03}
    assert validate_command("reference", b'{"value": 0}', 0.0, 0.06) == {"kind": "reference", "value": 0.0}
    assert validate_command("arm", b'{"confirm": true}', 0.0, 0.06) == {"kind": "arm"}
    assert validate_command("stop", b"", 0.0, 0.06) == {"kind": "stop", "reason": "remote stop"}
    for bad in (b"NaN", b"[1]", b'{"value": 1e9}', b'{"value": true}'):
        with pytest.raises(ValueError):
            validate_command("reference", bad, 0.0, 0.06)


@pytest.mark.parametrize(
    "kind,payload,match",
    [
        ("arm", b"", r'needs \{"confirm": true\}'),
        ("arm", b"{}", r"confirm.*Field required"),
        ("arm", b'{"confirm": 1}', r"confirm = 1"),
        ("arm", b'{"confirm": "true"}', r"confirm = 'true'"),
        ("arm", b'{"confirm": false}', r"confirm = False"),
        ("arm", b"true", r'must be \{"confirm": true\}'),
        ("reference", b'{"value": false}', r"value = False"),  # a bool is not a number
        ("reference", b"false", r"JSON object"),
        ("reference", b'{"value": "0.03"}', r"value = '0.03'"),  # no coercion from text
        ("reference", b'"0.03"', r"JSON object"),
        ("reference", b"[" * 5000 + b"]" * 5000, r"allowed size \[0, 1024\] bytes"),
        ("reference", b"[" * 500 + b"]" * 500, r"JSON object"),
        ("reference", b'{"value": 0.03, "extra": 1}', r"extra.*Extra inputs"),
        ("reference", b"\xff\xfe", r"not UTF-8"),
        ("reference", b'{"value": Infinity}', r"out of range"),
        ("stop", b'{"reason": 5}', r"reason = 5"),
    ],
)
def test_commands_are_strictly_typed_and_size_limited(kind, payload, match):
    with pytest.raises(ValueError, match=match):
        validate_command(kind, payload, 0.0, 0.06)


class _FakeZBytes:
    """Counts copies: an oversized payload must be refused by its length alone."""

    def __init__(self, n):
        self.n = n
        self.copied = 0

    def __len__(self):
        return self.n

    def to_bytes(self):
        self.copied += 1
        return b"x" * self.n


def _telemetry(commands_enabled=True):
    from orca_ctrl.config import TelemetryConfig
    from orca_ctrl.loop import EventBus, RecordRing
    from orca_ctrl.runtime.telemetry import Telemetry

    bus = EventBus()
    log_q = bus.subscribe()
    clock = {"t": 0.0}
    tel = Telemetry(
        TelemetryConfig(commands_enabled=commands_enabled),
        "sim",
        RecordRing(64),
        bus.subscribe(),
        deque(maxlen=64),
        dict,
        "{}",
        False,
        emit=bus.emit,
        clock=lambda: clock["t"],
    )
    return tel, log_q, clock


def test_every_rejection_reaches_the_event_bus_with_its_reason_and_floods_are_counted():
    from orca_ctrl.runtime.telemetry import COMMAND_BURST, REJECTION_EVENTS_PER_S

    tel, log_q, clock = _telemetry()
    big = _FakeZBytes(32 << 20)
    assert tel.handle_command("reference", big) is None and big.copied == 0
    assert tel.handle_command("reference", b'{"value": false}') is None
    assert tel.handle_command("reference", b'{"value": 0.02}') == {"kind": "reference", "value": 0.02}
    evs = [e for e in log_q if e["kind"] == "command_rejected"]
    assert [("1024" in e["reason"], "value = False" in e["reason"]) for e in evs] == [(True, False), (False, True)]
    # a flood within one second: every rejection counted, the events bounded
    for _ in range(200):
        tel.handle_command("arm", b"{}")
    clock["t"] = 1.5
    tel._flush_suppressed()
    evs = [e for e in log_q if e["kind"] == "command_rejected"]
    assert tel.rejected == 202
    assert len(evs) <= REJECTION_EVENTS_PER_S + 3
    assert sum(e.get("count", 1) for e in evs) == 202
    # the rate limit: a burst is accepted, the rest of it rejected with the reason
    clock["t"] = 10.0
    got = [tel.handle_command("reference", b"0.02") for _ in range(COMMAND_BURST + 5)]
    assert sum(g is not None for g in got) == COMMAND_BURST
    clock["t"] = 12.0
    tel._flush_suppressed()
    reasons = " ".join(e["reason"] for e in log_q if e["kind"] == "command_rejected")
    assert "rate limit" in reasons


def test_stop_is_never_rate_limited_and_junk_takes_no_allowance():
    from orca_ctrl.runtime.telemetry import COMMAND_BURST

    tel, log_q, clock = _telemetry()
    clock["t"] = 5.0
    # far beyond the burst, within one instant: every stop is accepted
    assert all(
        tel.handle_command("stop", b"") == {"kind": "stop", "reason": "remote stop"} for _ in range(10 * COMMAND_BURST)
    )
    # a flood of invalid commands uses none of the allowance of the valid ones
    for _ in range(10 * COMMAND_BURST):
        assert tel.handle_command("reference", b'{"value": false}') is None
        assert tel.handle_command("arm", b"{}") is None
    assert all(tel.handle_command("reference", b"0.02") is not None for _ in range(COMMAND_BURST))
    assert tel.handle_command("reference", b"0.02") is None  # the burst is spent now
    assert tel.handle_command("arm", b'{"confirm": true}') == {"kind": "arm"}
    assert tel.handle_command("stop", b"") is not None
    assert tel.accepted == 10 * COMMAND_BURST + COMMAND_BURST + 2


def test_disabled_commands_are_rejected_on_the_bus_too():
    tel, log_q, _ = _telemetry(commands_enabled=False)
    assert tel.handle_command("stop", b"") is None
    assert [e["reason"] for e in log_q if e["kind"] == "command_rejected"] == [
        "commands are disabled (telemetry.commands_enabled = false)"
    ]


def test_slow_subscriber_never_delays_the_loop():
    port = free_port()
    cfg = cfg_for(port)
    sub = {}

    def start_sub():
        sub["p"] = subprocess.Popen(
            [sys.executable, "-c", SLOW_SUBSCRIBER, str(port), "0.05", "4"], cwd=ROOT, stdout=subprocess.PIPE, text=True
        )

    # the service outlasts the subscriber's 4 s by as long as a loaded host may take to start it
    th, box = service_thread(cfg, duration_s=8.0)
    start_sub()
    th.join(60)
    out, _ = sub["p"].communicate(timeout=30)
    received = json.loads(out.splitlines()[-1])["received"]
    s = box["summary"]
    assert s["ticks"] + s["skipped_ticks"] == 1600  # every slot ran or was skipped after a host stall
    # the subscriber took a fraction of what was published (it sleeps 50 ms per sample) ...
    assert 0 < received < 0.5 * s["published"]
    # ... but every tick was either published or counted as dropped, and the loop kept its pace
    assert s["published"] + s["dropped_telemetry"] == s["ticks"]
    # A blocking publish would cost a deadline per sample (50 ms each); host stalls on a loaded
    # 2-core machine cost a few.  The loop-quality figures live in `orca-ctrl bench loop`.
    assert s["missed_deadlines"] <= 0.25 * s["ticks"]  # a blocking publish would miss nearly every one


def test_a_publisher_that_cannot_keep_up_drops_oldest_and_counts():
    # fast pace produces ticks far faster than anyone can publish them: the bounded queue
    # (8 records) overflows, the loop does not wait, drops are counted.
    port = free_port()
    cfg = cfg_for(port, telemetry={"queue_size": 8}, loop={"pace": "fast"})
    th, box = service_thread(cfg, duration_s=120.0)
    th.join(120)
    s = box["summary"]
    assert s["ticks"] == 24000
    assert s["dropped_telemetry"] > 0
    assert s["published"] + s["dropped_telemetry"] == s["ticks"]


def test_a_zenoh_config_file_gets_the_rx_bound_on_top(tmp_path):
    from orca_ctrl.runtime.telemetry import SESSION_RX_MAX_MESSAGE_BYTES, make_zenoh_config

    def bound(text):
        p = tmp_path / "z.json5"
        p.write_text(text)
        return json.loads(make_zenoh_config(config_file=str(p)).get_json("transport/link/rx/max_message_size"))

    assert bound('{mode: "peer"}') == SESSION_RX_MAX_MESSAGE_BYTES  # left out: bounded
    assert bound("{transport: {link: {rx: {max_message_size: 1073741824}}}}") == SESSION_RX_MAX_MESSAGE_BYTES
    assert bound("{transport: {link: {rx: {max_message_size: 4096}}}}") == 4096  # a tighter one is kept
    deploy = zenoh.Config.from_file(str(ROOT / "deploy" / "zenoh-remote.json5"))  # the file itself says so
    assert json.loads(deploy.get_json("transport/link/rx/max_message_size")) <= SESSION_RX_MAX_MESSAGE_BYTES


def test_oversized_payloads_through_the_session_never_become_commands():
    # The session bounds what it receives (transport/link/rx/max_message_size, 64 KiB) as a first
    # line only: zenoh drops some oversized messages and delivers others (measured here, 3 trials
    # each: 2 x 64 KiB never delivered, 8 x 64 KiB every time, 32 x 64 KiB once), and may drop the
    # link after one.  The guarantee is the command handler's: whatever arrives above 1024 bytes
    # is refused by its length, unread, and the command after it is taken.
    from orca_ctrl.runtime.telemetry import SESSION_RX_MAX_MESSAGE_BYTES, make_zenoh_config

    tel, log_q, _ = _telemetry()
    port = free_port()
    with zenoh.open(make_zenoh_config(f"tcp/127.0.0.1:{port}", rig_id="sim")) as svc:
        sub = svc.declare_subscriber("orca/sim/cmd/reference", zenoh.handlers.RingChannel(16))
        with zenoh.open(client_config(f"tcp/127.0.0.1:{port}")) as att:
            arrived, taken = [], []

            def received(marker):
                while (s := sub.try_recv()) is not None:
                    arrived.append(len(s.payload))
                    taken.append(tel.handle_command("reference", s.payload))
                return marker in arrived

            until(
                lambda: received(len(b"probe")),
                what="the route to the service",
                every=lambda: att.put("orca/sim/cmd/reference", b"probe"),
            )
            arrived.clear(), taken.clear(), log_q.clear()
            for n in (2, 8, 32):
                att.put("orca/sim/cmd/reference", b"x" * (n * SESSION_RX_MAX_MESSAGE_BYTES))
            small = b'{"value": 0.02}'
            # put again until it arrives: a link dropped after an oversized message reconnects
            until(
                lambda: received(len(small)),
                what="the small put after the oversized ones",
                every=lambda: att.put("orca/sim/cmd/reference", small),
            )
    big = [n for n in arrived if n > SESSION_RX_MAX_MESSAGE_BYTES]
    assert [t for t in taken if t is not None] and all(t == {"kind": "reference", "value": 0.02} for t in taken if t)
    assert sum(t is None for t in taken) == len(big)  # every oversized one that arrived: refused
    rejected = [e for e in log_q if e["kind"] == "command_rejected"]
    assert len(rejected) == len(big) and all("allowed size [0, 1024] bytes" in e["reason"] for e in rejected)
