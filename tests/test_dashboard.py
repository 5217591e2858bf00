"""The dashboard without a browser: the hub's throttling and fan-out, the web application
(page, static files, SSE stream, guarded commands) over real HTTP on loopback, the CLI's
bad input.  The browser end to end is in test_dashboard_browser.py."""

import asyncio
import json
import re
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from aiohttp.test_utils import TestClient, TestServer

from orca_ctrl.dashboard.hub import Hub
from orca_ctrl.dashboard.server import STATIC, make_app

ROOT = Path(__file__).resolve().parents[1]


def state(i, t=None):
    return {"tick": i, "t": i * 0.005 if t is None else t, "y": 0.01, "ref": 0.02, "_pub": None}


# --- hub ----------------------------------------------------------------------------------------
class FakeTimer:
    """The hub's clock and timer without the asyncio loop: time moves only by ``advance``,
    which runs what fell due in order (times in binary fractions: the counts are exact)."""

    def __init__(self):
        self.now = 0.0
        self.due: list[list] = []  # [when, fn, cancelled]

    def time(self):
        return self.now

    def call_at(self, when, fn):
        entry = [when, fn, False]
        self.due.append(entry)

        class Handle:
            def cancel(self_inner):
                entry[2] = True

        return Handle()

    def advance(self, dt):
        t_end = self.now + dt
        while True:
            ready = sorted((e for e in self.due if not e[2] and e[0] <= t_end), key=lambda e: e[0])
            if not ready:
                break
            e = ready[0]
            self.due.remove(e)
            self.now = max(self.now, e[0])
            e[1]()
        self.now = t_end


def fake_hub(**kw):
    clock = FakeTimer()
    return Hub(clock=clock.time, call_at=clock.call_at, **kw), clock


def test_hub_throttles_state_to_rate_keeps_the_newest_and_every_event():
    hub, clock = fake_hub(rate_hz=16.0)
    c, _, _ = hub.attach()
    dt = 1.0 / 256  # 256 Hz input for exactly one second
    for i in range(256):
        hub.on_state(state(i))
        if i % 16 == 0:
            hub.on_event({"kind": "zone", "t": i * dt, "n": i})
        clock.advance(dt)
    _, events, states = c.take()
    states = [json.loads(s) for s in states]
    # the first at once; then, every period, the newest input when the period is up (the
    # timer fires before the input of the same instant): 15, 31, ..., 255 at t = 1 s
    assert [s["tick"] for s in states] == [0, *range(15, 256, 16)]
    assert [s["_out"] for s in states] == [k / 16 for k in range(17)]
    assert hub.states_in == 256 and hub.states_out == 17
    assert [n for n, _ in events] == list(range(1, 17))  # every event, numbered
    assert [json.loads(e)["n"] for _, e in events] == list(range(0, 256, 16))
    # input slower than the rate: each sample goes out at once, none waits
    hub, clock = fake_hub(rate_hz=16.0)
    c, _, _ = hub.attach()
    for i in range(5):
        hub.on_state(state(i))
        assert [json.loads(s)["_out"] for s in c.take()[2]] == [i / 8]
        clock.advance(1 / 8)
    assert clock.due == []
    # a burst inside one period: one out at once, the newest of the rest one period later
    hub, clock = fake_hub(rate_hz=16.0)
    c, _, _ = hub.attach()
    for i in range(10):
        hub.on_state(state(i))
    assert [json.loads(s)["tick"] for s in c.take()[2]] == [0]
    clock.advance(1 / 16 - 1 / 1024)
    assert c.take()[2] == []
    clock.advance(1 / 1024)
    assert [json.loads(s)["tick"] for s in c.take()[2]] == [9]


def test_hub_on_the_asyncio_loop_spaces_states_a_period_apart():
    async def main():
        hub = Hub(rate_hz=50.0)
        c, _, _ = hub.attach()
        for i in range(60):
            hub.on_state(state(i))
            await asyncio.sleep(0.002)
        await asyncio.sleep(0.05)
        return [json.loads(s) for s in c.take()[2]]

    states = asyncio.run(main())
    outs = [s["_out"] for s in states]
    assert len(states) >= 2 and states[-1]["tick"] == 59
    assert min(np.diff(outs)) >= 1 / 50.0 - 1e-6


