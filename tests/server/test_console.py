"""The lab console end to end: Debian's Chromium (Selenium + chromedriver) against a real
daemon on the simulated lab (tones scene: 400 kcps with lines at 1234.5, 1251, 50003.3 Hz).

The console talks to the daemon only through /api/v1 and the WebSocket, so what the page
shows is checked against what the API says.  Screenshots go to the test's tmp dir (and,
with ``FLUXPROBE_SCREENSHOTS=DIR``, to DIR: docs/images/console.png comes from there).
"""

from __future__ import annotations

import math
import os
import re
import shutil
import time
from pathlib import Path

import httpx
import pytest
from server_helpers import wait_until as _wait_until

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
DRIVER = shutil.which("chromedriver") or "/usr/bin/chromedriver"

pytestmark = pytest.mark.skipif(
    not (Path(CHROMIUM).exists() and Path(DRIVER).exists()),
    reason="needs Debian's chromium and chromium-driver (apt-get install chromium chromium-driver)",
)

EXTERNAL = re.compile(r"(?:https?:)?//(?!/)[a-z0-9-]+(?:\.[a-z0-9-]+)+", re.I)
IMPORT = re.compile(r'^import [^;]*? from "([^"]+)";$', re.M)
WEB = Path(__file__).resolve().parents[2] / "web"


# Installed in every page before the console's modules run: window.fetch wrapped to count
# the requests in flight per "METHOD /path" (query dropped), the most at once, how many
# were aborted, and to answer the routes that match slowly (a slow daemon, seen from the
# browser: the console cannot tell the difference).
FETCH_PROBE = r"""
(() => {
  const real = window.fetch.bind(window);
  const probe = { delayMs: 0, match: null, inflight: {}, max: {}, count: {}, aborted: {} };
  // (requests in flight at a reset stay counted: they end after it)
  probe.reset = () => Object.assign(probe, { max: { ...probe.inflight }, count: {}, aborted: {} });
  Object.defineProperty(window, "__fetchProbe", { value: probe });
  window.fetch = async (url, opts = {}) => {
    const key = `${opts.method || "GET"} ${String(url).split("?")[0]}`;
    const bump = (o, d) => (o[key] = (o[key] || 0) + d);
    probe.max[key] = Math.max(probe.max[key] || 0, bump(probe.inflight, 1));
    bump(probe.count, 1);
    let open = true; // an aborted request ends when abort() is called, as the browser's does
    const end = () => {
      if (open) bump(probe.inflight, -1);
      open = false;
    };
    opts.signal?.addEventListener("abort", end);
    try {
      if (probe.delayMs && probe.match && new RegExp(probe.match).test(key)) {
        await new Promise((resolve, reject) => {
          const t = setTimeout(resolve, probe.delayMs);
          opts.signal?.addEventListener("abort", () => {
            clearTimeout(t);
            reject(new DOMException("the request was aborted", "AbortError"));
          });
        });
      }
      return await real(url, opts);
    } catch (e) {
      if (e.name === "AbortError") bump(probe.aborted, 1);
      throw e;
    } finally {
      end();
    }
  };
})();
"""


@pytest.fixture(scope="module")
def browser():
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for a in (
        "--headless=new",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-dev-shm-usage",
        "--window-size=1500,1900",
        "--no-first-run",
        "--disable-extensions",
    ):
        opts.add_argument(a)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    drv = webdriver.Chrome(service=Service(executable_path=DRIVER), options=opts)
    drv.set_page_load_timeout(30)
    drv.execute_cdp_cmd("Page.addScriptToEvaluateOnNewDocument", {"source": FETCH_PROBE})
    yield drv
    drv.quit()


@pytest.fixture(scope="module")
def shots(tmp_path_factory):
    out = [tmp_path_factory.mktemp("screenshots")]
    if os.environ.get("FLUXPROBE_SCREENSHOTS"):
        out.append(Path(os.environ["FLUXPROBE_SCREENSHOTS"]))
        out[-1].mkdir(parents=True, exist_ok=True)

    def save(drv, name: str) -> None:
        for d in out:
            drv.save_screenshot(str(d / f"{name}.png"))

    return save


def wait_until(pred, timeout_s: float, what: str, poll_s: float = 0.25):
    """Poll gently: every poll costs the browser, the driver and the daemon CPU."""
    return _wait_until(pred, timeout_s, what, poll_s=poll_s)


def q(drv, testid: str, css: str = ""):
    from selenium.webdriver.common.by import By

    return drv.find_element(By.CSS_SELECTOR, f'[data-testid="{testid}"] {css}'.strip())


def js(drv, expr: str):
    return drv.execute_script(f"return {expr};")


def sign_in(drv, url: str, token: str) -> None:
    drv.get(url + "/")
    drv.execute_script("sessionStorage.clear()")
    drv.get(url + "/")
    q(drv, "login-token").send_keys(token)
    q(drv, "login-submit").click()
    wait_until(lambda: js(drv, "window.fpConsole.user"), 15, "sign-in")


def switch_user(drv, token: str) -> None:
    """Sign out and in again on the same page (the live plots keep their last minute)."""
    drv.find_element("id", "logout").click()
    assert js(drv, "sessionStorage.getItem('fluxprobe-token')") is None
    assert q(drv, "user-role").text == "not signed in"
    q(drv, "login-token").send_keys(token)
    q(drv, "login-submit").click()
    wait_until(lambda: js(drv, "window.fpConsole.user"), 15, "sign-in")


