// The operator's view: plan view, charts and vehicle table of a live service or a recorded run.
// Plain JavaScript on <canvas>, no library and nothing fetched from anywhere but this server.
// Frames (see swarm_guidance/view/frames.py) come as server-sent events (live) or by sample
// (recorded). The page only reads: the server has no route that changes anything.
// What was drawn last is written on <body> (data-updates, data-aircraft, data-edges, ...)
// for the browser test.
"use strict";

const TRAIL_S = 60;
const COLORS = { informed: "#d62728", follower: "#1f77b4", free: "#9e9e9e", freeEdge: "#ff7f0e",
  edge: "rgba(44,160,44,0.55)", wp: "#ffd54f", wpEdge: "#b8860b", grid: "#eceff1" };

const S = {
  meta: null, live: true, frame: null, updates: 0, firstUpdateMs: null,
  series: { t: [], lambda2: [], V: [], dmin: [] },
  trail: [],                     // live: [{t, x: [...], y: [...]}]
  overview: null,                // recorded: /run
  playing: false, k: 0, playT: 0, fetching: false, pendingK: null, lastTickMs: 0,
  zoom: 1, panX: 0, panY: 0, scale: 1, drag: null,
};

const $ = (id) => document.getElementById(id);
const finite = (v) => typeof v === "number" && isFinite(v);
const fmt = (v, d) => (finite(v) ? v.toFixed(d) : "–");

async function getJSON(path) {
  const r = await fetch(path, { cache: "no-store" });
  if (!r.ok) throw new Error(path + ": " + r.status);
  return r.json();
}

// ---------------------------------------------------------------- plan view
function niceStep(span, lines) {
  const raw = span / lines, p = Math.pow(10, Math.floor(Math.log10(raw)));
  for (const m of [1, 2, 5, 10]) if (m * p >= raw) return m * p;
  return 10 * p;
}

function planBounds(f) {
  const xs = [], ys = [];
  const add = (x, y) => { if (finite(x) && finite(y)) { xs.push(x); ys.push(y); } };
  f.x.forEach((x, i) => add(x, f.y[i]));
  const wps = S.meta.waypoints || [];
  const follow = $("follow").checked;
  if (follow) {
    const w = wps[f.waypoint];
    if (w) add(w[0], w[1]);
  } else {
    wps.forEach((w) => add(w[0], w[1]));
    for (const p of trailPoints(f.t)) p.x.forEach((x, i) => add(x, p.y[i]));
  }
  let x0 = Infinity, x1 = -Infinity, y0 = Infinity, y1 = -Infinity;
  for (let k = 0; k < xs.length; k++) {
    x0 = Math.min(x0, xs[k]); x1 = Math.max(x1, xs[k]); y0 = Math.min(y0, ys[k]); y1 = Math.max(y1, ys[k]);
  }
  if (!xs.length) { x0 = y0 = -100; x1 = y1 = 100; }
  // the operator's zoom (wheel) and pan (drag) about the fitted view; a double click resets
  const span = Math.max(x1 - x0, y1 - y0, 120) / S.zoom;
  const cx = (x0 + x1) / 2 + S.panX, cy = (y0 + y1) / 2 + S.panY;
  return { x0: cx - span / 2, x1: cx + span / 2, y0: cy - span / 2, y1: cy + span / 2 };
}

function trailPoints(t) {
  if (S.live) return S.trail.filter((p) => p.t <= t && p.t >= t - TRAIL_S);
  const tr = S.overview.trail, out = [];
  for (let j = 0; j < tr.t.length; j++) {
    if (tr.t[j] > t) break;
    if (tr.t[j] >= t - TRAIL_S) out.push({ t: tr.t[j], x: tr.x[j], y: tr.y[j] });
  }
  return out;
}

