"""The dashboard without a browser: the hub's throttling and fan-out, the web application
(page, static files, SSE stream, guarded commands) over real HTTP on loopback, the CLI's
bad input.  The browser end to end is in test_dashboard_browser.py."""
import asyncio
import json
import re
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from aiohttp.test_utils import TestClient, TestServer

from orca_ctrl.dashboard.hub import Hub
from orca_ctrl.dashboard.server import STATIC, make_app

ROOT = Path(__file__).resolve().parents[1]


def state(i, t=None):
    return {"tick": i, "t": i * 0.005 if t is None else t, "y": 0.01, "ref": 0.02, "_pub": None}


# --- hub ----------------------------------------------------------------------------------------
def test_hub_throttles_state_to_rate_keeps_the_newest_and_every_event():
    async def main():
        hub = Hub(rate_hz=20.0)
        c, _, _ = hub.attach()
        loop = asyncio.get_running_loop()
        got_states, got_events = [], []
        t0 = loop.time()
        for i in range(200):                      # 200 Hz for about a second
            hub.on_state(state(i))
            if i % 10 == 0:
                hub.on_event({"kind": "zone", "t": i * 0.005, "n": i})
            await asyncio.sleep(0.005)
            _, ev, st = c.take()
            got_events += ev
            got_states += st
        elapsed = loop.time() - t0
        await asyncio.sleep(0.1)                  # the pending sample goes out when its period is up
        _, ev, st = c.take()
        got_events += ev
        got_states += st
        return hub, elapsed, [json.loads(s) for s in got_states], [(n, json.loads(e)) for n, e in got_events]

    hub, elapsed, states, events = asyncio.run(main())
    assert hub.states_in == 200
    expected = elapsed * 20.0
    assert expected - 3 <= len(states) <= expected + 2, (len(states), elapsed)
    assert states[-1]["tick"] == 199                          # the newest is never held back
    ticks = [s["tick"] for s in states]
    assert ticks == sorted(ticks) and len(set(ticks)) == len(ticks)
    assert [n for n, _ in events] == list(range(1, 21))        # all 20 events, numbered in order
    assert [e["n"] for _, e in events] == list(range(0, 200, 10))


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
    assert len(c.events) == 15 and c.overflow is True      # to be closed; it reconnects ...
    _, events, _ = hub.attach(last_event_id=3)            # ... with Last-Event-ID: 3
    assert [seq for seq, _ in events] == list(range(4, 16))
    assert [json.loads(t)["n"] for _, t in events] == list(range(3, 15))


def test_history_keeps_the_window_and_restarts_with_the_service():
    async def main():
        hub = Hub(rate_hz=200.0, window_s=1.0)
        for i in range(31):                        # t = 0 .. 3 s in steps of 0.1 s
            hub.on_state(state(i, t=i * 0.1))
            await asyncio.sleep(0.006)
        kept = [json.loads(t)["t"] for _, t in hub.history]
        hub.on_state(state(0, t=0.0))              # a new service run begins at t = 0
        await asyncio.sleep(0.01)
        return kept, [json.loads(t)["t"] for _, t in hub.history]

    kept, after = asyncio.run(main())
    assert kept[0] == pytest.approx(2.0) and kept[-1] == pytest.approx(3.0) and len(kept) == 11
    assert after == [0.0]


def test_hub_rejects_rates_and_windows_out_of_range():
    for kw, field in (({"rate_hz": 0.5}, "rate_hz"), ({"rate_hz": 201.0}, "rate_hz"), ({"window_s": 0.0}, "window_s")):
        with pytest.raises(ValueError, match=field):
            Hub(**kw)
    Hub(rate_hz=1.0, window_s=1.0)
    Hub(rate_hz=200.0, window_s=3600.0)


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
        assert "fetch(\"http" not in text and "EventSource(\"http" not in text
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
    assert snap[0] == {"retry": "1000"}                    # the browser reconnects after 1 s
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
        for i in range(10):                        # faster than this client's writer runs
            hub.on_event({"kind": "zone", "n": i})
        rest = b""
        while chunk := await asyncio.wait_for(resp.content.readany(), 5):
            rest += chunk                          # the server ends the stream ...
        resp2 = await client.get("/api/stream", headers={"Last-Event-ID": "0"})
        again = await _read_sse(resp2, lambda ms: any(m.get("event") == "history" for m in ms))
        resp2.close()
        for i in range(5):                         # the next writes find the browser gone
            hub.on_state(state(100 + i, t=1.0 + i))
            await asyncio.sleep(0.1)
        return rest, again, len(hub.clients)

    rest, again, clients = with_client(go, hub=hub)
    assert b"event: event" not in rest                   # ... without writing the backlog
    assert [json.loads(m["data"])["n"] for m in again if m.get("event") == "event"] == list(range(10))
    assert clients == 0


