// The console's video region: a render job's GIF (downloaded with the token in the
// Authorization header, shown through a blob: URL — never a token in a URL), and for an
// image job a frame-rate form that submits a render job (POST /jobs kind "render") and
// plays it when done.  Loaded after app.js, whose helpers (S, $, api, guard, showError) it uses.
"use strict";

S.video = { image: null, url: null, job: null };

async function showVideo(j) {
  const r = j.result || {};
  if (j.kind === "image") {
    S.video.image = j.id;
    $("video-title").textContent = `image ${j.id} on ${j.dataset_id}: ${r.nx}×${r.ny} pixels, ` +
      `${r.n_frequencies} frequencies`;
    $("video-note").textContent = "choose a frame rate and render it";
    showError("video", null);
    return;
  }
  S.video.image = j.source_job_id || S.video.image;
  // several frame rates leave a sheet (one row per rate) instead of a GIF
  const file = (r.files || []).includes("sheet.png") ? "sheet.png" : "video.gif";
  const blob = await guard("video", () => api("GET", `/results/${j.id}/files/${file}`, undefined, { blob: true }));
  if (!blob) return;
  if (S.video.url) URL.revokeObjectURL(S.video.url);
  S.video.url = URL.createObjectURL(blob);
  S.video.job = j.id;
  const img = $("video-img");
  img.src = S.video.url;
  img.alt = `video of render job ${j.id}`;
  img.dataset.job = j.id;
  img.hidden = false;
  $("video-title").textContent = `render ${j.id} of ${j.source_job_id}: ${r.n_frames} frames at ` +
    `${Plot.fmt(+r.fps)} fps from ${Plot.fmtTime(+r.start_s || 0)}`;
  $("video-note").textContent = `max ${Plot.fmt(r.max_cps ?? 0)} cps; raw frames: frames.npy`;
}

async function submitRender(ev) {
  ev.preventDefault();
  if (!S.video.image) return showError("video", new Error("view a done image job first (history: view)"));
  const body = { kind: "render", image_job_id: S.video.image, fps: $("render-fps").value.trim(),
    start_s: $("render-start").value.trim() || "0", n_frames: +$("render-frames").value };
  const j = await guard("video", () => api("POST", "/jobs", body));
  if (!j) return;
  $("video-note").textContent = `rendering ${j.id} …`;
  scheduleQueue();
  pollRender(j.id);
}

async function pollRender(id) {
  const j = await guard("video", () => api("GET", `/jobs/${id}`));
  if (!j) return;
  if (j.state === "done") return showVideo(j);
  if (j.state === "failed" || j.state === "cancelled") {
    return showError("video", new Error(`${id} ${j.state}${j.error ? ": " + j.error : ""}`));
  }
  $("video-note").textContent = `rendering ${id}: ${j.state} ${(100 * j.progress).toFixed(0)}%`;
  setTimeout(() => pollRender(id), 400);
}

$("render-form").addEventListener("submit", submitRender);
$("render-logfps").addEventListener("input", () => { $("render-fps").value = `1e${$("render-logfps").value}`; });