function drawPlan(f) {
  const cv = $("plan"), g = cv.getContext("2d"), W = cv.width, H = cv.height, M = 36;
  const b = planBounds(f);
  const sc = Math.min((W - 2 * M) / (b.x1 - b.x0), (H - 2 * M) / (b.y1 - b.y0));
  S.scale = sc;
  const cx = (b.x0 + b.x1) / 2, cy = (b.y0 + b.y1) / 2;
  const X = (x) => W / 2 + (x - cx) * sc, Y = (y) => H / 2 - (y - cy) * sc;
  g.clearRect(0, 0, W, H);
  // grid, metres east (x) and north (y)
  const step = niceStep((W - 2 * M) / sc, 8);
  g.strokeStyle = COLORS.grid; g.fillStyle = "#90a4ae"; g.lineWidth = 1; g.font = "10px sans-serif";
  const ex0 = cx - W / 2 / sc, ex1 = cx + W / 2 / sc, ny0 = cy - H / 2 / sc, ny1 = cy + H / 2 / sc;
  for (let x = Math.ceil(ex0 / step) * step; x <= ex1; x += step) {
    g.beginPath(); g.moveTo(X(x), 0); g.lineTo(X(x), H); g.stroke(); g.fillText(x.toFixed(0), X(x) + 2, H - 4);
  }
  for (let y = Math.ceil(ny0 / step) * step; y <= ny1; y += step) {
    g.beginPath(); g.moveTo(0, Y(y)); g.lineTo(W, Y(y)); g.stroke(); g.fillText(y.toFixed(0), 3, Y(y) - 2);
  }
  g.fillStyle = "#607d8b"; g.fillText("x east, m →", W - 80, H - 16); g.fillText("↑ y north, m", 4, 12);
  // scale bar
  g.strokeStyle = "#37474f"; g.lineWidth = 2;
  g.beginPath(); g.moveTo(W - 20 - step * sc, 20); g.lineTo(W - 20, 20); g.stroke();
  g.fillStyle = "#37474f"; g.fillText(step.toFixed(0) + " m", W - 20 - step * sc, 14);
  // waypoints
  const wps = S.meta.waypoints || [], rsw = S.meta.switch_radius_m;
  wps.forEach((w, k) => {
    const cur = k === f.waypoint, r = Math.max(finite(rsw) ? rsw * sc : 0, cur ? 9 : 6);
    g.beginPath(); g.arc(X(w[0]), Y(w[1]), r, 0, 2 * Math.PI);
    g.fillStyle = cur ? COLORS.wp : "rgba(255,213,79,0.15)"; g.fill();
    g.lineWidth = cur ? 2.5 : 1; g.strokeStyle = COLORS.wpEdge; g.stroke();
    g.fillStyle = "#5d4037"; g.font = (cur ? "bold " : "") + "12px sans-serif";
    g.fillText("WP" + (k + 1) + (cur ? " (current)" : ""), X(w[0]) + r + 3, Y(w[1]) - 3);
  });
  // trails
  const pts = trailPoints(f.t);
  g.lineWidth = 1.2;
  for (let i = 0; i < f.x.length; i++) {
    g.strokeStyle = f.informed[i] ? "rgba(214,39,40,0.35)" : "rgba(31,119,180,0.3)";
    g.beginPath(); let pen = false;
    for (const p of pts) {
      const x = p.x[i], y = p.y[i];
      if (!finite(x) || !finite(y)) { pen = false; continue; }
      if (pen) g.lineTo(X(x), Y(y)); else g.moveTo(X(x), Y(y));
      pen = true;
    }
    if (finite(f.x[i])) { if (pen) g.lineTo(X(f.x[i]), Y(f.y[i])); }
    g.stroke();
  }
  // sensing graph
  g.strokeStyle = COLORS.edge; g.lineWidth = f.edges.length > 200 ? 0.6 : 1.5;
  let edges = 0;
  for (const [i, j] of f.edges) {
    g.beginPath(); g.moveTo(X(f.x[i]), Y(f.y[i])); g.lineTo(X(f.x[j]), Y(f.y[j])); g.stroke();
    edges++;
  }
  // aircraft
  let drawn = 0;
  g.font = "11px sans-serif";
  // symbols shrink with the scale so that aircraft a separation apart stay apart
  const sep = finite(S.meta.separation_m) ? S.meta.separation_m : 20;
  const size = Math.min(1, Math.max(f.x.length <= 12 ? 0.8 : 0.45, (0.45 * sep * sc) / 11));
  const labels = f.x.length <= 12 || sep * sc >= 28;
  for (let i = 0; i < f.x.length; i++) {
    if (!finite(f.x[i]) || !finite(f.y[i])) continue;
    const px = X(f.x[i]), py = Y(f.y[i]), a = ((f.course[i] || 0) * Math.PI) / 180;
    const free = (f.commanded && !f.commanded[i]) || (f.obstacle && f.obstacle[i]);
    const stale = !f.fresh[i];
    g.save(); g.translate(px, py); g.rotate(a); g.scale(size, size);
    g.beginPath(); g.moveTo(0, -11); g.lineTo(6.5, 7); g.lineTo(0, 3.5); g.lineTo(-6.5, 7); g.closePath();
    g.fillStyle = stale ? "#ffffff" : free ? COLORS.free : f.informed[i] ? COLORS.informed : COLORS.follower;
    g.fill();
    g.setLineDash(stale ? [3, 2] : []);
    g.lineWidth = (free ? 2.2 : 1) / size; g.strokeStyle = free ? COLORS.freeEdge : "#263238"; g.stroke();
    g.restore();
    if (labels) { g.fillStyle = "#263238"; g.fillText(String(f.ids[i]), px + 8, py + 12); }
    drawn++;
  }
  const body = document.body.dataset;
  body.aircraft = String(drawn); body.edges = String(edges); body.waypoints = String(wps.length);
  body.waypoint = String(f.waypoint); body.t = String(f.t);
}

