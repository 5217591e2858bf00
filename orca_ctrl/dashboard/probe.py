"""The dashboard end to end in a real headless browser, and ``bench loop`` with it attached.

``run_probe`` starts ``orca-ctrl run`` on the sim rig (a zenoh JSON5 file with
``timestamping`` on, so every sample carries its publish time), ``orca-ctrl dashboard``
against it and headless Chromium (Debian's ``chromium``, driven by Playwright) with
several pages; it measures what the page sees: new points, publish-to-page latency,
how long an injected fault takes to show, whether every logged event reached every
page.  The browser test asserts on it; ``python -m orca_ctrl.dashboard.probe`` writes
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

BROWSER_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                "--disable-background-networking", "--disable-component-update", "--disable-sync"]
CHROMIUM_PATHS = ("/usr/bin/chromium", "/usr/bin/chromium-browser")
ROOT = Path(__file__).resolve().parents[2]

PROBE_KEYS = ("pages", "points_per_page", "points_new_in_1s", "latency_ms_p50", "latency_ms_p95", "latency_ms_max",
              "latency_samples", "rx_latency_ms_p95", "zenoh_hop_ms_p50", "zenoh_hop_ms_p95", "fault_shown_s", "fault_shown_s_max", "events_logged_after_attach",
              "events_missing", "hub", "bridge", "service", "screenshot", "command")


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


def _wait_port(port: int, timeout_s: float, proc: subprocess.Popen | None = None) -> None:
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if proc is not None and proc.poll() is not None:
            raise RuntimeError(f"process exited ({proc.returncode}) before listening on {port}")
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            return
        except OSError:
            time.sleep(0.05)
    raise TimeoutError(f"nothing listening on 127.0.0.1:{port} after {timeout_s} s")


def _pctl(a: list[float], q: float) -> float | None:
    if not a:
        return None
    s = sorted(a)
    return s[min(len(s) - 1, int(q * len(s)))]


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
    z.write_text(json.dumps({
        "mode": "peer", "listen": {"endpoints": [f"tcp/127.0.0.1:{port}"]}, "connect": {"endpoints": []},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "timestamping": {"enabled": True}}, indent=1), encoding="utf-8")
    conf = workdir / "service.toml"
    conf.write_text(f'[telemetry]\nzenoh_config = "{z}"\ncommands_enabled = {"true" if commands else "false"}\n',
                    encoding="utf-8")
    return conf


def _launch(p):
    return p.chromium.launch(executable_path=chromium_path(), args=BROWSER_ARGS, headless=True)


def _popen(args: list[str], **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "orca_ctrl", *args], cwd=ROOT, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, **kw)


def _stop(proc: subprocess.Popen | None, timeout_s: float = 15.0) -> None:
    if proc is None or proc.poll() is not None:
        return
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(5)


def run_probe(workdir: str | Path, fault_at_s: float = 15.0, after_fault_s: float = 1.0, pages: int = 2,
              screenshot: str | Path | None = None, command_ref: float | None = 0.02,
              viewport: tuple[int, int] = (1400, 1000), startup_timeout_s: float = 90.0) -> dict:
    """One service + one dashboard + ``pages`` browser pages; returns the figures (PROBE_KEYS).

    The service serves until stopped (``--duration 0``) with a fault injected at ``fault_at_s``
    of its run time; the pages must be live before then (else RuntimeError: the host was too
    slow for the chosen time).  ``after_fault_s`` after the fault shows the service is stopped.

    ``command_ref``: with a value, the service accepts commands, the dashboard offers controls
    and the first page sets that reference through its form (None: controls stay off)."""
    from playwright.sync_api import sync_playwright

    wd = Path(workdir)
    wd.mkdir(parents=True, exist_ok=True)
    zport, hport = free_port(), free_port()
    conf = zenoh_files(wd, zport, commands=command_ref is not None)
    t0 = time.monotonic()
    timings: dict = {}
    svc = _popen(["run", "--rig", "sim", "--duration", "0", "--config", str(conf), "--log",
                  str(wd / "runs"), "--inject", f"overtemp@{fault_at_s:g}", "--json"])
    svc_err = _Stderr(svc)
    dash = None
    out: dict = {}
    try:
        _wait_port(zport, startup_timeout_s, svc)
        timings["service_listening_s"] = time.monotonic() - t0
        dash_args = ["dashboard", "--connect", f"tcp/127.0.0.1:{zport}", "--port", str(hport), "--rig", "sim"]
        if command_ref is not None:
            dash_args.append("--controls")
        dash = _popen(dash_args)
        dash_err = _Stderr(dash)
        attached_wall = dash_err.first("dashboard: serving", 60.0, dash)
        timings["dashboard_serving_s"] = time.monotonic() - t0
        url = f"http://127.0.0.1:{hport}/"
        with sync_playwright() as p:
            browser = _launch(p)
            try:
                errors: list[str] = []
                pgs = []
                for _ in range(pages):
                    ctx = browser.new_context(viewport={"width": viewport[0], "height": viewport[1]})
                    pg = ctx.new_page()
                    pg.on("pageerror", lambda e: errors.append(str(e)))
                    pg.goto(url, timeout=20_000)
                    pgs.append(pg)

                def stats(pg):
                    return pg.evaluate("window.orcaDash.stats()")

                # every page draws new points
                t_end = time.monotonic() + 20
                while time.monotonic() < t_end and min(stats(pg)["points"] for pg in pgs) < 10:
                    time.sleep(0.1)
                timings["pages_live_s"] = time.monotonic() - t0
                live_t = max(stats(pg)["lastT"] or 0.0 for pg in pgs)
                timings["pages_live_at_run_t_s"] = live_t
                before = [stats(pg)["points"] for pg in pgs]
                time.sleep(1.0)
                after = [stats(pg)["points"] for pg in pgs]
                out["points_new_in_1s"] = [a - b for a, b in zip(after, before)]
                out["command"] = None
                if command_ref is not None:
                    out["command"] = _command_through_page(pgs[0], stats, command_ref)
                ready_t = max(stats(pg)["lastT"] or 0.0 for pg in pgs)
                if ready_t >= fault_at_s:
                    raise RuntimeError(f"the pages were ready only at run time {ready_t:.1f} s, after the fault "
                                       f"at {fault_at_s:g} s: the host is too slow for this fault time")
                # the injected fault on every page
                t_end = time.monotonic() + fault_at_s + 30
                while time.monotonic() < t_end:
                    if all(any(e["kind"] == "fault" and e.get("shown") for e in stats(pg)["events"]) for pg in pgs):
                        break
                    time.sleep(0.1)
                timings["fault_on_pages_s"] = time.monotonic() - t0
                if screenshot is not None:
                    pgs[0].screenshot(path=str(screenshot), full_page=True)
                    out["screenshot"] = str(screenshot)
                else:
                    out["screenshot"] = None
                # the service is stopped (its last events still come), then the pages are read
                time.sleep(after_fault_s)
                svc.send_signal(signal.SIGINT)
                svc.wait(60)
                time.sleep(1.0)
                final = [stats(pg) for pg in pgs]
                import urllib.request

                with urllib.request.urlopen(url + "api/stats", timeout=5) as r:
                    server_stats = json.loads(r.read())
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
    # events emitted after the dashboard's session was up must all be on every page
    after_attach = [e for e in logged if (e.get("wall") or 0) > attached_wall + 0.05]
    missing = []
    for i, st in enumerate(final):
        seen = {(e["kind"], e["t"], e["wall"]) for e in st["events"]}
        missing += [{"page": i, **e} for e in after_attach if (e["kind"], e.get("t"), e.get("wall")) not in seen]
    lat = [v for st in final for v in st["drawLatMs"]]
    rx = [v for st in final for v in st["rxLatMs"]]
    hop = [v for st in final for v in st["hopLatMs"]]
    shown = []
    for st in final:
        f = next((e for e in st["events"] if e["kind"] == "fault"), None)
        shown.append(None if f is None or not f.get("shown") else f["shown"] - f["wall"])
    out.update({
        "pages": pages,
        "points_per_page": [st["points"] for st in final],
        "latency_ms_p50": _pctl(lat, 0.50), "latency_ms_p95": _pctl(lat, 0.95),
        "latency_ms_max": max(lat) if lat else None, "latency_samples": len(lat),
        "rx_latency_ms_p95": _pctl(rx, 0.95),
        # of which service publish -> dashboard process (zenoh, over loopback)
        "zenoh_hop_ms_p50": _pctl(hop, 0.50), "zenoh_hop_ms_p95": _pctl(hop, 0.95),
        "fault_shown_s": shown,
        "fault_shown_s_max": max(s for s in shown if s is not None) if all(s is not None for s in shown) else None,
        "events_logged_after_attach": len(after_attach),
        "events_missing": missing,
        "hub": server_stats["hub"], "bridge": server_stats["bridge"],
        "service": {k: summary.get(k) for k in ("ticks", "missed_deadlines", "lateness_us_p99", "published",
                                                 "dropped_telemetry", "faults")},
        "chart_points_last": [st["chartPoints"] for st in final],
        "controls_shown": [st["controlsShown"] for st in final],
        "banner": final[0]["bannerText"],
        "timings": {**timings, "total_s": time.monotonic() - t0},
    })
    return out


def _command_through_page(pg, stats, value: float) -> dict:
    """Fill the reference form, click Set; wait for the service's command_applied event and
    a state sample carrying the new reference."""
    t_end = time.monotonic() + 10
    while time.monotonic() < t_end and not stats(pg)["controlsShown"]:
        time.sleep(0.1)
    shown = stats(pg)["controlsShown"]
    if not shown:
        return {"controls_shown": False}
    pg.fill("#ref-value", repr(value))
    pg.click("#btn-ref")
    applied = None
    ref_seen = None
    t_end = time.monotonic() + 10
    while time.monotonic() < t_end and (applied is None or ref_seen is None):
        st = pg.evaluate("({ev: window.orcaDash.stats().events, ref: window.orcaDash.lastRef()})")
        applied = next((e for e in st["ev"] if e["kind"] == "command_applied"), None)
        if st["ref"] is not None and abs(st["ref"] - value) < 1e-12:
            ref_seen = st["ref"]
        time.sleep(0.1)
    return {"controls_shown": True, "value": value, "applied": applied is not None, "state_ref": ref_seen,
            "result_text": pg.inner_text("#cmd-result")}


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
                    info["page_latency_ms_p95"] = _pctl(st["drawLatMs"], 0.95)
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


BENCH_KEYS = ("ticks", "missed_deadlines", "missed_deadline_share", "lateness_us_p50", "lateness_us_p99",
              "lateness_us_max", "compute_us_p99", "published", "dropped_telemetry", "fast_realtime_factor")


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
                runs.append({**{k: v for k, v in r.items() if k != "bench"},
                             **{k: r["bench"].get(k) for k in BENCH_KEYS}})
    return {"duration_s": duration_s, "repeats": repeats, "runs": runs}


def main(argv: list[str] | None = None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="python -m orca_ctrl.dashboard.probe",
                                 description="measure the dashboard in headless Chromium (docs/dashboard.md)")
    ap.add_argument("--out", required=True, help="JSON file for the figures")
    ap.add_argument("--screenshot", help="PNG of the first page after the fault")
    ap.add_argument("--fault-at-s", type=float, default=30.0)
    ap.add_argument("--after-fault-s", type=float, default=3.0)
    ap.add_argument("--bench-duration-s", type=float, default=0.0, help=">0: also bench loop without/with the dashboard")
    ap.add_argument("--bench-repeats", type=int, default=1)
    a = ap.parse_args(argv)
    why = browser_missing()
    if why:
        print(f"probe: {why}", file=sys.stderr)
        return 1
    import tempfile

    with tempfile.TemporaryDirectory(prefix="orca-dash-probe-") as tmp:
        res = {"command": f"python -m orca_ctrl.dashboard.probe {' '.join(argv if argv is not None else sys.argv[1:])}",
               "probe": run_probe(tmp, fault_at_s=a.fault_at_s, after_fault_s=a.after_fault_s,
                                  screenshot=a.screenshot)}
    if a.bench_duration_s > 0:
        res["bench_loop"] = bench_attached(a.bench_duration_s, a.bench_repeats)
    Path(a.out).write_text(json.dumps(res, indent=1, default=str) + "\n", encoding="utf-8")
    print(json.dumps({"latency_ms_p95": res["probe"]["latency_ms_p95"],
                      "fault_shown_s_max": res["probe"]["fault_shown_s_max"]}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())


def _f(v, fmt="{:.0f}"):
    return "–" if v is None else fmt.format(v)


def docs_tables(figures: dict) -> str:
    """The tables docs/dashboard.md quotes, rendered from the probe's JSON (a test checks
    the doc holds exactly this text for docs/dashboard.json)."""
    p = figures["probe"]
    lines = [
        "| measured in the page (all pages, live points) | value |",
        "|---|---|",
        (f"| publish → drawn latency p50 / p95 / max | {_f(p['latency_ms_p50'])} / **{_f(p['latency_ms_p95'])} ms** "
        f"/ {_f(p['latency_ms_max'])} ms ({p['latency_samples']} points) |"),
        f"| publish → received by the page, p95 | {_f(p['rx_latency_ms_p95'])} ms |",
        (f"| of which publish → dashboard process (zenoh), p50 / p95 | {_f(p['zenoh_hop_ms_p50'], '{:.1f}')} / "
        f"{_f(p['zenoh_hop_ms_p95'], '{:.1f}')} ms |"),
        f"| injected fault raised → shown, per page | {', '.join(_f(s, '{:.3f}') + ' s' for s in p['fault_shown_s'])} |",
        f"| new points per page in 1 s (30 Hz throttle) | {', '.join(str(n) for n in p['points_new_in_1s'])} |",
        f"| state samples in / sent to pages | {p['hub']['states_in']} / {p['hub']['states_out']} |",
        (f"| events logged after attach / missing on a page | {p['events_logged_after_attach']} / "
        f"{len(p['events_missing'])} |"),
        (f"| service: ticks, missed deadlines, published, dropped | {p['service']['ticks']}, "
        f"{p['service']['missed_deadlines']}, {p['service']['published']}, {p['service']['dropped_telemetry']} |"),
    ]
    b = figures.get("bench_loop")
    if b:
        lines += ["", ("| `bench loop --json` | ticks | missed deadlines | lateness p50 / p99 / max (µs) | "
                      "compute p99 (µs) | published / dropped | fast realtime factor | dashboard got / page points |"),
                  "|---|---|---|---|---|---|---|---|"]
        for r in b["runs"]:
            att = (f"{r.get('dashboard_states_rx')} / {r.get('page_points')}" if r["attached"] else "–")
            lines.append(
                f"| {'with dashboard + browser' if r['attached'] else 'alone'} | {r['ticks']} | "
                f"{r['missed_deadlines']} ({_f(100 * r['missed_deadline_share'], '{:.2f}')} %) | "
                f"{_f(r['lateness_us_p50'], '{:.1f}')} / {_f(r['lateness_us_p99'], '{:.1f}')} / "
                f"{_f(r['lateness_us_max'])} | {_f(r['compute_us_p99'], '{:.1f}')} | "
                f"{r['published']} / {r['dropped_telemetry']} | {_f(r['fast_realtime_factor'])}x | {att} |")
    return "\n".join(lines) + "\n"
