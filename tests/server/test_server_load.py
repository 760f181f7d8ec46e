"""The hardware queue under load (issue 14, findings 2 and 5).

Finding 5: back-to-back runs raced — the device worker sent a run's final event from the
run's thread while that thread was still alive, so the next queued run, dispatched at
once, was refused with "the devices are busy with" the previous one (5 of 40 failed).

Finding 2: every pixel event recomputed the scan order and looped over all done pixels on
the event loop, so one fast scan froze the API (and SIGTERM); ``GET /scans/{id}`` returned
every per-pixel count.
"""

from __future__ import annotations

import json
import sys
import time

from server_helpers import ThreadServer, make_tokens, wait_until


def test_forty_back_to_back_acquisitions_all_complete(tmp_path):
    from fluxprobe.client.http import Client

    tokens = make_tokens(tmp_path)
    with ThreadServer(tmp_path) as srv, Client(srv.url, tokens["operator"]) as op:
        ids = [op.acquire(0.01).id for _ in range(40)]  # all queued before the first runs
        done = wait_until(
            lambda: (
                (rows := [r for r in op.acquisitions() if r.id in ids])
                and all(r.state not in ("queued", "running") for r in rows)
                and rows
            ),
            120,
            "40 acquisitions to finish",
            poll_s=0.2,
        )
        bad = [(r.id, r.state, r.error) for r in done if r.state != "complete"]
        assert not bad, f"{len(bad)} of 40 failed: {bad[:3]}"
        assert all(r.n_records > 0 for r in done)


def _p(values: list[float], q: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, int(q * len(s)))]


def test_the_daemons_work_per_pixel_batch_does_not_grow_with_the_pixels_done():
    """What froze the old daemon, counted rather than timed: the worker sends the pixels
    as one event per :data:`EVENT_INTERVAL_S` (not one per pixel), and the daemon's work
    for a batch of 100 pixels of a 300 x 300 scan is the same function calls, Python and
    C, after 100 pixels as after 89,900 (before, every pixel event recomputed the scan
    order and looped over every pixel done)."""
    from fluxprobe.server.device_worker import EVENT_INTERVAL_S, _PixelBatch
    from fluxprobe.server.runs import RunManager, _Preview

    class Px:
        count, n_pixels, dwell_s = 5, 90_000, 0.001

        def __init__(self, i: int) -> None:
            self.index, self.pixels_done = i, i + 1

    sent: list[dict] = []
    batch, t0 = _PixelBatch("run_x", sent.append), time.monotonic()
    for i in range(20_000):  # as fast as the loop goes: far faster than 1 ms a pixel
        batch.add(Px(i))
    batch.flush()
    pixels = [e for e in sent if e["type"] == "pixels"]
    assert sum(len(e["indices"]) for e in pixels) == 20_000
    assert len(pixels) <= (time.monotonic() - t0) / EVENT_INTERVAL_S + 2, len(pixels)

    class Hub:
        def publish(self, *a, **kw) -> None:
            pass

    runs = RunManager.__new__(RunManager)  # the event path only: live runs and the hub
    runs.hub, runs.live = Hub(), {"run_x": {"preview": _Preview(300, 300, "raster")}}

    def calls(done: int) -> int:
        ev = {"type": "pixels", "run_id": "run_x", "indices": list(range(done - 100, done))}
        ev.update(counts=[5] * 100, pixels_done=done, n_pixels=90_000)
        n = [0]

        def prof(frame, event, arg):
            n[0] += event in ("call", "c_call")

        sys.setprofile(prof)
        try:
            runs._on_event(ev)
        finally:
            sys.setprofile(None)
        return n[0]

    assert calls(100) == calls(89_900) == calls(45_000)