def probe(drv) -> dict:
    """The fetch probe's counters since the page loaded (or since its reset)."""
    return js(drv, "JSON.parse(JSON.stringify(window.__fetchProbe))")


def slow(drv, pattern: str | None, delay_ms: int = 0) -> None:
    """Answer the console's requests whose "METHOD /path" matches ``pattern`` slowly."""
    drv.execute_script(
        "Object.assign(window.__fetchProbe, {match: arguments[0], delayMs: arguments[1]});"
        "window.__fetchProbe.reset()",
        pattern,
        delay_ms,
    )


def assert_no_pile_up(drv) -> None:
    """No GET of the console was ever in flight twice at once (its views poll in loops)."""
    piled = {k: n for k, n in probe(drv)["max"].items() if k.startswith("GET ") and n > 1}
    assert not piled, piled


def region_error(drv, testid: str) -> str:
    return q(drv, testid).find_element("css selector", ':scope > [data-testid="error"]').text


def _modules(lab) -> dict[str, httpx.Response]:
    """The console's ES modules as served: main.js and everything it imports, transitively."""
    out: dict[str, httpx.Response] = {}
    todo = ["/web/main.js"]
    while todo:
        path = todo.pop()
        if path in out:
            continue
        r = httpx.get(lab.url + path)
        assert r.status_code == 200, path
        out[path] = r
        for dep in IMPORT.findall(r.text):
            assert dep.startswith("./") and "/" not in dep[2:], f"{path} imports {dep}"
            todo.append("/web/" + dep[2:])
    return out


def test_served_console_and_docs_reference_no_external_host(lab):
    html = httpx.get(lab.url + "/").text
    assets = re.findall(r'(?:src|href)="([^"]+)"', html)
    assert {"/web/main.js", "/web/style.css"} <= set(assets)
    for a in assets:
        assert a.startswith("/") or a.startswith("data:"), a
    modules = _modules(lab)
    bodies = {"/": html} | {a: httpx.get(lab.url + a).text for a in assets if a.startswith("/")}
    bodies |= {path: r.text for path, r in modules.items()}
    for path, text in bodies.items():
        assert not EXTERNAL.search(text), f"{path} names an external host: {EXTERNAL.search(text)}"
        assert "@import" not in text
    docs = httpx.get(lab.url + "/docs").text
    refs = re.findall(r'(?:src|href)="([^"]+)"', docs)
    assert refs and all(r.startswith("/docs-assets/") for r in refs), refs
    for r in refs:
        assert httpx.get(lab.url + r).status_code == 200
    assert not EXTERNAL.search(docs)
    redoc = httpx.get(lab.url + "/redoc").text
    assert "/docs-assets/redoc.standalone.js" in redoc and "fonts.googleapis" not in redoc


# what builds markup or code from a string: none of it anywhere in the console
HTML_SINKS = re.compile(
    r"\b(innerHTML|outerHTML|insertAdjacentHTML|createContextualFragment|DOMParser|srcdoc"
    r"|document\.write(ln)?|eval|Function)\b|\bsetTimeout\(\s*[\"'`]"
)


def test_console_builds_its_dom_without_html_strings():
    """Views build elements with createElement and text nodes: no HTML sink in web/."""
    sources = sorted(WEB.glob("*.js"))
    assert len(sources) > 5
    for path in sources:
        for n, line in enumerate(path.read_text().splitlines(), 1):
            assert not HTML_SINKS.search(line), f"web/{path.name}:{n}: {line.strip()}"
    html = (WEB / "index.html").read_text()
    scripts = re.findall(r"<script\b[^>]*>", html)
    assert scripts == ['<script type="module" src="/web/main.js">'], scripts
    assert not re.search(r"\son[a-z]+\s*=", html), "inline event handler in index.html"
    assert "<script>" not in html and "javascript:" not in html


def test_modules_touch_no_globals():
    """One name on window (main.js's read-only fpConsole); no module writes another."""
    writes = {
        (path.name, m.group(0))
        for path in WEB.glob("*.js")
        for m in re.finditer(r"\b(?:window|globalThis|self)\.\w+\s*=(?!=)", path.read_text())
    }
    assert writes == {("main.js", "window.fpConsole =")}, writes
    for path in WEB.glob("*.js"):
        assert '"use strict"' not in path.read_text(), f"{path.name}: a classic script?"


def test_console_files_are_package_data_served_as_javascript(lab):
    """Every module main.js reaches is a file of web/, served with a JavaScript MIME type;
    no file of web/ is left unreached.  (That every file of web/ is in the wheel is
    tests/packaging/test_wheel.py's check: MANIFEST.in grafts the package.)"""
    files = sorted(p.name for p in WEB.iterdir() if not p.name.startswith("."))
    assert all(p.is_file() for p in WEB.iterdir()), "web/ has a subfolder"
    modules = _modules(lab)
    assert sorted(p.rsplit("/", 1)[1] for p in modules) == sorted(
        n for n in files if n.endswith(".js")
    )
    for path, r in modules.items():
        assert r.headers["content-type"].split(";")[0] == "text/javascript", (path, r.headers)


