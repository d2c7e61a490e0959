// kinefuse view: polls /state and /history every POLL_MS and draws the rolling plots, the stick figure and
// the status. No libraries; everything is drawn on <canvas> elements.
"use strict";

const POLL_MS = 100;
const STALE_S = 1.0;

let model = null;
let run = null;
let lastSeq = null;
let latest = null;
const hist = { t: [], status: [], q: [], tau: [] };
const hidden = new Set();
const view = { yaw: 0.45, pitch: 0.3, zoom: 1 };
let bbox = null;
let groups = [];

const $ = (id) => document.getElementById(id);
const colour = (k) => `hsl(${(k * 137.508) % 360}, 68%, 42%)`;
const finite = (v) => typeof v === "number" && Number.isFinite(v);

async function getJson(path) {
  const r = await fetch(path, { cache: "no-store" });
  if (!r.ok) throw new Error(`${path}: HTTP ${r.status}`);
  return r.json();
}

async function start() {
  try {
    model = await getJson("/model");
  } catch (e) {
    setBadge("unreachable", "viewer not reachable");
    setTimeout(start, 1000);
    return;
  }
  $("title").textContent = `· ${model.prefix} · ${model.model}`;
  hist.q = model.joints.map(() => []);
  hist.tau = model.joints.map(() => []);
  buildFlags();
  buildPlots();
  setupFigureInput();
  poll();
}

async function poll() {
  try {
    const state = await getJson("/state");
    const since = lastSeq === null ? "" : lastSeq;
    const h = await getJson(`/history?run=${run === null ? "" : run}&since=${since}`);
    merge(h);
    latest = state;
    render();
  } catch (e) {
    setBadge("unreachable", "viewer not reachable");
  }
  setTimeout(poll, POLL_MS);
}

// Appends a /history answer; a new run (the stream started again) clears the history and the figure's box.
function merge(h) {
  if (h.run !== run) {
    run = h.run;
    lastSeq = null;
    bbox = null;
    hist.t = [];
    hist.status = [];
    hist.q = model.joints.map(() => []);
    hist.tau = model.joints.map(() => []);
  }
  for (let i = 0; i < h.seq.length; i++) {
    hist.t.push(h.time_s[i]);
    hist.status.push(h.status[i]);
    for (let k = 0; k < model.joints.length; k++) {
      hist.q[k].push(h.q[k][i]);
      hist.tau[k].push(h.tau_nm[k][i]);
    }
  }
  if (h.seq.length) lastSeq = h.seq[h.seq.length - 1];
  trim();
}

function trim() {
  const n = hist.t.length;
  if (!n) return;
  const from = hist.t[n - 1] - model.history_s;
  let cut = 0;
  while (cut < n - 1 && !(hist.t[cut] >= from)) cut++;
  if (!cut) return;
  hist.t.splice(0, cut);
  hist.status.splice(0, cut);
  for (const a of hist.q) a.splice(0, cut);
  for (const a of hist.tau) a.splice(0, cut);
}

function render() {
  renderStats();
  renderFlags();
  for (const g of groups) drawPlot(g);
  drawFigure();
  document.body.dataset.ready = latest && latest.estimate ? "1" : "0";
}

function setBadge(kind, text) {
  const b = $("badge");
  b.className = `badge ${kind}`;
  b.textContent = text;
}

function fmt(v, digits, unit) {
  return finite(v) ? `${v.toFixed(digits)} ${unit}` : "–";
}

