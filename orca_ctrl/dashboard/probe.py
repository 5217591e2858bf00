"""The dashboard end to end in a real headless browser, and ``bench loop`` with it attached.

``run_probe`` starts ``orca-ctrl dashboard``, headless Chromium (Debian's ``chromium``,
driven by Playwright) with several pages on it, then ``orca-ctrl run`` on the sim rig (a
zenoh JSON5 file with ``timestamping`` on, so every sample carries its publish time); it
measures what the page sees: new points and their spacing, publish-to-page latency, how
long a fault the service raises (after the pages are live) takes to show, whether every
logged event reached every page.  The browser test asserts on it; ``python -m orca_ctrl.dashboard.probe`` writes
the figures (and the screenshot) published in docs/dashboard.md.

``bench_attached`` runs ``orca-ctrl bench loop --json`` without and with a dashboard
(and a browser page) attached, alternately.  The bench listens on a free port it does
not print, so the port is read from the bench process's listening sockets.

Everything stays on loopback; every wait is bounded.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

BROWSER_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
CHROMIUM_PATHS = ("/usr/bin/chromium", "/usr/bin/chromium-browser")
ROOT = Path(__file__).resolve().parents[2]

PROBE_KEYS = (
    "pages",
    "rate_hz",
    "points_per_page",
    "points_new_in_1s",
    "points_window_s",
    "point_spacing_ms_min",
    "latency_ms_p50",
    "latency_ms_p95",
    "latency_ms_max",
    "latency_samples",
    "rx_latency_ms_p95",
    "zenoh_hop_ms_p50",
    "zenoh_hop_ms_p95",
    "fault_trigger",
    "fault_shown_s",
    "fault_shown_s_max",
    "fault_raised_to_shown_s",
    "events_logged_after_attach",
    "events_missing",
    "hub",
    "bridge",
    "service",
    "screenshot",
    "command",
    "dashboard_waited",
)


def chromium_path() -> str | None:
    env = os.environ.get("ORCA_CHROMIUM")
    if env:
        return env if os.path.exists(env) else None
    for p in CHROMIUM_PATHS:
        if os.path.exists(p):
            return p
    return shutil.which("chromium")


def browser_missing() -> str | None:
    """Why no browser test can run here (None: it can)."""
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "the playwright Python package is not installed (pip install -e '.[test]')"
    if chromium_path() is None:
        return "no Chromium: install Debian's package (apt-get install -y chromium)"
    return None


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class _Stderr:
    """Collects a child's stderr lines in a thread (a full pipe would stall the child)."""

    def __init__(self, proc: subprocess.Popen):
        self.lines: list[tuple[float, str]] = []
        self._t = threading.Thread(target=self._read, args=(proc,), daemon=True)
        self._t.start()

    def _read(self, proc):
        for line in proc.stderr:
            self.lines.append((time.time(), line.rstrip("\n")))

    def first(self, needle: str, timeout_s: float, proc: subprocess.Popen) -> float:
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            for wall, line in list(self.lines):
                if needle in line:
                    return wall
            if proc.poll() is not None:
                break
            time.sleep(0.05)
        tail = "\n".join(line for _, line in self.lines[-20:])
        raise RuntimeError(f"{needle!r} not seen on stderr within {timeout_s} s:\n{tail}")

    def text(self) -> str:
        return "\n".join(line for _, line in self.lines)


def zenoh_files(workdir: Path, port: int, commands: bool) -> Path:
    """A service configuration listening on loopback ``port`` with publisher timestamps on."""
    z = workdir / "zenoh-timestamped.json5"
    z.write_text(
        json.dumps(
            {
                "mode": "peer",
                "listen": {"endpoints": [f"tcp/127.0.0.1:{port}"]},
                "connect": {"endpoints": []},
                "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
                "timestamping": {"enabled": True},
            },
            indent=1,
        ),
        encoding="utf-8",
    )
    conf = workdir / "service.toml"
    # the probe measures the dashboard: a host stall while Chromium starts on a loaded host (1.9 s
    # seen under CI) is the service's own fault to find elsewhere, not what this run is about
    conf.write_text(
        f'[telemetry]\nzenoh_config = "{z}"\ncommands_enabled = {"true" if commands else "false"}\n'
        "[safety]\nmax_tick_gap_s = 5.0\nmissed_deadline_streak = 100000\n",
        encoding="utf-8",
    )
    return conf


