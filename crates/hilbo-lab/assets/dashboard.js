// The hilbo dashboard page: draws a DashboardState (sent whole by the
// server on every change, or inlined in a static report) with uPlot.
(function () {
  "use strict";
  const STATIC = window.HILBO_STATIC;
  // The session token: in the page itself (every command needs it), or in
  // the address the page was opened with.
  const TOKEN = window.HILBO_TOKEN || new URLSearchParams(location.search).get("token");
  const $ = (id) => document.getElementById(id);
  const C = { blue: "#1f6fd1", green: "#1a9b5a", orange: "#e07b00", red: "#d33a2c", grey: "#8a96a3", purple: "#7a4fd0" };
  const band = (hex, a) => {
    const n = parseInt(hex.slice(1), 16);
    return "rgba(" + (n >> 16) + "," + ((n >> 8) & 255) + "," + (n & 255) + "," + a + ")";
  };
  let state = null;
  const charts = {};

  // ---------- formatting ----------
  const num = (v, d) => (v === null || v === undefined || !isFinite(v) ? "–" : Number(v).toFixed(d));
  function clock(s) {
    if (s === null || s === undefined || !isFinite(s)) return "–";
    s = Math.max(0, Math.round(s));
    const h = Math.floor(s / 3600), m = Math.floor((s % 3600) / 60), x = s % 60;
    const mm = h > 0 ? String(m).padStart(2, "0") : String(m);
    return (h > 0 ? h + ":" : "") + mm + ":" + String(x).padStart(2, "0");
  }
  const sd = (e) => Math.sqrt(Math.max(0, e.variance));
  function el(tag, cls, text) {
    const e = document.createElement(tag);
    if (cls) e.className = cls;
    if (text !== undefined) e.textContent = text;
    return e;
  }
  function unit() { return state && state.session ? state.session.unit : "W"; }
  function params() { return state && state.session ? state.session.parameters : []; }
  function pname(p) { return p.name + (p.unit ? " (" + p.unit + ")" : ""); }

  // ---------- charts ----------
  function width(id) { return Math.max(280, $(id).clientWidth || 600); }
  function makeChart(key, id, opts, data, height) {
    if (charts[key]) return charts[key];
    opts.width = width(id);
    opts.height = height || 240;
    opts.legend = { show: false };
    charts[key] = { plot: new uPlot(opts, data, $(id)), id: id };
    return charts[key];
  }
  function setData(key, data) {
    const c = charts[key];
    if (c) c.plot.setData(data, true);
  }
  window.addEventListener("resize", () => {
    for (const k in charts) charts[k].plot.setSize({ width: width(charts[k].id), height: charts[k].plot.height });
  });
  const points = (color, size) => ({ show: true, size: size || 6, fill: color, stroke: color });
  const noLine = () => null;

  function currentChart() {
    const cur = state.current;
    const inc = state.incumbent;
    const x = cur ? cur.elapsed_s : [];
    const m = cur ? cur.mean : [], s = cur ? cur.sd : [];
    const im = x.map(() => (inc ? inc.mean : null));
    const is = inc ? inc.sd : 0;
    const data = [x, cur ? cur.power : [], m, m.map((v, i) => v + 2 * s[i]), m.map((v, i) => v - 2 * s[i]),
      im, im.map((v) => (v === null ? null : v + 2 * is)), im.map((v) => (v === null ? null : v - 2 * is))];
    const u = unit();
    makeChart("current", "chart-current", {
      scales: { x: { time: false, range: (u, lo, hi) => [0, Math.max(30, Math.ceil((hi || 0) / 10) * 10)] } },
      axes: [{ label: "seconds since the setting changed" }, { label: "power (" + u + ")", size: 60 }],
      series: [{ label: "t (s)", value: (_, v) => num(v, 0) },
        { label: "breath", stroke: "#46505c", paths: noLine, points: points("#46505c", 7), value: (_, v) => num(v, 1) },
        { label: "estimate", stroke: C.blue, width: 2.5, points: { show: false } },
        { label: "+2σ", stroke: band(C.blue, 0.35), width: 1, points: { show: false } },
        { label: "−2σ", stroke: band(C.blue, 0.35), width: 1, points: { show: false } },
        { label: "incumbent", stroke: C.orange, width: 2, dash: [8, 5], points: { show: false } },
        { label: "+2σ*", stroke: band(C.orange, 0.3), width: 1, points: { show: false } },
        { label: "−2σ*", stroke: band(C.orange, 0.3), width: 1, points: { show: false } }],
      bands: [{ series: [3, 4], fill: band(C.blue, 0.14) }, { series: [6, 7], fill: band(C.orange, 0.2) }],
    }, data, 330);
    setData("current", data);
  }

  function ruleChart() {
    const cur = state.current;
    const x = cur ? cur.statistic.map((_, i) => i + 1) : [];
    const data = [x, cur ? cur.statistic : [], cur ? cur.threshold : []];
    makeChart("rule", "chart-rule", {
      scales: { x: { time: false } },
      axes: [{ label: "breaths in this evaluation", incrs: [1, 2, 5, 10, 20, 50] }, { label: "statistic", size: 60 }],
      series: [{ label: "breath", value: (_, v) => num(v, 0) },
        { label: "statistic", stroke: C.blue, width: 2, points: points(C.blue, 5), value: (_, v) => num(v, 3) },
        { label: "threshold", stroke: C.red, width: 2, dash: [6, 4], points: { show: false } }],
    }, data, 220);
    setData("rule", data);
  }

  function profileChart() {
    const now = state.device_now, next = state.device_next;
    const data = [now.percent, now.force_n, next ? next.force_n : now.percent.map(() => null)];
    makeChart("profile", "chart-profile", {
      scales: { x: { time: false, range: [0, 100] }, y: { range: (u, lo, hi) => [0, Math.max(50, hi * 1.1)] } },
      axes: [{ label: "% gait cycle" }, { label: "force (N)", size: 60 }],
      series: [{ label: "% gait", value: (_, v) => num(v, 0) },
        { label: "now", stroke: C.green, width: 3, fill: band(C.green, 0.12), points: { show: false } },
        { label: "next", stroke: C.purple, width: 2, dash: [7, 5], points: { show: false } }],
    }, data, 220);
    setData("profile", data);
    const t = now.params ? "On the device: assistance." : "On the device: zero assistance.";
    $("profile-note").textContent = t + (next ? " Dashed: the next setting." : " The next setting is chosen when this evaluation stops.");
  }

  function historyChart() {
    const ev = state.evaluations;
    const x = ev.map((e) => e.index);
    const mean = ev.map((e) => (e.estimate ? e.estimate.mean : null));
    const s = ev.map((e) => (e.estimate ? sd(e.estimate) : null));
    const expl = ev.map((e, i) => (e.phase === "exploration" ? mean[i] : null));
    const opt = ev.map((e, i) => (e.phase !== "exploration" ? mean[i] : null));
    let best = null;
    const bestSoFar = ev.map((e, i) => {
      if (e.told && !e.invalid && mean[i] !== null && (best === null || mean[i] < best)) best = mean[i];
      return best;
    });
    const hi = mean.map((v, i) => (v === null ? null : v + 2 * s[i]));
    const lo = mean.map((v, i) => (v === null ? null : v - 2 * s[i]));
    const data = [x, expl, opt, hi, lo, bestSoFar];
    // Whiskers: mean ± 2σ of each evaluation.
    const whiskers = (u) => {
      const ctx = u.ctx, d = u.data;
      ctx.save();
      ctx.lineWidth = 1.5 * devicePixelRatio;
      for (let i = 0; i < d[0].length; i++) {
        if (d[3][i] === null || d[4][i] === null) continue;
        const px = u.valToPos(d[0][i], "x", true);
        ctx.strokeStyle = d[1][i] !== null ? band(C.blue, 0.55) : band(C.green, 0.7);
        ctx.beginPath();
        ctx.moveTo(px, u.valToPos(d[3][i], "y", true));
        ctx.lineTo(px, u.valToPos(d[4][i], "y", true));
        ctx.stroke();
      }
      ctx.restore();
    };
    makeChart("history", "chart-history", {
      scales: { x: { time: false } },
      axes: [{ label: "evaluation", incrs: [1, 2, 5, 10, 20, 50] }, { label: "estimated cost (" + unit() + ")", size: 60 }],
      series: [{},
        { stroke: C.blue, paths: noLine, points: points(C.blue, 9) },
        { stroke: C.green, paths: noLine, points: points(C.green, 9) },
        { show: true, stroke: "transparent", paths: noLine, points: { show: false } },
        { show: true, stroke: "transparent", paths: noLine, points: { show: false } },
        { stroke: C.orange, width: 2.5, paths: uPlot.paths.stepped({ align: 1 }), points: { show: false } }],
      hooks: { draw: [whiskers] },
    }, data, 260);
    setData("history", data);
  }

  function slicesView() {
    const sl = state.slices;
    const box = $("slices");
    if (!sl) {
      if (!box.firstChild) box.appendChild(el("div", "empty", "The posterior appears after the first evaluation is told to the optimiser."));
      $("slices-title").textContent = "";
      return;
    }
    $("slices-title").textContent = "— " + sl.observations + " observations; incumbent " + num(sl.incumbent_mean, 1) + " ± " + num(sl.incumbent_sd, 1) + " " + unit();
    if (box.querySelector(".empty")) box.innerHTML = "";
    sl.slices.forEach((s, j) => {
      const key = "slice" + j;
      const upper = s.mean.map((m, i) => m + 2 * s.sd[i]);
      const lower = s.mean.map((m, i) => m - 2 * s.sd[i]);
      const data = [s.x, s.mean, upper, lower];
      if (!charts[key]) {
        const d = el("div", "slice");
        d.appendChild(el("h4", null, pname(s)));
        const c = el("div", "chart");
        c.id = "chart-" + key;
        d.appendChild(c);
        box.appendChild(d);
        const inc = { v: s.incumbent };
        makeChart(key, c.id, {
          legend: { show: false },
          scales: { x: { time: false } },
          axes: [{ size: 30 }, { size: 55 }],
          series: [{}, { stroke: C.blue, width: 2, points: { show: false } }, { stroke: band(C.blue, 0.3), width: 1, points: { show: false } }, { stroke: band(C.blue, 0.3), width: 1, points: { show: false } }],
          bands: [{ series: [2, 3], fill: band(C.blue, 0.14) }],
          hooks: { draw: [(u) => {
            const v = charts[key] ? charts[key].inc : inc.v;
            const px = u.valToPos(v, "x", true);
            const ctx = u.ctx;
            ctx.save();
            ctx.strokeStyle = C.orange; ctx.lineWidth = 2 * devicePixelRatio; ctx.setLineDash([5 * devicePixelRatio, 4 * devicePixelRatio]);
            ctx.beginPath(); ctx.moveTo(px, u.bbox.top); ctx.lineTo(px, u.bbox.top + u.bbox.height); ctx.stroke();
            ctx.restore();
          }] },
        }, data, 170);
      }
      charts[key].inc = s.incumbent;
      setData(key, data);
    });
  }

  // ---------- text views ----------
  function header() {
    const ph = state.phase;
    const p = $("phase");
    p.textContent = ph;
    p.className = "phase phase-" + ph;
    const cur = state.current;
    const st = $("status");
    const banner = $("banner");
    let status = "running", cls = "status", btxt = null, bcls = "";
    if (ph === "done") { status = "session over"; btxt = "The session is over." + (STATIC ? "" : " This page shows its final state."); bcls = "done"; }
    else if (STATIC) { status = "journal ends here"; btxt = "This journal ends before the session finished (interrupted); hilbo run --resume continues it."; bcls = "done"; }
    else if (ph === "idle") status = "waiting for the session";
    else if (state.paused) { status = "PAUSED"; cls += " paused"; btxt = "PAUSED — zero assistance. Press Resume to continue; the evaluation then restarts its estimate."; bcls = "paused"; }
    else if (cur && cur.held) { status = "HELD: " + cur.held.replace("_", " "); cls += " alarm"; btxt = "Evaluation held (" + cur.held.replace("_", " ") + "): zero assistance until it clears."; bcls = "alarm"; }
    else if (ph === "break") status = "break: zero assistance";
    st.textContent = status; st.className = cls;
    banner.textContent = btxt || ""; banner.className = "banner " + bcls + (btxt ? "" : " hidden");
    $("clock").textContent = clock(state.time_s);
    $("budget-left").textContent = clock(state.budget_left_s);
    $("budget-of").textContent = "of " + clock(state.budget_s);
    const frac = state.budget_s > 0 ? state.budget_left_s / state.budget_s : 0;
    $("budget-bar").style.width = (100 * frac).toFixed(1) + "%";
    $("breaths-accepted").textContent = state.breaths_accepted;
    $("breaths-rejected").textContent = state.breaths_rejected;
  }

  function settingLine(box, x) {
    box.innerHTML = "";
    if (!x) { box.appendChild(el("span", null, "zero assistance")); return; }
    params().forEach((p, j) => {
      const s = el("span", null, p.name + " ");
      s.appendChild(el("b", null, num(x[j], 2) + (p.unit ? " " + p.unit : "")));
      box.appendChild(s);
    });
  }

  function current() {
    const cur = state.current, inc = state.incumbent, u = unit();
    const n = cur ? cur.mean.length : 0;
    const again = cur && cur.remeasure_of !== null && cur.remeasure_of !== undefined ? " of #" + cur.remeasure_of : "";
    $("cur-title").textContent = cur ? "#" + cur.index + " · " + cur.phase + " · chosen by " + cur.proposer + again : (state.phase === "break" ? "— break" : "");
    const maxb = state.session ? state.session.max_breaths : 0;
    $("cur-breaths").innerHTML = "";
    $("cur-breaths").append(String(n), el("small", null, " / " + maxb));
    const est = $("cur-estimate");
    est.innerHTML = "";
    if (n > 0) est.append(num(cur.mean[n - 1], 1), el("small", null, " ± " + num(cur.sd[n - 1], 1) + " " + u));
    else est.textContent = "–";
    const ic = $("cur-incumbent");
    ic.innerHTML = "";
    if (inc) ic.append(num(inc.mean, 1), el("small", null, " ± " + num(inc.sd, 1) + " " + u));
    else ic.textContent = "–";
    const dec = $("cur-decision");
    if (n > 0 && cur.phase === "optimisation") {
      const sv = cur.statistic[n - 1], tv = cur.threshold[n - 1];
      const kind = state.session ? state.session.rule_kind : "";
      // Gittins continues above its threshold, sigma-offset below it.
      const crossed = kind === "gittins" ? sv <= tv : kind === "offset" ? sv > tv : false;
      const early = n < (state.session ? state.session.min_breaths : 0);
      dec.innerHTML = "";
      dec.append(num(sv, 2) + " vs " + num(tv, 2),
        el("small", null, early ? " · too early to stop" : crossed ? " · crossed" : " · continue"));
      dec.className = "big";
    } else if (cur) {
      dec.textContent = cur.phase === "exploration" ? "full window" : cur.phase === "validation" ? "fixed duration" : "–";
      dec.className = "big";
    } else { dec.textContent = "–"; dec.className = "big"; }
    settingLine($("cur-setting"), cur ? cur.setting : null);
    $("rule-name").textContent = state.session ? "— " + state.session.rule : "";
  }

  function logs() {
    const al = $("alarms");
    al.innerHTML = "";
    state.alarms.slice().reverse().forEach((a) => {
      const li = el("li");
      li.append(el("span", "t", clock(a.time_s)), el("span", "tag " + a.kind, a.kind.replace("_", " ")), a.message);
      al.appendChild(li);
    });
    if (!state.alarms.length) al.appendChild(el("li", "muted", "none"));
    $("alarm-count").textContent = state.alarms.length ? "(" + state.alarms.length + ")" : "";
    const rj = $("rejected");
    rj.innerHTML = "";
    state.rejected.slice().reverse().forEach((r) => {
      const li = el("li");
      li.append(el("span", "t", clock(r.time_s)), r.reason);
      rj.appendChild(li);
    });
    if (!state.rejected.length) rj.appendChild(el("li", "muted", "none (" + state.malformed + " malformed lines)"));
    const cm = $("commands");
    cm.innerHTML = "";
    state.commands.slice().reverse().forEach((c) => {
      const li = el("li");
      let t = c.command.command;
      if (c.command.setting) t += " [" + c.command.setting.map((v) => num(v, 2)).join(", ") + "]";
      li.append(el("span", "t", clock(c.time_s)), t);
      cm.appendChild(li);
    });
    if (!state.commands.length) cm.appendChild(el("li", "muted", "none yet"));
  }

  function live() { return !STATIC && state.live && state.phase !== "done"; }
  let tableKey = null;
  function table() {
    const t = $("eval-table");
    const head = t.tHead, body = t.tBodies[0];
    if (!head.rows.length) {
      const tr = head.insertRow();
      const left = ["#", "phase", "chosen by", "ended by", "told", "valid", ""];
      ["#", "phase", "chosen by"].concat(params().map((p) => p.name), ["breaths", "estimate", "±σ", "statistic", "ended by", "told", "valid", ""])
        .forEach((h) => tr.appendChild(el("th", left.includes(h) ? "l" : null, h)));
    }
    // Rebuilt only when it changed, so a row's button stays put under the pointer.
    const key = JSON.stringify([state.evaluations, live()]);
    if (key === tableKey) return;
    tableKey = key;
    let bestIdx = null, best = null;
    state.evaluations.forEach((e) => { if (e.told && !e.invalid && e.estimate && (best === null || e.estimate.mean < best)) { best = e.estimate.mean; bestIdx = e.index; } });
    body.innerHTML = "";
    state.evaluations.slice().reverse().forEach((e) => {
      const tr = body.insertRow();
      tr.id = "eval-row-" + e.index;
      if (e.invalid) tr.className = "invalid";
      else if (e.index === bestIdx) tr.className = "best";
      const by = e.proposer + (e.remeasure_of !== null && e.remeasure_of !== undefined ? " of #" + e.remeasure_of : "");
      const cells = [[e.index, "l"], [e.phase, "l"], [by, "l"]];
      params().forEach((_, j) => cells.push([e.setting.length ? num(e.setting[j], 2) : "zero"]));
      cells.push([e.breaths], [e.estimate ? num(e.estimate.mean, 1) : "–"], [e.estimate ? num(sd(e.estimate), 1) : "–"],
        [e.statistic === null || e.statistic === undefined ? "–" : num(e.statistic, 3)], [e.reason, "l"], [e.told ? "yes" : "no", "l"],
        [e.invalid ? "invalid: " + e.invalid : "yes", e.invalid ? "l why" : "l"]);
      cells.forEach(([v, c]) => tr.appendChild(el("td", c || null, String(v))));
      const act = el("td", "l");
      if (!e.invalid && live()) {
        const b = el("button", "btn small mark-invalid", "Mark invalid");
        b.type = "button";
        b.dataset.index = e.index;
        act.appendChild(b);
      }
      tr.appendChild(act);
    });
    if (!state.evaluations.length) { const tr = body.insertRow(); const td = el("td", "l muted", "none finished yet"); td.colSpan = 20; tr.appendChild(td); }
  }

  function summary() {
    const s = state.summary;
    $("summary-card").classList.toggle("hidden", !s);
    if (!s) return;
    const box = $("summary");
    box.innerHTML = "";
    const item = (k, v) => { const d = el("div", null, k); d.appendChild(el("b", null, v)); box.appendChild(d); };
    if (s.best_cost) item("best estimated cost", num(s.best_cost.mean, 1) + " " + s.unit + " (95 %: " + num(s.best_cost.lower95, 1) + "–" + num(s.best_cost.upper95, 1) + ")");
    if (s.reduction_pct !== null && s.reduction_pct !== undefined) item("reduction vs baseline", num(s.reduction_pct, 1) + " %");
    item("time used", clock(s.time_used_s) + " (" + clock(s.optimisation_time_s) + " optimising)");
    item("evaluations", s.evaluations + " (" + s.optimisation_evaluations + " optimising, " + num(s.evaluations_saved, 1) + " saved by stopping" +
      (s.invalid_evaluations ? ", " + s.invalid_evaluations + " invalid" : "") + ")");
    if (s.best_setting) item("best setting", params().map((p, j) => p.name + " " + num(s.best_setting[j], 2)).join(", "));
  }

  // ---------- controls ----------
  function message(text, ok) {
    const m = $("message");
    m.textContent = text;
    m.className = "message " + (ok ? "ok" : "err");
  }
  async function send(cmd) {
    const headers = { "Content-Type": "application/json" };
    if (TOKEN) headers.Authorization = "Bearer " + TOKEN;
    try {
      const r = await fetch("/api/command", { method: "POST", headers: headers, body: JSON.stringify(cmd) });
      const body = await r.json().catch(() => ({}));
      if (r.ok) message("sent: " + cmd.command + (cmd.command === "invalidate" ? (cmd.evaluation === null ? " (current)" : " #" + cmd.evaluation) : ""), true);
      else message(body.error || ("refused (" + r.status + ")"), false);
    } catch (e) { message("cannot reach the session: " + e, false); }
  }
  let formBuilt = false;
  function overrideForm() {
    if (formBuilt || !state.session) return;
    formBuilt = true;
    const box = $("override-fields");
    params().forEach((p, j) => {
      const l = el("label", null, pname(p) + " [" + p.lower + ", " + p.upper + "]");
      const i = el("input");
      i.type = "number"; i.step = "any"; i.id = "override-" + j; i.placeholder = p.lower + " – " + p.upper;
      l.appendChild(i);
      box.appendChild(l);
    });
  }
  function fillNext() {
    const x = (state.device_next && state.device_next.params) || (state.current && state.current.setting);
    if (!x) { message("no proposal to copy yet", false); return; }
    params().forEach((_, j) => { $("override-" + j).value = Number(x[j]).toFixed(2); });
  }
  function controls() {
    const live = !STATIC && state.live && state.phase !== "done";
    $("btn-pause").disabled = !live || state.paused;
    $("btn-resume").disabled = !live || !state.paused;
    $("btn-skip").disabled = !live || !state.current;
    $("btn-stop").disabled = !live;
    $("btn-override").disabled = !live;
    $("btn-invalidate").disabled = !live || !state.current;
  }
  // The reason is required: the server refuses a command without one too.
  function invalidate(index) {
    const reason = $("invalid-reason").value.trim();
    $("invalid-reason").classList.toggle("bad", !reason);
    if (!reason) { message("a reason is required to mark an evaluation invalid", false); return; }
    send({ command: "invalidate", evaluation: index, reason: reason });
  }
  function wire() {
    $("btn-pause").addEventListener("click", () => send({ command: "pause" }));
    $("btn-resume").addEventListener("click", () => send({ command: "resume" }));
    $("btn-skip").addEventListener("click", () => send({ command: "skip" }));
    $("btn-stop").addEventListener("click", () => { if (confirm("Stop the session now? This cannot be undone.")) send({ command: "stop" }); });
    $("btn-fill-next").addEventListener("click", fillNext);
    $("invalid-form").addEventListener("submit", (ev) => { ev.preventDefault(); invalidate(null); });
    $("eval-table").addEventListener("click", (ev) => {
      const b = ev.target.closest("button.mark-invalid");
      if (b) invalidate(Number(b.dataset.index));
    });
    $("override-form").addEventListener("submit", (ev) => {
      ev.preventDefault();
      const ps = params();
      const x = [];
      for (let j = 0; j < ps.length; j++) {
        const i = $("override-" + j);
        const v = parseFloat(i.value);
        const bad = !isFinite(v) || v < ps[j].lower || v > ps[j].upper;
        i.classList.toggle("bad", bad);
        if (!isFinite(v)) { message(ps[j].name + ": a number is needed", false); return; }
        x.push(v);
      }
      // The server applies the engine's checks (bounds, profile order, peak force).
      send({ command: "override", setting: x });
    });
  }

  // ---------- main ----------
  function render(s) {
    state = s;
    document.body.dataset.version = s.version;
    document.body.dataset.phase = s.phase;
    document.body.dataset.paused = s.paused;
    document.body.dataset.evaluations = s.evaluations.length;
    document.body.dataset.current = s.current ? s.current.index : "";
    document.body.dataset.invalid = s.evaluations.filter((e) => e.invalid).length;
    document.body.dataset.remeasuring = s.current && s.current.remeasure_of !== null && s.current.remeasure_of !== undefined ? s.current.remeasure_of : "";
    header(); current(); overrideForm(); controls(); logs(); table(); summary();
    currentChart(); ruleChart(); profileChart(); historyChart(); slicesView();
  }

  wire();
  if (STATIC) {
    $("controls-card").classList.add("hidden");
    $("conn").textContent = "report from the journal";
    render(STATIC);
  } else {
    const q = TOKEN ? "?token=" + encodeURIComponent(TOKEN) : "";
    const es = new EventSource("/api/events" + q);
    es.addEventListener("state", (e) => render(JSON.parse(e.data)));
    es.onopen = () => { $("conn").textContent = "live"; $("conn").className = "conn ok"; };
    es.onerror = () => {
      const over = state && (!state.live || state.phase === "done");
      $("conn").textContent = over ? "session over (server gone)" : "reconnecting…";
      $("conn").className = "conn bad";
      if (over) es.close();
    };
  }
})();