function renderStats() {
  const s = latest;
  const e = s.estimate;
  if (!e) setBadge("waiting", "waiting for estimates");
  else if (s.ended) setBadge("ended", "stream ended");
  else if (s.age_s > STALE_S) setBadge("stalled", `no estimate for ${s.age_s.toFixed(1)} s`);
  else setBadge("live", "live");
  $("rate").textContent = fmt(s.rate_hz, 1, "Hz");
  const l = s.latency;
  $("lat-in").textContent = l ? `${fmt(l.input_to_estimate_ms, 2, "ms")} (max ${fmt(l.input_to_estimate_max_1s_ms, 2, "ms")} /1 s)` : "–";
  $("lat-view").textContent = l ? `${fmt(l.estimate_to_view_ms, 2, "ms")} (max ${fmt(l.estimate_to_view_max_1s_ms, 2, "ms")} /1 s)` : "–";
  $("compute").textContent = e ? fmt(e.compute_ms, 2, "ms") : "–";
  $("time").textContent = e ? `${fmt(e.time_s, 3, "s")} (seq ${e.seq}, ${e.rows} rows)` : "–";
  $("counts").textContent = `${s.received} / ${s.dropped}`;
  if (s.imu) {
    $("imu-box").hidden = false;
    $("imu").textContent = `${fmt(s.imu.rate_hz, 0, "Hz")}, ${s.imu.received} received, ${s.imu.dropped} dropped`;
  }
  const msg = [s.error, s.warning].filter((m) => m).join(" · ");
  $("message").hidden = !msg;
  $("message").textContent = msg;
}

function buildFlags() {
  const box = $("flags");
  for (const f of model.flags) {
    const el = document.createElement("span");
    el.className = "flag";
    el.textContent = f.name;
    el.title = `status bit 0x${f.bit.toString(16)}: lit = set in the newest estimate, amber = seen in the plotted history`;
    el.dataset.bit = f.bit;
    box.appendChild(el);
  }
}

function renderFlags() {
  const now = latest.estimate ? latest.estimate.status : 0;
  let seen = 0;
  for (const s of hist.status) seen |= s;
  for (const el of $("flags").children) {
    const bit = Number(el.dataset.bit);
    el.className = `flag${now & bit ? " on" : seen & bit ? " seen" : ""}`;
  }
}

// One plot per quantity and unit that some joint has: angles (deg), positions (m), torques (N m), forces (N).
function buildPlots() {
  const box = $("plots");
  const spec = [
    ["q", "deg", "Joint angles (deg)"],
    ["q", "m", "Joint positions (m)"],
    ["tau", "N m", "Joint torques (N m)"],
    ["tau", "N", "Joint forces (N)"],
  ];
  for (const [source, unit, title] of spec) {
    const joints = [];
    model.joints.forEach((j, k) => {
      if ((source === "q" ? j.q_unit : j.tau_unit) === unit) joints.push(k);
    });
    if (!joints.length) continue;
    const fig = document.createElement("figure");
    const cap = document.createElement("figcaption");
    cap.textContent = `${title}, last ${model.history_s} s`;
    const canvas = document.createElement("canvas");
    canvas.className = "plot";
    canvas.dataset.quantity = `${source} ${unit}`;
    const legend = document.createElement("div");
    legend.className = "legend";
    const labels = joints.map((k) => legendEntry(legend, k));
    fig.append(cap, canvas, legend);
    box.appendChild(fig);
    groups.push({ source, unit, joints, canvas, labels });
  }
}

function legendEntry(legend, k) {
  const el = document.createElement("span");
  el.title = "click to hide or show";
  el.addEventListener("click", () => {
    if (hidden.has(k)) hidden.delete(k);
    else hidden.add(k);
    if (latest) render();
  });
  legend.appendChild(el);
  return el;
}

// A canvas sized to its CSS box in device pixels; returns the context in CSS pixels.
function fitCanvas(canvas) {
  const dpr = window.devicePixelRatio || 1;
  const w = canvas.clientWidth || canvas.width;
  const h = canvas.clientHeight || canvas.height;
  if (canvas.width !== Math.round(w * dpr) || canvas.height !== Math.round(h * dpr)) {
    canvas.width = Math.round(w * dpr);
    canvas.height = Math.round(h * dpr);
  }
  const ctx = canvas.getContext("2d");
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  ctx.clearRect(0, 0, w, h);
  return { ctx, w, h };
}