def _launch(p):
    return p.chromium.launch(executable_path=chromium_path(), args=BROWSER_ARGS, headless=True)


def _popen(args: list[str], **kw) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "orca_ctrl", *args],
        cwd=ROOT,
        text=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        **kw,
    )


def _stop(proc: subprocess.Popen | None, timeout_s: float = 15.0) -> None:
    if proc is None or proc.poll() is not None:
        return
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(5)


def _until(cond, timeout_s: float, what: str, poll_s: float = 0.1):
    """Poll ``cond()`` until it returns a true value (returned); RuntimeError naming ``what``
    after ``timeout_s``.  Every wait of the probe is one of these: a slow host makes the run
    longer, never out of order."""
    t_end = time.monotonic() + timeout_s
    while True:
        v = cond()
        if v:
            return v
        if time.monotonic() >= t_end:
            raise RuntimeError(f"{what}: not within {timeout_s:g} s")
        time.sleep(poll_s)


def _pct(a, q: float) -> float | None:
    return float(np.percentile(a, q)) if len(a) else None


def _http_json(url: str):
    import urllib.request

    with urllib.request.urlopen(url, timeout=10) as r:
        return json.loads(r.read())


def run_probe(
    workdir: str | Path,
    live_s: float = 2.0,
    after_fault_s: float = 1.0,
    pages: int = 2,
    screenshot: str | Path | None = None,
    command_ref: float = 0.02,
    rate_hz: float = 30.0,
    viewport: tuple[int, int] = (1400, 1000),
    timeout_s: float = 120.0,
) -> dict:
    """One dashboard + ``pages`` browser pages + one service; returns the figures (PROBE_KEYS).

    The order makes every step wait for the one before, so host load stretches the run and
    cannot reorder it: the dashboard starts first (it waits for the service, ``--wait-s``)
    and the pages open on it; then the service starts (sim rig, serving until stopped,
    commands on); once every page draws points, new points are counted for a second, the
    first page sets ``command_ref`` through its form, the pages stay live ``live_s`` more;
    then the fault: the first page sets the reference to the service's lowest allowed one
    (``telemetry.ref_min``, full contraction the wire cannot reach), the controller drives
    the output at its limit and the service's safety check trips ``overtemp_T1`` (the
    service's own fault path, raised after the pages are live, whatever the load).
    ``after_fault_s`` after it shows on every page the service is stopped, and the pages are
    read once they show its ``stopped`` event and have hidden the controls."""
    from playwright.sync_api import sync_playwright

    wd = Path(workdir)
    wd.mkdir(parents=True, exist_ok=True)
    zport, hport = free_port(), free_port()
    conf = zenoh_files(wd, zport, commands=True)
    t0 = time.monotonic()
    timings: dict = {}
    url = f"http://127.0.0.1:{hport}/"
    out: dict = {}
    dash = _popen(
        [
            "dashboard",
            "--connect",
            f"tcp/127.0.0.1:{zport}",
            "--port",
            str(hport),
            "--rig",
            "sim",
            "--controls",
            "--rate-hz",
            f"{rate_hz:g}",
            "--wait-s",
            f"{timeout_s:g}",
        ]
    )
    dash_err = _Stderr(dash)
    svc = None
    try:
        dash_err.first("dashboard: serving", timeout_s, dash)
        timings["dashboard_serving_s"] = time.monotonic() - t0
        with sync_playwright() as p:
            browser = _launch(p)
            try:
                errors: list[str] = []
                pgs = []
                for _ in range(pages):
                    ctx = browser.new_context(viewport={"width": viewport[0], "height": viewport[1]})
                    pg = ctx.new_page()
                    pg.on("pageerror", lambda e: errors.append(str(e)))
                    pg.goto(url, timeout=timeout_s * 1000)
                    pgs.append(pg)

                def stats(pg):
                    return pg.evaluate("window.orcaDash.stats()")

                # the pages are up on a dashboard still waiting for its service
                _until(lambda: all(stats(pg)["connected"] for pg in pgs), timeout_s, "pages connected to the dashboard")

                def first_attempt():
                    st = _http_json(url + "api/stats")
                    return st["bridge"]["connect_attempts"] >= 1 and st

                waiting = _until(first_attempt, timeout_s, "the dashboard's first connect attempt")
                out["dashboard_waited"] = {
                    "connected": waiting["bridge"]["connected"],
                    "connect_attempts": waiting["bridge"]["connect_attempts"],
                }
                timings["pages_open_s"] = time.monotonic() - t0
                svc = _popen(
                    [
                        "run",
                        "--rig",
                        "sim",
                        "--duration",
                        "0",
                        "--config",
                        str(conf),
                        "--log",
                        str(wd / "runs"),
                        "--json",
                    ]
                )
                svc_err = _Stderr(svc)

                # every page draws live points
                def live_everywhere():
                    if svc.poll() is not None:
                        raise RuntimeError(f"service exited ({svc.returncode}):\n{svc_err.text()[-3000:]}")
                    return min(stats(pg)["livePoints"] for pg in pgs) >= 10

                _until(live_everywhere, timeout_s, "live points on every page")
                timings["pages_live_s"] = time.monotonic() - t0
                before = [stats(pg) for pg in pgs]
                time.sleep(1.0)
                after = [stats(pg) for pg in pgs]
                out["points_new_in_1s"] = [a["livePoints"] - b["livePoints"] for a, b in zip(after, before)]
                out["points_window_s"] = [(a["nowMs"] - b["nowMs"]) / 1000 for a, b in zip(after, before)]
                out["command"] = _command_through_page(pgs[0], stats, command_ref, timeout_s)
                time.sleep(live_s)
                # the fault, raised by the service's safety check after the pages are live
                ref_min = float(pgs[0].get_attribute("#ref-value", "min"))
                out["fault_trigger"] = {"command": "reference", "value": ref_min}
                pgs[0].fill("#ref-value", repr(ref_min))
                pgs[0].click("#btn-ref")
                _until(
                    lambda: all(
                        any(e["kind"] == "fault" and e.get("shown") for e in stats(pg)["events"]) for pg in pgs
                    ),
                    timeout_s,
                    "the fault on every page",
                )
                timings["fault_on_pages_s"] = time.monotonic() - t0
                if screenshot is not None:
                    pgs[0].screenshot(path=str(screenshot), full_page=True)
                out["screenshot"] = str(screenshot) if screenshot is not None else None
                # the service is stopped; its last events still come, then it is gone
                time.sleep(after_fault_s)
                svc.send_signal(signal.SIGINT)
                svc.wait(timeout_s)

                def stopped_everywhere():
                    sts = [stats(pg) for pg in pgs]
                    done = all(
                        any(e["kind"] == "stopped" for e in st["events"]) and not st["controlsShown"] for st in sts
                    )
                    return done and sts

                final = _until(stopped_everywhere, timeout_s, "the stopped event and the controls hidden on every page")
                timings["stopped_on_pages_s"] = time.monotonic() - t0
                server_stats = _http_json(url + "api/stats")
                if errors:
                    raise RuntimeError(f"page errors: {errors}")
            finally:
                browser.close()
    finally:
        _stop(dash)
        _stop(svc)
    svc_out = svc.stdout.read()
    try:
        summary = json.loads(svc_out.splitlines()[-1])
    except (IndexError, json.JSONDecodeError):
        raise RuntimeError(f"service printed no summary (exit {svc.returncode}):\n{svc_err.text()[-3000:]}") from None
    from orca_ctrl.runlog import read_events

    logged = read_events(summary["log_path"])
    # every event the service emitted after the dashboard's first state sample was published
    # must be on every page (the dashboard subscribes to events before state)
    first_pub = server_stats["bridge"]["first_state_pub"]
    after_first = [e for e in logged if first_pub is not None and (e.get("wall") or 0.0) >= first_pub]
    missing = []
    for i, st in enumerate(final):
        seen = {(e["kind"], e["t"], e["wall"]) for e in st["events"]}
        missing += [{"page": i, **e} for e in after_first if (e["kind"], e.get("t"), e.get("wall")) not in seen]
    lat = [v for st in final for v in st["drawLatMs"]]
    rx = [v for st in final for v in st["rxLatMs"]]
    hop = [v for st in final for v in st["hopLatMs"]]
    shown, raised_shown = [], []
    for st in final:
        f = next((e for e in st["events"] if e["kind"] == "fault"), None)
        ok = f is not None and f.get("shown") is not None
        # from the service's publish of the fault event (its zenoh timestamp, as the dashboard
        # received it); from the loop's raising it (the event's wall) beside it
        shown.append(f["shown"] - (f["pub"] if f.get("pub") is not None else f["wall"]) if ok else None)
        raised_shown.append(f["shown"] - f["wall"] if ok else None)
    spacing = [float(np.min(np.diff(st["outT"]))) * 1000 for st in final if len(st["outT"]) > 1]
    out.update(
        {
            "pages": pages,
            "rate_hz": rate_hz,
            "points_per_page": [st["livePoints"] for st in final],
            "point_spacing_ms_min": min(spacing) if spacing else None,
            "latency_ms_p50": _pct(lat, 50),
            "latency_ms_p95": _pct(lat, 95),
            "latency_ms_max": max(lat) if lat else None,
            "latency_samples": len(lat),
            "rx_latency_ms_p95": _pct(rx, 95),
            # of which service publish -> dashboard process (zenoh, over loopback)
            "zenoh_hop_ms_p50": _pct(hop, 50),
            "zenoh_hop_ms_p95": _pct(hop, 95),
            "fault_shown_s": shown,
            "fault_shown_s_max": max(shown) if shown and all(v is not None for v in shown) else None,
            "fault_raised_to_shown_s": raised_shown,
            "events_logged_after_attach": len(after_first),
            "events_missing": missing,
            "hub": server_stats["hub"],
            "bridge": server_stats["bridge"],
            "service": {
                k: summary.get(k)
                for k in ("ticks", "missed_deadlines", "lateness_us_p99", "published", "dropped_telemetry", "faults")
            },
            "chart_points_last": [st["chartPoints"] for st in final],
            "controls_shown": [st["controlsShown"] for st in final],
            "stopped_seen": [any(e["kind"] == "stopped" for e in st["events"]) for st in final],
            "banner": final[0]["bannerText"],
            "timings": {**timings, "total_s": time.monotonic() - t0},
        }
    )
    return out


