// The instrument and lease views: GET /devices every 10 s while signed in (one loop), and
// at once after a change made here or announced on the feed.

import { api } from "./api.js";
import { $, guard, h, showError } from "./dom.js";
import { onFeed } from "./feed.js";
import { fmtTime } from "./plot.js";
import { Loop } from "./poll.js";
import { store } from "./store.js";

const ENDED = ["complete", "failed", "aborted"];

const loop = new Loop("devices", async (signal) => {
  const d = await guard("device-status", () => api("GET", "/devices", undefined, { signal }));
  if (d && !signal.aborted) {
    store.set({ devices: d });
    showError("lease", null);
  }
  return 10000;
});

export const refreshDevices = () => loop.kick();

function render({ devices: d }) {
  if (!d) return;
  const rows = [
    ["device worker", d.worker.state + (d.worker.last_error ? ` (${d.worker.last_error})` : "")],
    ["TDC", `${d.tdc.kind ?? "?"} ${d.tdc.class ?? ""}, ${d.tdc.resolution_s ? fmtTime(d.tdc.resolution_s) + " ticks" : ""}`],
    ["TDC settings", d.tdc.settings ? JSON.stringify(d.tdc.settings) : "—"],
    ["galvo", `${d.galvo.kind ?? "?"} ${d.galvo.identity ?? ""}`],
    ["galvo position", d.galvo.position_deg ? d.galvo.position_deg.map((v) => v.toFixed(3) + "°").join(", ") : "—"],
    ["busy with", d.busy_run_id || "idle"],
  ];
  if (d.tdc.lab_scene) rows.push(["simulated scene", d.tdc.lab_scene]);
  $("dev-table").replaceChildren(...rows.map(([k, v]) => h("tr", {}, h("th", {}, k), h("td", {}, v))));
  const L = d.lease;
  $("lease-holder").textContent = L ? L.holder : "free";
  $("lease-holder").dataset.holder = L ? L.holder : "";
  $("lease-exp").textContent = L
    ? `since ${L.since_utc.slice(11, 19)} UTC, expires in ${Math.round(L.expires_in_s)} s`
    : "";
}

// a change made from this console: its request, then a fresh GET /devices
async function change(region, method, path, body) {
  await guard(region, () => api(method, path, body));
  refreshDevices();
}

export function mountDevices() {
  $("dev-refresh").onclick = refreshDevices;
  $("galvo-form").addEventListener("submit", (ev) => {
    ev.preventDefault();
    change("device-status", "PUT", "/devices/galvo/position", { x_deg: +$("galvo-x").value, y_deg: +$("galvo-y").value });
  });
  $("tdc-form").addEventListener("submit", (ev) => {
    ev.preventDefault();
    change("device-status", "PATCH", "/devices/tdc", { sync_divider: +$("tdc-sync").value, binning: +$("tdc-binning").value });
  });
  $("lease-take").onclick = () => change("lease", "POST", "/devices/lease");
  $("lease-release").onclick = () => change("lease", "DELETE", "/devices/lease");
  onFeed("devices", refreshDevices);
  onFeed("run", (m) => ENDED.includes(m.state) && refreshDevices());
  store.subscribe(["devices"], render);
  store.subscribe(["user"], ({ user }) => loop.follow(user ? [user] : null));
}