// About `n` round tick values between lo and hi.
function ticks(lo, hi, n) {
  const raw = (hi - lo) / n;
  const mag = Math.pow(10, Math.floor(Math.log10(raw)));
  const step = [1, 2, 5, 10].map((m) => m * mag).find((s) => s >= raw) || raw;
  const out = [];
  for (let v = Math.ceil(lo / step) * step; v <= hi + step * 1e-9; v += step) out.push(Math.abs(v) < step * 1e-9 ? 0 : v);
  return { values: out, step };
}

function yRange(g) {
  let lo = Infinity;
  let hi = -Infinity;
  for (const k of g.joints) {
    if (hidden.has(k)) continue;
    for (const v of hist[g.source][k]) {
      if (finite(v)) {
        lo = Math.min(lo, v);
        hi = Math.max(hi, v);
      }
    }
  }
  if (!(hi >= lo)) return [-1, 1];
  if (hi - lo < 1e-9) return [lo - 0.5, hi + 0.5];
  const pad = 0.06 * (hi - lo);
  return [lo - pad, hi + pad];
}

function drawPlot(g) {
  const { ctx, w, h } = fitCanvas(g.canvas);
  const m = { l: 62, r: 10, t: 8, b: 22 };
  const pw = w - m.l - m.r;
  const ph = h - m.t - m.b;
  const n = hist.t.length;
  updateLegend(g);
  if (!n) {
    ctx.fillStyle = "#7b8794";
    ctx.fillText("waiting for estimates", m.l + 8, m.t + 18);
    return;
  }
  const span = model.history_s;
  const tEnd = hist.t[n - 1];
  const [lo, hi] = yRange(g);
  const X = (t) => m.l + ((t - tEnd + span) / span) * pw;
  const Y = (v) => m.t + ((hi - v) / (hi - lo)) * ph;
  drawAxes(ctx, m, pw, ph, lo, hi, Y, X, tEnd);
  ctx.save();
  ctx.beginPath();
  ctx.rect(m.l, m.t, pw, ph);
  ctx.clip();
  const stride = Math.max(1, Math.floor(n / Math.max(pw, 1)));
  for (const k of g.joints) {
    if (hidden.has(k)) continue;
    const v = hist[g.source][k];
    ctx.strokeStyle = colour(k);
    ctx.lineWidth = 1.5;
    ctx.beginPath();
    let pen = false;
    for (let i = 0; i < n; i += i + stride < n ? stride : Math.max(1, n - 1 - i)) {
      if (!finite(v[i]) || !finite(hist.t[i])) {
        pen = false;
        continue;
      }
      if (pen) ctx.lineTo(X(hist.t[i]), Y(v[i]));
      else ctx.moveTo(X(hist.t[i]), Y(v[i]));
      pen = true;
    }
    ctx.stroke();
  }
  ctx.restore();
}

function drawAxes(ctx, m, pw, ph, lo, hi, Y, X, tEnd) {
  ctx.strokeStyle = "#e3e7eb";
  ctx.fillStyle = "#56606b";
  ctx.lineWidth = 1;
  ctx.font = "11px system-ui, sans-serif";
  ctx.textAlign = "right";
  ctx.textBaseline = "middle";
  const yt = ticks(lo, hi, 5);
  const digits = Math.max(0, -Math.floor(Math.log10(yt.step)));
  for (const v of yt.values) {
    ctx.beginPath();
    ctx.moveTo(m.l, Y(v));
    ctx.lineTo(m.l + pw, Y(v));
    ctx.stroke();
    ctx.fillText(v.toFixed(digits), m.l - 6, Y(v));
  }
  ctx.textAlign = "center";
  ctx.textBaseline = "top";
  for (let s = -model.history_s; s <= 0; s += 2) {
    const x = X(tEnd + s);
    ctx.beginPath();
    ctx.moveTo(x, m.t);
    ctx.lineTo(x, m.t + ph);
    ctx.stroke();
    ctx.textAlign = s === 0 ? "right" : "center";
    ctx.fillText(s === 0 ? `t = ${tEnd.toFixed(1)} s` : `${s} s`, x, m.t + ph + 4);
  }
  ctx.strokeStyle = "#9aa4ae";
  ctx.strokeRect(m.l, m.t, pw, ph);
}