def test_a_slow_client_loses_old_states_never_events_and_resumes_from_the_log():
    async def main():
        hub = Hub(rate_hz=200.0, client_backlog=10, client_states=5)
        c, _, _ = hub.attach()
        for i in range(40):
            hub.on_state(state(i))
            await asyncio.sleep(0.006)
        for i in range(15):
            hub.on_event({"kind": "zone", "n": i})
        return hub, c

    hub, c = asyncio.run(main())
    assert len(c.states) == 5 and c.states_lost == hub.states_out - 5 > 0
    assert json.loads(c.states[-1])["tick"] == 39
    assert len(c.events) == 15 and c.overflow is True  # to be closed; it reconnects ...
    _, events, _ = hub.attach(last_event_id=3)  # ... with Last-Event-ID: 3
    assert [seq for seq, _ in events] == list(range(4, 16))
    assert [json.loads(t)["n"] for _, t in events] == list(range(3, 15))


def test_history_keeps_the_window_and_restarts_with_the_service():
    async def main():
        hub = Hub(rate_hz=200.0, window_s=1.0)
        for i in range(31):  # t = 0 .. 3 s in steps of 0.1 s
            hub.on_state(state(i, t=i * 0.1))
            await asyncio.sleep(0.006)
        kept = [json.loads(t)["t"] for _, t in hub.history]
        hub.on_state(state(0, t=0.0))  # a new service run begins at t = 0
        await asyncio.sleep(0.01)
        return kept, [json.loads(t)["t"] for _, t in hub.history]

    kept, after = asyncio.run(main())
    assert kept[0] == pytest.approx(2.0) and kept[-1] == pytest.approx(3.0) and len(kept) == 11
    assert after == [0.0]


@pytest.mark.parametrize("field,lo,hi", [("rate_hz", 1.0, 200.0), ("window_s", 1.0, 3600.0)])
def test_hub_rate_and_window_limits_at_just_inside_and_just_outside(field, lo, hi):
    for ok in (lo, np.nextafter(lo, np.inf), np.nextafter(hi, -np.inf), hi):
        Hub(**{field: float(ok)})
    for bad in (np.nextafter(lo, -np.inf), np.nextafter(hi, np.inf), float("nan")):
        with pytest.raises(ValueError, match=f"{field} = .*allowed range"):
            Hub(**{field: float(bad)})


def test_hub_keeps_max_events_and_counts_what_it_let_go():
    for ok in (1, 2, 10_000_000):
        assert Hub(max_events=ok).max_events == ok
    for bad in (0, 10_000_001, 2.5, True):
        with pytest.raises(ValueError, match="max_events"):
            Hub(max_events=bad)
    hub, _ = fake_hub(max_events=3)
    for i in range(5):
        hub.on_event({"kind": "zone", "n": i})
    assert [seq for seq, _ in hub.event_log] == [3, 4, 5]
    assert hub.stats()["events_dropped_from_log"] == 2 and hub.stats()["max_events"] == 3
    _, events, _ = hub.attach(last_event_id=0)  # a page back after 5 events gets the last 3
    assert [seq for seq, _ in events] == [3, 4, 5]


# --- the web application -----------------------------------------------------------------------
class FakeBridge:
    """The zenoh side replaced: what the app reads of it, and the commands it would put."""

    def __init__(self, alive=True, commands_enabled=True):
        self.rig = "sim"
        self.alive = {"sim": alive}
        self.last_status = {"commands_enabled": commands_enabled}
        self.config = {"telemetry": {"ref_min": 0.0, "ref_max": 0.06}}
        self.sent = []

    async def send_command(self, kind, payload):
        self.sent.append((kind, json.loads(payload)))
        return f"orca/{self.rig}/cmd/{kind}"

    def stats(self):
        return {"rig": self.rig}


def with_client(coro_fn, hub=None, bridge=None, controls=False):
    async def main():
        h = hub or Hub()
        b = bridge or FakeBridge()
        async with TestClient(TestServer(make_app(h, b, controls=controls))) as client:
            return await coro_fn(client, h, b)

    return asyncio.run(main())