RECLICK_S = 10.0


def _command_through_page(pg, stats, value: float, timeout_s: float) -> dict:
    """Fill the reference form, click Set; wait for the service's command_applied event with
    that value and a state sample carrying the new reference."""
    _until(lambda: stats(pg)["controlsShown"], timeout_s, "the controls on the page")
    clicks = {"n": 0, "at": -1e9}

    def click():
        # a click on a starved host can land before the page's form is wired to the service:
        # the same reference is set again every RECLICK_S until the service reports it applied
        pg.fill("#ref-value", repr(value))
        pg.click("#btn-ref")
        clicks["n"] += 1
        clicks["at"] = time.monotonic()

    click()

    def applied_and_seen():
        st = pg.evaluate("({ev: window.orcaDash.stats().events, ref: window.orcaDash.lastRef()})")
        for e in st["ev"]:
            if e["kind"] in ("command_rejected", "fault"):
                raise RuntimeError(f"reference {value} not applied: {e}")
        applied = any(e["kind"] == "command_applied" for e in st["ev"])
        if not applied and time.monotonic() - clicks["at"] > RECLICK_S:
            click()
        return applied and st["ref"] is not None and abs(st["ref"] - value) < 1e-12 and st

    st = _until(applied_and_seen, timeout_s, f"reference {value} applied and in the state")
    return {
        "controls_shown": True,
        "value": value,
        "applied": True,
        "state_ref": st["ref"],
        "result_text": pg.inner_text("#cmd-result"),
    }


