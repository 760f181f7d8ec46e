// The raster-scan form and the scan preview.  One loop per scan shown: GET /scans/{id}
// every 0.5 s while it is queued or running (each answer awaited before the next ask),
// woken early by the feed's run messages for it, aborted when another scan is shown or
// the user signs out.  A large running scan draws the feed's preview grid instead.

import { api } from "./api.js";
import { $, guard, showError } from "./dom.js";
import { onFeed } from "./feed.js";
import { fmt } from "./plot.js";
import { Loop } from "./poll.js";
import { store } from "./store.js";

const LIVE = ["queued", "running"];

const loop = new Loop("scan", async (signal, [, id]) => {
  const opts = { signal };
  if (!id) {
    // nothing started here: show the daemon's latest scan, if any (restarts this loop)
    const scans = await guard("scan-preview", () => api("GET", "/scans", undefined, opts));
    if (scans?.length && !signal.aborted) store.set({ scanId: scans[scans.length - 1].id });
    return null;
  }
  let s = await guard("scan-preview", () => api("GET", `/scans/${id}`, undefined, opts));
  if (!s || signal.aborted) return null;
  // per-pixel counts (?counts=true) for small scans and finished ones; a large running
  // scan draws from the feed's preview grid (at most 64 x 64) instead
  if (s.n_pixels <= 4096 || !LIVE.includes(s.state)) {
    const full = await guard("scan-preview", () => api("GET", `/scans/${id}?counts=true`, undefined, opts));
    if (signal.aborted) return null;
    if (full) s = full;
  }
  store.set({ scanRow: s, scanLive: null });
  return LIVE.includes(s.state) ? 500 : null;
});

function scanBody() {
  const num = (id) => ($(id).value === "" ? null : +$(id).value);
  const b = {
    nx: +$("scan-nx").value,
    ny: +$("scan-ny").value,
    dwell_time_s: +$("scan-dwell").value,
    settle_time_s: +$("scan-settle").value || 0,
    pattern: $("scan-pattern").value,
  };
  const x = [num("scan-x0"), num("scan-x1")], y = [num("scan-y0"), num("scan-y1")];
  if (x[0] !== null && x[1] !== null) b.x_range_deg = x;
  if (y[0] !== null && y[1] !== null) b.y_range_deg = y;
  return b;
}

function renderEstimate() {
  const b = scanBody();
  const n = b.nx * b.ny;
  const s = n * (b.dwell_time_s + b.settle_time_s);
  $("scan-estimate").textContent = `${n} pixels × (${b.dwell_time_s} s dwell + ${b.settle_time_s} s settle) ` +
    `≈ ${fmt(s)} s of exposure (at least, on paced hardware)`;
}

async function startScan(ev) {
  ev.preventDefault();
  const s = await guard("scan-form", () => api("POST", "/scans", scanBody()));
  if (s) store.set({ scanId: s.id, scanRow: s, scanGrid: null, scanLive: null });
}

async function control(what) {
  const { scanId } = store.get();
  if (!scanId) return showError("scan-form", new Error("no scan started from this console"));
  const s = await guard("scan-form", () => api("POST", `/scans/${scanId}/${what}`));
  if (s && store.get().scanId === s.id) {
    store.set({ scanRow: { ...store.get().scanRow, ...s } });
    loop.kick();
  }
}

// pixel i of a scan -> [column, row] (storage.scan_order)
function scanPos(i, nx, pattern) {
  const y = Math.floor(i / nx);
  let x = i % nx;
  if (pattern === "serpentine" && y % 2 === 1) x = nx - 1 - x;
  return [x, y];
}

// a five-stop approximation of matplotlib's viridis, t in [0, 1]
function viridis(t) {
  const stops = [[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]];
  const f = Math.min(0.9999, Math.max(0, t)) * (stops.length - 1), i = Math.floor(f), u = f - i;
  const [a, b] = [stops[i], stops[i + 1]];
  return `rgb(${a.map((v, k) => Math.round(v + u * (b[k] - v))).join(",")})`;
}

function render({ scanRow: r, scanGrid: grid, scanLive: live }) {
  $("scan-progress").textContent = live
    ? `${live.pixels_done}/${live.n_pixels} pixels`
    : r
      ? `${r.id}: ${r.pixels_done}/${r.n_pixels} pixels, ${r.state}`
      : "";
  const c = $("scan-canvas"), g = c.getContext("2d");
  g.fillStyle = "#eee";
  g.fillRect(0, 0, c.width, c.height);
  // two sources: the done pixels' counts of GET /scans/{id}, the feed's preview grid
  let best = { nx: 0, ny: 0, cells: [] };
  if (r?.counts) best = { nx: r.nx, ny: r.ny, cells: r.counts.map((v, i) => [...scanPos(i, r.nx, r.pattern), v]) };
  if (grid) {
    const cells = [];
    grid.counts.forEach((row, y) => row.forEach((v, x) => v > 0 && cells.push([x, y, v])));
    if (cells.length > best.cells.length) best = { nx: grid.nx, ny: grid.ny, cells };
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
  $("scan-range").textContent = best.cells.length
    ? `${lo.toLocaleString()} … ${hi.toLocaleString()} photons per pixel`
    : "";
}

export function mountScan() {
  $("scan").addEventListener("submit", startScan);
  $("scan").addEventListener("input", renderEstimate);
  for (const w of ["pause", "resume", "abort"]) $(`scan-${w}`).onclick = () => control(w);
  onFeed("scan_progress", (m) => {
    if (m.id === store.get().scanId) store.set({ scanGrid: m.preview, scanLive: { pixels_done: m.pixels_done, n_pixels: m.n_pixels } });
  });
  onFeed("run", (m) => m.id === store.get().scanId && loop.kick());
  store.subscribe(["scanRow", "scanGrid", "scanLive"], render);
  store.subscribe(["user", "scanId"], ({ user, scanId }) => loop.follow(user ? [user, scanId] : null));
  renderEstimate();
  render(store.get());
}
