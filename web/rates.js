// The count-rate view: the last minute of the feed's rate messages, per channel.

import { $ } from "./dom.js";
import { onFeed } from "./feed.js";
import { Axes, COLORS, range } from "./plot.js";
import { store } from "./store.js";

const WINDOW_MS = 60000;

function onRate(m) {
  const now = Date.now();
  const rates = {};
  for (const [ch, pts] of Object.entries(store.get().rates)) rates[ch] = pts.filter(([t]) => now - t <= WINDOW_MS);
  for (const [ch, cps] of Object.entries(m.channels_cps)) rates[ch] = [...(rates[ch] || []), [now, cps]];
  store.set({ rates, rateLatest: m.channels_cps });
}

function draw() {
  const { rates, rateLatest, wsState } = store.get();
  $("ws-state").textContent = wsState;
  $("rate-latest").textContent = rateLatest
    ? "latest: " + Object.entries(rateLatest).map(([c, v]) => `ch ${c}: ${Math.round(v).toLocaleString()} cps`).join(", ")
    : "no data yet";
  const canvas = $("rate-canvas");
  const ax = new Axes(canvas, { xlabel: "s ago", ylabel: "counts/s" });
  const now = Date.now();
  const shown = Object.keys(rates).sort().map((ch) => [ch, rates[ch].filter(([t]) => now - t <= WINDOW_MS)]);
  const all = shown.flatMap(([, pts]) => pts.map(([, v]) => v));
  const [, hi] = range(all.concat([0]));
  ax.frame(-WINDOW_MS / 1000, 0, 0, Math.max(hi, 1));
  const items = shown.map(([ch, pts], i) => {
    const col = COLORS[i % COLORS.length];
    ax.line(pts.map(([t]) => (t - now) / 1000), pts.map(([, v]) => v), col);
    return [`channel ${ch}`, col];
  });
  ax.legend(items);
  canvas.dataset.points = all.length;
  if (!all.length) ax.message("start an acquisition to see the count rate");
}

export function mountRates() {
  onFeed("rate", onRate);
  store.subscribe(["rates", "rateLatest", "wsState"], draw);
  // the time axis moves: redraw every second while signed in (no request)
  setInterval(() => {
    if (store.get().user) draw();
  }, 1000);
  draw();
}