STORE_UNIT = r"""
const done = arguments[arguments.length - 1];
import("/web/store.js").then(({ createStore }) => {
  const s = createStore({ a: 1, b: { x: [1, { y: 2 }] }, c: null });
  const calls = [];
  const offA = s.subscribe(["a"], (st, changed) => calls.push(["a", st.a, changed]));
  s.subscribe(["b", "c"], (st, changed) => calls.push(["bc", changed]));
  s.set({ a: 1 }); // unchanged: nobody is told
  s.set({ a: 2 });
  s.update("b", { z: 3 });
  s.set({ a: 3, c: 4 });
  offA();
  s.set({ a: 5 });
  // a subscriber that sets another slice: its subscribers see the newest state
  s.subscribe(["c"], (st) => st.c === 6 && s.set({ a: 7 }));
  s.subscribe(["a"], (st) => calls.push(["a2", s.get().a]));
  s.set({ c: 6 });
  const errors = [];
  for (const bad of [() => s.set({ zzz: 1 }), () => s.subscribe(["zzz"], () => 0)]) {
    try { bad(); } catch (e) { errors.push(e.message); }
  }
  let thrown = null;
  (() => {
    "use strict";
    try { s.get().b.x[1].y = 9; } catch (e) { thrown = e.constructor.name; }
  })();
  const st = s.get();
  const frozen = [st, st.b, st.b.x, st.b.x[1]].map(Object.isFrozen);
  done({ calls, errors, thrown, state: st, frozen });
}).catch((e) => done({ error: String(e) }));
"""

LOOP_UNIT = r"""
const done = arguments[arguments.length - 1];
import("/web/poll.js").then(async ({ Loop }) => {
  const tick = () => new Promise((r) => setTimeout(r, 0));
  const gates = [], steps = [], aborted = [];
  let inflight = 0, max = 0, next = null;
  // a step that "fetches" until the test opens its gate, or rejects when aborted (as fetch)
  const loop = new Loop("unit", (signal, arg) => new Promise((resolve, reject) => {
    steps.push(arg);
    max = Math.max(max, ++inflight);
    let settled = false;
    gates.push(() => { if (!settled) { settled = true; inflight--; resolve(next); } });
    signal.addEventListener("abort", () => {
      if (settled) return;
      settled = true;
      aborted.push(arg);
      inflight--;
      reject(new DOMException("aborted", "AbortError"));
    });
  }));
  const out = {};
  loop.start("a");
  for (let i = 0; i < 10; i++) { loop.kick(); await tick(); }
  out.duringFirst = steps.length; // 1: ten kicks wait for the step in flight
  gates[0]();
  await tick();
  out.afterFirst = steps.length; // 2: they coalesce into one more step
  gates[1]();
  await tick(); await tick();
  out.parked = steps.length; // 2: step returned null, so it waits for a kick
  loop.kick();
  await tick();
  out.kicked = steps.length; // 3
  loop.start("b"); // a view change: the step in flight is aborted, one for "b" starts
  await tick();
  out.restarted = [...steps];
  out.abortedOnChange = [...aborted];
  loop.follow(["c", 1]);
  await tick();
  loop.follow(["c", 1]); // the same view: nothing restarts
  await tick();
  out.followed = [...steps];
  loop.stop();
  loop.kick(); // a stopped loop ignores kicks
  await tick();
  out.stopped = { steps: steps.length, aborted: [...aborted], running: loop.running, inflight };
  // a periodic step: the next one comes by itself after the delay
  next = 20;
  loop.start("p");
  await tick();
  gates[gates.length - 1]();
  const t0 = performance.now();
  while (steps.length < out.stopped.steps + 2 && performance.now() - t0 < 5000) await tick();
  out.periodic = steps.slice(out.stopped.steps);
  loop.stop();
  out.max = max;
  done(out);
}).catch((e) => done({ error: String(e) }));
"""


def test_store_tells_subscribers_of_their_slices_and_freezes_state(lab, browser):
    browser.get(lab.url + "/")
    got = browser.execute_async_script(STORE_UNIT)
    assert "error" not in got, got
    assert got["calls"] == [
        ["a", 2, ["a"]],
        ["bc", ["b"]],
        ["a", 3, ["a", "c"]],
        ["bc", ["a", "c"]],
        # (a = 5 tells nobody: the a-subscriber is gone)
        ["bc", ["c"]],  # c = 6, whose subscriber sets a = 7, which the a2-subscriber sees
        ["a2", 7],  # once: set({c: 6}) itself did not change a
    ], got["calls"]
    assert got["state"] == {"a": 7, "b": {"x": [1, {"y": 2}], "z": 3}, "c": 6}
    assert got["frozen"] == [True, True, True, True]
    assert got["thrown"] == "TypeError"  # a view cannot change state behind the store's back
    assert all('no slice "zzz"' in e for e in got["errors"]) and len(got["errors"]) == 2


def test_poll_loop_never_piles_up_and_aborts_on_view_change(lab, browser):
    browser.get(lab.url + "/")
    got = browser.execute_async_script(LOOP_UNIT)
    assert "error" not in got, got
    assert got["duringFirst"] == 1 and got["afterFirst"] == 2
    assert got["parked"] == 2 and got["kicked"] == 3
    assert got["restarted"] == ["a", "a", "a", "b"] and got["abortedOnChange"] == ["a"]
    assert got["followed"][-1] == ["c", 1] and len(got["followed"]) == 5
    stopped = {"steps": 5, "aborted": ["a", "b", ["c", 1]], "running": False, "inflight": 0}
    assert got["stopped"] == stopped
    assert got["periodic"] == ["p", "p"]
    assert got["max"] == 1