# --- bench loop with and without the dashboard ---------------------------------------------------
def _listen_ports(pid: int) -> set[int]:
    import psutil

    try:
        conns = psutil.Process(pid).net_connections(kind="tcp")
    except (psutil.NoSuchProcess, psutil.AccessDenied):
        return set()
    return {c.laddr.port for c in conns if c.status == psutil.CONN_LISTEN and c.laddr.ip == "127.0.0.1"}


def _bench(duration_s: float, attach: bool, workdir: Path) -> dict:
    t_start = time.time()
    bench = _popen(["bench", "loop", "--json", "--duration", f"{duration_s:g}"])
    err = _Stderr(bench)
    info: dict = {"attached": attach}
    dash = None
    try:
        if attach:
            from playwright.sync_api import sync_playwright

            t_end = time.monotonic() + 120
            ports: set[int] = set()
            while time.monotonic() < t_end and not ports and bench.poll() is None:
                ports = _listen_ports(bench.pid)
                time.sleep(0.05)
            if not ports:
                raise RuntimeError(f"bench loop never listened:\n{err.text()[-2000:]}")
            zport = min(ports)
            hport = free_port()
            dash = _popen(["dashboard", "--connect", f"tcp/127.0.0.1:{zport}", "--port", str(hport)])
            derr = _Stderr(dash)
            info["attached_after_s"] = derr.first("dashboard: serving", 60, dash) - t_start
            with sync_playwright() as p:
                browser = _launch(p)
                try:
                    pg = browser.new_page()
                    pg.goto(f"http://127.0.0.1:{hport}/", timeout=20_000)
                    # stay attached for the real-time part (it ends when the port closes)
                    while bench.poll() is None and zport in _listen_ports(bench.pid):
                        time.sleep(0.5)
                    st = pg.evaluate("window.orcaDash.stats()")
                    info["page_points"] = st["points"]
                    info["page_latency_ms_p95"] = _pct(st["drawLatMs"], 95)
                finally:
                    browser.close()
            import urllib.request

            with urllib.request.urlopen(f"http://127.0.0.1:{hport}/api/stats", timeout=5) as r:
                s = json.loads(r.read())
            info["dashboard_states_rx"] = s["bridge"]["states_rx"]
            info["dashboard_states_to_page"] = s["hub"]["states_out"]
        out, _ = bench.communicate(timeout=duration_s + 600)
    finally:
        _stop(dash)
        if bench.poll() is None:
            bench.kill()
            bench.wait(5)
    if bench.returncode != 0:
        raise RuntimeError(f"bench loop exited {bench.returncode}:\n{err.text()[-3000:]}")
    return {**info, "bench": json.loads(out.splitlines()[-1])}