def test_a_fast_scan_leaves_the_api_responsive_and_sigterm_honoured(tmp_path):
    """300 x 300 pixels at 1 ms dwell, unpaced, galvos without settling time: ``/health``
    p99 < 100 ms over the first 2500 pixels, then SIGTERM in < 5 s (the old daemon's event
    loop fell behind after a few thousand pixels: its work per pixel grew with the pixels
    done; the test above counts that work).

    The scan's pixel rate depends on the machine's load (~50-1000 pixels/s here); the
    measurement stops at 2500 pixels or 40 s, and needs at least 1500 (6000 and 3000
    before: ~2x the CPU, and a load of 9 on this 2-core VM managed 2249 in 40 s)."""
    import json
    import signal

    import httpx
    from server_helpers import Daemon, free_port

    tokens = make_tokens(tmp_path)
    # no settling time; a serial timeout a loaded 2-core machine cannot miss by accident
    galvo = {"kind": "simulated", "settle_base_s": 0.0, "settle_per_deg_s": 0.0, "timeout_s": 5.0}
    d = Daemon(tmp_path, free_port(), env={"FLUXPROBE_GALVO": json.dumps(galvo)}).start()
    try:
        h = {"Authorization": f"Bearer {tokens['operator']}"}
        with httpx.Client(base_url=d.url + "/api/v1", headers=h, timeout=10) as c:
            r = c.post("/scans", json={"nx": 300, "ny": 300, "dwell_time_s": 0.001})
            assert r.status_code == 201, r.text
            sid = r.json()["id"]
            wait_until(lambda: c.get(f"/scans/{sid}").json()["state"] == "running", 30, "start")
            lat, t_end, done = [], time.monotonic() + 40, 0
            while time.monotonic() < t_end and done < 2500:
                for _ in range(40):
                    t0 = time.perf_counter()
                    assert c.get("/health").status_code == 200
                    lat.append(time.perf_counter() - t0)
                    time.sleep(0.02)
                s = c.get(f"/scans/{sid}")
                assert s.status_code == 200 and s.json()["counts"] is None
                done = s.json()["pixels_done"]
            assert s.json()["state"] == "running", "the scan must still run for SIGTERM"
        p50, p99 = _p(lat, 0.5), _p(lat, 0.99)
        print(
            f"scan load: {len(lat)} requests, {done} pixels, p50 {p50 * 1e3:.1f} ms, "
            f"p99 {p99 * 1e3:.1f} ms, max {max(lat) * 1e3:.1f} ms"
        )
        assert done >= 1500, f"only {done} pixels in 40 s"
        assert p99 < 0.1, f"/health p99 {p99 * 1e3:.0f} ms during the scan"
        t0 = time.monotonic()
        code = d.signal(signal.SIGTERM, timeout_s=30)
        took = time.monotonic() - t0
        print(f"SIGTERM during the scan: exit {code} after {took:.2f} s")
        assert took < 5.0, f"SIGTERM took {took:.1f} s"
        assert code in (0, -signal.SIGTERM)  # uvicorn re-raises the signal once shut down
        logs = "".join(p.read_text() for p in tmp_path.glob("daemon-*.log"))
        assert "daemon stopped cleanly" in logs
    finally:
        d.stop()


