// The datasets view: the list (GET /datasets, one loop: on sign-in, on the refresh button,
// after an upload or delete, and when the feed says a run ended), info, downloads, upload.

import { api } from "./api.js";
import { $, guard, h, showError } from "./dom.js";
import { onFeed } from "./feed.js";
import { Loop } from "./poll.js";
import { mine } from "./session.js";
import { store } from "./store.js";

const ENDED = ["complete", "failed", "aborted"];

const loop = new Loop("datasets", async (signal) => {
  const ds = await guard("datasets", () => api("GET", "/datasets", undefined, { signal }));
  if (ds && !signal.aborted) store.set({ datasets: ds });
  return null;
});

export const refreshDatasets = () => loop.kick();

function row(d) {
  const ok = mine(d.owner);
  const btn = (label, data, extra = {}) => h("button", { type: "button", class: "small", dataset: data, ...extra }, label);
  return h("tr", { dataset: { ds: d.id } },
    h("td", {}, d.id), h("td", {}, d.kind + (d.nx ? ` ${d.nx}×${d.ny}` : "")), h("td", {}, d.owner),
    h("td", {}, (d.n_records || 0).toLocaleString()), h("td", {}, d.complete ? "yes" : "no"),
    h("td", {},
      btn("info", { meta: d.id }), " ",
      btn("npy", { dl: d.id, fmt: "npy" }), " ",
      btn("ptu", { dl: d.id, fmt: "ptu" }), " ",
      btn("delete", { del: d.id }, { disabled: !ok, title: ok ? null : "only its owner or an admin may delete it" })));
}

function render({ datasets, dsMeta, uploaded }) {
  $("ds-body").replaceChildren(...(datasets.length
    ? datasets.slice().reverse().map(row)
    : [h("tr", {}, h("td", { colSpan: 6, class: "muted" }, "no datasets yet"))]));
  $("ds-meta").hidden = !dsMeta;
  $("ds-meta").textContent = dsMeta ? JSON.stringify(dsMeta, null, 2) : "";
  if (uploaded) $("upload").dataset.uploaded = uploaded;
}

async function showMeta(id) {
  const d = await guard("datasets", () => api("GET", `/datasets/${id}`));
  if (d) store.set({ dsMeta: d });
}

async function download(id, fmt) {
  const scan = store.get().datasets.find((d) => d.id === id)?.kind === "scan";
  const pixel = scan ? "&pixel=0" : "";
  const blob = await guard("datasets", () => api("GET", `/datasets/${id}/ticks?format=${fmt}${pixel}`, undefined, { blob: true }));
  if (!blob) return;
  const a = h("a", { href: URL.createObjectURL(blob), download: `${id}${pixel ? "-0" : ""}.${fmt}` });
  a.click();
  setTimeout(() => URL.revokeObjectURL(a.href), 10000);
}

async function remove(id) {
  if (!confirm(`Delete dataset ${id}?`)) return;
  await guard("datasets", () => api("DELETE", `/datasets/${id}`));
  refreshDatasets();
}

async function upload() {
  const f = $("upload-file").files[0];
  if (!f) return showError("upload", new Error("choose a .ptu or .npy file first"));
  const fd = new FormData();
  fd.append("file", f, f.name);
  for (const [id, field] of [["upload-resolution", "resolution_s"], ["upload-exposure", "exposure_s"]]) {
    const v = $(id).value.trim();
    if (v) fd.append(field, v);
  }
  const d = await guard("upload", () => api("POST", "/datasets", fd));
  if (d) {
    store.set({ uploaded: d.id });
    refreshDatasets();
  }
}

export function mountDatasets() {
  $("ds-refresh").onclick = refreshDatasets;
  $("ds-body").addEventListener("click", (ev) => {
    const b = ev.target.closest("button");
    if (b?.dataset.meta) showMeta(b.dataset.meta);
    if (b?.dataset.dl) download(b.dataset.dl, b.dataset.fmt);
    if (b?.dataset.del) remove(b.dataset.del);
  });
  $("upload-submit").onclick = upload;
  onFeed("run", (m) => ENDED.includes(m.state) && refreshDatasets());
  store.subscribe(["datasets", "dsMeta", "uploaded", "user"], render);
  store.subscribe(["user"], ({ user }) => loop.follow(user ? [user] : null));
}
