// Which job the result views show: viewJob(id) loads GET /jobs/{id} into store.viewed
// (the spectrum and flux views take probe jobs, the video view image and render jobs).
// Viewing another job aborts the load in flight.

import { api } from "./api.js";
import { guard } from "./dom.js";
import { Loop } from "./poll.js";
import { store } from "./store.js";

const loop = new Loop("selection", async (signal, id) => {
  const j = await guard("spectrum", () => api("GET", `/jobs/${id}`, undefined, { signal }));
  if (j?.result && !signal.aborted) store.set({ viewed: j });
  return null;
});

export const viewJob = (id) => loop.start(id);

export function mountSelection() {
  store.subscribe(["user"], ({ user }) => user || loop.stop());
}
