// orca-ctrl dashboard: one SSE stream in, uPlot strip charts, a lossless event list.
"use strict";
(function () {
  const $ = (id) => document.getElementById(id);
  const wallMs = () => performance.timeOrigin + performance.now();
  const LAT_KEEP = 2000;
  const DOM_EVENTS = 500;

  const S = {
    hello: null, boot: null, config: null, status: null, alive: null,
    window_s: 60, zoneNames: [], czoneNames: [],
    cols: null, dirty: false, charts: [], built: null,
    lastSeq: 0, events: [], faults: [],
    points: 0, live: 0, batches: 0, lastT: null, lastState: null,
    rxLat: [], drawLat: [], hopLat: [], outT: [], pendingPub: [], pendingShown: [],
    es: null, connected: false, reconnects: 0,
  };

  // -- columns -------------------------------------------------------------------------------
  const COLS = ["t", "y", "ref", "eps", "teps", "T1", "T2", "tT1", "tT2", "u", "V", "I",
                "sigma", "tsigma", "h", "th", "zone", "czone"];
  function emptyCols() { const c = {}; for (const k of COLS) c[k] = []; return c; }
  S.cols = emptyCols();

  function measurement() { return ((S.config || {}).estimator || {}).measurement || "strain"; }
  function drive() { return ((S.config || {}).controller || {}).drive || "voltage"; }

  function num(v) { return (typeof v === "number" && isFinite(v)) ? v : null; }

  function push(p) {
    const c = S.cols, tr = p.true || {};
    const t = num(p.t);
    if (t === null) return;
    if (S.lastT !== null && t < S.lastT) { S.cols = emptyCols(); S.lastT = null; }   // the service restarted
    const pct = measurement() === "strain" ? 100 : 1;
    const sc = (v, k) => (num(v) === null ? null : v * k);
    c.t.push(t); c.y.push(sc(p.y, pct)); c.ref.push(sc(p.ref, pct));
    c.eps.push(sc(p.eps, 100)); c.teps.push(sc(tr.eps, 100));
    c.T1.push(num(p.T1)); c.T2.push(num(p.T2)); c.tT1.push(num(tr.T1)); c.tT2.push(num(tr.T2));
    c.u.push(num(p.u)); c.V.push(num(p.V)); c.I.push(num(p.I));
    c.sigma.push(num(p.sigma)); c.tsigma.push(num(tr.sigma)); c.h.push(num(p.h)); c.th.push(num(tr.h));
    const zi = S.zoneNames.indexOf(p.zone), ci = S.czoneNames.indexOf(p.controller_zone);
    c.zone.push(zi < 0 ? null : zi); c.czone.push(ci < 0 ? null : ci);
    S.lastT = t; S.lastState = p; S.points++; S.dirty = true;
  }

  function trim() {
    const c = S.cols, t = c.t;
    if (!t.length) return;
    const lo = t[t.length - 1] - S.window_s;
    let n = 0;
    while (n < t.length && t[n] < lo) n++;
    if (n > 0) for (const k of COLS) c[k].splice(0, n);
  }

  // -- charts ----------------------------------------------------------------------------------
  const PALETTE = ["#4e79a7", "#f28e2b", "#e15759", "#76b7b2", "#59a14f", "#edc948", "#b07aa1", "#ff9da7", "#9c755f"];
  function line(label, color, extra) { return Object.assign({ label, stroke: color, width: 1.5, spanGaps: false }, extra || {}); }
  const dashed = { dash: [6, 4] };

  function chartWidth() { return Math.max(300, $("charts").clientWidth - 4); }

  function xScale(u, dmin, dmax) {
    const t = S.cols.t;
    if (!t.length) return [0, S.window_s];
    const tmax = t[t.length - 1];
    return [Math.max(t[0], tmax - S.window_s), Math.max(tmax, t[0] + 1)];
  }

  function specs() {
    const m = measurement();
    const yUnit = m === "strain" ? "strain (%)" : m === "force" ? "force (N)" : "resistance (Ω)";
    const uUnit = drive() === "current" ? "A" : "V";
    const out = [
      { id: "c-output", title: "output and reference", axes: [yUnit],
        series: [["y", line("y measured", PALETTE[0])], ["ref", line("reference", "#000", dashed)]]
          .concat(m === "strain" ? [["eps", line("ε estimated", PALETTE[1])], ["teps", line("ε true", PALETTE[2], dashed)]] : []) },
      { id: "c-temp", title: "temperatures", axes: ["°C"],
        series: [["T1", line("T1 est.", PALETTE[2])], ["T2", line("T2 est.", PALETTE[0])],
                 ["tT1", line("T1 true", PALETTE[2], dashed)], ["tT2", line("T2 true", PALETTE[0], dashed)]] },
      { id: "c-cmd", title: "command and supply", axes: [uUnit + " / A"],
        series: [["u", line("u command (" + uUnit + ")", PALETTE[4])], ["V", line("V (V)", PALETTE[6])], ["I", line("I (A)", PALETTE[5])]] },
      { id: "c-load", title: "stress σ and convection h", axes: ["σ (MPa)", "h (W/m²K)"],
        series: [["sigma", line("σ est.", PALETTE[8])], ["tsigma", line("σ true", PALETTE[8], dashed)],
                 ["h", line("h est.", PALETTE[3], { scale: "h" })], ["th", line("h true", PALETTE[3], Object.assign({ scale: "h" }, dashed))]] },
    ];
    return out;
  }

  function build() {
    for (const ch of S.charts) ch.plot.destroy();
    S.charts = [];
    const w = chartWidth();
    for (const sp of specs()) {
      const el = $(sp.id); el.innerHTML = "";
      const axes = [{ label: "t (s)" }, { label: sp.axes[0], size: 60 }];
      const scales = { x: { time: false, range: xScale } };
      if (sp.axes[1]) { axes.push({ label: sp.axes[1], scale: "h", side: 1, grid: { show: false }, size: 60 }); scales.h = {}; }
      const opts = { title: sp.title, width: w, height: 170, scales, axes,
                     series: [{ label: "t (s)" }].concat(sp.series.map((s) => s[1])), legend: { live: false } };
      const keys = sp.series.map((s) => s[0]);
      const plot = new uPlot(opts, dataFor(keys), el);
      S.charts.push({ plot, keys });
    }
    buildZones(w);
    S.built = measurement() + "/" + drive();
  }

  function dataFor(keys) { return [S.cols.t].concat(keys.map((k) => S.cols[k])); }

  function buildZones(w) {
    const el = $("c-zones"); el.innerHTML = "";
    const lanes = [["zone", S.zoneNames, "model zone"], ["czone", S.czoneNames, "controller zone"]];
    const draw = (u) => {
      const ctx = u.ctx, t = S.cols.t, bb = u.bbox, laneH = bb.height / 2;
      ctx.save();
      lanes.forEach(([key, names, label], li) => {
        const z = S.cols[key];
        let i = 0;
        while (i < t.length) {
          let j = i;
          while (j + 1 < t.length && z[j + 1] === z[i]) j++;
          const x0 = u.valToPos(t[i], "x", true), x1 = u.valToPos(j + 1 < t.length ? t[j + 1] : t[j], "x", true);
          if (z[i] !== null) {
            ctx.fillStyle = PALETTE[z[i] % PALETTE.length];
            ctx.fillRect(Math.max(x0, bb.left), bb.top + li * laneH + 2, Math.max(x1 - Math.max(x0, bb.left), 1), laneH - 4);
          }
          i = j + 1;
        }
        ctx.font = "11px sans-serif"; ctx.lineWidth = 3; ctx.strokeStyle = "#fff"; ctx.fillStyle = "#000";
        ctx.strokeText(label, bb.left + 4, bb.top + li * laneH + 14);
        ctx.fillText(label, bb.left + 4, bb.top + li * laneH + 14);
      });
      ctx.restore();
    };
    const opts = { title: "zones (top: model zone, bottom: controller zone)", width: w, height: 110,
                   scales: { x: { time: false, range: xScale }, y: { range: [0, 1] } },
                   axes: [{ label: "t (s)" }, { show: false }], series: [{}, { show: false }],
                   legend: { show: false }, hooks: { draw: [draw] } };
    const plot = new uPlot(opts, [S.cols.t, S.cols.t.map(() => null)], el);
    S.charts.push({ plot, keys: null });
    const leg = [];
    S.zoneNames.forEach((n, i) => leg.push(`<span class="sw" style="background:${PALETTE[i % PALETTE.length]}"></span>${n}`));
    const cl = [];
    S.czoneNames.forEach((n, i) => cl.push(`<span class="sw" style="background:${PALETTE[i % PALETTE.length]}"></span>${n}`));
    $("zone-legend").innerHTML = "model zone: " + leg.join("") + "<br>controller zone: " + cl.join("");
  }

  function frame() {
    if (S.dirty) {
      S.dirty = false;
      trim();
      const want = measurement() + "/" + drive();
      if (S.built !== want) build();
      for (const ch of S.charts) {
        if (ch.keys) ch.plot.setData(dataFor(ch.keys));
        else ch.plot.setData([S.cols.t, S.cols.t.map(() => null)]);
      }
      const now = wallMs();
      for (const pub of S.pendingPub) S.drawLat.push(now - pub * 1000);
      S.pendingPub = [];
      if (S.drawLat.length > LAT_KEEP) S.drawLat.splice(0, S.drawLat.length - LAT_KEEP);
      $("clock").textContent = S.lastT === null ? "t = –" : "t = " + S.lastT.toFixed(2) + " s";
      const st = S.lastState;
      const a = $("armed");
      a.textContent = st && st.armed ? "armed" : "not armed";
      a.className = "pill" + (st && st.armed ? "" : " off");
    }
    if (S.pendingShown.length) {
      const now = wallMs();
      for (const ev of S.pendingShown) ev._shown = now / 1000;
      S.pendingShown = [];
    }
    requestAnimationFrame(frame);
  }

  function p95(a) {
    if (!a.length) return null;
    const s = a.slice().sort((x, y) => x - y);
    return s[Math.min(s.length - 1, Math.floor(0.95 * s.length))];
  }

  setInterval(() => {
    const p = p95(S.drawLat);
    $("latency").textContent = p === null ? "latency p95 – (service timestamps off)" : "latency p95 " + p.toFixed(0) + " ms";
  }, 1000);

  // -- status, limits, events ---------------------------------------------------------------------
  function fmt(v) {
    if (v === null || v === undefined) return "–";
    if (typeof v === "number") return Number.isInteger(v) ? String(v) : v.toPrecision(4);
    if (typeof v === "object") return JSON.stringify(v);
    return String(v);
  }
  function table(id, rows) {
    $(id).innerHTML = rows.map(([k, v]) => `<tr><td>${k}</td><td>${escapeHtml(fmt(v))}</td></tr>`).join("");
  }
  function escapeHtml(s) { return String(s).replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" }[c])); }

  function showStatus() {
    const s = S.status || {};
    table("status", [["t (s)", s.t], ["ticks", s.ticks], ["missed deadlines", s.missed_deadlines], ["armed", s.armed],
      ["pace", s.pace], ["faults", (s.faults || []).map((f) => f.fault).join(", ") || "none"], ["stop reason", s.stop_reason],
      ["published", s.published], ["dropped telemetry", s.dropped_telemetry], ["commands enabled", s.commands_enabled],
      ["commands accepted / rejected", (s.commands_accepted ?? "–") + " / " + (s.commands_rejected ?? "–")],
      ["reference override", s.ref_override]]);
    updateControls();
  }
  function showLimits() {
    const c = S.config || {}, sf = c.safety || {}, tl = c.telemetry || {};
    table("limits", [["rig", (c.rig || {}).kind], ["estimator", ((c.estimator || {}).kind || "–") + " / " + measurement()],
      ["controller", ((c.controller || {}).kind || "–") + " / " + drive()], ["loop rate (Hz)", (c.loop || {}).rate_hz],
      ["max T1 (°C)", sf.max_T1_C], ["max T2 (°C)", sf.max_T2_C], ["max voltage (V)", sf.max_voltage_V],
      ["max current (A)", sf.max_current_A], ["max heating (s)", sf.max_heating_s],
      ["strain range", "[" + fmt(sf.strain_min) + ", " + fmt(sf.strain_max) + "]"], ["stale after (s)", sf.stale_s],
      ["command reference range", "[" + fmt(tl.ref_min) + ", " + fmt(tl.ref_max) + "]"]]);
    const r = $("ref-value");
    if (typeof tl.ref_min === "number") { r.min = tl.ref_min; r.max = tl.ref_max; }
  }
  function showAlive() {
    const a = S.alive || {};
    const el = $("alive");
    el.textContent = a.alive ? "service alive" : "service gone";
    el.className = "pill" + (a.alive ? "" : " bad");
    $("rig").textContent = "rig " + (a.rig || "?");
    updateControls();
  }

  function eventText(ev) {
    const skip = new Set(["kind", "t", "wall", "schema", "_seq", "_pub", "_rx", "_shown", "_added", "_out"]);
    const rest = Object.keys(ev).filter((k) => !skip.has(k)).map((k) => k + "=" + fmt(ev[k])).join(" ");
    return (ev.t === null || ev.t === undefined ? "" : "t=" + Number(ev.t).toFixed(3) + " s  ") + ev.kind + "  " + rest;
  }
  function addEvent(ev) {
    if (ev._seq <= S.lastSeq) return;      // a replay after a reconnect: already shown
    S.lastSeq = ev._seq;
    ev._added = wallMs() / 1000;
    S.events.push(ev);
    const li = document.createElement("li");
    li.className = ev.kind;
    li.textContent = eventText(ev);
    li.dataset.seq = ev._seq;
    const list = $("events");
    list.insertBefore(li, list.firstChild);
    while (list.children.length > DOM_EVENTS) list.removeChild(list.lastChild);
    $("event-count").textContent = "(" + S.events.length + (S.events.length > DOM_EVENTS ? ", latest " + DOM_EVENTS + " listed" : "") + ")";
    if (ev.kind === "fault") {
      S.faults.push(ev);
      const b = $("fault-banner");
      b.hidden = false;
      b.textContent = "FAULT " + ev.fault + (ev.t !== null && ev.t !== undefined ? " at t = " + Number(ev.t).toFixed(3) + " s" : "") + ": " + (ev.detail || "") + " — output off";
    } else if (ev.kind === "armed") {
      $("fault-banner").hidden = true;
    }
    S.pendingShown.push(ev);
  }

  // -- controls ----------------------------------------------------------------------------------
  function updateControls() {
    const on = !!(S.hello && S.hello.controls && S.status && S.status.commands_enabled === true && S.alive && S.alive.alive);
    $("controls").hidden = !on;
  }
  async function send(kind, body) {
    const res = $("cmd-result");
    try {
      const r = await fetch("/api/cmd/" + kind, { method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body) });
      const j = await r.json();
      res.textContent = r.ok ? "sent " + j.sent + " " + JSON.stringify(j.payload) : "refused: " + j.error;
    } catch (e) { res.textContent = "failed: " + e; }
  }
  $("btn-arm").onclick = () => send("arm", { confirm: true });
  $("btn-stop").onclick = () => send("stop", { reason: "dashboard stop" });
  $("btn-ref").onclick = () => send("reference", { value: parseFloat($("ref-value").value) });

  // -- the stream ----------------------------------------------------------------------------------
  function connect() {
    const es = new EventSource("/api/stream");
    S.es = es;
    es.onopen = () => { S.connected = true; $("link").textContent = "live"; $("link").className = "pill"; };
    es.onerror = () => { S.connected = false; S.reconnects++; $("link").textContent = "reconnecting"; $("link").className = "pill bad"; };
    es.addEventListener("hello", (m) => {
      const h = JSON.parse(m.data);
      if (S.boot !== null && S.boot !== h.server_boot && h.resumed_after !== null) {
        es.close(); S.lastSeq = 0; connect(); return;     // a new dashboard process: start from its log
      }
      S.hello = h; S.boot = h.server_boot;
      S.window_s = h.window_s; S.zoneNames = h.zone_names; S.czoneNames = h.controller_zone_names;
      S.cols = emptyCols(); S.lastT = null; S.dirty = true;   // the state history follows
      updateControls();
    });
    es.addEventListener("config", (m) => { S.config = JSON.parse(m.data); showLimits(); S.dirty = true; });
    es.addEventListener("status", (m) => { S.status = JSON.parse(m.data); showStatus(); });
    es.addEventListener("alive", (m) => { S.alive = JSON.parse(m.data); showAlive(); });
    es.addEventListener("event", (m) => addEvent(JSON.parse(m.data)));
    es.addEventListener("history", (m) => { for (const p of JSON.parse(m.data)) push(p); });
    es.addEventListener("state", (m) => {
      const now = wallMs();
      const pts = JSON.parse(m.data);
      S.batches++;
      for (const p of pts) {
        push(p);
        S.live++;
        if (typeof p._out === "number") S.outT.push(p._out);    // the dashboard's send time (its own clock)
        if (typeof p._pub === "number") {
          S.rxLat.push(now - p._pub * 1000);
          if (typeof p._rx === "number") S.hopLat.push((p._rx - p._pub) * 1000);
          S.pendingPub.push(p._pub);
        }
      }
      if (S.rxLat.length > LAT_KEEP) S.rxLat.splice(0, S.rxLat.length - LAT_KEEP);
      if (S.hopLat.length > LAT_KEEP) S.hopLat.splice(0, S.hopLat.length - LAT_KEEP);
      if (S.outT.length > LAT_KEEP) S.outT.splice(0, S.outT.length - LAT_KEEP);
    });
  }

  // what a test (or a curious operator in the console) can read
  window.orcaDash = {
    stats: () => ({
      nowMs: wallMs(), points: S.points, livePoints: S.live, outT: S.outT.slice(), batches: S.batches, lastT: S.lastT, connected: S.connected, reconnects: S.reconnects,
      chartPoints: S.cols.t.length, rxLatMs: S.rxLat.slice(), drawLatMs: S.drawLat.slice(), hopLatMs: S.hopLat.slice(),
      events: S.events.map((e) => ({ seq: e._seq, kind: e.kind, t: e.t, wall: e.wall, fault: e.fault,
                                    pub: e._pub, rx: e._rx, added: e._added, shown: e._shown })),
      alive: S.alive, status: S.status, controlsShown: !$("controls").hidden,
      bannerText: $("fault-banner").hidden ? null : $("fault-banner").textContent,
    }),
    lastRef: () => (S.lastState ? num(S.lastState.ref) : null),
  };

  window.addEventListener("resize", () => { for (const ch of S.charts) ch.plot.setSize({ width: chartWidth(), height: ch.plot.height }); });
  connect();
  requestAnimationFrame(frame);
})();
