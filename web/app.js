// The fluxprobe lab console: talks to the daemon only through the public REST API under
// /api/v1 and the WebSocket feed (ticket auth).  The API token lives in sessionStorage.
"use strict";

const API = "/api/v1";
const ROLES = { analyst: 1, operator: 2, admin: 3 };
const $ = (id) => document.getElementById(id);
const esc = (s) => String(s ?? "").replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" })[c]);

const S = {
  token: sessionStorage.getItem("fluxprobe-token"),
  user: null,
  ws: null,
  rates: {}, // channel -> [[t_ms, cps], ...]
  acqId: null,
  scanId: null,
  scanGrid: null,
  result: null, // {job, res (pixel result), pixel}
  spec: null, // spectrum x window
  flux: { t0: 0, t1: 1, seq: 0, data: null, exposure: 1 },
};
window.fpConsole = S; // for the end-to-end tests and the curious

// --- requests -----------------------------------------------------------------------
class ApiError extends Error {}

async function api(method, path, body, opts = {}) {
  const headers = { Authorization: `Bearer ${S.token}` };
  let payload;
  if (body instanceof FormData) payload = body;
  else if (body !== undefined) { headers["Content-Type"] = "application/json"; payload = JSON.stringify(body); }
  let r;
  try {
    r = await fetch(API + path, { method, headers, body: payload });
  } catch (e) {
    throw new ApiError(`${method} ${path}: the daemon is unreachable (${e.message})`);
  }
  if (!r.ok) {
    let detail = r.statusText;
    try {
      const j = await r.json();
      detail = typeof j.detail === "string" ? j.detail : JSON.stringify(j.detail);
      if (j.estimate) detail += ` (estimate: ${fmtEstimate(j.estimate)})`;
    } catch (e) { /* not JSON */ }
    const err = new ApiError(`${method} ${path} → ${r.status}: ${detail}`);
    err.status = r.status;
    throw err;
  }
  if (opts.blob) return r.blob();
  if (r.status === 204) return null;
  return r.json();
}

function region(id) { return document.querySelector(`[data-testid="${id}"]`); }
function showError(id, err) {
  const box = region(id).querySelector(':scope > [data-testid="error"]');
  box.textContent = err ? String(err.message || err) : "";
}
// run fn, reporting failures in the region's error box
async function guard(id, fn) {
  try {
    const out = await fn();
    showError(id, null);
    return out;
  } catch (e) {
    showError(id, e);
    return undefined;
  }
}

function fmtEstimate(e) {
  return `${e.n_frequencies.toLocaleString()} frequencies × ${e.n_pixels} pixel(s), ` +
    `${e.n_photons.toLocaleString()} photons, ≈ ${Plot.fmt(e.runtime_s)} s`;
}

// --- sign-in and roles ----------------------------------------------------------------
async function signIn(token) {
  S.token = token;
  try {
    S.user = await api("GET", "/whoami");
  } catch (e) {
    S.token = null;
    S.user = null;
    sessionStorage.removeItem("fluxprobe-token");
    showError("login", e.status === 401 ? new Error(`sign-in failed: ${e.message.split(": ").slice(1).join(": ")}`) : e);
    applyRole();
    return;
  }
  sessionStorage.setItem("fluxprobe-token", token);
  showError("login", null);
  $("login-token").value = "";
  applyRole();
  connectWs();
  refreshAll();
}

function signOut() {
  sessionStorage.removeItem("fluxprobe-token");
  S.token = null;
  S.user = null;
  if (S.ws) S.ws.close();
  applyRole();
}

function has(role) { return S.user && ROLES[S.user.role] >= ROLES[role]; }

function applyRole() {
  const u = S.user;
  $("user-role").textContent = u ? `${u.name} · ${u.role}` : "not signed in";
  $("user-role").dataset.role = u ? u.role : "";
  $("logout").hidden = !u;
  $("main").className = u ? "" : "signed-out";
  for (const [cls, role] of [["needs-operator", "operator"], ["needs-analyst", "analyst"], ["needs-admin", "admin"]]) {
    for (const el of document.querySelectorAll(`.${cls}`)) {
      const ok = has(role);
      const targets = el.tagName === "FORM" ? el.querySelectorAll("input, select, button") : [el];
      for (const t of targets) {
        t.disabled = !ok;
        t.title = ok ? "" : u ? `needs the ${role} role; you are ${u.role}` : "sign in first";
      }
    }
  }
}