function updateLegend(g) {
  const e = latest && latest.estimate;
  g.joints.forEach((k, i) => {
    const el = g.labels[i];
    const j = model.joints[k];
    const v = e ? (g.source === "q" ? e.q[k] : e.tau_nm[k]) : NaN;
    const text = `${j.name} ${finite(v) ? v.toFixed(g.unit === "deg" ? 1 : 3) : "–"}`;
    if (el.dataset.text !== text) {
      el.dataset.text = text;
      el.innerHTML = "";
      const sw = document.createElement("i");
      sw.style.background = colour(k);
      el.append(sw, document.createTextNode(text));
    }
    el.className = hidden.has(k) ? "off" : "";
  });
}

// ---- stick figure ----

const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
const unit = (a) => {
  const n = Math.hypot(a[0], a[1], a[2]) || 1;
  return [a[0] / n, a[1] / n, a[2] / n];
};

// World → camera: horizontal axes e1, e2 and up u (right-handed), turned by yaw about u, tilted by pitch.
function camera() {
  const u = unit(model.up);
  const a = Math.abs(u[2]) < 0.9 ? [0, 0, 1] : [1, 0, 0];
  const e1 = unit(cross(a, u));
  const e2 = cross(u, e1);
  const cy = Math.cos(view.yaw), sy = Math.sin(view.yaw);
  const cp = Math.cos(view.pitch), sp = Math.sin(view.pitch);
  return (p) => {
    const x = dot(p, e1), y = dot(p, e2), z = dot(p, u);
    const xr = x * cy - y * sy;
    const yr = x * sy + y * cy;
    return { x: xr, up: z * cp - yr * sp, depth: yr * cp + z * sp };
  };
}

function grow(points) {
  for (const p of points) {
    if (!p.every(finite)) continue;
    if (!bbox) bbox = { min: p.slice(), max: p.slice() };
    for (let i = 0; i < 3; i++) {
      bbox.min[i] = Math.min(bbox.min[i], p[i]);
      bbox.max[i] = Math.max(bbox.max[i], p[i]);
    }
  }
}

function drawFigure() {
  const canvas = $("figure");
  const { ctx, w, h } = fitCanvas(canvas);
  const pts = latest && latest.points_m;
  if (!pts || !pts.length) {
    ctx.fillStyle = "#7b8794";
    ctx.fillText(latest && latest.estimate ? "no pose (see the message above)" : "waiting for estimates", 16, 24);
    return;
  }
  grow(pts);
  const centre = bbox.min.map((v, i) => 0.5 * (v + bbox.max[i]));
  const radius = Math.max(0.5 * Math.hypot(...sub(bbox.max, bbox.min)), 1e-3);
  const s = (0.42 * Math.min(w, h) * view.zoom) / radius;
  const cam = camera();
  const c0 = cam(centre);
  const project = (p) => {
    const q = cam(p);
    return { x: w / 2 + s * (q.x - c0.x), y: h / 2 - s * (q.up - c0.up), depth: q.depth };
  };
  drawGround(ctx, project, centre, radius);
  const scr = pts.map(project);
  const order = model.segments.slice().sort((a, b) => segDepth(scr, b) - segDepth(scr, a));
  ctx.lineCap = "round";
  for (const [a, b] of order) {
    ctx.strokeStyle = b >= model.joints.length ? "#8a939d" : "#2b4c7e";
    ctx.lineWidth = b >= model.joints.length ? 4 : 6;
    ctx.beginPath();
    ctx.moveTo(scr[a].x, scr[a].y);
    ctx.lineTo(scr[b].x, scr[b].y);
    ctx.stroke();
  }
  scr.forEach((p, i) => {
    ctx.fillStyle = i < model.joints.length ? "#e07b00" : "#5b6470";
    ctx.beginPath();
    ctx.arc(p.x, p.y, i < model.joints.length ? 5 : 3.5, 0, 2 * Math.PI);
    ctx.fill();
  });
  drawTriad(ctx, cam, h);
  // For scripted checks: the projected points (CSS px in the canvas) and the canvas box in the page.
  canvas.dataset.figure = scr.map((p) => `${p.x.toFixed(1)},${p.y.toFixed(1)}`).join(" ");
  canvas.dataset.seq = latest.estimate ? latest.estimate.seq : "";
  const r = canvas.getBoundingClientRect();
  canvas.dataset.rect = [r.left, r.top, r.width, r.height].map((v) => Math.round(v)).join(",");
}