BENCH_KEYS = (
    "ticks",
    "missed_deadlines",
    "missed_deadline_share",
    "lateness_us_p50",
    "lateness_us_p99",
    "lateness_us_max",
    "compute_us_p99",
    "published",
    "dropped_telemetry",
    "fast_realtime_factor",
)


def bench_attached(duration_s: float = 60.0, repeats: int = 1, workdir: str | Path | None = None) -> dict:
    """``bench loop`` alone, then with a dashboard and a browser page attached, ``repeats`` times
    alternately (host load hits both alike)."""
    import tempfile

    runs = []
    with tempfile.TemporaryDirectory(prefix="orca-dash-bench-") as tmp:
        wd = Path(workdir or tmp)
        for _ in range(repeats):
            for attach in (False, True):
                r = _bench(duration_s, attach, wd)
                runs.append(
                    {**{k: v for k, v in r.items() if k != "bench"}, **{k: r["bench"].get(k) for k in BENCH_KEYS}}
                )
    return {"duration_s": duration_s, "repeats": repeats, "runs": runs}


def main(argv: list[str] | None = None) -> int:
    import argparse

    ap = argparse.ArgumentParser(
        prog="python -m orca_ctrl.dashboard.probe",
        description="measure the dashboard in headless Chromium (docs/dashboard.md)",
    )
    ap.add_argument("--out", required=True, help="JSON file for the figures")
    ap.add_argument("--screenshot", help="PNG of the first page after the fault")
    ap.add_argument(
        "--live-s", type=float, default=20.0, help="s the pages stay live after the command, before the fault"
    )
    ap.add_argument(
        "--after-fault-s", type=float, default=3.0, help="s between the fault shown and stopping the service"
    )
    ap.add_argument(
        "--bench-duration-s", type=float, default=0.0, help=">0: also bench loop without/with the dashboard"
    )
    ap.add_argument("--bench-repeats", type=int, default=1)
    a = ap.parse_args(argv)
    why = browser_missing()
    if why:
        print(f"probe: {why}", file=sys.stderr)
        return 1
    import tempfile

    with tempfile.TemporaryDirectory(prefix="orca-dash-probe-") as tmp:
        res = {
            "command": f"python -m orca_ctrl.dashboard.probe {' '.join(argv if argv is not None else sys.argv[1:])}",
            "probe": run_probe(tmp, live_s=a.live_s, after_fault_s=a.after_fault_s, screenshot=a.screenshot),
        }
    if a.bench_duration_s > 0:
        res["bench_loop"] = bench_attached(a.bench_duration_s, a.bench_repeats)
    Path(a.out).write_text(json.dumps(res, indent=1, default=str) + "\n", encoding="utf-8")
    print(
        json.dumps(
            {"latency_ms_p95": res["probe"]["latency_ms_p95"], "fault_shown_s_max": res["probe"]["fault_shown_s_max"]}
        )
    )
    return 0