def test_views_render_from_the_store_and_nothing_else_is_global(lab, browser):
    drv = browser
    drv.get(lab.url + "/")
    drv.execute_script(
        "const s = window.fpConsole.store;"
        "s.set({acqNote: 'acq_x 42 photons', errors: {...s.get().errors, queue: 'a reason'}})"
    )
    assert drv.find_element("id", "acq-status").text == "acq_x 42 photons"
    assert region_error(drv, "queue") == "a reason"
    drv.execute_script(
        "const s = window.fpConsole.store; s.set({errors: {...s.get().errors, queue: ''}})"
    )
    assert region_error(drv, "queue") == ""
    # the read-only view of the state: no assignment reaches the store
    assert js(
        drv,
        "(() => { 'use strict'; try { window.fpConsole.acqNote = 'x'; } catch (e) {"
        " return e instanceof TypeError && window.fpConsole.acqNote === 'acq_x 42 photons'; } })()",
    )
    # the console's own names on window, against a page of the same origin without the
    # console (both with the test's fetch probe); Selenium's script helpers left out
    names = "Object.getOwnPropertyNames(window)"
    console_names = set(js(drv, names))
    drv.get(lab.url + "/web/style.css")
    extra = console_names - set(js(drv, names)) - {"ret_nodes", "se_exportedFunctionSymbol"}
    assert extra == {"fpConsole"}, extra


def test_docs_render_offline(lab, browser):
    """Swagger UI comes up from the daemon's own assets (Chromium has no route out)."""
    browser.get(lab.url + "/docs")
    wait_until(
        lambda: js(browser, "document.querySelectorAll('.opblock').length") > 20,
        30,
        "Swagger UI to render the API",
        poll_s=0.2,
    )
    assert "fluxprobe" in browser.find_element("css selector", ".swagger-ui .info").text
    assert "/api/v1/results/{job_id}/flux" in browser.find_element("id", "swagger-ui").text


def test_bad_token_is_refused_with_a_reason(lab, browser):
    browser.get(lab.url + "/")
    browser.execute_script("sessionStorage.clear()")
    q(browser, "login-token").send_keys("not-a-token")
    q(browser, "login-submit").click()
    wait_until(lambda: region_error(browser, "login"), 10, "the sign-in error")
    assert region_error(browser, "login") == "sign-in failed: invalid or revoked token"
    assert q(browser, "user-role").text == "not signed in"
    assert js(browser, "sessionStorage.getItem('fluxprobe-token')") is None


def test_operator_takes_lease_acquires_and_scans(lab, browser, shots):
    drv = browser
    sign_in(drv, lab.url, lab.tokens["operator"])
    assert q(drv, "user-role").text == "operator · operator"
    assert (
        "fluxprobe-token" not in drv.current_url and lab.tokens["operator"] not in drv.current_url
    )
    wait_until(lambda: "ready" in q(drv, "device-status").text, 15, "device status")
    wait_until(
        lambda: js(drv, "document.getElementById('ws-state').textContent") == "live", 15, "ws"
    )

    drv.find_element("id", "lease-take").click()
    wait_until(
        lambda: js(drv, "document.getElementById('lease-holder').dataset.holder"), 10, "lease"
    )
    assert js(drv, "document.getElementById('lease-holder').dataset.holder") == "operator"
    api_lease = httpx.get(lab.url + "/api/v1/devices", headers=_h(lab, "operator")).json()["lease"]
    assert api_lease["holder"] == "operator"

    # acquire 1 s: the count-rate plot gets points from the WebSocket feed
    exp = q(drv, "acquire", "#acq-exposure")
    exp.clear()
    exp.send_keys("1")
    assert q(drv, "acquire-start").is_enabled()
    q(drv, "acquire-start").click()
    wait_until(
        lambda: int(q(drv, "count-rate", "canvas").get_attribute("data-points") or 0) > 0,
        30,
        "a count-rate point",
    )
    rates = js(drv, "Object.values(window.fpConsole.rates).flat().map(p => p[1])")
    assert max(rates) > 1e5  # the tones scene runs at 400 kcps
    acq = js(drv, "window.fpConsole.acqId")
    wait_until(lambda: _get(lab, f"/acquisitions/{acq}")["state"] == "complete", 60, "the acq")

    # an 8x8 scan: the preview fills in
    form = q(drv, "scan-form")
    for field, value in (("#scan-nx", "8"), ("#scan-ny", "8"), ("#scan-dwell", "0.01")):
        el = form.find_element("css selector", field)
        el.clear()
        el.send_keys(value)
    assert "64 pixels" in form.find_element("id", "scan-estimate").text
    form.find_element("id", "scan-start").click()
    wait_until(lambda: js(drv, "window.fpConsole.scanId"), 10, "the scan to be created")
    scan_id = js(drv, "window.fpConsole.scanId")
    wait_until(lambda: _get(lab, f"/scans/{scan_id}")["state"] == "complete", 60, "the scan")
    wait_until(
        lambda: q(drv, "scan-preview", "canvas").get_attribute("data-filled") == "64",
        15,
        "the preview to fill",
    )
    assert region_error(drv, "scan-preview") == ""
    shots(drv, "console-operator")