def test_the_page_and_its_chart_library_are_served_from_the_package_with_no_outside_url():
    async def go(client, hub, bridge):
        page = await (await client.get("/")).text()
        js = await (await client.get("/static/dashboard.js")).text()
        lib = await client.get("/static/vendor/uPlot.iife.min.js")
        return page, js, lib.status, await lib.text()

    page, js, status, lib = with_client(go)
    assert '<script src="/static/vendor/uPlot.iife.min.js">' in page
    # nothing fetched from elsewhere (a lab PC may be offline)
    for text in (page, js):
        assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", text)
        assert 'fetch("http' not in text and 'EventSource("http' not in text
    assert status == 200 and lib.startswith("/*! https://github.com/leeoniya/uPlot (v1.6.32) */")
    licence = (STATIC / "vendor" / "uPlot.LICENSE").read_text()
    assert "MIT License" in licence and "Leon Sorokin" in licence


async def _read_sse(resp, until, timeout=5.0):
    """Parse SSE messages until ``until(messages)`` is true."""
    msgs, buf = [], ""
    loop = asyncio.get_running_loop()
    t_end = loop.time() + timeout
    while not until(msgs):
        chunk = await asyncio.wait_for(resp.content.readany(), max(0.01, t_end - loop.time()))
        buf += chunk.decode()
        while "\n\n" in buf:
            block, buf = buf.split("\n\n", 1)
            m = {}
            for line in block.splitlines():
                if line.startswith(":"):
                    continue
                k, _, v = line.partition(": ")
                m[k] = v
            if m:
                msgs.append(m)
    return msgs


def test_sse_stream_snapshot_live_state_and_resume_after_last_event_id():
    hub = Hub(rate_hz=100.0)

    async def go(client, hub, bridge):
        hub.set_info("alive", {"rig": "sim", "alive": True})
        hub.on_event({"kind": "started", "t": 0.0})
        hub.on_event({"kind": "zone", "t": 0.4, "zone": 2})
        hub.on_state(state(1))
        resp = await client.get("/api/stream")
        snap = await _read_sse(resp, lambda ms: any(m.get("event") == "history" for m in ms))
        hub.on_state(state(5))
        live = await _read_sse(resp, lambda ms: any(m.get("event") == "state" for m in ms))
        resp.close()
        resp2 = await client.get("/api/stream", headers={"Last-Event-ID": "1"})
        resumed = await _read_sse(resp2, lambda ms: any(m.get("event") == "history" for m in ms))
        resp2.close()
        bad = await client.get("/api/stream", headers={"Last-Event-ID": "x"})
        return snap, live, resumed, bad.status

    snap, live, resumed, bad = with_client(go, hub=hub)
    assert snap[0] == {"retry": "1000"}  # the browser reconnects after 1 s
    snap = snap[1:]
    names = [m["event"] for m in snap]
    assert names[0] == "hello" and "alive" in names and names[-1] == "history"
    hello = json.loads(snap[0]["data"])
    assert hello["controls"] is False and hello["rate_hz"] == 100.0 and "5'" in hello["zone_names"]
    evs = [m for m in snap if m["event"] == "event"]
    assert [m["id"] for m in evs] == ["1", "2"] and json.loads(evs[1]["data"])["zone"] == 2
    assert [s["tick"] for s in json.loads(snap[-1]["data"])] == [1]
    st = next(m for m in live if m["event"] == "state")
    assert [s["tick"] for s in json.loads(st["data"])] == [5]
    assert [m["id"] for m in resumed if m.get("event") == "event"] == ["2"]
    assert bad == 400


def test_a_client_far_behind_is_closed_and_gets_every_event_on_reconnect():
    hub = Hub(client_backlog=3)

    async def go(client, hub, bridge):
        resp = await client.get("/api/stream")
        await _read_sse(resp, lambda ms: any(m.get("event") == "history" for m in ms))
        for i in range(10):  # faster than this client's writer runs
            hub.on_event({"kind": "zone", "n": i})
        rest = b""
        while chunk := await asyncio.wait_for(resp.content.readany(), 5):
            rest += chunk  # the server ends the stream ...
        resp2 = await client.get("/api/stream", headers={"Last-Event-ID": "0"})
        again = await _read_sse(resp2, lambda ms: any(m.get("event") == "history" for m in ms))
        resp2.close()
        for i in range(5):  # the next writes find the browser gone
            hub.on_state(state(100 + i, t=1.0 + i))
            await asyncio.sleep(0.1)
        return rest, again, len(hub.clients)

    rest, again, clients = with_client(go, hub=hub)
    assert b"event: event" not in rest  # ... without writing the backlog
    assert [json.loads(m["data"])["n"] for m in again if m.get("event") == "event"] == list(range(10))
    assert clients == 0


SAME_ORIGIN = object()