def _post(kind, body, content_type="application/json", origin=None):
    async def go(client, hub, bridge):
        headers = {"Content-Type": content_type}
        if origin is not None:
            headers["Origin"] = origin
        r = await client.post(f"/api/cmd/{kind}", data=body, headers=headers)
        return r.status, await r.json(), bridge.sent

    return go


@pytest.mark.parametrize("controls,bridge,req,status,needle", [
    (False, FakeBridge(), _post("arm", "{}"), 403, "--controls"),
    (True, FakeBridge(), _post("launch", "{}"), 404, "allowed one of"),
    (True, FakeBridge(), _post("arm", "{}", content_type="text/plain"), 415, "application/json"),
    (True, FakeBridge(), _post("arm", "{}", origin="http://evil.example"), 403, "Origin"),
    (True, FakeBridge(alive=False), _post("arm", "{}"), 409, "not alive"),
    (True, FakeBridge(commands_enabled=False), _post("arm", "{}"), 409, "commands_enabled = false"),
    (True, FakeBridge(), _post("reference", json.dumps({"value": 0.5})), 422, "out of range [0.0, 0.06]"),
    (True, FakeBridge(), _post("reference", json.dumps({"value": 0.06000000000000001})), 422, "out of range"),
    (True, FakeBridge(), _post("reference", json.dumps({"valu": 0.02})), 422, "valu"),
    (True, FakeBridge(), _post("arm", json.dumps({"confirm": False})), 422, "confirm"),
    (True, FakeBridge(), _post("arm", "{}"), 422, "confirm"),
])
def test_commands_refused_unless_controls_on_service_accepting_and_valid(controls, bridge, req, status, needle):
    code, body, sent = with_client(req, bridge=bridge, controls=controls)
    assert code == status and needle in body["error"], body
    assert sent == []                               # nothing reached zenoh


@pytest.mark.parametrize("kind,body,payload", [
    ("reference", json.dumps({"value": 0.06}), {"value": 0.06}),      # the limit itself is allowed
    ("reference", "0.0", {"value": 0.0}),
    ("arm", json.dumps({"confirm": True}), {"confirm": True}),
    ("stop", json.dumps({"reason": "operator"}), {"reason": "operator"}),
])
def test_valid_commands_are_put_on_the_service_keys(kind, body, payload):
    code, resp, sent = with_client(_post(kind, body), controls=True)
    assert code == 202 and resp == {"sent": f"orca/sim/cmd/{kind}", "payload": payload}
    assert sent == [(kind, payload)]


# --- CLI ------------------------------------------------------------------------------------------
def cli(*args, timeout=60):
    return subprocess.run([sys.executable, "-m", "orca_ctrl", *args], check=False, capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)


def test_dashboard_cli_bad_input_names_the_option_and_range():
    for args, needle in ((["--port", "65536"], "--port = 65536: allowed range [0, 65535]"),
                         (["--rate-hz", "0.5"], "--rate-hz = 0.5: allowed range [1, 200]"),
                         (["--window-s", "4000"], "--window-s = 4000.0: allowed range [1, 3600]"),
                         (["--rig", "a/b"], "--rig = 'a/b'")):
        r = cli("dashboard", *args)
        assert r.returncode == 2 and needle in r.stderr, (args, r.stderr)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]                   # bound, not listening: nothing to connect to
        r = cli("dashboard", "--connect", f"tcp/127.0.0.1:{port}", "--port", "0")
    assert r.returncode == 2 and f"--connect = 'tcp/127.0.0.1:{port}'" in r.stderr


# --- docs ---------------------------------------------------------------------------------------
def test_docs_quote_the_published_probe_figures_and_screenshot():
    from orca_ctrl.dashboard.probe import BENCH_KEYS, PROBE_KEYS, docs_tables

    figs = json.loads((ROOT / "docs" / "dashboard.json").read_text(encoding="utf-8"))
    doc = (ROOT / "docs" / "dashboard.md").read_text(encoding="utf-8")
    p = figs["probe"]
    assert set(PROBE_KEYS) <= set(p)
    assert docs_tables(figs) in doc                            # the tables are the JSON's, verbatim
    assert figs["command"].split()[:3] == ["python", "-m", "orca_ctrl.dashboard.probe"]
    assert " ".join(figs["command"].split()[3:]) in " ".join(doc.split())   # the command that made them
    # what the published run showed (the targets)
    assert 0.0 < p["latency_ms_p95"] < 200.0 and p["events_missing"] == [] and p["fault_shown_s_max"] < 1.0
    runs = figs["bench_loop"]["runs"]
    assert [r["attached"] for r in runs] == [False, True] * figs["bench_loop"]["repeats"]
    for r in runs:
        assert set(BENCH_KEYS) <= set(r)
        if r["attached"]:
            assert r["dashboard_states_rx"] > 0.5 * r["published"] and r["page_points"] > 0
    png = ROOT / "docs" / "dashboard.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 30_000
    assert "](dashboard.png)" in doc
