// shakerlab console page: the WebSocket protocol of shakerlab/console/protocol.py, drawn with uPlot.
// Automation hooks (README): data-rig-state, data-leg="1".."6", data-telemetry-seq, data-action,
// data-iteration; window.shakerlabConsole.stats holds the telemetry received and its latencies.
(() => {
  "use strict";
  const $ = (id) => document.getElementById(id);
  let DOFS = [];                    // the rig's DOF names, as the welcome message states them (rig.dofs)
  const COLOURS = ["#1565c0", "#2e7d32", "#c62828", "#6a1b9a", "#ef6c00", "#00838f", "#5d4037", "#ad1457"];
  const S = {
    client: null, name: null, rig: null, control: null, ws: null, job: null,
    rows: [], names: [], tolerance: null, psd: null, pending: new Map(), nextId: 1,
    trace: null,                   // the telemetry traces, one per DOF: made by welcome
    charts: { traces: [], convergence: null, psd: null },
    stats: { received: 0, latencies: [], lastTime: null },
  };
  window.shakerlabConsole = S;     // S.send(op, args) -> Promise of the reply (automation)

  // ------------------------------------------------------------------ connection
  function pageName() {
    const q = new URLSearchParams(location.search).get("name");
    return q || "browser";
  }

  function connect() {
    const proto = location.protocol === "https:" ? "wss" : "ws";
    const ws = new WebSocket(`${proto}://${location.host}/ws?name=${encodeURIComponent(pageName())}`);
    S.ws = ws;
    ws.onopen = () => { $("link").textContent = "online"; $("link").className = "link up"; };
    ws.onclose = () => {
      $("link").textContent = "offline"; $("link").className = "link down";
      S.client = null; updateControl();
      for (const [, p] of S.pending) p.reject(new Error("connection closed"));
      S.pending.clear();
      setTimeout(connect, 1000);
    };
    ws.onmessage = (ev) => {
      let msg;
      try { msg = JSON.parse(ev.data); } catch (e) { return; }
      const h = HANDLERS[msg.type];
      if (h) h(msg);
    };
  }

  function send(op, args) {
    return new Promise((resolve, reject) => {
      if (!S.ws || S.ws.readyState !== WebSocket.OPEN) { reject(new Error("not connected")); return; }
      const id = S.nextId++;
      S.pending.set(id, { resolve, reject });
      S.ws.send(JSON.stringify({ op, id, args: args || {} }));
    });
  }

  S.send = send;
  setInterval(() => {
    if (S.ws && S.ws.readyState === WebSocket.OPEN && Date.now() - (S.lastPing || 0) > 900) {
      S.lastPing = Date.now(); send("ping").catch(() => {});
    }
  }, 1000);

  // ------------------------------------------------------------------ messages
  const HANDLERS = {
    welcome(m) {
      S.client = m.client; S.name = m.name; S.rig = m.rig; S.control = m.control;
      DOFS = m.rig.dofs.slice();
      S.trace = { t: [], r: DOFS.map(() => []), g: DOFS.map(() => []), dirty: false, last: -1 };
      $("rig-name").textContent = `${m.rig.name} · ${m.rig.backend}${m.rig.realtime ? " (real time)" : ""}`;
      $("backend-name").textContent = m.rig.backend;
      buildLegs(); buildCharts();
      S.rows = []; S.names = [];
      document.querySelector("#iterations tbody").innerHTML = "";
      if (m.job) { S.tolerance = m.job.tolerance; showJob(m.job); }
      for (const row of m.rows || []) addRow(row, m.job ? m.job.names : [], m.job ? m.job.tolerance : null);
      if (m.psd) showPsd(m.psd);
      $("events").innerHTML = "";
      for (const e of m.events || []) addEvent(e);
      showRuns(m.runs);
      updateControl();
    },
    reply(m) {
      const p = S.pending.get(m.id);
      if (!p) return;
      S.pending.delete(m.id);
      if (m.ok) p.resolve(m.result); else p.reject(Object.assign(new Error(m.error.message), { type: m.error.type }));
    },
    telemetry(m) {
      const st = $("rig-state");
      if (st.dataset.rigState !== m.state) { st.dataset.rigState = m.state; st.textContent = m.state; }
      setText($("alarms"), (m.alarms || []).join(" · "));
      showLegs(m.legs);
      showHealth(m.health);
      if (m.trace) addTrace(m.trace);
      S.control = m.control; updateControl();
      if (m.job) showJob(m.job);
      const seq = $("telemetry");
      seq.dataset.telemetrySeq = String(m.seq);
      if (Date.now() - (S.seqShown || 0) >= 500) { S.seqShown = Date.now(); seq.textContent = String(m.seq); }
      // rig -> page latency: from the moment the rig's state was read to its display here,
      // counted for messages that carry a new reading
      const st2 = S.stats;
      st2.received += 1;
      // a page in a background tab has its timers slowed down, not its messages: renew control here too
      if (Date.now() - (S.lastPing || 0) > 1000) { S.lastPing = Date.now(); send("ping").catch(() => {}); }
      if (m.time !== st2.lastTime && st2.latencies.length < 50000) {
        st2.latencies.push((Date.now() / 1000 - m.time) * 1000);
        st2.lastTime = m.time;
      }
    },
    job(m) {
      const j = m.job;
      if (!S.job || S.job.id !== j.id) {                 // a new job: fresh table and plots
        S.rows = []; S.names = []; S.psd = null;
        document.querySelector("#iterations tbody").innerHTML = "";
        document.querySelector("#iterations thead").innerHTML = "";
        drawConvergence();
      }
      S.tolerance = j.tolerance;
      showJob(j);
    },
    iteration(m) { addRow(m.row, m.names, m.tolerance); if (m.psd) showPsd(m.psd); },
    event(m) { addEvent(m); },
    runs(m) { showRuns(m.runs); },
  };

  // ------------------------------------------------------------------ rig state
  function buildLegs() {
    const box = $("legs"); box.innerHTML = "";
    for (let k = 1; k <= 6; k++) {
      const row = document.createElement("div"); row.className = "leg";
      row.innerHTML = `<span class="name">leg ${k}</span><span class="bar"><span class="mid"></span><span class="fill"></span></span>` +
        `<span class="val" data-leg="${k}">–</span>`;
      box.appendChild(row);
    }
  }

  function showLegs(legs) {
    if (!S.rig) return;
    const half = S.rig.half_stroke;
    for (let k = 1; k <= 6; k++) {
      const v = legs ? legs[k - 1] : null;
      const val = document.querySelector(`[data-leg="${k}"]`);
      if (!val) continue;
      const bar = val.previousElementSibling, fill = bar.querySelector(".fill");
      if (v === null || v === undefined) { val.textContent = "–"; fill.style.width = "0"; continue; }
      const mm = v * 1000;
      const text = (mm >= 0 ? "+" : "") + mm.toFixed(2);
      if (val.textContent === text) continue;       // unchanged: no layout, no repaint (a rig at rest)
      val.textContent = text;
      val.dataset.valueMm = mm.toFixed(4);
      const frac = Math.min(1, Math.abs(v) / half) * 50;
      fill.style.width = frac + "%";
      fill.style.left = (v >= 0 ? 50 : 50 - frac) + "%";
      bar.classList.toggle("warn", Math.abs(v) > 0.8 * half);
    }
  }

  function showHealth(h) {
    const now = Date.now();
    if (now - (S.healthShown || 0) < 500) return;      // twice a second is enough for counters
    S.healthShown = now;
    const body = document.querySelector("#health tbody");
    const rows = Object.entries(h || {}).map(([k, v]) => {
      const text = typeof v === "number" ? (Number.isInteger(v) ? String(v) : v.toPrecision(5)) : String(v);
      return `<tr><th>${esc(k)}</th><td>${esc(text)}</td></tr>`;
    });
    const html = rows.join("");
    if (body.dataset.html !== html) { body.innerHTML = html; body.dataset.html = html; }
  }

  // a DOM write only when the value changes: 25 telemetry updates a second otherwise repaint the page each time
  function setText(el, text) { if (el.textContent !== text) el.textContent = text; }
  function setWidth(el, width) { if (el.style.width !== width) el.style.width = width; }

  function updateControl() {
    const c = S.control || {};
    const mine = c.held && c.holder === S.client;
    setText($("control-text"), mine ? "you control the rig" : (c.held ? `view-only (${c.name} controls)` : "view-only"));
    setText($("control-btn"), mine ? "Release control" : "Take control");
    $("control-btn").disabled = !S.client || (c.held && !mine);
    for (const b of document.querySelectorAll("[data-control]")) b.disabled = !mine;
    $("estop").disabled = false;
  }

  function showJob(j) {
    S.job = j;
    setText($("job"), `${j.kind} ${j.label}: ${j.state}${j.stage ? " · " + j.stage : ""}`);
    const p = j.play;
    setWidth($("play-bar"), p && p.total ? (100 * p.done / p.total).toFixed(1) + "%" : (j.state === "done" ? "100%" : "0px"));
    setText($("play-text"), p ? `${p.label}: ${p.done} / ${p.total} samples` : "");
    setText($("ident-text"), j.ident_plays ? `identification: play ${j.ident_plays}` + (j.ident_expected ? ` of ${j.ident_expected}` : "") : "");
    setText($("message"), j.message || "");
  }

  function addEvent(e) {
    const li = document.createElement("li");
    li.textContent = `${new Date(e.time * 1000).toLocaleTimeString()} ${e.message}`;
    const ul = $("events"); ul.insertBefore(li, ul.firstChild);
    while (ul.children.length > 100) ul.removeChild(ul.lastChild);
  }

  function fillSelect(sel, values) {
    const keep = sel.value;
    sel.innerHTML = values.map((v) => `<option>${esc(v)}</option>`).join("");
    if (values.includes(keep)) sel.value = keep;
  }

  function showRuns(r) {
    if (!r) return;
    fillSelect($("target"), r.targets);
    fillSelect($("drive"), r.drives);
    fillSelect($("run"), r.runs.filter((x) => x.identified).map((x) => x.name));
    document.querySelector("#runs tbody").innerHTML = r.runs.map((x) =>
      `<tr data-run="${esc(x.name)}"><td>${esc(x.name)}</td><td>${esc(x.status)}</td><td>${x.iterations}</td>` +
      `<td>${x.report ? `<a href="${esc(x.report)}" target="_blank">report</a>` : "–"}</td></tr>`).join("");
  }

  // ------------------------------------------------------------------ iterations
  function addRow(row, names, tolerance) {
    if (!S.names.length && names && names.length) {
      S.names = names;
      document.querySelector("#iterations thead").innerHTML = "<tr><th>iteration</th>" +
        names.map((n) => `<th>${esc(n)}</th>`).join("") +
        "<th>worst</th><th>status</th><th>model error</th><th>worst's error mostly in</th></tr>";
    }
    if (tolerance !== null && tolerance !== undefined) S.tolerance = tolerance;
    if (S.rows.some((r) => r.iteration === row.iteration)) return;
    S.rows.push(row);
    const tol = S.tolerance;
    const tr = document.createElement("tr");
    tr.dataset.iteration = String(row.iteration);
    tr.innerHTML = `<td>${row.iteration}${row.best ? " ★" : ""}</td>` +
      row.values.map((v) => `<td class="${tol !== null && v <= tol ? "ok" : "bad"}">${v.toFixed(4)}</td>`).join("") +
      `<td>${esc(row.worst)} ${row.worst_value.toFixed(4)}</td><td>${esc(row.status || "")}</td>` +
      `<td>${row.model_error ? `${esc(row.model_error.name)} ${row.model_error.value.toFixed(2)}` : "–"}</td>` +
      `<td>${row.error_location ? `${esc(row.error_location.band)} ` +
        `${(100 * row.error_location.error_share).toFixed(0)} % ` +
        `(target ${(100 * row.error_location.target_share).toFixed(1)} %)` : "–"}</td>`;
    document.querySelector("#iterations tbody").appendChild(tr);
    drawConvergence();
  }

  // ------------------------------------------------------------------ charts
  function width(el) { return Math.max(200, el.clientWidth - 4); }
  const expTicks = (u, vals) => vals.map((v) => (v === null ? "" : v.toExponential(0)));

  function buildCharts() {
    const box = $("traces"); box.innerHTML = "";
    S.charts.traces = DOFS.map((d, i) => {
      const div = document.createElement("div"); box.appendChild(div);
      return new uPlot({
        title: d, width: Math.max(200, box.clientWidth / 2 - 12), height: 120, legend: { show: false },
        scales: { x: { time: false } }, cursor: { show: false },
        series: [{}, { stroke: "rgba(40,40,50,0.55)", width: 1.5 }, { stroke: COLOURS[i], width: 1 }],
        axes: [{ size: 24 }, { size: 46 }],
      }, [[], [], []], div);
    });
    const sel = $("psd-dof");
    sel.innerHTML = DOFS.map((d) => `<option>${d}</option>`).join("");
    sel.onchange = () => S.psd && showPsd(S.psd);
    drawConvergence();
  }

  function addTrace(tr) {
    if (!S.rig) return;
    const T = S.trace, fs = S.rig.sample_rate;
    const idx = tr.index;
    if (idx.length && idx[0] < T.last) { T.t = []; T.r = DOFS.map(() => []); T.g = DOFS.map(() => []); }
    for (let j = 0; j < idx.length; j++) {
      T.t.push(idx[j] / fs);
      for (let d = 0; d < DOFS.length; d++) {
        T.r[d].push(tr.response[d][j]);
        T.g[d].push(tr.target ? tr.target[d][j] : null);
      }
    }
    if (idx.length) T.last = idx[idx.length - 1];
    const keep = Math.round(10 * (tr.rate || 50));
    if (T.t.length > keep) {
      const cut = T.t.length - keep;
      T.t.splice(0, cut); for (let d = 0; d < DOFS.length; d++) { T.r[d].splice(0, cut); T.g[d].splice(0, cut); }
    }
    // at most 5 redraws a second (the page must not load the rig's machine); once a second for
    // a simulation faster than real time, whose traces come in excerpts anyway
    const wait = S.rig.realtime || S.rig.backend !== "sim" ? 200 : 1000;
    if (!T.dirty) { T.dirty = true; setTimeout(() => requestAnimationFrame(drawTraces), wait); }
  }

  function drawTraces() {
    const T = S.trace; T.dirty = false;
    if (document.hidden) return;
    S.charts.traces.forEach((u, d) => u.setData([T.t, T.g[d], T.r[d]]));
  }

  function drawConvergence() {
    const div = $("convergence");
    if (S.charts.convergence) { S.charts.convergence.destroy(); S.charts.convergence = null; }
    div.innerHTML = "";
    const names = S.names.length ? S.names : DOFS;
    const xs = S.rows.map((r) => r.iteration);
    const data = [xs, ...names.map((_, c) => S.rows.map((r) => r.values[c]))];
    const series = [{}, ...names.map((n, c) => ({ label: n, stroke: COLOURS[c % COLOURS.length], width: 2, points: { show: true } }))];
    if (S.tolerance) { series.push({ label: "tolerance", stroke: "#000", dash: [6, 4], width: 1 }); data.push(xs.map(() => S.tolerance)); }
    S.charts.convergence = new uPlot({
      width: width(div.parentElement), height: 200, scales: { x: { time: false }, y: { distr: 3 } },
      legend: { live: false }, series,
      axes: [{ label: "iteration", incrs: [1, 2, 5, 10] }, { size: 50 }],
    }, data, div);
  }

  function showPsd(p) {
    S.psd = p;
    const div = $("psd");
    if (S.charts.psd) { S.charts.psd.destroy(); S.charts.psd = null; }
    div.innerHTML = "";
    const d = Math.max(0, DOFS.indexOf($("psd-dof").value));
    S.charts.psd = new uPlot({
      width: width(div.parentElement), height: 200, scales: { x: { time: false }, y: { distr: 3 } },
      legend: { live: false },
      series: [{ label: "Hz" }, { label: `target ${DOFS[d]}`, stroke: "#99a", width: 1.5 },
        { label: `iteration ${S.rows.length} response`, stroke: COLOURS[d], width: 1 }],
      axes: [{ label: "Hz" }, { size: 60, values: expTicks }],
    }, [p.f, p.target[d], p.response[d]], div);
  }

  // ------------------------------------------------------------------ actions
  function num(id) { const v = $(id).value; return v === "" ? null : Number(v); }

  function jobArgs(kind) {
    const a = {};
    if (kind === "replicate" || kind === "identify") {
      a.target = $("target").value;
      const lo = num("band-lo"), hi = num("band-hi");
      if (lo !== null && hi !== null) a.band = [lo, hi];
      for (const [k, id] of [["period", "period"], ["realisations", "realisations"], ["steps", "steps"]]) {
        const v = num(id); if (v !== null) a[k] = v;
      }
    }
    if (kind === "replicate" || kind === "iterate") {
      const t = num("tolerance"), m = num("max-iterations");
      if (t !== null) a.tolerance = t;
      if (m !== null) a.max_iterations = m;
    }
    if (kind === "iterate") a.run = $("run").value;
    if (kind === "play") a.drive = $("drive").value;
    return a;
  }

  function act(kind) {
    send(kind, jobArgs(kind)).then(() => {}, (e) => {
      $("message").textContent = `${kind}: ${e.message}`;
      addEvent({ time: Date.now() / 1000, message: `${kind} refused: ${e.message}` });
    });
  }

  function estop() { act("estop"); }

  for (const b of document.querySelectorAll("[data-action]")) {
    b.addEventListener("click", () => act(b.dataset.action));
  }
  document.addEventListener("keydown", (e) => {
    if (e.key === "Escape") { e.preventDefault(); estop(); }
  }, true);

  $("control-btn").addEventListener("click", () => {
    const c = S.control || {};
    const mine = c.held && c.holder === S.client;
    send("control", { take: !mine }).then((info) => { S.control = info; updateControl(); },
      (e) => { $("message").textContent = e.message; });
  });

  $("upload-btn").addEventListener("click", async () => {
    const f = $("upload").files[0];
    if (!f) { $("message").textContent = "choose a file to upload"; return; }
    const q = new URLSearchParams({ kind: $("upload-kind").value, name: f.name, client: S.client || "" });
    try {
      const r = await fetch(`/api/upload?${q}`, { method: "POST", body: f });
      const j = await r.json();
      $("message").textContent = j.ok ? `uploaded ${j.name}` : `upload: ${j.error.message}`;
    } catch (e) { $("message").textContent = `upload: ${e.message}`; }
  });

  function esc(s) {
    return String(s).replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" }[c]));
  }

  connect();
})();
