/* host-ilc live view: the run's state, from server-sent events (or, in a report, from the data in the page),
   drawn with uPlot. Nothing here can start a trial or change a voltage: besides the stream, the only request the
   page makes is POST /abort, with the run's token. The messages and how they change the state are those of
   host_ilc/lab/live.py (LiveHub._apply); units s, cm, kV. */
(function () {
  "use strict";
  var $ = function (id) { return document.getElementById(id); };
  var view = { state: blank(), renders: 0, messages: 0, errors: [], mode: "live", connected: false, abort: null,
               renderMs: [] };  // the last renders' durations (bench/learn_overhead.py --live prints them)
  window.hilcLive = view;
  var token = new URLSearchParams(location.search).get("token") || "";
  window.addEventListener("error", function (e) { view.errors.push(String(e.message)); });

  function blank() {
    return { header: null, rows: [], trial: null, previous: null, status: null, clock: null, events: [],
             banner: null, stop: null, abort: null };
  }
  // a trial's states before it ends, in order (live.py's IN_PROGRESS; the browser test checks both agree)
  var IN_PROGRESS = ["uploading", "armed", "playing"];
  var TRIAL_STATE = {
    uploading: "uploading the table and the feet, verifying, syncing the clock",
    armed: "armed: the trial starts on the device's clock",
    playing: "playing"
  };
  function strip(m) { var o = Object.assign({}, m); delete o.kind; delete o.seq; return o; }
  function push(a, b) { for (var i = 0; i < b.length; i++) a.push(b[i]); }

  // ---------------------------------------------------------------- the state (as LiveHub._apply)
  function apply(s, m) {
    switch (m.kind) {
      case "run":
        s.header = m.header; s.rows = (m.header.rows || []).slice(); s.trial = null; s.previous = null;
        s.stop = null; s.banner = null; return ["all"];
      case "trial":
        if (s.trial && s.trial.y && s.trial.status === "ok") s.previous = { itn: s.trial.itn, y: s.trial.y };
        s.trial = Object.assign(strip(m), { frames_t: [], frames_x: [], y: null, status: "uploading" });
        return ["trial", "volt", "feet", "status"];
      case "phase":
        if (s.trial && IN_PROGRESS.indexOf(s.trial.status) >= 0) s.trial.status = m.phase;
        return ["trial", "status", "cursor"];
      case "frames":
        if (s.trial) { push(s.trial.frames_t, m.t); push(s.trial.frames_x, m.x); }
        return ["trial", "status"];
      case "status": s.status = strip(m); return ["status", "cursor"];
      case "clock": s.clock = strip(m); return ["status"];
      case "event":
        s.events.push(strip(m));
        if (s.events.length > 50) s.events.splice(0, s.events.length - 50);
        if (s.trial && m.name === "FOOT") s.trial.feet_now = m.state;
        if (s.trial && m.name === "TRIAL_DONE") s.trial.feet_now = 0;
        return ["events", "status"];
      case "trial_end":
        s.rows.push(m.row);
        if (s.trial) { s.trial.y = m.y; s.trial.status = m.row.status; }
        s.banner = m.banner || (s.banner && s.banner.level === "fault" ? s.banner : null);
        return ["history", "trial", "status", "banner"];
      case "banner": s.banner = m.banner; return ["banner"];
      case "stop":
        s.stop = strip(m);
        if (s.trial && IN_PROGRESS.indexOf(s.trial.status) >= 0) s.trial.status = m.interrupted ? "aborted" : "stopped";
        return ["banner", "status", "abort", "cursor"];
      case "abort": s.abort = strip(m); return ["banner", "abort"];
    }
    return [];
  }

  // ---------------------------------------------------------------- formatting
  function fmt(v, d) { return v === null || v === undefined || !isFinite(v) ? "–" : Number(v).toFixed(d); }
  function clock(sec) {
    if (sec === null || sec === undefined) return "–";
    var s = Math.round(sec), h = Math.floor(s / 3600), m = Math.floor((s % 3600) / 60), r = s % 60;
    return (h ? h + ":" + String(m).padStart(2, "0") : m) + ":" + String(r).padStart(2, "0");
  }
  function el(tag, text, cls) {
    var e = document.createElement(tag);
    if (text !== undefined && text !== null) e.textContent = text;
    if (cls) e.className = cls;
    return e;
  }
  function okRows(s) { return s.rows.filter(function (r) { return r.status === "ok" && r.maer !== null; }); }
  function best(s) {
    // the run's best as learn chose it (the latest row's best_itn: the law's estimate, else the denoised MAER),
    // else, for rows that do not say, the lowest measured MAER
    var ok = okRows(s), b = null, said = null;
    s.rows.forEach(function (r) { if (r.best_itn !== undefined && r.best_itn !== null) said = r.best_itn; });
    if (said !== null) ok.forEach(function (r) { if (r.itn === said) b = r; });
    if (b === null) ok.forEach(function (r) { if (b === null || r.maer < b.maer) b = r; });
    return b;
  }
  function bestBasis(s) {
    var basis = null;
    s.rows.forEach(function (r) { if (r.best_basis) basis = r.best_basis; });
    return basis === "estimate" ? " (on the estimate)" : basis === "denoised" ? " (denoised)" : "";
  }
  function runState(s) {
    if (s.stop) return s.stop.interrupted ? "interrupted" : "stopped";
    if (view.mode === "static") return "report";
    return s.header ? "running" : "waiting";
  }

  // ---------------------------------------------------------------- charts
  var charts = {};
  function width(id) { var e = $(id); return Math.max(320, (e && e.clientWidth) || 640); }
  function elapsed() {
    var s = view.state, st = s.status;
    if (!s.trial || !st || st.phase !== "playing" || st.itn !== s.trial.itn || s.trial.status !== "playing") return null;
    return Math.min(st.elapsed_s, s.trial.duration_s);
  }
  function cursorHook(u) {
    var at = elapsed();
    if (at === null) return;
    var x = u.valToPos(at, "x", true), ctx = u.ctx;
    ctx.save();
    ctx.setLineDash([]);
    ctx.strokeStyle = "#d92d20";
    ctx.lineWidth = 1.5 * (window.devicePixelRatio || 1);
    ctx.beginPath();
    ctx.moveTo(x, u.bbox.top);
    ctx.lineTo(x, u.bbox.top + u.bbox.height);
    ctx.stroke();
    ctx.restore();
  }
  function xRange() {
    return function (u, min, max) {
      var tr = view.state.trial, d = tr ? tr.duration_s : null;
      if (!d && view.state.header && view.state.header.t && view.state.header.t.length)
        d = view.state.header.t[view.state.header.t.length - 1];
      return d ? [0, d] : [min, max];
    };
  }
  function trialChart() {
    return new uPlot({
      width: width("trial-chart"), height: 280,
      legend: { live: false },
      scales: { x: { time: false, range: xRange() } },
      axes: [{ label: "time (s)" }, { label: "displacement (cm)", size: 64 }],
      series: [
        { label: "t (s)", value: function (u, v) { return fmt(v, 3); } },
        { label: "measured", stroke: "#1570ef", width: 1.2, spanGaps: true },
        { label: "previous ITN", stroke: "#98a2b3", width: 1, spanGaps: true },
        { label: "desired y_d", stroke: "#101828", dash: [6, 4], width: 2, spanGaps: true }
      ],
      hooks: { draw: [cursorHook] }
    }, [[], [], [], []], $("trial-chart"));
  }
  function voltChart() {
    return new uPlot({
      width: width("volt-chart"), height: 170,
      legend: { live: false },
      scales: { x: { time: false, range: xRange() } },
      axes: [{}, { label: "LUT voltage (kV)", size: 64 }],
      series: [
        { label: "t (s)", value: function (u, v) { return fmt(v, 3); } },
        { label: "voltage played", stroke: "#dc6803", width: 1.5 },
        { label: "v_max", stroke: "#d92d20", dash: [5, 4], width: 1 },
        { label: "v_min", stroke: "#98a2b3", dash: [2, 3], width: 1 }
      ],
      hooks: { draw: [cursorHook] }
    }, [[], [], [], []], $("volt-chart"));
  }
  function feetChart() {
    var step = uPlot.paths && uPlot.paths.stepped ? uPlot.paths.stepped({ align: 1 }) : undefined;
    var colors = ["#2e90fa", "#12b76a", "#7a5af8", "#f04438"];
    var series = [{ label: "t (s)", value: function (u, v) { return fmt(v, 3); } }];
    for (var f = 0; f < 4; f++)
      series.push({ label: "EA" + (f + 1), stroke: colors[f], width: 2, paths: step,
                    value: function (u, v, si) { return v === null || v === undefined ? "–" : (v - (si - 1) > 0.3 ? "on" : "off"); } });
    return new uPlot({
      width: width("feet-chart"), height: 190,
      legend: { show: false },
      scales: { x: { time: false, range: xRange() }, y: { auto: false, range: [-0.15, 3.95] } },
      axes: [{ label: "time (s)" }, { label: "feet (up: holding)", size: 64, splits: function () { return [0.35, 1.35, 2.35, 3.35]; },
              values: function (u, v) { return v.map(function (_x, i) { return "EA" + (i + 1); }); } }],
      series: series,
      hooks: { draw: [cursorHook] }
    }, [[], [], [], [], []], $("feet-chart"));
  }
  function maerChart() {
    return new uPlot({
      width: width("maer-chart"), height: 240,
      legend: { live: false },
      scales: { x: { time: false }, y: { distr: 3 } },
      axes: [{ label: "ITN", incrs: [1, 2, 5, 10, 20, 50, 100] }, { label: "MAER (%)", size: 64 }],
      series: [
        { label: "ITN" },
        { label: "MAER (measured)", stroke: "#1570ef", width: 2, points: { show: true, size: 6 } },
        { label: "true MAER", stroke: "#53b1fd", dash: [4, 3], width: 1, points: { show: true, size: 4 } },
        { label: "best", stroke: "#f79009", paths: function () { return null; },
          points: { show: true, size: 12, fill: "#fdb022", stroke: "#b54708" } },
        { label: "predicted floor", stroke: "#12b76a", dash: [6, 4], width: 1.5, points: { show: false } },
        { label: "target", stroke: "#d92d20", dash: [2, 3], width: 1.5, points: { show: false } },
        { label: "noise alone", stroke: "#7a5af8", dash: [2, 3], width: 1, points: { show: false } }
      ],
      hooks: { draw: [failedHook] }
    }, [[], [], [], [], [], [], []], $("maer-chart"));
  }
  function failedHook(u) {  // a dotted line at each ITN with a failed attempt
    var s = view.state, ctx = u.ctx;
    ctx.save();
    ctx.strokeStyle = "#f04438";
    ctx.setLineDash([3, 3]);
    s.rows.forEach(function (r) {
      if (r.status === "ok") return;
      var x = u.valToPos(r.itn, "x", true);
      if (!isFinite(x)) return;
      ctx.beginPath(); ctx.moveTo(x, u.bbox.top); ctx.lineTo(x, u.bbox.top + u.bbox.height); ctx.stroke();
    });
    ctx.restore();
  }

  function constant(n, v) { var a = new Array(n); for (var i = 0; i < n; i++) a[i] = (v === undefined ? null : v); return a; }

  function drawTrial() {
    var s = view.state, h = s.header || {}, tr = s.trial;
    if (!charts.trial) charts.trial = trialChart();
    var t = (tr && tr.t) || h.t || [];
    var yd = h.y_d && h.y_d.length === t.length ? h.y_d : constant(t.length);
    var prev = s.previous && s.previous.y && s.previous.y.length === t.length ? s.previous.y : constant(t.length);
    var data;  // measured first, so that the desired displacement is drawn on top of the camera's noise
    if (tr && tr.frames_t && tr.frames_t.length) data = uPlot.join([[tr.frames_t, tr.frames_x], [t, prev, yd]]);
    else data = [t, tr && tr.y && tr.y.length === t.length ? tr.y : constant(t.length), prev, yd];
    charts.trial.setData(data);
  }
  function drawVolt() {
    var s = view.state, h = s.header || {}, tr = s.trial;
    if (!charts.volt) charts.volt = voltChart();
    var t = (tr && tr.t) || [], v = (tr && tr.volts) || [];
    charts.volt.setData([t, v, constant(t.length, h.v_max_kv), constant(t.length, h.v_min_kv)]);
  }
  function drawFeet() {
    var tr = view.state.trial;
    if (!charts.feet) charts.feet = feetChart();
    var t = (tr && tr.t) || [], ev = ((tr && tr.feet) || []).slice().sort(function (a, b) { return a[0] - b[0]; });
    var lines = [t];
    var masks = new Array(t.length), j = 0, mask = 0;
    for (var k = 0; k < t.length; k++) {
      while (j < ev.length && ev[j][0] <= k) { mask = ev[j][1]; j++; }
      masks[k] = mask;
    }
    for (var f = 0; f < 4; f++) {
      var a = new Array(t.length);
      for (var i = 0; i < t.length; i++) a[i] = f + ((masks[i] >> f) & 1 ? 0.7 : 0);
      lines.push(a);
    }
    charts.feet.setData(lines);
  }
  function drawHistory() {
    var s = view.state, h = s.header || {}, ok = okRows(s), b = best(s);
    var tbody = $("maer-table").tBodies[0];
    tbody.textContent = "";
    s.rows.forEach(function (r) {
      var tr = el("tr", null, r.status === "ok" ? (b && r === b ? "best" : "") : "failed");
      tr.dataset.itn = r.itn;
      var note = r.status === "ok" ? (b && r === b ? "★ best" + bestBasis(s) : "") : (r.reason || "failed");
      if (r.note) note = (note ? note + "; " : "") + r.note;
      if (r.status === "ok" && h.target_maer && r.maer < h.target_maer) note = (note ? note + "; " : "") + "below target";
      [r.itn, r.attempt || 0, r.status, fmt(r.maer, 3), fmt(r.true_maer, 3), note].forEach(function (v) {
        tr.appendChild(el("td", String(v)));
      });
      tbody.appendChild(tr);
    });
    if (!ok.length) return;
    if (!charts.maer) charts.maer = maerChart();
    var x = ok.map(function (r) { return r.itn; });
    var n = x.length;
    var pos = function (v) { return v && v > 0 ? v : null; };
    charts.maer.setData([
      x,
      ok.map(function (r) { return pos(r.maer); }),
      ok.map(function (r) { return pos(r.true_maer); }),
      ok.map(function (r) { return r === b ? r.maer : null; }),
      constant(n, pos(h.floor_maer)),
      constant(n, pos(h.target_maer)),
      constant(n, pos(h.noise_maer))
    ]);
  }
  function redrawCursor(all, d) {  // the charts whose data did not change: their elapsed-time line moved
    ["volt", "feet", "trial"].forEach(function (k) { if (charts[k] && !all && !d[k]) charts[k].redraw(false); });
  }

  // ---------------------------------------------------------------- panels
  function kv(rows) {
    var tbody = $("status-table").tBodies[0];
    tbody.textContent = "";
    rows.forEach(function (r) {
      var tr = el("tr");
      tr.appendChild(el("th", r[0]));
      var td = el("td", r[1]);
      if (r[2]) td.id = r[2];
      tr.appendChild(td);
      tbody.appendChild(tr);
    });
  }
  function deviceState(s) {
    var st = s.status, state = runState(s);
    if (state === "interrupted") return "aborted: output 0, feet off";
    if (state === "stopped" || state === "report") return "ready: output 0, feet off";
    if (s.trial && IN_PROGRESS.indexOf(s.trial.status) >= 0) return TRIAL_STATE[s.trial.status];
    if (!st) return "–";
    if (st.phase === "playing") return "playing";
    if (st.phase === "probing") return "playing the probe trial (before ITN 0)";
    if (st.phase === "preparing") return "uploading, verifying, syncing";
    if (st.phase === "resting") return "ready (resting)";
    if (st.phase === "settling") return "ready (waiting for the robot to settle)";
    return st.phase;
  }
  function drawStatus() {
    var s = view.state, h = s.header || {}, st = s.status, tr = s.trial, c = s.clock, b = best(s);
    document.body.dataset.runState = runState(s);
    $("run-title").textContent = h.title ? h.title + (h.run_dir ? " — " + h.run_dir : "") : "live view";
    var where = "–";
    if (st) {
      where = "ITN " + st.itn + "/" + st.last_itn + (st.attempt ? " (attempt " + (st.attempt + 1) + ")" : "") + "  " + st.phase;
      if (st.phase === "playing") where += "  " + fmt(Math.min(st.elapsed_s, st.duration_s), 1) + " / " + fmt(st.duration_s, 1) + " s";
      if (st.phase === "resting") where += ", " + fmt(Math.max(0, st.duration_s - st.elapsed_s), 0) + " s to go";
    }
    if (s.stop) where = s.stop.text.split(":")[0] + (tr ? " (last: ITN " + tr.itn + ", " + tr.status + ")" : "");
    var rows = [
      ["run", runState(s)],
      ["now", where],
      ["time left", st && !s.stop ? "~" + clock(st.eta_s) : "–"],
      ["device", deviceState(s)],
      ["frames this trial", tr ? String(tr.frames_t.length) : "0", "frames-count"],
      ["clock sync", c ? "offset " + fmt(c.offset_s, 4) + " s, drift " + fmt(c.drift_ppm, 0) + " ppm" +
        (Math.abs(c.drift_ppm) > 1e4 ? " (device clock ×" + fmt(1 + c.drift_ppm * 1e-6, 3) + ")" : "") : "–"],
      ["", c ? "residual " + fmt(1e3 * c.residual_rms_s, 3) + " ms, RTT min " + fmt(1e3 * c.rtt_min_s, 2) + " ms, " + (c.samples_used || 0) + " pings" : ""],
      ["best", b ? "ITN " + b.itn + ": " + fmt(b.maer, 3) + " %" : "–"],
      ["predicted floor", h.floor_maer !== undefined && h.floor_maer !== null ? fmt(h.floor_maer, 3) + " % (plant " + (h.floor_plant || "?") + ")" : "–"],
      ["target", h.target_maer ? fmt(h.target_maer, 3) + " %" : "none"],
      ["noise alone", h.noise_maer ? fmt(h.noise_maer, 2) + " % (σ " + h.noise_cm + " cm)" : "–"],
      ["law", h.law ? h.law + " (" + h.domain + "), gait " + h.gait : (h.kind || "–")],
      ["port", h.port || "–"],
      ["firmware", h.firmware || "–"]
    ];
    kv(rows);
    var feet = $("feet");
    feet.textContent = "";
    var mask = 0;
    if (tr && tr.status === "playing" && !s.stop) {
      if (tr.feet_now !== undefined) mask = tr.feet_now;
      else {
        var at = elapsed(), k = at === null ? -1 : Math.floor(at * (h.knot_rate_hz || 25) + 1e-9);
        (tr.feet || []).forEach(function (e) { if (e[0] <= k) mask = e[1]; });
      }
    }
    for (var f = 0; f < 4; f++) {
      var d = el("span", null, "foot" + ((mask >> f) & 1 ? " on" : ""));
      d.appendChild(el("i"));
      d.appendChild(document.createTextNode("EA" + (f + 1)));
      feet.appendChild(d);
    }
    var title = "trial";
    if (tr) title = (tr.label ? tr.label + " — " : "") + "ITN " + tr.itn + (tr.attempt ? " (attempt " + (tr.attempt + 1) + ")" : "");
    $("trial-title").textContent = title;
    $("trial-state").textContent = tr ? tr.status : "";
  }
  function drawEvents() {
    var ol = $("events");
    ol.textContent = "";
    view.state.events.slice(-20).reverse().forEach(function (e) {
      var parts = Object.keys(e).filter(function (k) { return k !== "name" && k !== "host_s"; })
        .map(function (k) { return k + "=" + e[k]; });
      ol.appendChild(el("li", e.name + (parts.length ? " " + parts.join(" ") : "")));
    });
  }
  function drawBanner() {
    var s = view.state, box = $("banner"), lines = [];
    if (s.banner) lines.push([s.banner.level, s.banner.text]);
    if (s.abort && !s.stop) lines.push(["info", "Abort requested from the live view: the trial is being aborted…"]);
    if (s.stop) lines.push([s.stop.interrupted ? "fault" : "info", s.stop.text]);
    else if (view.mode === "live" && !token)
      lines.push(["warning", "this address has no token: open the one host-ilc printed (…/?token=…) to see the run"]);
    else if (view.mode === "live" && !view.everConnected && view.refused)
      lines.push(["warning", "the run's stream refused this page: its token is not this run's (open the address " +
                             "host-ilc printed), or the run is over"]);
    else if (view.mode === "live" && s.header && !view.connected)
      lines.push(["warning", "lost the connection to host-ilc; retrying (the run goes on without this page)"]);
    box.textContent = "";
    box.hidden = !lines.length;
    if (!lines.length) return;
    var top = lines.some(function (l) { return l[0] === "fault"; }) ? "fault" : lines.some(function (l) { return l[0] === "warning"; }) ? "warning" : "info";
    box.className = "banner " + top;
    lines.forEach(function (l) { box.appendChild(el("div", l[1], "line " + l[0])); });
  }
  function drawAbort() {
    var s = view.state, b = $("abort");
    b.hidden = view.mode !== "live";
    b.disabled = !(view.connected && s.header && !s.stop && !s.abort);
    b.className = s.abort ? "sent" : "";
    b.textContent = s.abort && !s.stop ? "Aborting…" : "Abort";
  }
  function drawConn() {
    var p = $("conn");
    if (view.mode === "static") { p.textContent = "report"; p.className = "pill ended"; return; }
    if (view.state.stop) { p.textContent = "run over"; p.className = "pill ended"; return; }
    p.textContent = view.connected ? "live" : "connecting…";
    p.className = "pill " + (view.connected ? "live" : "lost");
  }

  // ---------------------------------------------------------------- rendering, at most 5 times a second
  // (twice a second when a beat only moves the elapsed-time line and the status: the page's drawing shares the
  // lab PC's CPUs with the run, and on emu:// with the emulated firmware)
  var dirty = {}, pending = false, lastDraw = 0, BUSY_MS = 200, QUIET_MS = 500;
  function mark(keys) {
    keys.forEach(function (k) { dirty[k] = true; });
    if (pending) return;
    pending = true;
    var quiet = Object.keys(dirty).every(function (k) { return k === "status" || k === "cursor"; });
    setTimeout(render, Math.max(0, (quiet ? QUIET_MS : BUSY_MS) - (Date.now() - lastDraw)));
  }
  function render() {
    pending = false;
    lastDraw = Date.now();
    var d = dirty, all = d.all, t0 = window.performance ? performance.now() : Date.now();
    dirty = {};
    try {
      if (all || d.trial) drawTrial();
      if (all || d.volt) drawVolt();
      if (all || d.feet) drawFeet();
      if (all || d.history) drawHistory();
      if (all || d.status) drawStatus();
      if (all || d.events) drawEvents();
      drawBanner();
      drawAbort();
      drawConn();
      if (d.cursor) redrawCursor(all, d);
      view.renders++;
      view.renderMs.push((window.performance ? performance.now() : Date.now()) - t0);
      if (view.renderMs.length > 200) view.renderMs.shift();
    } catch (e) {
      view.errors.push(String(e && e.stack || e));
    }
  }
  window.addEventListener("resize", function () {
    Object.keys(charts).forEach(function (k) {
      var id = { trial: "trial-chart", volt: "volt-chart", feet: "feet-chart", maer: "maer-chart" }[k];
      charts[k].setSize({ width: width(id), height: charts[k].height });
    });
  });

  // ---------------------------------------------------------------- the stream and the abort
  function connect() {
    if (!token) { mark(["banner"]); return; }
    var es = new EventSource("events?token=" + encodeURIComponent(token));
    es.onopen = function () { view.connected = view.everConnected = true; mark(["banner", "abort"]); };
    es.onmessage = function (e) {
      var m = JSON.parse(e.data);
      view.messages++;
      view.connected = view.everConnected = true;
      if (m.kind === "snapshot") { view.state = Object.assign(blank(), m.state); mark(["all"]); return; }
      mark(apply(view.state, m));
      if (m.kind === "stop") es.close();
    };
    es.onerror = function () {
      view.connected = false;
      if (es.readyState === 2 && !view.everConnected) view.refused = true;  // closed for good: a 403, not a retry
      if (view.state.stop) es.close();
      mark(["banner"]);
    };
    view.source = es;
  }
  $("abort").addEventListener("click", function () {
    var s = view.state, tr = s.trial;
    var what = tr ? "ITN " + tr.itn : "the run";
    if (!window.confirm("Abort " + what + "? The device stops the trial at once (output 0, feet off), as Ctrl-C does. " +
                        "The saved trials stay; continue later with host-ilc learn --resume.")) return;
    var b = $("abort");
    b.disabled = true;
    fetch("abort", { method: "POST", headers: { "X-Live-Token": token }, cache: "no-store" })
      .then(function (r) {
        view.abort = r.status;
        if (r.status === 403) { s.banner = { level: "fault", text: "Abort refused: this page's token is not the run's (open the URL the terminal printed)" }; }
        else if (r.status === 409) { s.banner = { level: "info", text: "the run had already stopped" }; }
        else if (!s.abort) { s.abort = { requested: true, by: "this page" }; }
        mark(["banner", "abort"]);
      })
      .catch(function () {
        s.banner = { level: "fault", text: "Abort could not reach host-ilc: press Ctrl-C in its terminal" };
        mark(["banner", "abort"]);
      });
  });

  var data = $("hilc-data");
  if (data) {  // a report: the run's data is in the page
    view.mode = "static";
    var report = JSON.parse(data.textContent);
    view.state = Object.assign(blank(), report.state);
    var trials = report.trials || [];
    var select = $("trial-select");
    if (trials.length) {
      select.hidden = false;
      trials.forEach(function (t, i) {
        var o = el("option", "ITN " + t.itn + (t.attempt ? " attempt " + (t.attempt + 1) : "") + (t.status !== "ok" ? " (failed)" : "") + (t.note ? " " + t.note : ""));
        o.value = String(i);
        select.appendChild(o);
      });
      var shown = report.shown === undefined ? trials.length - 1 : report.shown;
      select.value = String(shown);
      var choose = function (i) {
        var t = trials[i], prev = null;
        for (var j = i - 1; j >= 0; j--) if (trials[j].status === "ok" && trials[j].y) { prev = { itn: trials[j].itn, y: trials[j].y }; break; }
        view.state.trial = Object.assign({ frames_t: [], frames_x: [] }, t);
        view.state.previous = prev;
        mark(["trial", "volt", "feet", "status"]);
      };
      select.addEventListener("change", function () { choose(Number(select.value)); });
      choose(shown);
    }
    mark(["all"]);
  } else {
    mark(["all"]);
    connect();
  }
})();
