"""The hardware queue under load (issue 14, findings 2 and 5).

Finding 5: back-to-back runs raced — the device worker sent a run's final event from the
run's thread while that thread was still alive, so the next queued run, dispatched at
once, was refused with "the devices are busy with" the previous one (5 of 40 failed).

Finding 2: every pixel event recomputed the scan order and looped over all done pixels on
the event loop, so one fast scan froze the API (and SIGTERM); ``GET /scans/{id}`` returned
every per-pixel count.
"""

from __future__ import annotations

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


def test_a_fast_scan_leaves_the_api_responsive_and_sigterm_honoured(tmp_path):
    """300 x 300 pixels at 1 ms dwell, unpaced, galvos without settling time: ``/health``
    p99 < 100 ms over the first 6000 pixels (the old daemon's event loop fell behind after
    a few thousand: its work per pixel grew with the pixels done), then SIGTERM in < 5 s.

    The scan's pixel rate depends on the machine's load (~150-1000 pixels/s here); the
    measurement stops at 6000 pixels or 40 s, and needs at least 3000."""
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
            while time.monotonic() < t_end and done < 6000:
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
        assert done >= 3000, f"only {done} pixels in 40 s"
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