def test_tcspc_panel_says_why_without_a_sync(lab, browser):
    """The tones scene has no pulsed laser: the histogram panel shows the daemon's reason."""
    drv = browser  # still the operator, whose 1 s acquisition is complete
    wait_until(lambda: region_error(drv, "tcspc"), 15, "the TCSPC panel's error")
    assert "no sync edges" in region_error(drv, "tcspc")
    assert q(drv, "tcspc", "canvas").get_attribute("data-bars") == "0"


def test_analyst_cannot_acquire(lab, browser):
    drv = browser
    switch_user(drv, lab.tokens["analyst"])
    assert q(drv, "user-role").text == "analyst · analyst"
    btn = q(drv, "acquire-start")
    assert not btn.is_enabled()
    assert btn.get_attribute("title") == "needs the operator role; you are analyst"
    assert not drv.find_element("id", "lease-take").is_enabled()
    r = httpx.post(
        lab.url + "/api/v1/acquisitions", json={"exposure_s": 0.1}, headers=_h(lab, "analyst")
    )
    assert r.status_code == 403 and "operator" in r.json()["detail"]


def test_analyst_job_spectrum_and_flux_zoom(lab, browser, shots):
    drv = browser  # still the analyst
    acq_ds = next(d["id"] for d in reversed(_get(lab, "/datasets")) if d["kind"] == "acquisition")
    wait_until(lambda: acq_ds in q(drv, "datasets").text, 15, "the dataset list")
    drv.execute_script(f"document.getElementById('job-dataset').value = '{acq_ds}'")
    bands = drv.find_element("id", "job-bands")
    bands.clear()
    bands.send_keys("1000:1400 49000:51000")
    drv.find_element("id", "job-estimate-btn").click()
    wait_until(lambda: "daemon estimate" in drv.find_element("id", "job-estimate").text, 10, "est")
    est = httpx.post(
        lab.url + "/api/v1/jobs/estimate",
        headers=_h(lab, "analyst"),
        json={"dataset_id": acq_ds, "bands": ["1000:1400", "49000:51000"]},
    ).json()
    assert f"{est['n_frequencies']:,} frequencies" in drv.find_element("id", "job-estimate").text
    drv.find_element("id", "job-submit").click()
    wait_until(lambda: js(drv, "window.fpConsole.watchJob"), 10, "the job to be submitted")
    job = js(drv, "window.fpConsole.watchJob")
    wait_until(lambda: _get(lab, f"/jobs/{job}")["state"] == "done", 90, "the job to finish")
    wait_until(
        lambda: f'data-job="{job}" data-state="done"' in q(drv, "queue").get_attribute("innerHTML"),
        15,
        "the job done in the history",
    )
    wait_until(
        lambda: int(q(drv, "spectrum", "canvas").get_attribute("data-components") or 0),
        15,
        "the spectrum",
    )
    res = _get(lab, f"/jobs/{job}")["result"]
    rows = q(drv, "spectrum", "#comp-body").find_elements("css selector", "tr")
    assert len(rows) == len(res["components"])
    # the measured |2p_f| envelope of every band is drawn with the components
    envelope = [
        (f, a)
        for band in res["spectrum"]
        for f, a in zip(band["frequency"], band["amplitude"])
        if f > 0 and a > 0
    ]
    assert envelope
    drawn = q(drv, "spectrum", "canvas").get_attribute("data-spectrum-points")
    assert int(drawn) == len(envelope)
    freqs = sorted(c["frequency"] for c in res["components"])
    for line in (1234.5, 1251.0, 50003.3):  # the scene's lines are found and tabled
        assert min(abs(f - line) for f in freqs) < 0.5
        assert any(abs(float(r.text.split()[0]) - line) < 0.5 for r in rows)

    # the microscope in time: 1 s -> 1 ns in ten-fold steps, re-sampled on every zoom
    def window():
        return js(
            drv,
            "window.fpConsole.flux.data && [window.fpConsole.flux.data.t0, "
            "window.fpConsole.flux.data.t1, String(window.fpConsole.flux.t0), "
            "String(window.fpConsole.flux.t1)]",
        )

    wait_until(
        lambda: (w := window()) and float(w[1]) - float(w[0]) == pytest.approx(1.0),
        15,
        "the whole-exposure flux",
    )
    widths = []
    for _ in range(9):
        drv.find_element("id", "flux-in").click()
        wait_until(
            lambda: (
                (w := window())
                and w[0] == w[2]
                and w[1] == w[3]
                and float(w[1]) - float(w[0]) < 0.5 * (widths or [2.0])[-1]
            ),
            15,
            "a re-sample after zooming",
        )
        w = window()
        widths.append(float(w[1]) - float(w[0]))
    assert widths[-1] == pytest.approx(1e-9, rel=1e-5)
    t0, t1 = window()[:2]
    page = js(drv, "window.fpConsole.flux.data.means_cps")
    api = httpx.get(
        lab.url + f"/api/v1/results/{job}/flux",
        params={"t0": t0, "t1": t1, "n": 1024},
        headers=_h(lab, "analyst"),
    ).json()
    assert len(page) == 1024 and page == api["means_cps"]
    # in 1 ns the kHz lines barely move: the curve is φ at the window's centre, evaluated
    # here from the result's components, to within the steepest slope times the width
    mid, width = (float(t0) + float(t1)) / 2, float(t1) - float(t0)
    comps = res["components"]
    phi = res["dc"] + sum(
        c["amplitude"] * math.cos(2 * math.pi * c["frequency"] * mid + c["phase"]) for c in comps
    )
    slope = sum(c["amplitude"] * 2 * math.pi * c["frequency"] for c in comps)
    assert max(page) - min(page) <= slope * width
    assert max(abs(v - phi) for v in page) <= slope * width
    assert q(drv, "flux-viewer", "canvas").get_attribute("data-n") == "1024"
    assert region_error(drv, "flux-viewer") == ""
    drv.find_element("id", "flux-reset").click()
    wait_until(
        lambda: (w := window()) and float(w[1]) - float(w[0]) == pytest.approx(1.0),
        15,
        "the whole exposure again",
    )
    assert_no_pile_up(drv)
    drv.execute_script("window.scrollTo(0, 0)")
    shots(drv, "console")


