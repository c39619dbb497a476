// smms console page: replay (GET /api/series, played here) and live (Server-Sent Events on
// /api/events). No dependencies, no build step. Every request carries the page's token.
"use strict";

const TOKEN = new URLSearchParams(location.search).get("token") || "";
const api = (p) => p + (p.includes("?") ? "&" : "?") + "token=" + encodeURIComponent(TOKEN);
const $ = (id) => document.getElementById(id);
const PALETTE = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2",
                 "#17becf", "#bcbd22", "#7f7f7f"];
const color = (a) => (a === 0 ? "#111" : PALETTE[(a - 1) % PALETTE.length]);
const LIVE_KEEP = 600; // live history samples kept for the plots

const S = {
  meta: null, series: null, live: null, t: 0, idx: 0, playing: false, speed: 1, last: null,
  yaw: -0.7, pitch: 0.45, target: null, lastSend: 0, paused: false, recording: false,
  hist: { t: [], sync: [], rates: [], lat: [] }, snap: null, picks: [],
};

// ------------------------------------------------------------------ geometry and drawing
function project(p, canvas) {
  const w = canvas.width, h = canvas.height, r = S.meta.reach || 1;
  if (S.meta.view === "2d") {
    const s = Math.min(w, h) * 0.46 / r;
    return [w / 2 + s * p[0], h / 2 - s * p[1]];
  }
  const s = Math.min(w, h) * 0.6 / r;
  const cy = Math.cos(S.yaw), sy = Math.sin(S.yaw), cp = Math.cos(S.pitch), sp = Math.sin(S.pitch);
  const x = cy * p[0] - sy * p[1], y = sy * p[0] + cy * p[1];
  return [w / 2 + s * x, h * 0.62 - s * (p[2] * cp - y * sp)];
}

function unproject2d(px, py, canvas) {
  const r = S.meta.reach || 1, s = Math.min(canvas.width, canvas.height) * 0.46 / r;
  return [(px - canvas.width / 2) / s, (canvas.height / 2 - py) / s];
}

function stick(ctx, canvas, pts, col, width, dash) {
  if (!pts || pts.some((p) => p.some((v) => v === null || !isFinite(v)))) return;
  ctx.save();
  ctx.strokeStyle = col; ctx.fillStyle = col; ctx.lineWidth = width; ctx.setLineDash(dash || []);
  ctx.beginPath();
  pts.forEach((p, k) => { const q = project(p, canvas); k ? ctx.lineTo(q[0], q[1]) : ctx.moveTo(q[0], q[1]); });
  ctx.stroke();
  ctx.setLineDash([]);
  pts.forEach((p) => { const q = project(p, canvas); ctx.beginPath(); ctx.arc(q[0], q[1], width + 1, 0, 7); ctx.fill(); });
  ctx.restore();
}

function backdrop(ctx, canvas) {
  ctx.clearRect(0, 0, canvas.width, canvas.height);
  ctx.fillStyle = "#fff"; ctx.fillRect(0, 0, canvas.width, canvas.height);
  ctx.strokeStyle = "#e6e6e6"; ctx.lineWidth = 1;
  const r = (S.meta.reach || 1) * (S.meta.view === "2d" ? 1 : 0.7), n = 4;
  for (let k = -n; k <= n; k++) {
    const a = k * r / n;
    const seg = (p, q) => { const u = project(p, canvas), v = project(q, canvas); ctx.beginPath(); ctx.moveTo(u[0], u[1]); ctx.lineTo(v[0], v[1]); ctx.stroke(); };
    seg([a, -r, 0], [a, r, 0]); seg([-r, a, 0], [r, a, 0]);
  }
}

function pose() {
  if (S.meta.mode === "live") return S.snap ? S.snap.pose : null;
  const P = S.series.pose, i = S.idx;
  return { q: P.q[i], x: P.x[i], ghost: P.ghost[i], aligned: P.aligned[i], ghost_aligned: P.ghost_aligned[i] };
}

