// The job form: a probe or image job on a dataset, estimated by the daemon before it is
// submitted; the submitted job is watched (viewed when done).

import { api, fmtEstimate } from "./api.js";
import { $, guard, h } from "./dom.js";
import { refreshQueue } from "./queue.js";
import { store } from "./store.js";

const words = (id) => $(id).value.split(/[\s,]+/).filter(Boolean);

function jobBody() {
  const b = { kind: $("job-kind").value, dataset_id: $("job-dataset").value, priority: +$("job-priority").value || 0 };
  const mode = $("job-mode").value;
  if (mode === "bands") b.bands = words("job-bands");
  else if (mode === "fmax") b.fmax_hz = +$("job-fmax").value;
  else b.frequencies_hz = words("job-freqs").map(Number);
  if ($("job-deadtime").value) b.dead_time_s = +$("job-deadtime").value;
  if (b.kind === "image") return b; // no CFAR, every pixel: the options of `fluxprobe image`
  if ($("job-alpha").value) b.alpha = +$("job-alpha").value;
  if ($("job-pixels").value.trim()) b.pixels = words("job-pixels").map(Number);
  return b;
}

async function estimate() {
  store.set({ jobNote: "" });
  const e = await guard("job-form", () => api("POST", "/jobs/estimate", jobBody()));
  if (e) store.set({ jobNote: "daemon estimate: " + fmtEstimate(e) });
  return e;
}

async function submit(ev) {
  ev.preventDefault();
  const e = await estimate();
  if (!e) return;
  const j = await guard("job-form", () => api("POST", "/jobs", jobBody()));
  if (!j) return;
  store.set({ watchJob: j.id, jobNote: `submitted ${j.id}; daemon estimate: ${fmtEstimate(e)}` });
  refreshQueue();
}

// the dataset choices, newest first, keeping the one chosen
function renderDatasets({ datasets }) {
  const sel = $("job-dataset"), keep = sel.value;
  sel.replaceChildren(...datasets.slice().reverse().map((d) =>
    h("option", { value: d.id }, `${d.id} (${d.kind}, ${d.owner})`)));
  if (datasets.some((d) => d.id === keep)) sel.value = keep;
}

export function mountJobForm() {
  $("job").addEventListener("submit", submit);
  $("job-estimate-btn").onclick = estimate;
  store.subscribe(["jobNote"], ({ jobNote }) => {
    $("job-estimate").textContent = jobNote;
  });
  store.subscribe(["datasets"], renderDatasets);
}
