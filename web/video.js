// The video view: a render job's GIF (downloaded with the token in the Authorization
// header, shown through a blob: URL — never a token in a URL), and for an image job a
// frame-rate form that submits a render job (POST /jobs kind "render"), followed by one
// loop until it is done and then played here.

import { api } from "./api.js";
import { $, guard, showError } from "./dom.js";
import { fmt, fmtTime } from "./plot.js";
import { Loop } from "./poll.js";
import { viewJob } from "./selection.js";
import { store } from "./store.js";

// the file of a render job: GET /results/{id}/files/…, aborted when another job is viewed
const fileLoop = new Loop("video-file", async (signal, j) => {
  const r = j.result || {};
  // several frame rates leave a sheet (one row per rate) instead of a GIF
  const file = (r.files || []).includes("sheet.png") ? "sheet.png" : "video.gif";
  const blob = await guard("video", () => api("GET", `/results/${j.id}/files/${file}`, undefined, { blob: true, signal }));
  if (!blob || signal.aborted) return null;
  const old = store.get().video.url;
  store.update("video", {
    image: j.source_job_id || store.get().video.image,
    job: j.id,
    url: URL.createObjectURL(blob),
    title: `render ${j.id} of ${j.source_job_id}: ${r.n_frames} frames at ${fmt(+r.fps)} fps from ${fmtTime(+r.start_s || 0)}`,
    note: `max ${fmt(r.max_cps ?? 0)} cps; raw frames: frames.npy`,
  });
  if (old) URL.revokeObjectURL(old);
  return null;
});

// a render job submitted here: GET /jobs/{id} every 0.4 s until it ends
const renderLoop = new Loop("render", async (signal, id) => {
  const j = await guard("video", () => api("GET", `/jobs/${id}`, undefined, { signal }));
  if (!j || signal.aborted) return null;
  if (j.state === "done") {
    viewJob(id);
    return null;
  }
  if (j.state === "failed" || j.state === "cancelled") {
    showError("video", new Error(`${id} ${j.state}${j.error ? ": " + j.error : ""}`));
    return null;
  }
  store.update("video", { note: `rendering ${id}: ${j.state} ${(100 * j.progress).toFixed(0)}%` });
  return 400;
});

function onViewed({ viewed: j }) {
  if (!j) return;
  if (j.kind === "render") return fileLoop.start(j);
  if (j.kind !== "image") return;
  const r = j.result || {};
  store.update("video", {
    image: j.id,
    title: `image ${j.id} on ${j.dataset_id}: ${r.nx}×${r.ny} pixels, ${r.n_frequencies} frequencies`,
    note: "choose a frame rate and render it",
  });
  showError("video", null);
}

async function submitRender(ev) {
  ev.preventDefault();
  const { image } = store.get().video;
  if (!image) return showError("video", new Error("view a done image job first (history: view)"));
  const body = {
    kind: "render",
    image_job_id: image,
    fps: $("render-fps").value.trim(),
    start_s: $("render-start").value.trim() || "0",
    n_frames: +$("render-frames").value,
  };
  const j = await guard("video", () => api("POST", "/jobs", body));
  if (!j) return;
  store.update("video", { note: `rendering ${j.id} …` });
  renderLoop.start(j.id);
}

function render({ video: v }) {
  $("video-title").textContent = v.title || "none selected";
  if (v.note) $("video-note").textContent = v.note;
  const img = $("video-img");
  if (v.url && img.src !== v.url) {
    img.src = v.url;
    img.alt = `video of render job ${v.job}`;
    img.dataset.job = v.job;
    img.hidden = false;
  }
}

export function mountVideo() {
  $("render-form").addEventListener("submit", submitRender);
  $("render-logfps").addEventListener("input", () => {
    $("render-fps").value = `1e${$("render-logfps").value}`;
  });
  store.subscribe(["viewed"], onViewed);
  store.subscribe(["video"], render);
  store.subscribe(["user"], ({ user }) => {
    if (user) return;
    renderLoop.stop();
    fileLoop.stop();
  });
}
