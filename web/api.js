// Requests to the daemon: only the public REST API under /api/v1, the token from the store
// in the Authorization header (never in a URL).  Failures become ApiError with the
// daemon's one-line reason; an aborted request rejects with the browser's AbortError.

import { fmt } from "./plot.js";
import { store } from "./store.js";

export const API = "/api/v1";

export class ApiError extends Error {
  constructor(message, status) {
    super(message);
    this.status = status;
  }
}

export const isAbort = (e) => e?.name === "AbortError";

export function fmtEstimate(e) {
  return `${e.n_frequencies.toLocaleString()} frequencies × ${e.n_pixels} pixel(s), ` +
    `${e.n_photons.toLocaleString()} photons, ≈ ${fmt(e.runtime_s)} s`;
}

// api("GET", "/devices"), api("POST", "/jobs", body), api("GET", path, undefined, { blob, signal })
export async function api(method, path, body, { blob = false, signal } = {}) {
  const headers = { Authorization: `Bearer ${store.get().token}` };
  let payload;
  if (body instanceof FormData) payload = body;
  else if (body !== undefined) {
    headers["Content-Type"] = "application/json";
    payload = JSON.stringify(body);
  }
  let r;
  try {
    r = await fetch(API + path, { method, headers, body: payload, signal });
  } catch (e) {
    if (isAbort(e)) throw e;
    throw new ApiError(`${method} ${path}: the daemon is unreachable (${e.message})`);
  }
  if (!r.ok) {
    let detail = r.statusText;
    try {
      const j = await r.json();
      detail = typeof j.detail === "string" ? j.detail : JSON.stringify(j.detail);
      if (j.estimate) detail += ` (estimate: ${fmtEstimate(j.estimate)})`;
    } catch (e) {
      if (isAbort(e)) throw e; // otherwise: not JSON, keep the status text
    }
    throw new ApiError(`${method} ${path} → ${r.status}: ${detail}`, r.status);
  }
  if (blob) return r.blob();
  if (r.status === 204) return null;
  return r.json();
}
