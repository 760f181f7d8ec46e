// The live TCSPC histogram: GET /acquisitions/{id}/histogram of the acquisition started
// from this console, once a second (one loop) until its store is closed, drawn as bars
// over one laser period.

import { api, isAbort } from "./api.js";
import { $, showError } from "./dom.js";
import { Axes, COLORS, fmtTime } from "./plot.js";
import { Loop } from "./poll.js";
import { store } from "./store.js";

const ENDED = ["complete", "failed", "aborted", "interrupted"];

function query() {
  const bins = Math.max(1, Math.min(65536, Math.round(+$("tcspc-bins").value || 250)));
  const params = new URLSearchParams({ bins: String(bins) });
  const ns = $("tcspc-period").value.trim();
  if (ns) params.set("period_s", String(+ns * 1e-9));
  return params;
}

const loop = new Loop("tcspc", async (signal, [id]) => {
  if (store.get().tcspc.acqId !== id) {
    store.set({ tcspc: { acqId: id, final: false, lastTry: false, data: null, note: "" } });
  }
  if (store.get().tcspc.final) return null; // a form change kicks it again
  try {
    const h = await api("GET", `/acquisitions/${id}/histogram?${query()}`, undefined, { signal });
    if (signal.aborted) return null;
    store.update("tcspc", { data: h, final: h.complete, note: "" });
    showError("tcspc", null);
  } catch (e) {
    if (isAbort(e) || signal.aborted) return null;
    if (e.status !== 409) {
      showError("tcspc", e);
      store.update("tcspc", { final: true }); // a refusal of the request stays one
      return null;
    }
    // no data or no sync edge yet: keep waiting while the run lives; once it has ended,
    // ask once more: its closed store answers for good (409 again: it has no sync)
    const run = await api("GET", `/acquisitions/${id}`, undefined, { signal }).catch(() => null);
    if (signal.aborted) return null;
    const ended = Boolean(run) && ENDED.includes(run.state);
    if (ended && store.get().tcspc.lastTry) {
      showError("tcspc", e);
      store.update("tcspc", { final: true, note: "" });
      return null;
    }
    showError("tcspc", null);
    store.update("tcspc", { note: e.message.replace(/^.*→ 409: /, "waiting: "), lastTry: ended });
  }
  return store.get().tcspc.final ? null : 1000;
});

function draw() {
  const { tcspc: T, acqId } = store.get();
  const c = $("tcspc-canvas");
  const h = T.data;
  const log = $("tcspc-log").checked;
  const ax = new Axes(c, { xlabel: "ns after the sync (modulo the laser period)", ylabel: "photons per bin", ylog: log });
  if (!h) {
    ax.frame(0, 50, log ? 0.5 : 0, log ? 10 : 1);
    c.dataset.bars = 0;
    $("tcspc-info").textContent = T.note || "no histogram yet";
    ax.message(acqId ? "waiting for photons and sync edges" : "start an acquisition to see its TCSPC histogram");
    return;
  }
  const period = h.period_s * 1e9, w = h.bin_s * 1e9;
  let hi = 0, peak = 0, total = 0, bars = 0;
  h.counts.forEach((n, k) => {
    total += n;
    if (n > 0) bars++;
    if (n > hi) { hi = n; peak = k; }
  });
  ax.frame(0, period, log ? 0.5 : 0, log ? Math.max(2, hi * 2) : Math.max(1, hi * 1.05));
  ax.clip((g) => {
    g.fillStyle = COLORS[0];
    const base = ax.py(ax.y0);
    h.counts.forEach((n, k) => {
      if (n <= 0) return;
      const x0 = ax.px(k * w), x1 = ax.px((k + 1) * w), y = ax.py(n);
      g.fillRect(x0, y, Math.max(1, x1 - x0), base - y);
    });
  });
  Object.assign(c.dataset, { bars, total, peakBin: peak });
  const per = h.periods_per_sync != null ? `, ${+h.periods_per_sync.toPrecision(6)} periods each` : "";
  $("tcspc-info").textContent = `${h.acquisition_id}: ${total.toLocaleString()} photons, ` +
    `${h.n_sync.toLocaleString()} sync edges (${h.sync}${per}); period ${+period.toPrecision(6)} ns ` +
    `(${h.period_source}), ${h.bins} bins of ${fmtTime(h.bin_s)}; peak at ` +
    `${((peak + 0.5) * w).toFixed(2)} ns — ${h.complete ? "final" : "live"}`;
}

export function mountTcspc() {
  $("tcspc-form").addEventListener("submit", (ev) => ev.preventDefault());
  $("tcspc-form").addEventListener("change", () => {
    store.update("tcspc", { final: false }); // new bins or period: ask again
    draw(); // the log scale
    loop.kick();
  });
  store.subscribe(["tcspc", "acqId"], draw);
  store.subscribe(["user", "acqId"], ({ user, acqId }) => loop.follow(user && acqId ? [acqId] : null));
  draw();
}