// --- instrument -----------------------------------------------------------------------
async function refreshDevices() {
  const d = await guard("device-status", () => api("GET", "/devices"));
  if (!d) return;
  const rows = [
    ["device worker", d.worker.state + (d.worker.last_error ? ` (${d.worker.last_error})` : "")],
    ["TDC", `${d.tdc.kind ?? "?"} ${d.tdc.class ?? ""}, ${d.tdc.resolution_s ? Plot.fmtTime(d.tdc.resolution_s) + " ticks" : ""}`],
    ["TDC settings", d.tdc.settings ? JSON.stringify(d.tdc.settings) : "—"],
    ["galvo", `${d.galvo.kind ?? "?"} ${d.galvo.identity ?? ""}`],
    ["galvo position", d.galvo.position_deg ? d.galvo.position_deg.map((v) => v.toFixed(3) + "°").join(", ") : "—"],
    ["busy with", d.busy_run_id || "idle"],
  ];
  if (d.tdc.lab_scene) rows.push(["simulated scene", d.tdc.lab_scene]);
  $("dev-table").innerHTML = rows.map(([k, v]) => `<tr><th>${esc(k)}</th><td>${esc(v)}</td></tr>`).join("");
  S.devices = d;
  const L = d.lease;
  $("lease-holder").textContent = L ? L.holder : "free";
  $("lease-holder").dataset.holder = L ? L.holder : "";
  $("lease-exp").textContent = L ? `since ${L.since_utc.slice(11, 19)} UTC, expires in ${Math.round(L.expires_in_s)} s` : "";
  showError("lease", null);
}

async function takeLease() {
  await guard("lease", () => api("POST", "/devices/lease"));
  await refreshDevices();
}
async function releaseLease() {
  await guard("lease", () => api("DELETE", "/devices/lease"));
  await refreshDevices();
}

// --- WebSocket feed ---------------------------------------------------------------------
async function connectWs() {
  if (!S.user) return;
  if (S.ws && S.ws.readyState <= 1) return;
  const t = await guard("count-rate", () => api("POST", "/ws-ticket"));
  if (!t) return;
  const proto = location.protocol === "https:" ? "wss" : "ws";
  const ws = new WebSocket(`${proto}://${location.host}${API}/ws?ticket=${encodeURIComponent(t.ticket)}`);
  S.ws = ws;
  ws.onopen = () => { $("ws-state").textContent = "live"; };
  ws.onclose = (ev) => {
    $("ws-state").textContent = "off";
    if (ev.code === 4401) showError("count-rate", new Error(`live feed refused: ${ev.reason}`));
    if (S.user && S.ws === ws) setTimeout(connectWs, 2000);
  };
  ws.onmessage = (ev) => onMessage(JSON.parse(ev.data));
}

function onMessage(m) {
  if (m.type === "rate") {
    const now = Date.now();
    for (const [ch, cps] of Object.entries(m.channels_cps)) {
      (S.rates[ch] = S.rates[ch] || []).push([now, cps]);
    }
    $("rate-latest").textContent = "latest: " +
      Object.entries(m.channels_cps).map(([c, v]) => `ch ${c}: ${Math.round(v).toLocaleString()} cps`).join(", ");
    drawRates();
  } else if (m.type === "scan_progress" && m.id === S.scanId) {
    S.scanGrid = m.preview;
    $("scan-progress").textContent = `${m.pixels_done}/${m.n_pixels} pixels`;
    drawScan();
  } else if (m.type === "acquisition_progress") {
    $("acq-status").textContent = `${m.run_id || ""} ${(m.n_records || 0).toLocaleString()} photons`;
  } else if (m.type === "run") {
    if (m.id === S.acqId) $("acq-status").textContent = `${m.id} ${m.state}${m.error ? ": " + m.error : ""}`;
    if (m.id === S.scanId) refreshScan();
    if (["complete", "failed", "aborted"].includes(m.state)) { refreshDatasets(); refreshDevices(); }
  } else if (m.type === "job") {
    scheduleQueue();
  } else if (m.type === "devices") {
    refreshDevices();
  }
}