def _post(kind, body, content_type="application/json", origin=SAME_ORIGIN):
    async def go(client, hub, bridge):
        headers = {"Content-Type": content_type}
        if origin is SAME_ORIGIN:  # what a browser sends from the dashboard's page
            headers["Origin"] = f"http://{client.server.host}:{client.server.port}"
        elif origin is not None:
            headers["Origin"] = origin
        r = await client.post(f"/api/cmd/{kind}", data=body, headers=headers)
        return r.status, await r.json(), bridge.sent

    return go


@pytest.mark.parametrize(
    "controls,bridge,req,status,needle",
    [
        (False, FakeBridge(), _post("arm", "{}"), 403, "--controls"),
        (True, FakeBridge(), _post("launch", "{}"), 404, "allowed one of"),
        (True, FakeBridge(), _post("arm", "{}", content_type="text/plain"), 415, "application/json"),
        (True, FakeBridge(), _post("arm", "{}", origin="http://evil.example"), 403, "Origin"),
        (True, FakeBridge(), _post("stop", "{}", origin=None), 403, "Origin header missing"),
        (True, FakeBridge(), _post("stop", "{}", origin="null"), 403, "Origin"),
        (True, FakeBridge(alive=False), _post("arm", "{}"), 409, "not alive"),
        (True, FakeBridge(commands_enabled=False), _post("arm", "{}"), 409, "commands_enabled = false"),
        (True, FakeBridge(), _post("reference", json.dumps({"value": 0.5})), 422, "out of range [0.0, 0.06]"),
        (True, FakeBridge(), _post("reference", json.dumps({"value": 0.06000000000000001})), 422, "out of range"),
        (True, FakeBridge(), _post("reference", json.dumps({"valu": 0.02})), 422, "valu"),
        (True, FakeBridge(), _post("arm", json.dumps({"confirm": False})), 422, "confirm"),
        (True, FakeBridge(), _post("arm", "{}"), 422, "confirm"),
    ],
)
def test_commands_refused_unless_controls_on_service_accepting_and_valid(controls, bridge, req, status, needle):
    code, body, sent = with_client(req, bridge=bridge, controls=controls)
    assert code == status and needle in body["error"], body
    assert sent == []  # nothing reached zenoh


@pytest.mark.parametrize(
    "kind,body,payload",
    [
        ("reference", json.dumps({"value": 0.06}), {"value": 0.06}),  # the limit itself is allowed
        ("reference", "0.0", {"value": 0.0}),
        ("arm", json.dumps({"confirm": True}), {"confirm": True}),
        ("stop", json.dumps({"reason": "operator"}), {"reason": "operator"}),
    ],
)
def test_valid_commands_are_put_on_the_service_keys(kind, body, payload):
    code, resp, sent = with_client(_post(kind, body), controls=True)
    assert code == 202 and resp == {"sent": f"orca/sim/cmd/{kind}", "payload": payload}
    assert sent == [(kind, payload)]


# --- CLI ------------------------------------------------------------------------------------------
def cli(*args, timeout=60):
    return subprocess.run(
        [sys.executable, "-m", "orca_ctrl", *args],
        check=False,
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
    )


def _opts(**kw):
    base = {
        "port": 8080,
        "host": "127.0.0.1",
        "rig": None,
        "controls": False,
        "rate_hz": 30.0,
        "window_s": 60.0,
        "wait_s": 30.0,
        "max_events": 10000,
        "allow_remote_controls": False,
    }
    return {**base, **kw}


def _edges(lo, hi):
    """(allowed, refused) values at a float range's limits: at, just inside, just outside."""
    ok = [lo, np.nextafter(lo, np.inf), np.nextafter(hi, -np.inf), hi]
    return [float(v) for v in ok], [float(np.nextafter(lo, -np.inf)), float(np.nextafter(hi, np.inf)), float("nan")]


@pytest.mark.parametrize(
    "option,field,allowed,refused",
    [
        ("--port", "port", [0, 1, 65534, 65535], [-1, 65536]),
        ("--max-events", "max_events", [1, 2, 9_999_999, 10_000_000], [0, 10_000_001]),
        ("--rate-hz", "rate_hz", *_edges(1.0, 200.0)),
        ("--window-s", "window_s", *_edges(1.0, 3600.0)),
        ("--wait-s", "wait_s", *_edges(0.0, 86400.0)),
    ],
)
def test_dashboard_option_limits_at_just_inside_and_just_outside(option, field, allowed, refused):
    from orca_ctrl.cli.dashboard import option_error

    for v in allowed:
        assert option_error(**_opts(**{field: v})) is None, (field, v)
    for v in refused:
        why = option_error(**_opts(**{field: v}))
        assert why is not None and why.startswith(f"{option} = {v}: allowed range ["), (field, v, why)