def test_flux_zoom_on_a_slow_daemon_aborts_the_stale_resample(lab, browser):
    """Three zooms while each re-sample takes 5 s: a new window aborts the request for the
    old one, so one request is in flight at a time and the last window is the one shown."""
    drv = browser  # the analyst, viewing the probe job over its whole exposure
    job = js(drv, "window.fpConsole.result.job.id")
    key = f"GET /api/v1/results/{job}/flux"
    slow(drv, r"^GET /api/v1/results/", 5000)
    for _ in range(3):
        drv.find_element("id", "flux-in").click()
        time.sleep(0.3)  # past the 40 ms a zoom waits for the next one
    shown = (
        "(() => { const f = window.fpConsole.flux;"
        " return f.data && f.data.t0 === String(f.t0) && f.data.t1 === String(f.t1)"
        " && +f.data.t1 - +f.data.t0; })()"
    )
    wait_until(lambda: js(drv, shown), 30, "the last window's re-sample")
    assert js(drv, shown) == pytest.approx(1e-3, rel=1e-6)
    p = probe(drv)
    assert (p["count"][key], p["aborted"][key], p["max"][key]) == (3, 2, 1), p
    slow(drv, None)
    drv.find_element("id", "flux-reset").click()
    wait_until(lambda: js(drv, shown) == pytest.approx(1.0), 15, "the whole exposure again")


def test_adaptive_job_says_what_it_left_out(lab, browser):
    """A --fmax job from the console: the result shows the plan's summary line, the one
    the CLI prints on stderr (RESULT.json adaptive.summary), word for word."""
    from selenium.webdriver.support.ui import Select

    drv = browser  # the analyst
    acq_ds = next(d["id"] for d in reversed(_get(lab, "/datasets")) if d["kind"] == "acquisition")
    drv.execute_script(f"document.getElementById('job-dataset').value = '{acq_ds}'")
    drv.execute_script("window.fpConsole.store.set({ watchJob: null })")
    Select(drv.find_element("id", "job-mode")).select_by_value("fmax")
    fmax = drv.find_element("id", "job-fmax")
    fmax.clear()
    fmax.send_keys("1e6")
    drv.find_element("id", "job-submit").click()
    wait_until(lambda: js(drv, "window.fpConsole.watchJob"), 10, "the job to be submitted")
    job = js(drv, "window.fpConsole.watchJob")
    wait_until(lambda: _get(lab, f"/jobs/{job}")["state"] == "done", 120, "the job to finish")
    summary = _get(lab, f"/jobs/{job}")["result"]["adaptive"]["summary"]
    assert "skipped" in summary and "may be missed" in summary
    note = '[data-testid="result-notes"] [data-note="adaptive plan"]'
    wait_until(
        lambda: (
            js(drv, f"document.querySelector('{note}')?.textContent") == f"adaptive plan: {summary}"
        ),
        20,
        "the adaptive summary under the result",
    )
    Select(drv.find_element("id", "job-mode")).select_by_value("bands")


def test_failed_requests_show_their_reason(lab, browser):
    drv = browser  # the analyst: upload may not exist yet, a bad band is a 422
    bands = drv.find_element("id", "job-bands")
    bands.clear()
    bands.send_keys("nonsense")
    drv.find_element("id", "job-estimate-btn").click()
    wait_until(lambda: region_error(drv, "job-form"), 10, "the job-form error")
    assert "422" in region_error(drv, "job-form")
    drv.execute_script(
        "const s = window.fpConsole.store, r = s.get().result;"
        "s.set({result: {...r, job: {...r.job, id: 'job_nope'}}});"
        "document.getElementById('flux-in').click()"
    )
    wait_until(lambda: region_error(drv, "flux-viewer"), 10, "the flux-viewer error")
    assert "404" in region_error(drv, "flux-viewer")
    job = next(j["id"] for j in _get(lab, "/history") if j["state"] == "done")
    for params, code, words in (
        ({"t0": "0.5", "t1": "0.5"}, 422, "t1 > t0"),
        ({"t0": "abc"}, 422, "numbers of seconds"),
        ({"pixel": 3}, 422, "only for scan results"),
        ({"n": 0}, 422, ""),
    ):
        r = httpx.get(
            lab.url + f"/api/v1/results/{job}/flux", params=params, headers=_h(lab, "analyst")
        )
        assert r.status_code == code and words in r.json()["detail"], r.text