function drawViews() {
  const P = pose();
  const cm = $("view-main"), ctx = cm.getContext("2d");
  backdrop(ctx, cm);
  if (!P) return;
  const A = S.meta.agents;
  for (let a = A.length - 1; a >= 0; a--) {
    if (a > 0) stick(ctx, cm, P.ghost_aligned[a], color(A[a]), 1.5, [5, 4]);
    stick(ctx, cm, P.aligned[a], color(A[a]), a === 0 ? 4 : 2.5);
  }
  if (S.target && S.meta.view === "2d") {
    const q = project(S.target.point, cm);
    ctx.strokeStyle = "#f0a"; ctx.lineWidth = 2; ctx.beginPath(); ctx.arc(q[0], q[1], 7, 0, 7); ctx.stroke();
  }
  A.forEach((ag, a) => {
    const c = document.querySelector(`.agent[data-agent="${S.meta.labels[a]}"] canvas`);
    if (!c) return;
    const g = c.getContext("2d");
    backdrop(g, c);
    stick(g, c, P.x[a], "#aaa", 1);
    if (a > 0) stick(g, c, P.ghost[a], color(ag), 1.5, [5, 4]);
    stick(g, c, P.q[a], color(ag), 2.5);
  });
}

// ------------------------------------------------------------------ plots
function plot(canvas, opt) {
  const ctx = canvas.getContext("2d"), w = canvas.width, h = canvas.height;
  const L = 46, R = 8, T = 6, B = 18;
  ctx.clearRect(0, 0, w, h); ctx.fillStyle = "#fff"; ctx.fillRect(0, 0, w, h);
  const tr = (v) => (opt.log ? Math.log10(Math.max(v, 1e-9)) : v);
  let lo = Infinity, hi = -Infinity;
  for (const s of opt.lines) for (const v of s.y) if (v !== null && isFinite(v)) { const u = tr(v); lo = Math.min(lo, u); hi = Math.max(hi, u); }
  if (opt.ylim) { lo = opt.ylim[0]; hi = opt.ylim[1]; }
  if (!isFinite(lo)) { lo = 0; hi = 1; }
  if (hi - lo < 1e-12) { hi = lo + 1; }
  if (!opt.log) { lo = Math.min(lo, 0); hi += 0.05 * (hi - lo); }
  const x0 = opt.x0 || 0, x1 = Math.max(opt.x1, x0 + 1e-9);
  const X = (t) => L + (w - L - R) * (t - x0) / (x1 - x0), Y = (v) => h - B - (h - T - B) * (tr(v) - lo) / (hi - lo);
  ctx.strokeStyle = "#999"; ctx.lineWidth = 1; ctx.strokeRect(L, T, w - L - R, h - T - B);
  ctx.fillStyle = "#555"; ctx.font = "10px sans-serif";
  for (let k = 0; k <= 2; k++) {
    const u = lo + (hi - lo) * k / 2, yy = h - B - (h - T - B) * k / 2;
    const lab = opt.ticks ? "" : opt.log ? Math.pow(10, u).toExponential(0) : (Math.abs(u) >= 100 ? u.toFixed(0) : u.toPrecision(2));
    ctx.fillText(lab, 2, yy + 3);
  }
  if (opt.ticks) opt.ticks.forEach((lab, k) => ctx.fillText(lab, 2, Y(k + 1) + 3));
  ctx.fillText(x0.toFixed(2) + " s", L, h - 5); ctx.fillText(x1.toFixed(2) + " s", w - R - 40, h - 5);
  ctx.save(); ctx.beginPath(); ctx.rect(L, T, w - L - R, h - T - B); ctx.clip();
  for (const s of opt.lines) {
    ctx.strokeStyle = s.color; ctx.lineWidth = s.width || 1.3; ctx.setLineDash(s.dash || []);
    ctx.beginPath(); let pen = false;
    const xs = s.x || opt.x;
    for (let k = 0; k < s.y.length && k < xs.length; k++) {
      if (xs[k] > (opt.until ?? opt.now) + 1e-9) break;
      const v = s.y[k];
      if (v === null || !isFinite(v)) { pen = false; continue; }
      pen ? ctx.lineTo(X(xs[k]), Y(v)) : ctx.moveTo(X(xs[k]), Y(v)); pen = true;
    }
    ctx.stroke();
  }
  ctx.setLineDash([]);
  if (opt.dots) for (const d of opt.dots) { if (d[0] > opt.now + 1e-9) break; ctx.fillStyle = d[2]; ctx.fillRect(X(d[0]) - 1.5, Y(d[1]) - 1.5, 3, 3); }
  ctx.strokeStyle = "#f0a"; ctx.beginPath(); ctx.moveTo(X(opt.now), T); ctx.lineTo(X(opt.now), h - B); ctx.stroke();
  ctx.restore();
}

