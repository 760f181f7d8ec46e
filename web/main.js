// The fluxprobe lab console: talks to the daemon only through the public REST API under
// /api/v1 and the WebSocket feed (ticket auth).  The entry module: it mounts the views,
// each of which renders from the one store (store.js) and fetches through its own loop
// (poll.js), and signs in again with a token kept in sessionStorage.

import { mountAcquire } from "./acquire.js";
import { mountDatasets } from "./datasets.js";
import { mountDevices } from "./devices.js";
import { mountErrors } from "./dom.js";
import { mountFeed } from "./feed.js";
import { mountJobForm } from "./jobform.js";
import { mountQueue } from "./queue.js";
import { mountRates } from "./rates.js";
import { mountResults } from "./results.js";
import { mountScan } from "./scan.js";
import { mountSelection } from "./selection.js";
import { mountSession, signIn } from "./session.js";
import { store } from "./store.js";
import { mountTcspc } from "./tcspc.js";
import { mountVideo } from "./video.js";

mountErrors();
mountSession();
mountFeed();
mountRates();
mountDevices();
mountAcquire();
mountTcspc();
mountScan();
mountJobForm();
mountQueue();
mountDatasets();
mountSelection();
mountResults();
mountVideo();

// The console's one name on window: a read-only view of the store's state for the
// end-to-end tests and the curious (window.fpConsole.user, .flux.data, …), and the store.
const view = { store };
for (const key of Object.keys(store.get())) {
  Object.defineProperty(view, key, { get: () => store.get()[key], enumerable: true });
}
window.fpConsole = Object.freeze(view);

const { token } = store.get();
if (token) signIn(token);