function drawRates() {
  const ax = new Plot.Axes($("rate-canvas"), { xlabel: "s ago", ylabel: "counts/s" });
  const now = Date.now();
  const all = [];
  for (const ch in S.rates) {
    S.rates[ch] = S.rates[ch].filter(([t]) => now - t <= 60000);
    for (const [, v] of S.rates[ch]) all.push(v);
  }
  const [, hi] = Plot.range(all.concat([0]));
  ax.frame(-60, 0, 0, Math.max(hi, 1));
  const items = [];
  Object.keys(S.rates).sort().forEach((ch, i) => {
    const pts = S.rates[ch];
    const col = Plot.COLORS[i % Plot.COLORS.length];
    ax.line(pts.map(([t]) => (t - now) / 1000), pts.map(([, v]) => v), col);
    items.push([`channel ${ch}`, col]);
  });
  ax.legend(items);
  const n = Object.values(S.rates).reduce((a, p) => a + p.length, 0);
  $("rate-canvas").dataset.points = n;
  if (!n) ax.message("start an acquisition to see the count rate");
}

// --- acquisitions and scans ---------------------------------------------------------------
async function startAcquisition(ev) {
  ev.preventDefault();
  const a = await guard("acquire", () => api("POST", "/acquisitions", { exposure_s: +$("acq-exposure").value }));
  if (!a) return;
  S.acqId = a.id;
  $("acq-status").textContent = `${a.id} ${a.state}`;
  refreshDevices();
}
async function stopAcquisition() {
  if (!S.acqId) return showError("acquire", new Error("no acquisition started from this console"));
  const a = await guard("acquire", () => api("POST", `/acquisitions/${S.acqId}/stop`));
  if (a) $("acq-status").textContent = `${a.id} ${a.state}`;
}

function scanBody() {
  const num = (id) => ($(id).value === "" ? null : +$(id).value);
  const b = { nx: +$("scan-nx").value, ny: +$("scan-ny").value, dwell_time_s: +$("scan-dwell").value,
    settle_time_s: +$("scan-settle").value || 0, pattern: $("scan-pattern").value };
  const x = [num("scan-x0"), num("scan-x1")], y = [num("scan-y0"), num("scan-y1")];
  if (x[0] !== null && x[1] !== null) b.x_range_deg = x;
  if (y[0] !== null && y[1] !== null) b.y_range_deg = y;
  return b;
}
function updateScanEstimate() {
  const b = scanBody();
  const n = b.nx * b.ny;
  const s = n * (b.dwell_time_s + b.settle_time_s);
  $("scan-estimate").textContent = `${n} pixels × (${b.dwell_time_s} s dwell + ${b.settle_time_s} s settle) ` +
    `≈ ${Plot.fmt(s)} s of exposure (at least, on paced hardware)`;
}
async function startScan(ev) {
  ev.preventDefault();
  const s = await guard("scan-form", () => api("POST", "/scans", scanBody()));
  if (!s) return;
  S.scanId = s.id;
  S.scanGrid = null;
  S.scanCounts = null;
  S.scanRow = s;
  drawScan();
  refreshScan();
}
async function scanControl(what) {
  if (!S.scanId) return showError("scan-form", new Error("no scan started from this console"));
  const s = await guard("scan-form", () => api("POST", `/scans/${S.scanId}/${what}`));
  if (s) { S.scanRow = s; refreshScan(); }
}
async function refreshScan() {
  if (!S.scanId) return;
  let s = await guard("scan-preview", () => api("GET", `/scans/${S.scanId}`));
  if (!s) return;
  // per-pixel counts (?counts=true) for small scans and finished ones; a large running
  // scan draws from the WebSocket's preview grid (at most 64 x 64) instead
  if (s.n_pixels <= 4096 || !["queued", "running"].includes(s.state)) {
    const full = await guard("scan-preview", () => api("GET", `/scans/${S.scanId}?counts=true`));
    if (full) s = full;
  }
  S.scanRow = s;
  S.scanCounts = s.counts || null;
  $("scan-progress").textContent = `${s.id}: ${s.pixels_done}/${s.n_pixels} pixels, ${s.state}`;
  drawScan();
  if (["queued", "running"].includes(s.state)) setTimeout(refreshScan, 500);
}

// pixel i of a scan -> [column, row] (storage.scan_order)
function scanPos(i, nx, pattern) {
  const y = Math.floor(i / nx);
  let x = i % nx;
  if (pattern === "serpentine" && y % 2 === 1) x = nx - 1 - x;
  return [x, y];
}