def test_upload_from_the_console(lab, browser, tmp_path):
    """The analyst uploads a .npy of ticks with its tick length; it becomes their dataset.
    Without the tick length the daemon's one-line 422 shows in the upload region."""
    import numpy as np

    drv = browser  # still the analyst
    ticks = np.sort(np.random.default_rng(7).integers(0, 25_000_000_000, 2000))
    path = tmp_path / "mine.npy"
    np.save(path, ticks.astype(np.int64))
    drv.find_element("id", "upload-resolution").clear()
    drv.find_element("id", "upload-file").send_keys(str(path))
    drv.find_element("id", "upload-submit").click()
    wait_until(lambda: region_error(drv, "upload"), 15, "the upload error")
    assert "422" in region_error(drv, "upload") and "resolution" in region_error(drv, "upload")
    drv.find_element("id", "upload-resolution").send_keys("4e-12")
    drv.find_element("id", "upload-file").send_keys(str(path))
    drv.find_element("id", "upload-submit").click()
    wait_until(lambda: q(drv, "upload").get_attribute("data-uploaded"), 30, "the upload")
    ds_id = q(drv, "upload").get_attribute("data-uploaded")
    ds = _get(lab, f"/datasets/{ds_id}")
    assert ds["owner"] == "analyst" and ds["n_records"] == 2000, ds
    wait_until(lambda: ds_id in q(drv, "datasets").text, 15, "the upload in the dataset list")
    assert region_error(drv, "upload") == ""


def test_render_job_video_plays_in_the_video_region(lab, browser, shots):
    """An image job viewed from the history offers a frame-rate form; the render job it
    submits plays as a GIF fetched with the token in a header (a blob: URL in the page)."""
    op, an = _h(lab, "operator"), _h(lab, "analyst")
    r = httpx.post(
        lab.url + "/api/v1/scans", headers=op, json={"nx": 3, "ny": 3, "dwell_time_s": 0.005}
    )
    assert r.status_code == 201, r.text
    scan = r.json()["id"]
    wait_until(lambda: _get(lab, f"/scans/{scan}")["state"] == "complete", 60, "the scan")
    ds = _get(lab, f"/scans/{scan}")["dataset_id"]
    body = {"kind": "image", "dataset_id": ds, "frequencies_hz": [1234.5, 1251.0, 50003.3]}
    r = httpx.post(lab.url + "/api/v1/jobs", headers=an, json=body)
    assert r.status_code == 201, r.text
    image = r.json()["id"]
    wait_until(lambda: _get(lab, f"/jobs/{image}")["state"] == "done", 90, "the image job")
    drv = browser
    sign_in(drv, lab.url, lab.tokens["analyst"])
    view = f'data-view="{image}"'
    wait_until(lambda: view in q(drv, "queue").get_attribute("innerHTML"), 15, "the history")
    q(drv, "queue", f"[{view}]").click()
    wait_until(lambda: image in drv.find_element("id", "video-title").text, 10, "the image")
    for field, value in (("render-fps", "2e3"), ("render-frames", "5")):
        el = drv.find_element("id", field)
        el.clear()
        el.send_keys(value)
    drv.find_element("id", "render-submit").click()
    shown = (
        "(() => { const i = document.getElementById('video-img');"
        " return !i.hidden && i.complete && i.naturalWidth > 0 && i.dataset.job; })()"
    )
    wait_until(lambda: js(drv, shown), 90, "the render job's video")
    job = js(drv, "document.getElementById('video-img').dataset.job")
    j = _get(lab, f"/jobs/{job}")
    assert j["kind"] == "render" and j["state"] == "done" and j["source_job_id"] == image
    assert j["result"]["shape"] == [5, 3, 3]
    src = js(drv, "document.getElementById('video-img').src")
    assert src.startswith("blob:") and lab.tokens["analyst"] not in src
    assert js(drv, "document.getElementById('video-img').naturalWidth") == 3 * 8
    assert job in drv.find_element("id", "video-title").text
    assert region_error(drv, "video") == ""
    assert_no_pile_up(drv)
    drv.execute_script("document.getElementById('video').scrollIntoView()")
    shots(drv, "video")