function legend() {
  const el = $("legend");
  el.innerHTML = "";
  S.meta.agents.forEach((ag, a) => {
    const s = document.createElement("span"), sw = document.createElement("i");
    sw.style.background = color(ag);
    s.append(sw, S.meta.labels[a]);
    s.className = "legend-item"; s.dataset.agent = S.meta.labels[a];
    el.appendChild(s);
  });
}

function pickTicks() {
  const N = S.meta.N, out = [];
  for (let i = 1; i <= N; i++) out.push(N <= 8 || i % Math.ceil(N / 8) === 0 ? "s" + i : "");
  return out;
}

function fmt(v) { return v === null || v === undefined || !isFinite(v) ? "–" : Number(v).toExponential(2); }

function drawPlots() {
  const m = S.meta, cs = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd"];
  if (m.mode === "replay") {
    const R = S.series, now = S.t, end = R.t[R.t.length - 1];
    const lines = R.sync.map((y, j) => ({ y, color: color(R.sync_slaves[j]) }));
    lines.push({ y: R.sync_max, color: "#000", dash: [3, 3], width: 1 });
    plot($("plot-sync"), { x: R.t, x1: end, now, lines, log: true });
    const rt = R.rates;
    plot($("plot-rates"), { x: rt.t, x1: end, now, until: now + rt.width, lines: [
      { y: rt.control_m, color: "#111" }, { y: rt.control_s, color: cs[0] },
      { y: rt.forward, color: cs[1], dash: [4, 2] }, { y: rt.backward, color: cs[2], dash: [2, 2] }] });
    const dots = [];
    R.picks.t.forEach((t, k) => {
      const s = R.picks.slave[k];
      if (s === -2) for (let i = 1; i <= m.N; i++) dots.push([t, i, color(i)]);
      else dots.push([t, s, color(s)]);
    });
    plot($("plot-picks"), { x: R.t, x1: end, now, lines: [], dots, ylim: [0.5, m.N + 0.5], ticks: pickTicks() });
    const ne = [];
    if (R.net_err_max) ne.push({ y: R.net_err_max, color: "#d62728" });
    if (R.net_err_mean) ne.push({ y: R.net_err_mean, color: "#1f77b4", dash: [4, 2] });
    plot($("plot-neterr"), { x: R.t, x1: end, now, lines: ne, log: true });
    const i = S.idx;
    $("sync-now").innerHTML = R.sync.map((y, j) => `<span data-slave="${R.sync_slaves[j]}" data-value="${y[i]}">s${R.sync_slaves[j]} ${fmt(y[i])}</span>`).join(" · ") +
      ` · <span id="sync-max-now" data-value="${R.sync_max[i]}">max ${fmt(R.sync_max[i])}</span>`;
  } else {
    const H = S.hist, now = H.t.length ? H.t[H.t.length - 1] : 0, x0 = H.t.length ? H.t[0] : 0;
    const N = S.meta.agents.length - 1, lines = [];
    for (let j = 0; j < N; j++) lines.push({ y: H.sync.map((r) => r[j]), color: color(S.meta.agents[j + 1]) });
    plot($("plot-sync"), { x: H.t, x0, x1: Math.max(now, x0 + 1), now, lines, log: true });
    plot($("plot-rates"), { x: H.t, x0, x1: Math.max(now, x0 + 1), now, lines: [
      { y: H.rates.map((r) => r.reports), color: cs[0] },
      { y: H.rates.map((r) => r.forward), color: cs[1], dash: [4, 2] },
      { y: H.rates.map((r) => r.backward), color: cs[2], dash: [2, 2] }] });
    const dots = S.picks.filter((p) => p[0] >= x0).map((p) => [p[0], p[1], color(p[1])]);
    plot($("plot-picks"), { x: H.t, x0, x1: Math.max(now, x0 + 1), now, lines: [], dots, ylim: [0.5, m.N + 0.5], ticks: pickTicks() });
    plot($("plot-neterr"), { x: H.t, x0, x1: Math.max(now, x0 + 1), now, log: true, lines: [
      { y: H.lat.map((r) => r.forward), color: "#d62728" }, { y: H.lat.map((r) => r.backward), color: "#1f77b4", dash: [4, 2] }] });
    const last = H.sync.length ? H.sync[H.sync.length - 1] : [];
    $("sync-now").innerHTML = last.map((v, j) => `<span data-slave="${j + 1}" data-value="${v}">s${j + 1} ${fmt(v)}</span>`).join(" · ");
  }
}