function drawScan() {
  const c = $("scan-canvas"), g = c.getContext("2d");
  g.fillStyle = "#eee";
  g.fillRect(0, 0, c.width, c.height);
  const r = S.scanRow;
  // two sources: the done pixels' counts of GET /scans/{id}, the WebSocket's preview grid
  let best = { nx: 0, ny: 0, cells: [] };
  if (r && S.scanCounts) {
    best = { nx: r.nx, ny: r.ny, cells: S.scanCounts.map((v, i) => [...scanPos(i, r.nx, r.pattern), v]) };
  }
  if (S.scanGrid) {
    const cells = [];
    S.scanGrid.counts.forEach((row, y) => row.forEach((v, x) => { if (v > 0) cells.push([x, y, v]); }));
    if (cells.length > best.cells.length) best = { nx: S.scanGrid.nx, ny: S.scanGrid.ny, cells };
  }
  c.dataset.filled = best.cells.length;
  if (!best.nx) return;
  const vals = best.cells.map((p) => p[2]);
  const lo = Math.min(...vals), hi = Math.max(...vals);
  const w = c.width / best.nx, h = c.height / best.ny;
  for (const [x, y, v] of best.cells) {
    g.fillStyle = viridis(hi > lo ? (v - lo) / (hi - lo) : 0.5);
    g.fillRect(x * w, y * h, Math.ceil(w), Math.ceil(h));
  }
  $("scan-range").textContent = best.cells.length ? `${lo.toLocaleString()} … ${hi.toLocaleString()} photons per pixel` : "";
}

// a five-stop approximation of matplotlib's viridis, t in [0, 1]
function viridis(t) {
  const stops = [[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]];
  const f = Math.min(0.9999, Math.max(0, t)) * (stops.length - 1), i = Math.floor(f), u = f - i;
  const [a, b] = [stops[i], stops[i + 1]];
  return `rgb(${a.map((v, k) => Math.round(v + u * (b[k] - v))).join(",")})`;
}

// --- jobs and the queue ------------------------------------------------------------------------
function jobBody() {
  const b = { kind: $("job-kind").value, dataset_id: $("job-dataset").value, priority: +$("job-priority").value || 0 };
  const mode = $("job-mode").value;
  if (mode === "bands") b.bands = $("job-bands").value.split(/[\s,]+/).filter(Boolean);
  else if (mode === "fmax") b.fmax_hz = +$("job-fmax").value;
  else b.frequencies_hz = $("job-freqs").value.split(/[\s,]+/).filter(Boolean).map(Number);
  if ($("job-deadtime").value) b.dead_time_s = +$("job-deadtime").value;
  if (b.kind === "image") return b; // no CFAR, every pixel: the options of `fluxprobe image`
  if ($("job-alpha").value) b.alpha = +$("job-alpha").value;
  if ($("job-pixels").value.trim()) b.pixels = $("job-pixels").value.split(/[\s,]+/).filter(Boolean).map(Number);
  return b;
}
async function estimateJob() {
  $("job-estimate").textContent = "";
  const e = await guard("job-form", () => api("POST", "/jobs/estimate", jobBody()));
  if (e) $("job-estimate").textContent = "daemon estimate: " + fmtEstimate(e);
  return e;
}
async function submitJob(ev) {
  ev.preventDefault();
  const e = await estimateJob();
  if (!e) return;
  const j = await guard("job-form", () => api("POST", "/jobs", jobBody()));
  if (!j) return;
  S.watchJob = j.id;
  $("job-estimate").textContent = `submitted ${j.id}; daemon estimate: ${fmtEstimate(e)}`;
  refreshQueue();
}

