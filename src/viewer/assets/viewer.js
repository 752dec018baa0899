// derma viewer: polls the server's state, shows each pass's image, sends the settings.
"use strict";

const $ = (id) => document.getElementById(id);
const controls = Array.from(document.querySelectorAll("[data-key]"));
const numeric = new Set(["melanin", "blood_scale", "saturation", "corneum_mm", "surface_roughness",
  "light_angle_deg", "camera_angle_deg", "passes", "width", "height", "seed"]);
const viewer = {
  state: null, shownKey: "", initialised: false, pick: null, box: null, drag: null, size: null,
  exposure() { return this.state ? this.state.exposure * Math.pow(2, Number($("exposure").value)) : 1; },
};
window.dermaViewer = viewer;

function fmt(v, digits) {
  if (v === null || v === undefined || !isFinite(v)) return "–";
  if (Math.abs(v) >= 1e4 || (Math.abs(v) < 1e-3 && v !== 0)) return v.toExponential(2);
  return v.toFixed(digits === undefined ? 3 : digits);
}

function showOutput(el) {
  const out = document.querySelector(`output[for="${el.id}"]`);
  if (out) out.textContent = el.value;
}

function settings() {
  const s = {};
  for (const el of controls) {
    if (el.value === "") continue;
    s[el.dataset.key] = numeric.has(el.dataset.key) ? Number(el.value) : el.value;
  }
  return s;
}

let sendTimer = null;
function scheduleSend() {
  clearTimeout(sendTimer);
  sendTimer = setTimeout(send, 250);
}

async function send() {
  const r = await fetch("/api/render", { method: "POST", headers: { "Content-Type": "application/json" },
    body: JSON.stringify(settings()) });
  const j = await r.json();
  $("error").textContent = r.ok ? "" : j.error;
}

for (const el of controls) {
  el.addEventListener("input", () => { showOutput(el); if (el.type === "range") scheduleSend(); });
  el.addEventListener("change", () => { showOutput(el); scheduleSend(); });
}
$("cancel").onclick = () => fetch("/api/cancel", { method: "POST" });
$("restart").onclick = send;
$("exposure").addEventListener("input", () => {
  $("exposure").previousElementSibling.textContent = `${fmt(Math.pow(2, Number($("exposure").value)), 2)}×`;
  refreshImages(true);
});
$("pin").onclick = async () => {
  const r = await fetch("/api/pin", { method: "POST" });
  if (!r.ok) { $("error").textContent = (await r.json()).error; return; }
  $("ab").hidden = false; $("unpin").disabled = false;
  refreshImages(true);
};
$("unpin").onclick = async () => {
  await fetch("/api/unpin", { method: "POST" });
  $("ab").hidden = true; $("unpin").disabled = true;
};

function fill(c) {
  for (const el of controls) {
    const v = c[el.dataset.key];
    if (v === null || v === undefined) continue;
    el.value = typeof v === "number" && !Number.isInteger(v) ? Number(v.toFixed(4)) : v;
    showOutput(el);
  }
}

function refreshImages(force) {
  const s = viewer.state;
  if (!s || s.pass === 0) return;
  const key = `${s.shown}.${s.pass}`;
  if (!force && key === viewer.shownKey) return;
  viewer.shownKey = key;
  const q = `exposure=${viewer.exposure()}&v=${key}`;
  $("image").src = `/api/image.png?${q}`;
  if (s.pinned) {
    $("pinned").src = `/api/pinned.png?${q}`;
    $("diff").src = `/api/diff.png?v=${key}`;
    fetch("/api/diff").then((r) => r.ok ? r.json() : null).then((d) => {
      if (!d) { $("diff-scale").textContent = "–"; $("diff-rmse").textContent = "(size differs)"; return; }
      const y = d.channels.find((c) => c[0] === "Y");
      $("diff-scale").textContent = fmt(d.heatmap_full_scale_y, 4);
      $("diff-rmse").textContent = y ? fmt(y[1].rmse, 4) : "–";
    });
  }
  if (viewer.pick) pickAgain();
}