function counters() {
  const m = S.meta, rows = [];
  if (m.mode === "replay") {
    const c = S.series.counts, i = S.idx, per = c.periodic[i];
    const pct = (v) => (per ? (100 * (1 - v / per)).toFixed(1) + " %" : "–");
    rows.push(["forward packets sent / periodic (saved)", `${c.forward[i]} / ${per} (${pct(c.forward[i])})`]);
    rows.push(["backward packets sent / periodic (saved)", `${c.backward[i]} / ${per} (${pct(c.backward[i])})`]);
    rows.push(["control updates " + m.labels.join(" / "), c.control.map((v) => v[i]).join(" / ")]);
    rows.push(["drops by kind", "0 (offline: no faults)"]);
    rows.push(["deadline misses", "n/a (offline)"]);
  } else if (S.snap) {
    const c = S.snap.counts, d = S.snap.drops, lat = S.snap.latency, per = S.snap.periodic;
    const pct = (v) => (per ? (100 * (1 - v / per)).toFixed(1) + " %" : "–");
    rows.push(["forward sent / delivered", `${c.forward_sent} / ${c.forward_delivered}`]);
    rows.push(["backward picks sent / delivered", `${c.backward_sent} / ${c.backward_delivered}`]);
    rows.push(["sent / periodic (saved): fwd, bwd",
               `${c.forward_sent} / ${per} (${pct(c.forward_sent)}), ${c.backward_sent} / ${per} (${pct(c.backward_sent)})`]);
    rows.push(["slave reports", `${c.reports}`]);
    rows.push(["TOD/RR picks per slave", S.snap.picks.join(" / ")]);
    const kinds = [];
    for (const [k, v] of Object.entries(d)) {
      if (typeof v === "number") kinds.push(`${k} ${v}`);
      else for (const [r, n] of Object.entries(v)) kinds.push(`${k} ${r} ${n}`);
    }
    rows.push(["drops by kind", kinds.join(", ") || "0"]);
    rows.push(["one-way latency fwd / bwd (median)", `${fmt(lat.forward)} / ${fmt(lat.backward)} s`]);
    const loops = Object.entries(S.snap.loops || {});
    rows.push(["deadline misses (per node loop)", loops.length
      ? loops.map(([k, v]) => `${k} ${v.misses}/${v.steps}` + (v.skipped ? ` +${v.skipped} skipped` : "")).join(", ")
      : "– (no node status yet; lockstep has no deadlines)"]);
  }
  $("counters").tBodies[0].innerHTML = rows.map((r, k) => `<tr data-row="${k}"><th>${r[0]}</th><td>${r[1]}</td></tr>`).join("");
}