// ---------------------------------------------------------------- charts
function drawChart(id, t, y, cursorT, ref) {
  const cv = $(id), g = cv.getContext("2d"), W = cv.width, H = cv.height, L = 46, R = 8, T = 8, B = 18;
  g.clearRect(0, 0, W, H);
  let y0 = Infinity, y1 = -Infinity, t0 = Infinity, t1 = -Infinity;
  for (let k = 0; k < t.length; k++) {
    if (!finite(y[k])) continue;
    y0 = Math.min(y0, y[k]); y1 = Math.max(y1, y[k]); t0 = Math.min(t0, t[k]); t1 = Math.max(t1, t[k]);
  }
  if (finite(ref)) { y0 = Math.min(y0, ref); y1 = Math.max(y1, ref); }
  g.font = "10px sans-serif"; g.fillStyle = "#607d8b";
  if (!(y1 >= y0) || !(t1 >= t0)) { g.fillText("no data", W / 2 - 18, H / 2); return; }
  if (y1 - y0 < 1e-9) { y0 -= 1; y1 += 1; }
  const pad = 0.05 * (y1 - y0); y0 -= pad; y1 += pad;
  if (t1 - t0 < 1e-9) t1 = t0 + 1;
  const X = (v) => L + ((v - t0) / (t1 - t0)) * (W - L - R), Y = (v) => H - B - ((v - y0) / (y1 - y0)) * (H - T - B);
  g.strokeStyle = "#cfd8dc"; g.lineWidth = 1; g.strokeRect(L, T, W - L - R, H - T - B);
  const lab = (v) => (Math.abs(v) >= 1e4 || (Math.abs(v) < 1e-2 && v !== 0) ? v.toExponential(1) : v.toPrecision(3));
  g.fillText(lab(y1 - pad), 2, T + 8); g.fillText(lab(y0 + pad), 2, H - B);
  g.fillText(t0.toFixed(0) + " s", L, H - 5); g.fillText(t1.toFixed(0) + " s", W - R - 30, H - 5);
  if (finite(ref)) {
    g.setLineDash([4, 3]); g.strokeStyle = "#ef6c00";
    g.beginPath(); g.moveTo(L, Y(ref)); g.lineTo(W - R, Y(ref)); g.stroke(); g.setLineDash([]);
  }
  g.strokeStyle = "#1565c0"; g.lineWidth = 1.5; g.beginPath();
  let pen = false;
  for (let k = 0; k < t.length; k++) {
    if (!finite(y[k])) { pen = false; continue; }
    if (pen) g.lineTo(X(t[k]), Y(y[k])); else g.moveTo(X(t[k]), Y(y[k]));
    pen = true;
  }
  g.stroke();
  if (finite(cursorT)) {
    g.strokeStyle = "#c62828"; g.lineWidth = 1;
    g.beginPath(); g.moveTo(X(cursorT), T); g.lineTo(X(cursorT), H - B); g.stroke();
  }
}

function drawCharts(f) {
  const s = S.live ? S.series : S.overview;
  drawChart("c-lambda2", s.t, s.lambda2, f.t, 0);
  drawChart("c-V", s.t, s.V, f.t, null);
  drawChart("c-dmin", s.t, s.dmin, f.t, S.meta.separation_m);
}

// ---------------------------------------------------------------- table
function cell(tr, text, left) {
  const td = document.createElement("td");
  td.textContent = text;
  if (left) td.className = "l";
  tr.appendChild(td);
}