async function poll() {
  try {
    const r = await fetch("/api/state");
    const s = await r.json();
    viewer.state = s;
    if (!viewer.initialised) { fill(s.controls); viewer.initialised = true; }
    $("status").textContent = s.status + (s.generation !== s.shown ? " (new settings queued)" : "");
    $("pass").textContent = s.pass;
    $("passes").textContent = s.passes;
    const last = s.history[s.history.length - 1];
    $("rate").textContent = last ? `${fmt(last.photons_per_s / 1e3, 1)} k photons emitted/s` : "–";
    $("radius").textContent = last && last.mean_radius_mm ? `${fmt(last.mean_radius_mm, 3)} mm` : "–";
    $("eta").textContent = s.eta_s === null ? "–" : `${fmt(s.eta_s, 0)} s`;
    if (s.status === "error") $("error").textContent = s.error;
    $("ref-kind").textContent = s.reference || "reference (none)";
    document.body.dataset.shown = s.shown;
    document.body.dataset.pass = s.pass;
    refreshImages(false);
    drawConvergence(s.history);
  } catch (e) {
    $("status").textContent = "server unreachable";
  }
  setTimeout(poll, 300);
}

function axes(ctx, w, h, pad) {
  ctx.clearRect(0, 0, w, h);
  ctx.strokeStyle = "#2d3138"; ctx.lineWidth = 1;
  ctx.strokeRect(pad.l, pad.t, w - pad.l - pad.r, h - pad.t - pad.b);
  ctx.fillStyle = "#8a929e"; ctx.font = "11px system-ui";
}

function line(ctx, xs, ys, x, y, colour) {
  ctx.strokeStyle = colour; ctx.lineWidth = 2; ctx.beginPath();
  let started = false;
  xs.forEach((xv, i) => {
    const yv = ys[i];
    if (yv === null || !isFinite(yv)) return;
    if (started) ctx.lineTo(x(xv), y(yv)); else { ctx.moveTo(x(xv), y(yv)); started = true; }
  });
  ctx.stroke();
}

function drawConvergence(history) {
  const c = $("convergence"), ctx = c.getContext("2d"), w = c.width, h = c.height;
  const pad = { l: 46, r: 46, t: 8, b: 22 };
  axes(ctx, w, h, pad);
  if (!history.length) return;
  const passes = history.map((r) => r.pass);
  const ys = history.map((r) => r.mean_y), rs = history.map((r) => r.rmse);
  const n = Math.max(2, passes[passes.length - 1]);
  const x = (p) => pad.l + (p - 1) / (n - 1) * (w - pad.l - pad.r);
  const range = (v) => {
    const f = v.filter((a) => a !== null && isFinite(a));
    if (!f.length) return null;
    let lo = Math.min(...f), hi = Math.max(...f);
    if (hi - lo < 1e-12) { lo -= Math.abs(lo) * 0.05 + 1e-6; hi += Math.abs(hi) * 0.05 + 1e-6; }
    return [lo, hi];
  };
  const ry = range(ys), rr = range(rs);
  const scale = (r) => (v) => h - pad.b - (v - r[0]) / (r[1] - r[0]) * (h - pad.t - pad.b);
  ctx.fillText(`pass ${n}`, w - pad.r - 40, h - 6);
  ctx.fillText("1", pad.l, h - 6);
  if (ry) {
    line(ctx, passes, ys, x, scale(ry), "#f2c46d");
    ctx.fillStyle = "#f2c46d";
    ctx.fillText(fmt(ry[1], 4), 2, pad.t + 10); ctx.fillText(fmt(ry[0], 4), 2, h - pad.b);
  }
  if (rr) {
    line(ctx, passes, rs, x, scale(rr), "#7cc4e0");
    ctx.fillStyle = "#7cc4e0";
    ctx.fillText(fmt(rr[1], 4), w - pad.r + 4, pad.t + 10); ctx.fillText(fmt(rr[0], 4), w - pad.r + 4, h - pad.b);
  }
}

function drawSpectrum(j) {
  const c = $("spectrum-plot"), ctx = c.getContext("2d"), w = c.width, h = c.height;
  const pad = { l: 40, r: 10, t: 8, b: 22 };
  axes(ctx, w, h, pad);
  const lam = j.lambda_nm;
  const x = (l) => pad.l + (l - 380) / 400 * (w - pad.l - pad.r);
  const y = (v) => h - pad.b - v / 0.8 * (h - pad.t - pad.b);
  for (const t of [0.2, 0.4, 0.6]) ctx.fillText(t.toFixed(1), 8, y(t) + 4);
  for (const l of [400, 500, 600, 700]) ctx.fillText(l, x(l) - 10, h - 6);
  const env = j.nist_forearm;
  if (env) {
    ctx.fillStyle = "rgba(90, 98, 112, 0.55)"; ctx.beginPath();
    lam.forEach((l, i) => (i ? ctx.lineTo(x(l), y(env.p95[i])) : ctx.moveTo(x(l), y(env.p95[i]))));
    for (let i = lam.length - 1; i >= 0; i--) ctx.lineTo(x(lam[i]), y(env.p5[i]));
    ctx.fill();
    line(ctx, lam, env.median, x, y, "#8a929e");
  }
  if (j.radiance_factor) line(ctx, lam, j.radiance_factor, x, y, "#e0a27c");
}