let queueTimer = null;
function scheduleQueue() {
  if (queueTimer) return;
  queueTimer = setTimeout(() => { queueTimer = null; refreshQueue(); }, 200);
}
async function refreshQueue() {
  const q = await guard("queue", () => api("GET", "/queue"));
  if (!q) return;
  const h = (await guard("queue", () => api("GET", "/history?limit=30"))) || [];
  $("queue-paused").textContent = q.paused ? "(paused: no jobs start)" : "";
  S.queuePaused = q.paused;
  $("queue-toggle").textContent = q.paused ? "resume queue" : "pause queue";
  const mine = (j) => has("admin") || (S.user && j.user === S.user.name);
  $("queue-body").innerHTML = [...q.running, ...q.queued].map((j) => `
    <tr data-job="${esc(j.id)}" data-state="${esc(j.state)}"><td>${esc(j.id)}</td><td>${esc(j.state)}</td>
    <td>${esc(j.user)}</td><td>${j.priority}</td><td>${esc(j.dataset_id)}</td>
    <td><progress max="1" value="${j.progress}"></progress> ${(100 * j.progress).toFixed(0)}%</td>
    <td><button type="button" class="small" data-cancel="${esc(j.id)}" ${mine(j) ? "" : 'disabled title="only its owner or an admin may cancel it"'}>cancel</button></td></tr>`).join("")
    || '<tr><td colspan="7" class="muted">the queue is empty</td></tr>';
  $("history-body").innerHTML = h.map((j) => `
    <tr data-job="${esc(j.id)}" data-state="${esc(j.state)}"><td>${esc(j.id)}</td><td>${esc(j.state)}${j.error ? ": " + esc(j.error) : ""}</td>
    <td>${esc(j.user)}</td><td>${esc(j.dataset_id)}</td><td>${esc((j.finished_utc || "").slice(0, 19))}</td>
    <td>${j.state === "done" ? `<button type="button" class="small" data-view="${esc(j.id)}">view</button>` : ""}</td></tr>`).join("");
  if (S.watchJob && h.some((j) => j.id === S.watchJob && j.state === "done")) {
    const id = S.watchJob;
    S.watchJob = null;
    viewResult(id);
  }
  if (q.running.length || q.queued.length) setTimeout(scheduleQueue, 1000);
}
async function toggleQueue() {
  await guard("queue", () => api("PATCH", "/queue", { paused: !S.queuePaused }));
  refreshQueue();
}
async function cancelJob(id) {
  await guard("queue", () => api("DELETE", `/jobs/${id}`));
  refreshQueue();
}

// --- datasets ------------------------------------------------------------------------------------
async function refreshDatasets() {
  const ds = await guard("datasets", () => api("GET", "/datasets"));
  if (!ds) return;
  const mine = (d) => has("admin") || (S.user && d.owner === S.user.name);
  $("ds-body").innerHTML = ds.slice().reverse().map((d) => `
    <tr data-ds="${esc(d.id)}"><td>${esc(d.id)}</td><td>${esc(d.kind)}${d.nx ? ` ${d.nx}×${d.ny}` : ""}</td>
    <td>${esc(d.owner)}</td><td>${(d.n_records || 0).toLocaleString()}</td><td>${d.complete ? "yes" : "no"}</td>
    <td><button type="button" class="small" data-meta="${esc(d.id)}">info</button>
    <button type="button" class="small" data-dl="${esc(d.id)}" data-fmt="npy">npy</button>
    <button type="button" class="small" data-dl="${esc(d.id)}" data-fmt="ptu">ptu</button>
    <button type="button" class="small" data-del="${esc(d.id)}" ${mine(d) ? "" : 'disabled title="only its owner or an admin may delete it"'}>delete</button></td></tr>`).join("")
    || '<tr><td colspan="6" class="muted">no datasets yet</td></tr>';
  const sel = $("job-dataset"), keep = sel.value;
  sel.innerHTML = ds.slice().reverse().map((d) => `<option value="${esc(d.id)}">${esc(d.id)} (${esc(d.kind)}, ${esc(d.owner)})</option>`).join("");
  if (ds.some((d) => d.id === keep)) sel.value = keep;
  S.datasets = ds;
}
async function showMeta(id) {
  const d = await guard("datasets", () => api("GET", `/datasets/${id}`));
  if (d) { $("ds-meta").hidden = false; $("ds-meta").textContent = JSON.stringify(d, null, 2); }
}
async function download(id, fmt) {
  const pixel = S.datasets?.find((d) => d.id === id)?.kind === "scan" ? "&pixel=0" : "";
  const blob = await guard("datasets", () => api("GET", `/datasets/${id}/ticks?format=${fmt}${pixel}`, undefined, { blob: true }));
  if (!blob) return;
  const a = document.createElement("a");
  a.href = URL.createObjectURL(blob);
  a.download = `${id}${pixel ? "-0" : ""}.${fmt}`;
  a.click();
  setTimeout(() => URL.revokeObjectURL(a.href), 10000);
}
async function deleteDataset(id) {
  if (!confirm(`Delete dataset ${id}?`)) return;
  await guard("datasets", () => api("DELETE", `/datasets/${id}`));
  refreshDatasets();
}
async function upload() {
  const f = $("upload-file").files[0];
  if (!f) return showError("upload", new Error("choose a .ptu or .npy file first"));
  const fd = new FormData();
  fd.append("file", f, f.name);
  for (const [id, field] of [["upload-resolution", "resolution_s"], ["upload-exposure", "exposure_s"]]) {
    const v = $(id).value.trim();
    if (v) fd.append(field, v);
  }
  const d = await guard("upload", () => api("POST", "/datasets", fd));
  if (d) {
    $("upload").dataset.uploaded = d.id;
    refreshDatasets();
  }
}