function render() {
  const m = S.meta;
  if (m.mode === "replay") {
    $("time").textContent = `t = ${S.t.toFixed(3)} s / ${S.series.t[S.series.t.length - 1].toFixed(3)} s`;
    $("scrub").value = String(Math.round(1000 * S.t / Math.max(S.series.t[S.series.t.length - 1], 1e-9)));
  } else {
    $("time").textContent = S.snap ? `t = ${S.snap.t.toFixed(3)} s (live)` : "t = – (waiting for the run)";
  }
  drawViews(); drawPlots(); counters();
}

// ------------------------------------------------------------------ replay
function seek(t) {
  const T = S.series.t, end = T[T.length - 1];
  S.t = Math.min(Math.max(t, 0), end);
  let lo = 0, hi = T.length - 1;
  while (lo < hi) { const mid = (lo + hi + 1) >> 1; if (T[mid] <= S.t + 1e-12) lo = mid; else hi = mid - 1; }
  S.idx = lo;
}

function tick(ts) {
  if (!S.playing) return;
  if (S.last !== null) seek(S.t + (ts - S.last) / 1000 * S.speed);
  S.last = ts;
  render();
  if (S.t >= S.series.t[S.series.t.length - 1]) { setPlaying(false); return; }
  requestAnimationFrame(tick);
}

function setPlaying(on) {
  S.playing = on; S.last = null;
  $("play").textContent = on ? "Pause" : "Play";
  $("play").dataset.state = on ? "playing" : "paused";
  if (on) {
    if (S.t >= S.series.t[S.series.t.length - 1]) seek(0);
    requestAnimationFrame(tick);
  }
}

function setupReplay() {
  $("replay-controls").hidden = false;
  $("play").addEventListener("click", () => setPlaying(!S.playing));
  $("speed").addEventListener("change", (e) => { S.speed = Number(e.target.value); });
  $("scrub").addEventListener("input", (e) => {
    seek(Number(e.target.value) / 1000 * S.series.t[S.series.t.length - 1]); render();
  });
}

// ------------------------------------------------------------------ live
function setupLive() {
  $("sync-caption").innerHTML = "sync error of the virtual systems |x<sub>m</sub> − (x<sub>si</sub> − γ<sub>i</sub>)| (log scale)";
  $("rates-caption").textContent = "rates (Hz, last second): slave reports (blue), forward sends (red), backward picks (green)";
  $("neterr-caption").textContent = "one-way latency (s, median over the last packets): forward red, backward blue";
  $("main-caption").innerHTML = "formation view (live, virtual systems): master x<sub>m</sub> (black) and every slave at x<sub>si</sub> − γ<sub>i</sub>; dashed: the ghost the master holds";
  const es = new EventSource(api("/api/events"));
  es.addEventListener("snapshot", (e) => {
    const s = JSON.parse(e.data);
    S.snap = s;
    const H = S.hist;
    H.t.push(s.t); H.sync.push(s.sync); H.rates.push(s.rates); H.lat.push(s.latency);
    for (const p of s.recent_picks) if (!S.picks.length || p[0] > S.picks[S.picks.length - 1][0]) S.picks.push(p);
    if (S.picks.length > 5 * LIVE_KEEP) S.picks.splice(0, S.picks.length - 5 * LIVE_KEEP);
    for (const k of ["t", "sync", "rates", "lat"]) if (H[k].length > LIVE_KEEP) H[k].shift();
    render();
  });
  es.onerror = () => { $("status").textContent = "event stream interrupted (retrying)"; };
  es.onopen = () => { $("status").textContent = ""; };
}

