// The console's result views: a result's spectrum and component table, and the
// "microscope in time" (GET /api/v1/results/{job}/flux, re-sampled on every zoom).
// Loaded before app.js, whose helpers (S, $, api, guard, showError) these call.
"use strict";

// --- results: spectrum and components ---------------------------------------------------------------
async function viewResult(id) {
  const j = await guard("spectrum", () => api("GET", `/jobs/${id}`));
  if (!j || !j.result) return;
  if (j.kind === "image" || j.kind === "render") return showVideo(j); // video.js
  S.result = { job: j, pixel: null };
  const scan = "results" in j.result;
  $("result-pixel").disabled = !scan;
  if (scan) { S.result.pixel = j.result.pixels[0]; $("result-pixel").value = S.result.pixel; }
  selectPixel();
}
function selectPixel() {
  const r = S.result;
  if (!r) return;
  let res = r.job.result;
  if ("results" in res) {
    const i = res.pixels.indexOf(r.pixel);
    if (i < 0) return showError("spectrum", new Error(`pixel ${r.pixel} was not probed in ${r.job.id}`));
    res = res.results[i];
  }
  r.res = res;
  showError("spectrum", null);
  $("result-title").textContent = `${r.job.id} on ${r.job.dataset_id}${r.pixel !== null ? `, pixel ${r.pixel}` : ""}: ` +
    `dc ${Math.round(res.dc).toLocaleString()} cps, ${res.components.length} components`;
  $("comp-body").innerHTML = res.components.map((c) => `<tr><td>${c.frequency.toPrecision(10)}</td>
    <td>${c.amplitude.toPrecision(5)}</td><td>${c.phase.toFixed(4)}</td><td>${c.energy != null ? c.energy.toPrecision(4) : ""}</td>
    <td>${c.band ?? ""}</td></tr>`).join("");
  S.spec = null;
  drawSpectrum();
  S.flux.exposure = res.exposure || 1;
  setFluxWindow(0, S.flux.exposure);
}
function specExtent(res) {
  const f = res.components.map((c) => c.frequency).concat((res.bands || []).flatMap((b) => [b.fmin, b.fmax]));
  const pos = f.filter((v) => v > 0);
  if (!pos.length) return [1, 1e6];
  return [Math.min(...pos) / 2, Math.max(...pos) * 2];
}
function drawSpectrum() {
  const res = S.result?.res;
  const ax = new Plot.Axes($("spec-canvas"), { xlog: true, ylog: true, xlabel: "frequency (Hz)", ylabel: "amplitude 2|p_f| (cps)" });
  if (!res) { ax.frame(1, 1e9, 1, 1e6); ax.message("submit a job or view one from the history"); return; }
  S.spec = S.spec || specExtent(res);
  const amps = res.components.map((c) => c.amplitude).filter((v) => v > 0);
  const thr = (res.bands || []).map((b) => b.threshold).filter((v) => v > 0);
  const envelope = (res.spectrum || []).flatMap((b) => b.amplitude).filter((v) => v > 0);
  const vals = amps.concat(thr, envelope, [res.dc]);
  ax.frame(S.spec[0], S.spec[1], Math.min(...vals) / 3, Math.max(...vals) * 3);
  // the measured |2p_f| envelope of each band (RESULT.json "spectrum", max-pooled), drawn
  // per band so that bands on different grids are not joined
  let nSpec = 0;
  for (const band of res.spectrum || []) {
    const keep = band.frequency.map((f, i) => i).filter((i) => band.frequency[i] > 0 && band.amplitude[i] > 0);
    nSpec += keep.length;
    ax.line(keep.map((i) => band.frequency[i]), keep.map((i) => band.amplitude[i]), "#888");
  }
  for (const b of res.bands || []) if (b.threshold > 0) ax.hseg(Math.max(b.fmin, S.spec[0]), b.fmax, b.threshold, "#c33");
  ax.stems(res.components.map((c) => c.frequency), res.components.map((c) => c.amplitude), Plot.COLORS[0]);
  ax.legend([["components", Plot.COLORS[0]], ...(nSpec ? [["measured |2p_f|", "#888"]] : []),
    ...(thr.length ? [["CFAR threshold", "#c33"]] : [])]);
  $("spec-canvas").dataset.components = res.components.length;
  $("spec-canvas").dataset.spectrumPoints = nSpec;
  S.specAxes = ax;
}
function zoomSpectrum(ev) {
  if (!S.result || !S.specAxes) return;
  ev.preventDefault();
  const ax = S.specAxes, at = Math.log10(ax.inv(ev.offsetX));
  const k = ev.deltaY < 0 ? 0.8 : 1.25;
  const [a, b] = S.spec.map(Math.log10);
  S.spec = [Math.pow(10, at + (a - at) * k), Math.pow(10, at + (b - at) * k)];
  drawSpectrum();
}