function segDepth(scr, [a, b]) {
  return 0.5 * (scr[a].depth + scr[b].depth);
}

// A grid on the horizontal plane through the lowest point seen.
function drawGround(ctx, project, centre, radius) {
  const u = unit(model.up);
  const a = Math.abs(u[2]) < 0.9 ? [0, 0, 1] : [1, 0, 0];
  const e1 = unit(cross(a, u));
  const e2 = cross(u, e1);
  let low = Infinity;
  for (let i = 0; i < 8; i++) {
    const corner = [0, 1, 2].map((k) => ((i >> k) & 1 ? bbox.max[k] : bbox.min[k]));
    low = Math.min(low, dot(corner, u));
  }
  const base = sub(centre, u.map((c) => c * (dot(centre, u) - low)));
  const at = (i, j) => base.map((c, k) => c + (i * e1[k] + j * e2[k]) * radius);
  ctx.strokeStyle = "#e6e9ed";
  ctx.lineWidth = 1;
  for (let t = -1; t <= 1.0001; t += 0.25) {
    for (const [p, q] of [[at(t, -1), at(t, 1)], [at(-1, t), at(1, t)]]) {
      const P = project(p);
      const Q = project(q);
      ctx.beginPath();
      ctx.moveTo(P.x, P.y);
      ctx.lineTo(Q.x, Q.y);
      ctx.stroke();
    }
  }
}

// The world axes (x red, y green, z blue) in the lower left corner.
function drawTriad(ctx, cam, h) {
  const o = cam([0, 0, 0]);
  const names = ["x", "y", "z"];
  const colours = ["#c8372d", "#1f8a4c", "#2463c9"];
  ctx.font = "11px system-ui, sans-serif";
  ctx.textAlign = "center";
  ctx.textBaseline = "middle";
  for (let i = 0; i < 3; i++) {
    const e = [0, 0, 0];
    e[i] = 1;
    const q = cam(e);
    const x = 34 + 22 * (q.x - o.x);
    const y = h - 34 - 22 * (q.up - o.up);
    ctx.strokeStyle = colours[i];
    ctx.lineWidth = 2;
    ctx.beginPath();
    ctx.moveTo(34, h - 34);
    ctx.lineTo(x, y);
    ctx.stroke();
    ctx.fillStyle = colours[i];
    ctx.fillText(names[i], 34 + 30 * (q.x - o.x), h - 34 - 30 * (q.up - o.up));
  }
}

function setupFigureInput() {
  const canvas = $("figure");
  let drag = null;
  canvas.addEventListener("pointerdown", (e) => {
    drag = { x: e.clientX, y: e.clientY, yaw: view.yaw, pitch: view.pitch };
    canvas.setPointerCapture(e.pointerId);
  });
  canvas.addEventListener("pointermove", (e) => {
    if (!drag) return;
    view.yaw = drag.yaw + 0.01 * (e.clientX - drag.x);
    view.pitch = Math.max(-1.55, Math.min(1.55, drag.pitch + 0.01 * (e.clientY - drag.y)));
    if (latest) drawFigure();
  });
  const end = () => {
    drag = null;
  };
  canvas.addEventListener("pointerup", end);
  canvas.addEventListener("pointercancel", end);
  canvas.addEventListener("dblclick", () => {
    Object.assign(view, { yaw: 0.45, pitch: 0.3, zoom: 1 });
    if (latest) drawFigure();
  });
  canvas.addEventListener("wheel", (e) => {
    e.preventDefault();
    view.zoom = Math.max(0.1, Math.min(20, view.zoom * Math.exp(-0.001 * e.deltaY)));
    if (latest) drawFigure();
  }, { passive: false });
}

start();