def test_scan_preview_polls_one_request_at_a_time_on_a_slow_daemon(lab, browser):
    """Each GET /scans/{id} answered only after 1 s (twice the preview's 0.5 s period),
    while the feed's run messages and the pause and resume buttons ask for more: the
    preview's one loop never has two requests in flight and still shows the finished scan.
    Signing out aborts the request in flight, and nothing is asked after."""
    drv = browser
    sign_in(drv, lab.url, lab.tokens["operator"])
    slow(drv, r"^GET /api/v1/scans/", 1000)
    form = q(drv, "scan-form")
    for field, value in (("#scan-nx", "4"), ("#scan-ny", "4"), ("#scan-settle", "0.15")):
        el = form.find_element("css selector", field)
        el.clear()
        el.send_keys(value)
    old = js(drv, "window.fpConsole.scanId")
    form.find_element("id", "scan-start").click()
    wait_until(lambda: js(drv, "window.fpConsole.scanId") != old, 10, "the new scan")
    scan_id = js(drv, "window.fpConsole.scanId")
    key = f"GET /api/v1/scans/{scan_id}"
    wait_until(lambda: _get(lab, f"/scans/{scan_id}")["state"] == "running", 30, "it to run")
    form.find_element("id", "scan-pause").click()
    wait_until(lambda: _get(lab, f"/scans/{scan_id}")["state"] == "paused", 30, "the pause")
    for _ in range(3):  # three more asks while a slow request is in flight
        form.find_element("id", "scan-resume").click()
    wait_until(lambda: _get(lab, f"/scans/{scan_id}")["state"] == "complete", 60, "the scan")
    wait_until(
        lambda: "16/16 pixels, complete" in drv.find_element("id", "scan-progress").text,
        30,
        "the preview to show the finished scan",
    )
    assert q(drv, "scan-preview", "canvas").get_attribute("data-filled") == "16"
    p = probe(drv)
    assert p["max"][key] == 1 and p["count"][key] >= 4, p
    assert_no_pile_up(drv)

    # a view change (here: signing out) aborts the request in flight
    form.find_element("id", "scan-settle").clear()
    form.find_element("id", "scan-settle").send_keys("0")
    slow(drv, r"^GET /api/v1/scans/", 5000)
    form.find_element("id", "scan-start").click()
    wait_until(lambda: js(drv, "window.fpConsole.scanId") != scan_id, 10, "another scan")
    key = f"GET /api/v1/scans/{js(drv, 'window.fpConsole.scanId')}"
    wait_until(lambda: probe(drv)["inflight"].get(key) == 1, 10, "its first slow request")
    drv.find_element("id", "logout").click()
    wait_until(lambda: probe(drv)["aborted"].get(key) == 1, 5, "the request to be aborted")
    before = probe(drv)
    assert before["inflight"][key] == 0
    time.sleep(1.5)
    after = probe(drv)
    asked = {k: n - before["count"].get(k, 0) for k, n in after["count"].items()}
    assert not any(asked.values()), asked  # signed out: no loop asks anything
    slow(drv, None)
    q(drv, "login-token").send_keys(lab.tokens["operator"])
    q(drv, "login-submit").click()
    wait_until(lambda: js(drv, "window.fpConsole.user"), 15, "sign-in")
    wait_until(
        lambda: "complete" in drv.find_element("id", "scan-progress").text, 60, "the last scan"
    )


def _h(lab, who: str) -> dict:
    return {"Authorization": f"Bearer {lab.tokens[who]}"}


def _get(lab, path: str):
    r = httpx.get(lab.url + "/api/v1" + path, headers=_h(lab, "admin"), timeout=10)
    r.raise_for_status()
    return r.json()


@pytest.fixture(scope="module")
def fan_lab(tmp_path_factory):
    """A second daemon, on the default lab (the fan: a 20 MHz laser, its sync on marker 4)."""
    from server_helpers import ThreadServer, make_tokens

    data = tmp_path_factory.mktemp("fan-console")
    tokens = make_tokens(data)
    with ThreadServer(data, lab_scene=None) as srv:
        srv.tokens = tokens
        yield srv


def test_tcspc_histogram_of_a_1s_acquisition(fan_lab, browser, shots):
    drv = browser
    sign_in(drv, fan_lab.url, fan_lab.tokens["operator"])
    exp = q(drv, "acquire", "#acq-exposure")
    exp.clear()
    exp.send_keys("1")
    q(drv, "acquire-start").click()
    wait_until(lambda: js(drv, "window.fpConsole.acqId"), 10, "the acquisition to be created")
    acq = js(drv, "window.fpConsole.acqId")
    canvas = q(drv, "tcspc", "canvas")
    wait_until(lambda: int(canvas.get_attribute("data-bars") or 0) > 0, 60, "histogram bars")
    wait_until(lambda: js(drv, "window.fpConsole.tcspc.final"), 60, "the final histogram")
    assert region_error(drv, "tcspc") == ""
    page = js(drv, "window.fpConsole.tcspc.data")
    api = httpx.get(
        fan_lab.url + f"/api/v1/acquisitions/{acq}/histogram",
        params={"bins": 250},
        headers={"Authorization": f"Bearer {fan_lab.tokens['operator']}"},
        timeout=30,
    ).json()
    assert api["complete"] and page["counts"] == api["counts"]
    assert int(canvas.get_attribute("data-total")) == api["n_photons"] > 10_000
    peak = max(range(250), key=lambda k: api["counts"][k])
    assert canvas.get_attribute("data-peak-bin") == str(peak)
    assert "final" in drv.find_element("id", "tcspc-info").text
    assert_no_pile_up(drv)
    drv.execute_script("document.getElementById('tcspc').scrollIntoView()")
    shots(drv, "console-tcspc")


def test_no_javascript_errors(browser):
    """Failed requests (the tests above provoke 401, 404, 422) log as network errors; any
    other severe console entry is a bug in the console's JavaScript."""
    severe = [e for e in browser.get_log("browser") if e["level"] == "SEVERE"]
    bugs = [e["message"] for e in severe if "Failed to load resource" not in e["message"]]
    assert severe, "the browser log is not captured (the 404 and 422 above should be there)"
    assert not bugs, bugs