// --- the microscope in time ---------------------------------------------------------------------
const MIN_WIDTH_S = 1e-13;
function setFluxWindow(t0, t1) {
  const exp = S.flux.exposure;
  let w = Math.min(Math.max(t1 - t0, MIN_WIDTH_S), exp);
  t0 = Math.min(Math.max(t0, 0), exp - w);
  S.flux.t0 = t0;
  S.flux.t1 = t0 + w;
  $("flux-window").textContent = `window ${Plot.fmtTime(S.flux.t0)} … +${Plot.fmtTime(w)}`;
  clearTimeout(S.flux.timer);
  S.flux.timer = setTimeout(resampleFlux, 40);
}
async function resampleFlux() {
  const r = S.result;
  if (!r) return;
  const seq = ++S.flux.seq;
  const t0 = String(S.flux.t0), t1 = String(S.flux.t1);
  const q = `t0=${t0}&t1=${t1}&n=1024${r.pixel !== null ? `&pixel=${r.pixel}` : ""}`;
  const started = performance.now();
  const d = await guard("flux-viewer", () => api("GET", `/results/${r.job.id}/flux?${q}`));
  if (!d || seq !== S.flux.seq) return;
  d.roundtrip_ms = performance.now() - started;
  S.flux.data = d;
  drawFlux();
}
function drawFlux() {
  const d = S.flux.data;
  const c = $("flux-canvas");
  const w = +d.t1 - +d.t0;
  // x axis: offset from the window start in a unit that suits the width
  const unit = [1, 1e-3, 1e-6, 1e-9, 1e-12, 1e-15].find((u) => w >= u) || 1e-15;
  const name = { 1: "s", 1e-3: "ms", 1e-6: "µs", 1e-9: "ns", 1e-12: "ps", 1e-15: "fs" }[unit];
  const ax = new Plot.Axes(c, { xlabel: `t − ${Plot.fmtTime(+d.t0)} (${name})`, ylabel: "φ(t) frame mean (cps)" });
  const xs = d.means_cps.map((_, k) => ((k + 0.5) * d.dt_s) / unit);
  // the noise band: ±2 pointwise sd (issue 24), drawn as two light lines
  const sd = d.noise_sd_cps || null;
  const lo = sd ? d.means_cps.map((v, k) => v - 2 * sd[k]) : null;
  const hi = sd ? d.means_cps.map((v, k) => v + 2 * sd[k]) : null;
  const [y0, y1] = Plot.range(sd ? lo.concat(hi) : d.means_cps);
  ax.frame(0, w / unit, y0, y1);
  if (sd) {
    ax.line(xs, lo, "#9ecae1");
    ax.line(xs, hi, "#9ecae1");
  }
  ax.line(xs, d.means_cps, Plot.COLORS[0]);
  const items = [[`${d.n} frames of ${Plot.fmtTime(d.dt_s)}, ${Math.round(d.roundtrip_ms)} ms`, Plot.COLORS[0]]];
  if (d.shown) items.push([d.shown, Plot.COLORS[0]]);
  if (sd) items.push(["±2 sd noise", "#9ecae1"]);
  ax.legend(items);
  Object.assign(c.dataset, { t0: d.t0, t1: d.t1, n: d.n });
  S.fluxAxes = ax;
}
function zoomFlux(factor, at) {
  const { t0, t1 } = S.flux;
  const c = at ?? (t0 + t1) / 2;
  setFluxWindow(c - (c - t0) * factor, c + (t1 - c) * factor);
}
