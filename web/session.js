// Sign-in, sign-out and the role gates: the token lives in sessionStorage and the store;
// every view follows store.user (signed out: its loop stops).

import { api } from "./api.js";
import { $, showError } from "./dom.js";
import { store } from "./store.js";

const ROLES = { analyst: 1, operator: 2, admin: 3 };
const KEY = "fluxprobe-token";

export function has(role) {
  const { user } = store.get();
  return Boolean(user) && ROLES[user.role] >= ROLES[role];
}

// may this user change or cancel a thing owned by `owner`?
export function mine(owner) {
  const { user } = store.get();
  return has("admin") || (Boolean(user) && owner === user.name);
}

export async function signIn(token) {
  store.set({ token, user: null });
  let user;
  try {
    user = await api("GET", "/whoami");
  } catch (e) {
    sessionStorage.removeItem(KEY);
    store.set({ token: null, user: null });
    const reason = e.message.split(": ").slice(1).join(": ");
    showError("login", e.status === 401 ? new Error(`sign-in failed: ${reason}`) : e);
    return;
  }
  if (store.get().token !== token) return; // signed out or in again meanwhile
  sessionStorage.setItem(KEY, token);
  showError("login", null);
  $("login-token").value = "";
  store.set({ user });
}

export function signOut() {
  sessionStorage.removeItem(KEY);
  store.set({ token: null, user: null });
}

function renderRole({ user: u }) {
  $("user-role").textContent = u ? `${u.name} · ${u.role}` : "not signed in";
  $("user-role").dataset.role = u ? u.role : "";
  $("logout").hidden = !u;
  $("main").className = u ? "" : "signed-out";
  for (const role of Object.keys(ROLES)) {
    const ok = has(role);
    for (const el of document.querySelectorAll(`.needs-${role}`)) {
      const targets = el.tagName === "FORM" ? el.querySelectorAll("input, select, button") : [el];
      for (const t of targets) {
        t.disabled = !ok;
        t.title = ok ? "" : u ? `needs the ${role} role; you are ${u.role}` : "sign in first";
      }
    }
  }
}

export function mountSession() {
  $("login").addEventListener("submit", (ev) => {
    ev.preventDefault();
    const t = $("login-token").value.trim();
    if (!t) return showError("login", new Error("paste an API token (fluxprobe token create)"));
    signIn(t);
  });
  $("logout").onclick = signOut;
  store.subscribe(["user"], renderRole);
  renderRole(store.get());
}