def test_fifty_websocket_clients_and_a_slow_reader_during_a_scan(tmp_path):
    """50 feeds that read everything and one that reads nothing for the whole scan.

    Every reading feed must see the scan's final ``pixels_done == n_pixels`` and its ``run``
    event ``complete``; the stalled feed must cost the daemon bounded memory (its buffer
    drops the oldest events and coalesces states) and, when it finally reads, get the
    latest state and a ``dropped`` count; ``/health`` p99 stays < 100 ms throughout."""
    import asyncio
    import threading

    import httpx
    import websockets
    from server_helpers import Daemon, free_port

    tokens = make_tokens(tmp_path)
    galvo = {"kind": "simulated", "settle_base_s": 0.0, "settle_per_deg_s": 0.0, "timeout_s": 5.0}
    d = Daemon(tmp_path, free_port(), env={"FLUXPROBE_GALVO": json.dumps(galvo)}).start()
    api = d.url + "/api/v1"
    n_feeds, nx, ny = 50, 12, 12
    results: dict = {}

    def tickets(n: int) -> list[str]:
        h = {"Authorization": f"Bearer {tokens['analyst']}"}
        return [httpx.post(api + "/ws-ticket", headers=h).json()["ticket"] for _ in range(n)]

    async def feed(ticket: str, stall: threading.Event | None) -> dict:
        seen = {"done": 0, "complete": False, "dropped": 0, "n": 0}
        url = d.url.replace("http://", "ws://") + f"/api/v1/ws?ticket={ticket}"
        async with websockets.connect(url, max_queue=1, ping_interval=None) as ws:
            if stall is not None:  # read nothing until the scan is over
                while not stall.is_set():
                    await asyncio.sleep(0.1)
            while True:
                try:
                    m = json.loads(
                        await asyncio.wait_for(
                            ws.recv(), timeout=3.0 if stall is not None else 30.0
                        )
                    )
                except asyncio.TimeoutError:
                    return seen
                seen["n"] += 1
                if m["type"] == "scan_progress":
                    seen["done"] = max(seen["done"], m["pixels_done"])
                elif m["type"] == "dropped":
                    seen["dropped"] += m["n_messages"]
                elif m["type"] == "run" and m["state"] == "complete" and m["kind"] == "scan":
                    seen["complete"] = True
                    if stall is None:
                        return seen

    def rss_kb() -> int:
        for line in open(f"/proc/{d.proc.pid}/status"):
            if line.startswith("VmRSS"):
                return int(line.split()[1])
        raise AssertionError("no VmRSS")

    try:
        ts = tickets(n_feeds + 1)
        scan_over = threading.Event()

        def clients():
            async def go():
                tasks = [feed(t, None) for t in ts[:n_feeds]] + [feed(ts[-1], scan_over)]
                return await asyncio.gather(*tasks)

            results["feeds"] = asyncio.run(go())

        th = threading.Thread(target=clients, daemon=True)
        th.start()
        time.sleep(2.0)  # let the feeds connect
        rss0 = rss_kb()
        h = {"Authorization": f"Bearer {tokens['operator']}"}
        lat, peak = [], rss0
        with httpx.Client(base_url=api, headers=h, timeout=10) as c:
            r = c.post("/scans", json={"nx": nx, "ny": ny, "dwell_time_s": 0.005})
            assert r.status_code == 201, r.text
            sid = r.json()["id"]
            deadline = time.monotonic() + 120
            while c.get(f"/scans/{sid}").json()["state"] not in ("complete", "failed"):
                assert time.monotonic() < deadline, "scan did not finish in 120 s"
                for _ in range(10):
                    t0 = time.perf_counter()
                    assert c.get("/health").status_code == 200
                    lat.append(time.perf_counter() - t0)
                    time.sleep(0.02)
                peak = max(peak, rss_kb())
            assert c.get(f"/scans/{sid}").json()["state"] == "complete"
        t_scan = time.monotonic() - deadline + 120
        scan_over.set()
        th.join(60)
        assert not th.is_alive(), "the feeds did not finish"
        feeds = results["feeds"]
        reading, slow = feeds[:n_feeds], feeds[-1]
        p99 = _p(lat, 0.99)
        print(
            f"50 feeds + 1 stalled during a {nx}x{ny} scan: /health {len(lat)} requests, "
            f"p50 {_p(lat, 0.5) * 1e3:.1f} ms, p99 {p99 * 1e3:.1f} ms; daemon RSS "
            f"{rss0 / 1024:.0f} → peak {peak / 1024:.0f} MB; stalled feed got {slow['n']} "
            f"messages, {slow['dropped']} reported dropped; scan {t_scan:.1f} s"
        )
        assert all(f["done"] == nx * ny and f["complete"] for f in reading), reading
        assert slow["done"] == nx * ny, slow  # the latest state survives the stall
        assert peak - rss0 < 100 * 1024, "a stalled feed must not grow the daemon"
        # the issue sets no figure for this load (the 300x300 scan's bound is 100 ms); 0.5 s
        # is a stall, not scheduling noise: p99 57 ms at load 4, 306 ms at load 15 here
        assert p99 < 0.5, f"/health p99 {p99 * 1e3:.0f} ms"
    finally:
        d.stop()