// --- wiring ----------------------------------------------------------------------------------------
async function latestScan() {
  if (S.scanId) return refreshScan();
  const scans = await guard("scan-preview", () => api("GET", "/scans"));
  if (scans && scans.length) {
    S.scanId = scans[scans.length - 1].id;
    refreshScan();
  }
}

function refreshAll() {
  latestScan();
  refreshDevices();
  refreshDatasets();
  refreshQueue();
  drawRates();
  drawScan();
  drawSpectrum();
}

function wire() {
  $("login").addEventListener("submit", (ev) => {
    ev.preventDefault();
    const t = $("login-token").value.trim();
    if (!t) return showError("login", new Error("paste an API token (fluxprobe token create)"));
    signIn(t);
  });
  $("logout").onclick = signOut;
  $("dev-refresh").onclick = refreshDevices;
  $("galvo-form").addEventListener("submit", async (ev) => {
    ev.preventDefault();
    await guard("device-status", () => api("PUT", "/devices/galvo/position", { x_deg: +$("galvo-x").value, y_deg: +$("galvo-y").value }));
    refreshDevices();
  });
  $("tdc-form").addEventListener("submit", async (ev) => {
    ev.preventDefault();
    await guard("device-status", () => api("PATCH", "/devices/tdc", { sync_divider: +$("tdc-sync").value, binning: +$("tdc-binning").value }));
    refreshDevices();
  });
  $("lease-take").onclick = takeLease;
  $("lease-release").onclick = releaseLease;
  $("acq-form").addEventListener("submit", startAcquisition);
  $("acquire-stop").onclick = stopAcquisition;
  $("scan").addEventListener("submit", startScan);
  $("scan").addEventListener("input", updateScanEstimate);
  for (const w of ["pause", "resume", "abort"]) $(`scan-${w}`).onclick = () => scanControl(w);
  $("job").addEventListener("submit", submitJob);
  $("job-estimate-btn").onclick = estimateJob;
  $("queue-toggle").onclick = toggleQueue;
  $("queue").addEventListener("click", (ev) => {
    const b = ev.target.closest("button");
    if (b?.dataset.cancel) cancelJob(b.dataset.cancel);
    if (b?.dataset.view) viewResult(b.dataset.view);
  });
  $("ds-refresh").onclick = refreshDatasets;
  $("ds-body").addEventListener("click", (ev) => {
    const b = ev.target.closest("button");
    if (b?.dataset.meta) showMeta(b.dataset.meta);
    if (b?.dataset.dl) download(b.dataset.dl, b.dataset.fmt);
    if (b?.dataset.del) deleteDataset(b.dataset.del);
  });
  $("upload-submit").onclick = upload;
  $("result-pixel").addEventListener("change", () => { if (S.result) { S.result.pixel = +$("result-pixel").value; selectPixel(); } });
  $("spec-canvas").addEventListener("wheel", zoomSpectrum, { passive: false });
  $("spec-reset").onclick = () => { S.spec = null; drawSpectrum(); };
  $("flux-in").onclick = () => zoomFlux(0.1);
  $("flux-out").onclick = () => zoomFlux(10);
  $("flux-reset").onclick = () => setFluxWindow(0, S.flux.exposure);
  $("flux-left").onclick = () => { const w = S.flux.t1 - S.flux.t0; setFluxWindow(S.flux.t0 - w / 2, S.flux.t1 - w / 2); };
  $("flux-right").onclick = () => { const w = S.flux.t1 - S.flux.t0; setFluxWindow(S.flux.t0 + w / 2, S.flux.t1 + w / 2); };
  $("flux-canvas").addEventListener("wheel", (ev) => {
    if (!S.fluxAxes || !S.flux.data) return;
    ev.preventDefault();
    const at = S.flux.t0 + S.fluxAxes.frac(ev.offsetX) * (S.flux.t1 - S.flux.t0);
    zoomFlux(ev.deltaY < 0 ? 0.8 : 1.25, at);
  }, { passive: false });
  setInterval(() => { if (S.user) drawRates(); }, 1000);
  setInterval(() => { if (S.user) refreshDevices(); }, 10000);
  updateScanEstimate();
  applyRole();
  drawRates();
  drawSpectrum();
  if (S.token) signIn(S.token);
}

wire();
