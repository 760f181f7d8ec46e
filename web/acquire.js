// The acquire view: start and stop an acquisition; its progress comes from the feed.

import { api } from "./api.js";
import { $, guard, showError } from "./dom.js";
import { refreshDevices } from "./devices.js";
import { onFeed } from "./feed.js";
import { store } from "./store.js";

async function start(ev) {
  ev.preventDefault();
  const a = await guard("acquire", () => api("POST", "/acquisitions", { exposure_s: +$("acq-exposure").value }));
  if (!a) return;
  store.set({ acqId: a.id, acqNote: `${a.id} ${a.state}` });
  refreshDevices();
}

async function stop() {
  const { acqId } = store.get();
  if (!acqId) return showError("acquire", new Error("no acquisition started from this console"));
  const a = await guard("acquire", () => api("POST", `/acquisitions/${acqId}/stop`));
  if (a) store.set({ acqNote: `${a.id} ${a.state}` });
}

export function mountAcquire() {
  $("acq-form").addEventListener("submit", start);
  $("acquire-stop").onclick = stop;
  onFeed("acquisition_progress", (m) =>
    store.set({ acqNote: `${m.run_id || ""} ${(m.n_records || 0).toLocaleString()} photons` }),
  );
  onFeed("run", (m) => {
    if (m.id === store.get().acqId) store.set({ acqNote: `${m.id} ${m.state}${m.error ? ": " + m.error : ""}` });
  });
  store.subscribe(["acqNote"], ({ acqNote }) => {
    $("acq-status").textContent = acqNote;
  });
}