def _f(v, fmt="{:.0f}"):
    return "–" if v is None else fmt.format(v)


def docs_tables(figures: dict) -> str:
    """The tables docs/dashboard.md quotes, rendered from the probe's JSON (a test checks
    the doc holds exactly this text for docs/dashboard.json)."""
    p = figures["probe"]
    lines = [
        "| measured in the page (all pages, live points) | value |",
        "|---|---|",
        (
            f"| publish → drawn latency p50 / p95 / max | {_f(p['latency_ms_p50'])} / **{_f(p['latency_ms_p95'])} ms** "
            f"/ {_f(p['latency_ms_max'])} ms ({p['latency_samples']} points) |"
        ),
        f"| publish → received by the page, p95 | {_f(p['rx_latency_ms_p95'])} ms |",
        (
            f"| of which publish → dashboard process (zenoh), p50 / p95 | {_f(p['zenoh_hop_ms_p50'], '{:.1f}')} / "
            f"{_f(p['zenoh_hop_ms_p95'], '{:.1f}')} ms |"
        ),
        (
            f"| fault event published by the service → shown, per page | "
            f"{', '.join(_f(s, '{:.3f}') + ' s' for s in p['fault_shown_s'])} |"
        ),
        (
            f"| fault raised by the loop → shown, per page | "
            f"{', '.join(_f(s, '{:.3f}') + ' s' for s in p['fault_raised_to_shown_s'])} |"
        ),
        (
            f"| new points per page in about 1 s ({_f(p['rate_hz'], '{:g}')} Hz throttle), over the page's own "
            f"seconds | {', '.join(f'{n} in {w:.2f} s' for n, w in zip(p['points_new_in_1s'], p['points_window_s']))} |"
        ),
        (
            f"| closest two points on a page, by the dashboard's send clock | "
            f"{_f(p['point_spacing_ms_min'], '{:.1f}')} ms (period {_f(1000 / p['rate_hz'], '{:.1f}')} ms) |"
        ),
        f"| state samples in / sent to pages | {p['hub']['states_in']} / {p['hub']['states_out']} |",
        (
            f"| events logged after the dashboard's first state sample / missing on a page | "
            f"{p['events_logged_after_attach']} / {len(p['events_missing'])} |"
        ),
        (
            f"| service: ticks, missed deadlines, published, dropped | {p['service']['ticks']}, "
            f"{p['service']['missed_deadlines']}, {p['service']['published']}, {p['service']['dropped_telemetry']} |"
        ),
    ]
    b = figures.get("bench_loop")
    if b:
        lines += [
            "",
            (
                "| `bench loop --json` | ticks | missed deadlines | lateness p50 / p99 / max (µs) | "
                "compute p99 (µs) | published / dropped | fast realtime factor | dashboard got / page points |"
            ),
            "|---|---|---|---|---|---|---|---|",
        ]
        for r in b["runs"]:
            att = f"{r.get('dashboard_states_rx')} / {r.get('page_points')}" if r["attached"] else "–"
            lines.append(
                f"| {'with dashboard + browser' if r['attached'] else 'alone'} | {r['ticks']} | "
                f"{r['missed_deadlines']} ({_f(100 * r['missed_deadline_share'], '{:.2f}')} %) | "
                f"{_f(r['lateness_us_p50'], '{:.1f}')} / {_f(r['lateness_us_p99'], '{:.1f}')} / "
                f"{_f(r['lateness_us_max'])} | {_f(r['compute_us_p99'], '{:.1f}')} | "
                f"{r['published']} / {r['dropped_telemetry']} | {_f(r['fast_realtime_factor'])}x | {att} |"
            )
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    raise SystemExit(main())
