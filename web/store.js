// The console's one state: a store of frozen top-level slices.  Views read it with get(),
// change it only through set() and update(), and render when the slices they subscribed
// to change.  Nothing else in the console holds state that a view draws.
//
//   const store = createStore({ user: null, rates: {} });
//   const off = store.subscribe(["user"], (state) => render(state.user));
//   store.set({ user: { name: "ana", role: "analyst" } });   // render runs once
//   store.update("flux", { t0: 0.5 });                        // merges into one slice
//   off();

// freeze plain objects and arrays all the way down (what a view may draw must not be
// changed behind the store's back); anything else (a Blob, a Date) is kept as it is
function deepFreeze(v) {
  if (v === null || typeof v !== "object" || Object.isFrozen(v)) return v;
  const proto = Object.getPrototypeOf(v);
  if (!Array.isArray(v) && proto !== Object.prototype && proto !== null) return v;
  for (const k of Object.keys(v)) deepFreeze(v[k]);
  return Object.freeze(v);
}

export function createStore(initial) {
  let state = deepFreeze({ ...initial });
  const subs = new Set();

  function set(patch) {
    const changed = [];
    const next = { ...state };
    for (const [k, v] of Object.entries(patch)) {
      if (!(k in state)) throw new Error(`the console's store has no slice "${k}"`);
      if (next[k] !== v) {
        next[k] = deepFreeze(v);
        changed.push(k);
      }
    }
    if (!changed.length) return;
    state = Object.freeze(next);
    for (const s of [...subs]) {
      if (subs.has(s) && s.keys.some((k) => changed.includes(k))) s.fn(state, changed);
    }
  }

  return {
    get: () => state,
    set,
    // merge a patch into one object slice: update("flux", { data })
    update(key, patch) {
      set({ [key]: { ...state[key], ...patch } });
    },
    // fn(state, changedKeys) after every set() that changes one of keys; returns unsubscribe
    subscribe(keys, fn) {
      for (const k of keys) if (!(k in state)) throw new Error(`the console's store has no slice "${k}"`);
      const s = { keys, fn };
      subs.add(s);
      return () => subs.delete(s);
    },
  };
}

// The console's state.  A slice that a view draws belongs here; what only a view's own
// machinery needs (a WebSocket, an AbortController, canvas axes) stays in its module.
export const store = createStore({
  token: sessionStorage.getItem("fluxprobe-token"),
  user: null, // GET /whoami
  errors: {}, // region (data-testid) -> the message its error box shows
  devices: null, // GET /devices
  wsState: "off", // the live feed: "off" | "live"
  rates: {}, // channel -> [[t_ms, cps], ...] over the last minute
  rateLatest: null, // the last rate message's channels_cps
  acqId: null, // the acquisition started from this console
  acqNote: "",
  scanId: null, // the scan shown in the preview (started here, or the daemon's latest)
  scanRow: null, // GET /scans/{id} (with counts for small or finished scans)
  scanGrid: null, // the WebSocket's preview grid of a running scan
  scanLive: null, // the WebSocket's {pixels_done, n_pixels} since the last GET
  queue: null, // GET /queue
  history: [], // GET /history
  watchJob: null, // a job submitted here: viewed when it is done
  jobNote: "", // the job form's estimate line
  datasets: [], // GET /datasets
  dsMeta: null, // GET /datasets/{id} of the "info" button
  uploaded: null, // the id of the last dataset uploaded from this console
  selected: null, // the job id to view (history "view", a finished watch or render job)
  viewed: null, // GET /jobs/{selected}
  result: null, // {job, pixel}: the probe result in the spectrum and flux views
  spec: null, // the spectrum's frequency window [f0, f1]
  flux: { t0: 0, t1: 1, exposure: 1, data: null }, // the microscope in time
  tcspc: { acqId: null, final: false, lastTry: false, data: null, note: "" },
  video: { image: null, job: null, url: null, title: "", note: "" },
});