@pytest.mark.parametrize(
    "host,allow,refused",
    [
        ("127.0.0.1", False, False),
        ("127.1.2.3", False, False),
        ("::1", False, False),
        ("localhost", False, False),
        ("0.0.0.0", False, True),
        ("::", False, True),
        ("192.168.1.20", False, True),
        ("rig-pc.lab", False, True),
        ("0.0.0.0", True, False),
    ],
)
def test_controls_beyond_loopback_need_allow_remote_controls(host, allow, refused):
    from orca_ctrl.cli.dashboard import option_error

    why = option_error(**_opts(host=host, controls=True, allow_remote_controls=allow))
    assert (why is not None) == refused, why
    if refused:
        assert why.startswith(f"--host = {host!r}") and "--allow-remote-controls" in why
    assert option_error(**_opts(host=host)) is None  # without controls any host is fine


def test_dashboard_cli_bad_input_names_the_option_and_range():
    for args, needle in (
        (["--port", "65536"], "--port = 65536: allowed range [0, 65535]"),
        (["--rate-hz", "0.5"], "--rate-hz = 0.5: allowed range [1, 200]"),
        (["--window-s", "4000"], "--window-s = 4000.0: allowed range [1, 3600]"),
        (["--rig", "a/b"], "--rig = 'a/b'"),
        (["--host", "0.0.0.0", "--controls"], "--host = '0.0.0.0'"),
    ):
        r = cli("dashboard", *args)
        assert r.returncode == 2 and needle in r.stderr, (args, r.stderr)


def test_dashboard_waits_for_the_service_then_gives_up_naming_connect_and_wait():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # bound, not listening: nothing to connect to
        t0 = time.monotonic()
        r = cli("dashboard", "--connect", f"tcp/127.0.0.1:{port}", "--port", "0", "--wait-s", "1.5")
        elapsed = time.monotonic() - t0
    assert r.returncode == 2, r.stderr
    assert f"--connect = 'tcp/127.0.0.1:{port}'" in r.stderr and "--wait-s = 1.5 s" in r.stderr
    attempts = int(re.search(r"\((\d+) attempts", r.stderr).group(1))
    assert attempts >= 2 and elapsed >= 1.5  # it retried for the wait, then gave up
    assert "dashboard: serving http://127.0.0.1:" in r.stderr  # the page was up meanwhile


# --- docs ---------------------------------------------------------------------------------------
def test_docs_quote_the_published_probe_figures_and_screenshot():
    from orca_ctrl.dashboard.probe import BENCH_KEYS, PROBE_KEYS, docs_tables

    figs = json.loads((ROOT / "docs" / "dashboard.json").read_text(encoding="utf-8"))
    doc = (ROOT / "docs" / "dashboard.md").read_text(encoding="utf-8")
    p = figs["probe"]
    assert set(PROBE_KEYS) <= set(p)
    assert docs_tables(figs) in doc  # the tables are the JSON's, verbatim
    assert figs["command"].split()[:3] == ["python", "-m", "orca_ctrl.dashboard.probe"]
    assert " ".join(figs["command"].split()[3:]) in " ".join(doc.split())  # the command that made them
    # what the published run showed (the targets)
    assert 0.0 < p["latency_ms_p95"] < 200.0 and p["events_missing"] == [] and p["fault_shown_s_max"] < 1.0
    assert p["point_spacing_ms_min"] >= 1000.0 / p["rate_hz"] - 1e-3 and all(n > 0 for n in p["points_new_in_1s"])
    assert p["service"]["faults"][0]["fault"] == "overtemp_T1" and p["fault_trigger"]["command"] == "reference"
    runs = figs["bench_loop"]["runs"]
    assert [r["attached"] for r in runs] == [False, True] * figs["bench_loop"]["repeats"]
    for r in runs:
        assert set(BENCH_KEYS) <= set(r)
        if r["attached"]:
            assert r["dashboard_states_rx"] > 0.5 * r["published"] and r["page_points"] > 0
    png = ROOT / "docs" / "dashboard.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 30_000
    assert "](dashboard.png)" in doc
