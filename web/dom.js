// DOM helpers: elements are built with createElement and text nodes, never from HTML
// strings (tests/server/test_console.py forbids every HTML-string sink in web/).

import { isAbort } from "./api.js";
import { store } from "./store.js";

export const $ = (id) => document.getElementById(id);

// h("td", { class: "muted", dataset: { job: id } }, "text", childNode, ...)
// props become element properties where the element has one (disabled, title, value,
// colSpan, type, max), attributes otherwise; children are nodes or text
export function h(tag, props = {}, ...children) {
  const el = document.createElement(tag);
  for (const [k, v] of Object.entries(props)) {
    if (v === null || v === undefined || v === false) continue;
    if (k === "class") el.className = v;
    else if (k === "dataset") Object.assign(el.dataset, v);
    else if (k in el) el[k] = v;
    else el.setAttribute(k, v);
  }
  for (const c of children.flat()) {
    if (c === null || c === undefined || c === false) continue;
    el.append(c instanceof Node ? c : String(c));
  }
  return el;
}

// --- region errors: errors[testid] in the store, drawn in the region's own error box ---------
export function region(id) {
  return document.querySelector(`[data-testid="${id}"]`);
}

export function showError(id, err) {
  const msg = err ? String(err.message || err) : "";
  const errors = store.get().errors;
  if ((errors[id] || "") === msg) return;
  store.set({ errors: { ...errors, [id]: msg } });
}

// run fn, reporting a failure in the region's error box and clearing it on success;
// an aborted request (the view moved on) is neither
export async function guard(id, fn) {
  try {
    const out = await fn();
    showError(id, null);
    return out;
  } catch (e) {
    if (!isAbort(e)) showError(id, e);
    return undefined;
  }
}

export function mountErrors() {
  const draw = ({ errors }) => {
    for (const box of document.querySelectorAll('[data-testid] > [data-testid="error"]')) {
      box.textContent = errors[box.parentElement.dataset.testid] || "";
    }
  };
  store.subscribe(["errors"], draw);
  draw(store.get());
}