function drawTable(f) {
  const nb = f.ids.map(() => []);
  for (const [i, j] of f.edges) { nb[i].push(f.ids[j]); nb[j].push(f.ids[i]); }
  const rows = [];
  for (let i = 0; i < f.ids.length; i++) {
    const tr = document.createElement("tr");
    const free = (f.commanded && !f.commanded[i]) || (f.obstacle && f.obstacle[i]);
    tr.className = [f.informed[i] ? "informed" : "", free ? "free" : "", f.fresh[i] ? "" : "stale"].join(" ");
    let ctl = "– (kinematic)";
    if (f.commanded) {
      if (f.commanded[i]) ctl = "yes";
      else {
        const st = f.control ? f.control[i] : "not commanded", why = f.why ? f.why[i] : "";
        ctl = "no: " + st + (why && why !== st ? " (" + why + ")" : "");
      }
      if (f.obstacle && f.obstacle[i]) ctl += " [obstacle]";
      if (f.rejoining && f.rejoining[i]) ctl += " [rejoining]";
    }
    cell(tr, String(f.ids[i]));
    cell(tr, f.informed[i] ? "informed" : "follower", true);
    cell(tr, f.mode ? f.mode[i] : "–", true);
    cell(tr, ctl, true);
    cell(tr, f.link_age_s ? fmt(f.link_age_s[i], 2) + (f.fresh[i] ? "" : " STALE") : (f.fresh[i] ? "–" : "STALE"));
    cell(tr, f.input_hz ? fmt(f.input_hz[i], 1) : "–");
    cell(tr, f.bank_deg ? fmt(f.bank_deg[i], 1) : "–");
    cell(tr, f.airspeed_cmd_mps ? fmt(f.airspeed_cmd_mps[i], 1) : "–");
    cell(tr, fmt(f.speed[i], 1));
    cell(tr, fmt(f.z[i], 0));
    const ns = nb[i].sort((a, b) => a - b);
    cell(tr, ns.length + (ns.length ? ": " + ns.slice(0, 10).join(", ") + (ns.length > 10 ? ", …" : "") : ""), true);
    rows.push(tr);
  }
  $("vehicles").tBodies[0].replaceChildren(...rows);
}

// ---------------------------------------------------------------- one frame
function render(f) {
  S.frame = f;
  drawPlan(f);
  drawCharts(f);
  drawTable(f);
  $("events").textContent = (f.events || []).join("\n");
  const n = f.ids.length, fresh = f.fresh.filter(Boolean).length;
  const cmd = f.commanded ? f.commanded.filter(Boolean).length : null;
  const nwp = (S.meta.waypoints || []).length;
  let rate = "";
  if (S.live && S.updates > 1) {
    const s = (performance.now() - S.firstUpdateMs) / 1000;
    if (s > 0) rate = ", " + ((S.updates - 1) / s).toFixed(1) + " updates/s";
  }
  $("status").textContent = (S.live ? "live" : "recorded " + S.meta.run) + " · t = " + fmt(f.t, 1) +
    " s · waypoint " + (f.waypoint + 1) + "/" + nwp + " · λ2 = " + fmt(f.lambda2, 3) +
    " · min distance " + fmt(f.dmin, 1) + " m · fresh " + fresh + "/" + n +
    (cmd === null ? "" : " · under command " + cmd) + " · " + f.edges.length + " edges" + rate;
  $("clock").textContent = fmt(f.t, 1) + " s";
}

// ---------------------------------------------------------------- live
function onLiveFrame(f) {
  // a service that discovers its vehicles may add columns: trails restart with them
  if (S.frame && S.frame.ids.join() !== f.ids.join()) S.trail = [];
  const s = S.series, last = s.t.length ? s.t[s.t.length - 1] : -Infinity;
  if (f.t > last) {
    s.t.push(f.t); s.lambda2.push(f.lambda2); s.V.push(f.V); s.dmin.push(f.dmin);
    S.trail.push({ t: f.t, x: f.x, y: f.y });
    while (S.trail.length && S.trail[0].t < f.t - TRAIL_S) S.trail.shift();
  }
  S.updates++;
  if (S.firstUpdateMs === null) S.firstUpdateMs = performance.now();
  document.body.dataset.updates = String(S.updates);
  document.body.dataset.seq = String(f.seq || 0);
  render(f);
}