// ------------------------------------------------------------------ operator
async function send(cmd) {
  try {
    const r = await fetch(api("/api/command"), { method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(cmd) });
    const txt = await r.text();
    $("ctl-log").textContent = r.ok ? `sent ${cmd.cmd}` : `refused: ${txt}`;
    $("ctl-log").dataset.last = cmd.cmd;
  } catch (err) { $("ctl-log").textContent = "error: " + err; }
}

function ik(x, y) {
  const [l1, l2] = S.meta.links[0];
  const r2 = x * x + y * y, c2 = Math.max(-1, Math.min(1, (r2 - l1 * l1 - l2 * l2) / (2 * l1 * l2)));
  const P = pose(), cur = P ? P.q[0] : null;
  let q2 = Math.acos(c2);
  if (cur) { const e = [cur[1][0], cur[1][1]], tip = [cur[2][0] - e[0], cur[2][1] - e[1]];
    const cross = e[0] * tip[1] - e[1] * tip[0]; if (cross < 0) q2 = -q2; }
  const q1 = Math.atan2(y, x) - Math.atan2(l2 * Math.sin(q2), l1 + l2 * Math.cos(q2));
  return [q1, q2];
}

function sendTarget(q, point, force) {
  const now = performance.now();
  S.target = { q, point };
  if (!force && now - S.lastSend < 50) return; // ≤ 20 commands per second while dragging
  S.lastSend = now;
  send({ cmd: "target", q, stiffness: Number($("ctl-stiffness").value), damping: 0.1 * Number($("ctl-stiffness").value), active: true });
}

function setupOperator() {
  const m = S.meta;
  $("operator").hidden = false;
  const bind = (id, out, f) => {
    const el = $(id); const o = $(out);
    const show = () => { if (o) o.textContent = el.value; };
    show(); el.addEventListener("input", show); el.addEventListener("change", () => { show(); f(Number(el.value)); });
  };
  $("ctl-delay").value = m.delay_bound.backward; $("ctl-sigma").value = m.trigger.sigma; $("ctl-c").value = m.trigger.c_s;
  $("ctl-protocol").value = m.protocol === "rr" ? "rr" : "tod";
  if (m.recording === true) { S.recording = true; $("ctl-record").textContent = "stop recording"; }
  bind("ctl-stiffness", "out-stiffness", () => {});
  bind("ctl-delay", "out-delay", (v) => send({ cmd: "network", channel: "both", delay_bound: v }));
  bind("ctl-loss", "out-loss", (v) => send({ cmd: "network", channel: "both", loss: v }));
  bind("ctl-sigma", "out-sigma", (v) => send({ cmd: "trigger", sigma: v }));
  bind("ctl-c", "out-c", (v) => send({ cmd: "trigger", c_m: v, c_s: v }));
  $("ctl-protocol").addEventListener("change", (e) => send({ cmd: "protocol", protocol: e.target.value }));
  $("ctl-release").addEventListener("click", () => { S.target = null; send({ cmd: "target", q: S.meta.q0, active: false }); });
  $("ctl-pause").addEventListener("click", (e) => { S.paused = !S.paused; e.target.textContent = S.paused ? "resume" : "pause"; send({ cmd: "pause", paused: S.paused }); });
  // e-stop: every robot node holds (docs/live.md, Faults and safety); a second click is the explicit resume
  $("ctl-estop").addEventListener("click", (e) => { S.estop = !S.estop; e.target.textContent = S.estop ? "resume from e-stop" : "E-STOP"; send({ cmd: "estop", engaged: S.estop }); });
  $("ctl-record").addEventListener("click", (e) => { S.recording = !S.recording; e.target.textContent = S.recording ? "stop recording" : "start recording"; send({ cmd: "record", recording: S.recording }); });
  const sb = $("slave-buttons");
  for (let i = 1; i <= m.N && i <= 16; i++) for (const action of ["kill", "restart"]) {
    const b = document.createElement("button"); b.type = "button"; b.textContent = `${action} s${i}`;
    b.dataset.slave = i; b.dataset.action = action; b.addEventListener("click", () => send({ cmd: "slave", slave: i, action }));
    sb.appendChild(b);
  }
  if (m.view === "2d") {
    const c = $("view-main"); let down = false;
    const at = (e) => { const r = c.getBoundingClientRect(); const p = unproject2d((e.clientX - r.left) * c.width / r.width, (e.clientY - r.top) * c.height / r.height, c); return p; };
    c.addEventListener("mousedown", (e) => { down = true; const p = at(e); sendTarget(ik(p[0], p[1]), [p[0], p[1], 0], true); render(); });
    c.addEventListener("mousemove", (e) => { if (!down) return; const p = at(e); sendTarget(ik(p[0], p[1]), [p[0], p[1], 0], false); render(); });
    window.addEventListener("mouseup", (e) => { if (!down) return; down = false; const p = at(e); sendTarget(ik(p[0], p[1]), [p[0], p[1], 0], true); render(); });
  } else {
    $("drag-hint").textContent = "joint sliders set the master's target (drag the view to orbit)";
    const jt = $("joint-targets");
    m.q0.forEach((v, j) => {
      const l = document.createElement("label"); l.textContent = `q*${j + 1} `;
      const s = document.createElement("input"); s.type = "range"; s.min = -3.14; s.max = 3.14; s.step = 0.01; s.value = v; s.className = "ctl-joint"; s.dataset.joint = j;
      s.addEventListener("input", () => sendTarget([...jt.querySelectorAll("input")].map((e) => Number(e.value)), null, false));
      s.addEventListener("change", () => sendTarget([...jt.querySelectorAll("input")].map((e) => Number(e.value)), null, true));
      l.appendChild(s); jt.appendChild(l);
    });
  }
}

