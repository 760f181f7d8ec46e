// The result views of a probe job: its spectrum and component table, and the "microscope
// in time" (GET /results/{job}/flux, re-sampled on every zoom; a new window aborts the
// request in flight).  The job comes from store.viewed (selection.js).

import { api } from "./api.js";
import { $, guard, h, showError } from "./dom.js";
import { Axes, COLORS, fmtTime, range } from "./plot.js";
import { Loop } from "./poll.js";
import { store } from "./store.js";

const MIN_WIDTH_S = 1e-13;
let specAxes = null; // the last drawn axes: wheel positions -> frequencies
let fluxAxes = null;

// the result of one pixel (a scan's job holds one per probed pixel), or an Error
function pixelResult(job, pixel) {
  const res = job.result;
  if (!("results" in res)) return res;
  const i = res.pixels.indexOf(pixel);
  return i < 0 ? new Error(`pixel ${pixel} was not probed in ${job.id}`) : res.results[i];
}

// show (job, pixel): the spectrum at its full extent, φ(t) over the whole exposure
function select(job, pixel) {
  const res = pixelResult(job, pixel);
  if (res instanceof Error) return showError("spectrum", res);
  showError("spectrum", null);
  const exposure = res.exposure || 1;
  store.set({ result: { job, pixel, res }, spec: null, flux: { t0: 0, t1: exposure, exposure, data: null } });
}

function onViewed({ viewed: j }) {
  if (!j || j.kind === "image" || j.kind === "render") return; // the video view's
  select(j, "results" in j.result ? j.result.pixels[0] : null);
}

// --- the spectrum and its components ---------------------------------------------------------
function specExtent(res) {
  const f = res.components.map((c) => c.frequency).concat((res.bands || []).flatMap((b) => [b.fmin, b.fmax]));
  const pos = f.filter((v) => v > 0);
  if (!pos.length) return [1, 1e6];
  return [Math.min(...pos) / 2, Math.max(...pos) * 2];
}

// the lines under the result's title (one per fact a probe result states)
function resultSummary(r) {
  const { job, pixel, res } = r;
  return `${job.id} on ${job.dataset_id}${pixel !== null ? `, pixel ${pixel}` : ""}: ` +
    `dc ${Math.round(res.dc).toLocaleString()} cps, ${res.components.length} components`;
}

function componentRow(c) {
  return h("tr", {},
    h("td", {}, c.frequency.toPrecision(10)), h("td", {}, c.amplitude.toPrecision(5)),
    h("td", {}, c.phase.toFixed(4)), h("td", {}, c.energy != null ? c.energy.toPrecision(4) : ""),
    h("td", {}, c.band ?? ""));
}

function renderResult({ result: r }) {
  $("result-pixel").disabled = !(r && r.pixel !== null);
  if (r && r.pixel !== null) $("result-pixel").value = r.pixel;
  $("result-title").textContent = r ? resultSummary(r) : "none selected";
  $("comp-body").replaceChildren(...(r ? r.res.components.map(componentRow) : []));
  $("result-notes").replaceChildren(...(r ? resultNotes(r.res) : []));
}

// what a result says its reader must know: its warnings (no photons, ...) and, for an
// adaptive plan, what it left out (RESULT.json adaptive.summary, the CLI's stderr line)
function resultNotes(res) {
  const lines = (res.warnings || []).map((w) => ["warning", w]);
  if (res.adaptive && res.adaptive.summary) lines.push(["adaptive plan", res.adaptive.summary]);
  return lines.map(([what, text]) => {
    const p = document.createElement("p");
    p.dataset.note = what;
    p.textContent = `${what}: ${text}`;
    return p;
  });
}

function drawSpectrum({ result, spec }) {
  const res = result?.res;
  const canvas = $("spec-canvas");
  const ax = new Axes(canvas, { xlog: true, ylog: true, xlabel: "frequency (Hz)", ylabel: "amplitude 2|p_f| (cps)" });
  specAxes = null;
  if (!res) {
    ax.frame(1, 1e9, 1, 1e6);
    ax.message("submit a job or view one from the history");
    return;
  }
  const [f0, f1] = spec || specExtent(res);
  const amps = res.components.map((c) => c.amplitude).filter((v) => v > 0);
  const thr = (res.bands || []).map((b) => b.threshold).filter((v) => v > 0);
  const envelope = (res.spectrum || []).flatMap((b) => b.amplitude).filter((v) => v > 0);
  const vals = amps.concat(thr, envelope, [res.dc]);
  ax.frame(f0, f1, Math.min(...vals) / 3, Math.max(...vals) * 3);
  // the measured |2p_f| envelope of each band (RESULT.json "spectrum", max-pooled), drawn
  // per band so that bands on different grids are not joined
  let nSpec = 0;
  for (const band of res.spectrum || []) {
    const keep = band.frequency.map((f, i) => i).filter((i) => band.frequency[i] > 0 && band.amplitude[i] > 0);
    nSpec += keep.length;
    ax.line(keep.map((i) => band.frequency[i]), keep.map((i) => band.amplitude[i]), "#888");
  }
  for (const b of res.bands || []) if (b.threshold > 0) ax.hseg(Math.max(b.fmin, f0), b.fmax, b.threshold, "#c33");
  ax.stems(res.components.map((c) => c.frequency), res.components.map((c) => c.amplitude), COLORS[0]);
  ax.legend([["components", COLORS[0]], ...(nSpec ? [["measured |2p_f|", "#888"]] : []),
    ...(thr.length ? [["CFAR threshold", "#c33"]] : [])]);
  canvas.dataset.components = res.components.length;
  canvas.dataset.spectrumPoints = nSpec;
  specAxes = ax;
}