async function startLive() {
  try {
    const h = await getJSON("/history");
    S.series = { t: h.t, lambda2: h.lambda2, V: h.V, dmin: h.dmin };
    S.trail = h.trail.t.map((t, j) => ({ t, x: h.trail.x[j], y: h.trail.y[j] }));
  } catch (e) { /* a page may open before the first frame */ }
  const es = new EventSource("/events");
  es.onmessage = (ev) => onLiveFrame(JSON.parse(ev.data));
  es.onerror = () => { $("status").textContent = "connection lost: retrying ..."; };
}

// ---------------------------------------------------------------- recorded
function kAt(t) {
  const ts = S.overview.t;
  let lo = 0, hi = ts.length - 1;
  while (lo < hi) { const m = (lo + hi + 1) >> 1; if (ts[m] <= t) lo = m; else hi = m - 1; }
  return lo;
}

async function showK(k) {
  if (S.fetching) { S.pendingK = k; return; }
  S.fetching = true;
  try {
    const f = await getJSON("/frame?k=" + k);
    S.k = f.k; S.updates++;
    document.body.dataset.updates = String(S.updates);
    $("slider").value = String(f.k);
    render(f);
  } finally {
    S.fetching = false;
    if (S.pendingK !== null && S.pendingK !== S.k) { const p = S.pendingK; S.pendingK = null; showK(p); }
    else S.pendingK = null;
  }
}

function playTick() {
  if (!S.playing) return;
  const now = performance.now(), ts = S.overview.t;
  S.playT += ((now - S.lastTickMs) / 1000) * Number($("speed").value);
  S.lastTickMs = now;
  if (S.playT >= ts[ts.length - 1]) { S.playT = ts[ts.length - 1]; setPlaying(false); }
  const k = kAt(S.playT);
  if (k !== S.k) showK(k);
}

function setPlaying(on) {
  S.playing = on;
  $("play").textContent = on ? "pause" : "play";
  document.body.dataset.playing = on ? "1" : "0";
  if (on) {
    const ts = S.overview.t;
    if (S.k >= ts.length - 1) S.k = 0;
    S.playT = ts[S.k]; S.lastTickMs = performance.now();
  }
}

async function startRecorded() {
  S.overview = await getJSON("/run");
  $("player").hidden = false;
  const sl = $("slider");
  sl.max = String(S.overview.t.length - 1);
  sl.addEventListener("input", () => { setPlaying(false); showK(Number(sl.value)); });
  $("play").addEventListener("click", () => setPlaying(!S.playing));
  setInterval(playTick, 100);
  await showK(0);
  if (new URLSearchParams(location.search).has("play")) setPlaying(true);
}

function planControls() {
  const cv = $("plan"), redraw = () => { if (S.frame) render(S.frame); };
  cv.addEventListener("wheel", (ev) => {
    ev.preventDefault();
    S.zoom = Math.min(50, Math.max(0.2, S.zoom * Math.pow(1.15, ev.deltaY < 0 ? 1 : -1)));
    redraw();
  }, { passive: false });
  cv.addEventListener("mousedown", (ev) => { S.drag = { x: ev.clientX, y: ev.clientY }; });
  window.addEventListener("mouseup", () => { S.drag = null; });
  window.addEventListener("mousemove", (ev) => {
    if (!S.drag) return;
    const r = cv.width / cv.clientWidth;  // canvas pixels per CSS pixel
    S.panX -= ((ev.clientX - S.drag.x) * r) / S.scale;
    S.panY += ((ev.clientY - S.drag.y) * r) / S.scale;
    S.drag = { x: ev.clientX, y: ev.clientY };
    redraw();
  });
  cv.addEventListener("dblclick", () => { S.zoom = 1; S.panX = S.panY = 0; redraw(); });
}

async function main() {
  S.meta = await getJSON("/meta");
  S.live = S.meta.kind === "live";
  document.body.dataset.kind = S.meta.kind;
  $("title").textContent = "swarm-guidance view: " + S.meta.name;
  document.title = "view: " + S.meta.name;
  $("follow").addEventListener("change", () => { S.panX = S.panY = 0; if (S.frame) render(S.frame); });
  planControls();
  if (S.meta.bank !== "commanded") {  // a recorded run holds the yaw rate, not the commands
    $("h-bank").textContent = "bank from r, °";
    $("events").hidden = true;
  }
  if (S.live) await startLive(); else await startRecorded();
}

main().catch((e) => { $("status").textContent = "error: " + e.message; document.body.dataset.error = e.message; });