function setupOrbit() {
  const c = $("view-main"); let last = null;
  c.addEventListener("mousedown", (e) => { last = [e.clientX, e.clientY]; });
  window.addEventListener("mouseup", () => { last = null; });
  window.addEventListener("mousemove", (e) => {
    if (!last) return;
    S.yaw += (e.clientX - last[0]) * 0.01; S.pitch = Math.max(-1.4, Math.min(1.4, S.pitch + (e.clientY - last[1]) * 0.01));
    last = [e.clientX, e.clientY]; render();
  });
}

// ------------------------------------------------------------------ start
async function main() {
  const r = await fetch(api("/api/meta"));
  if (!r.ok) { document.body.textContent = "console: " + r.status + " " + (await r.text()); return; }
  const m = S.meta = await r.json();
  $("title").textContent = `smms console — ${m.name}`;
  $("mode").textContent = m.mode;
  $("run-info").textContent = `${m.scheme}, ${m.protocol}, N = ${m.N}, n = ${m.n}, ${m.model} (${m.view})`;
  $("picks-caption").textContent = `slave-side picks (${m.protocol}; backward transmissions by slave)`;
  const box = $("agents");
  m.agents.forEach((ag, a) => {
    const f = document.createElement("figure"); f.className = "agent"; f.dataset.agent = m.labels[a];
    const cap = document.createElement("figcaption"), cv = document.createElement("canvas");
    cap.style.color = color(ag);
    cap.textContent = m.labels[a];
    cv.width = 114; cv.height = 96;
    f.append(cap, cv);
    box.appendChild(f);
  });
  legend();
  $("notes").innerHTML = (m.notes || []).map((n) => `<li>${n}</li>`).join("");
  if (m.view === "3d") setupOrbit();
  if (m.commands) setupOperator();
  if (m.mode === "replay") {
    const s = await fetch(api("/api/series"));
    if (!s.ok) { $("status").textContent = "series: " + s.status + " " + (await s.text()); return; }
    S.series = await s.json();
    setupReplay(); seek(0);
  } else setupLive();
  render();
  document.body.dataset.ready = "1";
}

main();
