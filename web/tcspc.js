// The console's live TCSPC histogram: GET /api/v1/acquisitions/{id}/histogram for the
// acquisition started from this console, polled every second until its store is closed,
// drawn as bars over one laser period.  Loaded after app.js (uses S, $, api, showError).
"use strict";

const TCSPC = { acqId: null, final: false, lastTry: false, data: null, busy: false, note: "" };
S.tcspc = TCSPC;

function tcspcQuery() {
  const bins = Math.max(1, Math.min(65536, Math.round(+$("tcspc-bins").value || 250)));
  const params = new URLSearchParams({ bins: String(bins) });
  const ns = $("tcspc-period").value.trim();
  if (ns) params.set("period_s", String(+ns * 1e-9));
  return params;
}

async function pollTcspc() {
  const T = TCSPC;
  if (!S.user || !S.acqId || T.busy) return;
  if (T.acqId !== S.acqId) Object.assign(T, { acqId: S.acqId, final: false, lastTry: false, data: null, note: "" });
  if (T.final) return;
  T.busy = true;
  const id = T.acqId;
  try {
    const h = await api("GET", `/acquisitions/${id}/histogram?${tcspcQuery()}`);
    if (id !== T.acqId) return;
    Object.assign(T, { data: h, final: h.complete, note: "" });
    showError("tcspc", null);
  } catch (e) {
    if (e.status === 409) {
      // no data or no sync edge yet: keep waiting while the run lives
      T.note = e.message.replace(/^.*→ 409: /, "waiting: ");
      showError("tcspc", null);
      // once the run has ended, ask once more: its closed store answers for good
      const run = await api("GET", `/acquisitions/${id}`).catch(() => null);
      const ended = run && ["complete", "failed", "aborted", "interrupted"].includes(run.state);
      if (ended && T.lastTry) T.final = true;
      T.lastTry = Boolean(ended);
    } else {
      showError("tcspc", e);
      T.final = true; // a refusal (no sync, unknown period) does not change by asking again
    }
  } finally {
    T.busy = false;
    drawTcspc();
  }
}

function drawTcspc() {
  const c = $("tcspc-canvas");
  const h = TCSPC.data;
  const log = $("tcspc-log").checked;
  const ax = new Plot.Axes(c, { xlabel: "ns after the sync (modulo the laser period)", ylabel: "photons per bin", ylog: log });
  if (!h) {
    ax.frame(0, 50, log ? 0.5 : 0, log ? 10 : 1);
    c.dataset.bars = 0;
    $("tcspc-info").textContent = TCSPC.note || "no histogram yet";
    ax.message(S.acqId ? "waiting for photons and sync edges" : "start an acquisition to see its TCSPC histogram");
    return;
  }
  const period = h.period_s * 1e9, w = h.bin_s * 1e9;
  let hi = 0, peak = 0, total = 0, bars = 0;
  h.counts.forEach((n, k) => { total += n; if (n > 0) bars++; if (n > hi) { hi = n; peak = k; } });
  ax.frame(0, period, log ? 0.5 : 0, log ? Math.max(2, hi * 2) : Math.max(1, hi * 1.05));
  ax.clip((g) => {
    g.fillStyle = Plot.COLORS[0];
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
    `(${h.period_source}), ${h.bins} bins of ${Plot.fmtTime(h.bin_s)}; peak at ` +
    `${((peak + 0.5) * w).toFixed(2)} ns — ${h.complete ? "final" : "live"}`;
}

function wireTcspc() {
  $("tcspc-form").addEventListener("submit", (ev) => ev.preventDefault());
  $("tcspc-form").addEventListener("change", () => {
    TCSPC.final = false; // new bins or period: ask again
    if (!S.acqId) drawTcspc(); else pollTcspc();
  });
  setInterval(pollTcspc, 1000);
  drawTcspc();
}

wireTcspc();
