// The queue and history view: GET /queue and /history (one loop while signed in): every
// second while jobs are queued or running, woken by the feed's job messages (at most
// five times a second), idle otherwise.  A job submitted here is viewed once it is done.

import { api } from "./api.js";
import { $, guard, h } from "./dom.js";
import { onFeed } from "./feed.js";
import { Loop } from "./poll.js";
import { viewJob } from "./selection.js";
import { mine } from "./session.js";
import { store } from "./store.js";

const loop = new Loop(
  "queue",
  async (signal) => {
    const q = await guard("queue", () => api("GET", "/queue", undefined, { signal }));
    if (!q || signal.aborted) return null;
    const hist = (await guard("queue", () => api("GET", "/history?limit=30", undefined, { signal }))) || [];
    if (signal.aborted) return null;
    store.set({ queue: q, history: hist });
    const { watchJob } = store.get();
    if (watchJob && hist.some((j) => j.id === watchJob && j.state === "done")) {
      store.set({ watchJob: null });
      viewJob(watchJob);
    }
    return q.running.length || q.queued.length ? 1000 : null;
  },
  { minGapMs: 200 },
);

export const refreshQueue = () => loop.kick();

function queueRow(j) {
  const ok = mine(j.user);
  return h("tr", { dataset: { job: j.id, state: j.state } },
    h("td", {}, j.id), h("td", {}, j.state), h("td", {}, j.user), h("td", {}, j.priority),
    h("td", {}, j.dataset_id),
    h("td", {}, h("progress", { max: 1, value: j.progress }), ` ${(100 * j.progress).toFixed(0)}%`),
    h("td", {}, h("button", {
      type: "button", class: "small", dataset: { cancel: j.id }, disabled: !ok,
      title: ok ? null : "only its owner or an admin may cancel it",
    }, "cancel")));
}

function historyRow(j) {
  return h("tr", { dataset: { job: j.id, state: j.state } },
    h("td", {}, j.id), h("td", {}, j.state + (j.error ? ": " + j.error : "")), h("td", {}, j.user),
    h("td", {}, j.dataset_id), h("td", {}, (j.finished_utc || "").slice(0, 19)),
    h("td", {}, j.state === "done" ? h("button", { type: "button", class: "small", dataset: { view: j.id } }, "view") : null));
}

function render({ queue: q, history }) {
  if (!q) return;
  $("queue-paused").textContent = q.paused ? "(paused: no jobs start)" : "";
  $("queue-toggle").textContent = q.paused ? "resume queue" : "pause queue";
  const jobs = [...q.running, ...q.queued];
  $("queue-body").replaceChildren(...(jobs.length
    ? jobs.map(queueRow)
    : [h("tr", {}, h("td", { colSpan: 7, class: "muted" }, "the queue is empty"))]));
  $("history-body").replaceChildren(...history.map(historyRow));
}

async function act(method, path, body) {
  await guard("queue", () => api(method, path, body));
  refreshQueue();
}

export function mountQueue() {
  $("queue-toggle").onclick = () => act("PATCH", "/queue", { paused: !store.get().queue?.paused });
  $("queue").addEventListener("click", (ev) => {
    const b = ev.target.closest("button");
    if (b?.dataset.cancel) act("DELETE", `/jobs/${b.dataset.cancel}`);
    if (b?.dataset.view) viewJob(b.dataset.view);
  });
  onFeed("job", refreshQueue);
  store.subscribe(["queue", "history", "user"], render);
  store.subscribe(["user"], ({ user }) => loop.follow(user ? [user] : null));
}