function showPick(j) {
  drawSpectrum(j);
  const rgb = j.srgb8;
  const where = j.box ? `box (${j.box[0]}, ${j.box[1]})–(${j.box[2]}, ${j.box[3]}), ${j.pixels} px` : `pixel (${j.x}, ${j.y})`;
  $("pixel-info").innerHTML =
    `<dt>pick</dt><dd id="pick-where">${where}</dd>` +
    `<dt>XYZ</dt><dd>${j.xyz.map((v) => fmt(v, 4)).join(", ")}</dd>` +
    `<dt>sRGB</dt><dd>${rgb.join(", ")}<span class="swatch" style="background: rgb(${rgb.join(",")})"></span></dd>` +
    `<dt>L*a*b*</dt><dd>${j.lab.map((v) => fmt(v, 1)).join(", ")}</dd>`;
  document.body.dataset.spectrum = j.radiance_factor ? j.radiance_factor.length : 0;
}

async function pickAgain() {
  const p = viewer.pick, q = `exposure=${viewer.exposure()}`;
  const url = p.length === 2 ? `/api/pixel?x=${p[0]}&y=${p[1]}&${q}`
    : `/api/region?x0=${p[0]}&y0=${p[1]}&x1=${p[2]}&y1=${p[3]}&${q}`;
  const r = await fetch(url);
  if (r.ok) showPick(await r.json());
}

const overlay = $("overlay");
// The size of the last image shown: while the next pass's image loads, the element's natural size
// reads 0, and a click then must still land on the image the user sees. A pick does not outlive
// a change of the image's size.
$("image").addEventListener("load", () => {
  const img = $("image"), s = viewer.size;
  if (s && (s[0] !== img.naturalWidth || s[1] !== img.naturalHeight)) { viewer.pick = null; drawBox(); }
  viewer.size = [img.naturalWidth, img.naturalHeight];
});
function pixelAt(ev) {
  const s = viewer.size, b = overlay.getBoundingClientRect();
  if (!s) return null;
  const px = Math.floor((ev.clientX - b.left) / b.width * s[0]);
  const py = Math.floor((ev.clientY - b.top) / b.height * s[1]);
  return [Math.min(Math.max(px, 0), s[0] - 1), Math.min(Math.max(py, 0), s[1] - 1)];
}
function drawBox() {
  const ctx = overlay.getContext("2d"), b = overlay.getBoundingClientRect(), s = viewer.size;
  overlay.width = b.width; overlay.height = b.height;
  ctx.clearRect(0, 0, b.width, b.height);
  const p = viewer.drag || (viewer.pick && viewer.pick.length === 4 ? viewer.pick : null);
  if (!p || !s) return;
  const sx = b.width / s[0], sy = b.height / s[1];
  ctx.strokeStyle = "#e0a27c"; ctx.lineWidth = 1.5;
  ctx.strokeRect(Math.min(p[0], p[2]) * sx, Math.min(p[1], p[3]) * sy,
    (Math.abs(p[2] - p[0]) + 1) * sx, (Math.abs(p[3] - p[1]) + 1) * sy);
}
overlay.addEventListener("mousedown", (ev) => {
  const p = pixelAt(ev);
  if (p) viewer.drag = [p[0], p[1], p[0], p[1]];
});
overlay.addEventListener("mousemove", (ev) => {
  if (!viewer.drag) return;
  const p = pixelAt(ev);
  if (p) { viewer.drag[2] = p[0]; viewer.drag[3] = p[1]; drawBox(); }
});
window.addEventListener("mouseup", () => {
  const d = viewer.drag;
  viewer.drag = null;
  if (!d) return;
  viewer.pick = Math.abs(d[2] - d[0]) + Math.abs(d[3] - d[1]) >= 2 ? d : [d[0], d[1]];
  drawBox();
  pickAgain();
});

drawSpectrum({ lambda_nm: Array.from({ length: 81 }, (_, i) => 380 + 5 * i), nist_forearm: null });
poll();