function zoomSpectrum(ev) {
  const { result, spec } = store.get();
  if (!result || !specAxes) return;
  ev.preventDefault();
  const at = Math.log10(specAxes.inv(ev.offsetX));
  const k = ev.deltaY < 0 ? 0.8 : 1.25;
  const [a, b] = (spec || specExtent(result.res)).map(Math.log10);
  store.set({ spec: [Math.pow(10, at + (a - at) * k), Math.pow(10, at + (b - at) * k)] });
}

// --- the microscope in time ------------------------------------------------------------------
const fluxLoop = new Loop("flux", async (signal, [id, pixel, t0, t1]) => {
  const q = `t0=${String(t0)}&t1=${String(t1)}&n=1024${pixel !== null ? `&pixel=${pixel}` : ""}`;
  const started = performance.now();
  const d = await guard("flux-viewer", () => api("GET", `/results/${id}/flux?${q}`, undefined, { signal }));
  if (d && !signal.aborted) store.update("flux", { data: { ...d, roundtrip_ms: performance.now() - started } });
  return null;
});

function setFluxWindow(t0, t1) {
  const exp = store.get().flux.exposure;
  const w = Math.min(Math.max(t1 - t0, MIN_WIDTH_S), exp);
  t0 = Math.min(Math.max(t0, 0), exp - w);
  store.update("flux", { t0, t1: t0 + w });
}

function zoomFlux(factor, at) {
  const { t0, t1 } = store.get().flux;
  const c = at ?? (t0 + t1) / 2;
  setFluxWindow(c - (c - t0) * factor, c + (t1 - c) * factor);
}

function shiftFlux(halves) {
  const { t0, t1 } = store.get().flux;
  const w = t1 - t0;
  setFluxWindow(t0 + (halves * w) / 2, t1 + (halves * w) / 2);
}

// a new window or result: re-sample it 40 ms after the last change (wheel zooms come fast)
let resampleTimer = null;
function followWindow({ result, flux }) {
  $("flux-window").textContent = result
    ? `window ${fmtTime(flux.t0)} … +${fmtTime(flux.t1 - flux.t0)}`
    : "";
  clearTimeout(resampleTimer);
  if (!result) return fluxLoop.stop();
  const key = [result.job.id, result.pixel, flux.t0, flux.t1];
  resampleTimer = setTimeout(() => fluxLoop.follow(key), 40);
}

function drawFlux({ flux }) {
  const d = flux.data;
  const c = $("flux-canvas");
  if (!d) return;
  const w = +d.t1 - +d.t0;
  // x axis: offset from the window start in a unit that suits the width
  const unit = [1, 1e-3, 1e-6, 1e-9, 1e-12, 1e-15].find((u) => w >= u) || 1e-15;
  const name = { 1: "s", 1e-3: "ms", 1e-6: "µs", 1e-9: "ns", 1e-12: "ps", 1e-15: "fs" }[unit];
  const ax = new Axes(c, { xlabel: `t − ${fmtTime(+d.t0)} (${name})`, ylabel: "φ(t) frame mean (cps)" });
  const xs = d.means_cps.map((_, k) => ((k + 0.5) * d.dt_s) / unit);
  // the noise band: ±2 pointwise sd (issue 24), drawn as two light lines
  const sd = d.noise_sd_cps || null;
  const lo = sd ? d.means_cps.map((v, k) => v - 2 * sd[k]) : null;
  const hi = sd ? d.means_cps.map((v, k) => v + 2 * sd[k]) : null;
  const [y0, y1] = range(sd ? lo.concat(hi) : d.means_cps);
  ax.frame(0, w / unit, y0, y1);
  if (sd) {
    ax.line(xs, lo, "#9ecae1");
    ax.line(xs, hi, "#9ecae1");
  }
  ax.line(xs, d.means_cps, COLORS[0]);
  const items = [[`${d.n} frames of ${fmtTime(d.dt_s)}, ${Math.round(d.roundtrip_ms)} ms`, COLORS[0]]];
  if (d.shown) items.push([d.shown, COLORS[0]]);
  if (sd) items.push(["±2 sd noise", "#9ecae1"]);
  ax.legend(items);
  Object.assign(c.dataset, { t0: d.t0, t1: d.t1, n: d.n });
  fluxAxes = ax;
}

export function mountResults() {
  $("result-pixel").addEventListener("change", () => {
    const { result } = store.get();
    if (result) select(result.job, +$("result-pixel").value);
  });
  $("spec-canvas").addEventListener("wheel", zoomSpectrum, { passive: false });
  $("spec-reset").onclick = () => store.set({ spec: null });
  $("flux-in").onclick = () => zoomFlux(0.1);
  $("flux-out").onclick = () => zoomFlux(10);
  $("flux-reset").onclick = () => setFluxWindow(0, store.get().flux.exposure);
  $("flux-left").onclick = () => shiftFlux(-1);
  $("flux-right").onclick = () => shiftFlux(1);
  $("flux-canvas").addEventListener("wheel", (ev) => {
    const { flux } = store.get();
    if (!fluxAxes || !flux.data) return;
    ev.preventDefault();
    const at = flux.t0 + fluxAxes.frac(ev.offsetX) * (flux.t1 - flux.t0);
    zoomFlux(ev.deltaY < 0 ? 0.8 : 1.25, at);
  }, { passive: false });
  store.subscribe(["viewed"], onViewed);
  store.subscribe(["result"], renderResult);
  store.subscribe(["result", "spec"], drawSpectrum);
  store.subscribe(["result", "flux"], followWindow);
  store.subscribe(["flux"], drawFlux);
  store.subscribe(["user"], ({ user }) => user || fluxLoop.stop());
  drawSpectrum(store.get());
}
