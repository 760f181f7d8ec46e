// The WebSocket feed (ticket auth): open while signed in, reconnecting after a drop.
// Views register for message types with onFeed(type, fn); the feed holds no view state.

import { API, api } from "./api.js";
import { guard, showError } from "./dom.js";
import { store } from "./store.js";

const handlers = new Map(); // type -> [fn, ...]
let ws = null;
let connecting = false;

export function onFeed(type, fn) {
  if (!handlers.has(type)) handlers.set(type, []);
  handlers.get(type).push(fn);
}

async function connect() {
  if (!store.get().user || connecting || (ws && ws.readyState <= WebSocket.OPEN)) return;
  connecting = true;
  const who = store.get().user;
  const t = await guard("count-rate", () => api("POST", "/ws-ticket"));
  connecting = false;
  if (store.get().user !== who) return connect(); // signed out or in as someone else meanwhile
  if (!t) return;
  const proto = location.protocol === "https:" ? "wss" : "ws";
  const sock = new WebSocket(`${proto}://${location.host}${API}/ws?ticket=${encodeURIComponent(t.ticket)}`);
  ws = sock;
  sock.onopen = () => {
    if (ws === sock) store.set({ wsState: "live" });
  };
  sock.onclose = (ev) => {
    if (ws !== sock) return;
    ws = null;
    store.set({ wsState: "off" });
    if (ev.code === 4401) showError("count-rate", new Error(`live feed refused: ${ev.reason}`));
    if (store.get().user) setTimeout(connect, 2000);
  };
  sock.onmessage = (ev) => {
    const m = JSON.parse(ev.data);
    for (const fn of handlers.get(m.type) || []) fn(m);
  };
}

export function mountFeed() {
  store.subscribe(["user"], ({ user }) => {
    if (user) return connect();
    const sock = ws;
    ws = null;
    if (sock) sock.close();
    store.set({ wsState: "off" });
  });
}
