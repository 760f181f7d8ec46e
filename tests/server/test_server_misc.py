"""Issue 14, finding 8's leftovers: revoked tokens' WebSocket feeds, ``GET /queue`` with
2000 queued jobs, streamed tick exports, slow-loris bodies, lab fields checked at
submission.

One daemon with the uvicorn configuration of ``fluxprobe serve`` (its limits) and short
timeouts: ``header_timeout_s`` 1 s, ``body_timeout_s`` 1 s.
"""

from __future__ import annotations

import json
import os
import sys
import threading
import time

import httpx
import pytest
from server_helpers import Daemon, ThreadServer, free_port, make_tokens, wait_until


@pytest.fixture(scope="module")
def srv(tmp_path_factory):
    data = tmp_path_factory.mktemp("misc")
    tokens = make_tokens(data)
    with ThreadServer(
        data,
        serve_config=True,
        header_timeout_s=1.0,
        body_timeout_s=1.0,
        ws_auth_recheck_s=0.5,
        log_level="warning",
    ) as s:
        s.tokens = tokens
        s.api = s.url + "/api/v1"
        yield s


def _h(srv, who: str) -> dict:
    return {"Authorization": f"Bearer {srv.tokens[who]}"}


def _p(values: list[float], q: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, int(q * len(s)))]


class _HealthProbe:
    """``GET /health`` in a loop on its own connection, in a thread: the latencies, s."""

    def __init__(self, url: str) -> None:
        self.url, self.lat, self.stop = url + "/api/v1/health", [], threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        with httpx.Client(timeout=10) as c:
            while not self.stop.is_set():
                t0 = time.perf_counter()
                assert c.get(self.url).status_code == 200
                self.lat.append(time.perf_counter() - t0)
                time.sleep(0.005)

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop.set()
        self.thread.join(20)


# -- WebSocket feeds end with their token -------------------------------------------------


def _closed_code(feed, timeout_s: float) -> tuple[int | None, float]:
    """Read ``feed`` until the server closes it: (close code, seconds it took)."""
    from websockets.exceptions import ConnectionClosed

    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        try:
            feed.ws.recv(timeout=timeout_s)
        except ConnectionClosed as exc:
            return (exc.rcvd.code if exc.rcvd else None), time.monotonic() - t0
        except TimeoutError:
            break
    return None, time.monotonic() - t0


def test_revoking_a_token_closes_its_open_feeds(srv):
    from fluxprobe.client.http import Client

    adm = _h(srv, "admin")

    def fresh(name: str) -> tuple[str, str]:
        r = httpx.post(srv.api + "/tokens", json={"name": name, "role": "analyst"}, headers=adm)
        assert r.status_code == 201, r.text
        return r.json()["id"], r.json()["token"]

    (tid, secret), (_, other) = fresh("wsvictim"), fresh("wsbystander")
    with Client(srv.url, secret) as c, Client(srv.url, other) as o:
        feeds = [c.watch(["run"]), c.watch(["job"])]
        bystander = o.watch(["run"])
        ticket = c.ws_ticket().ticket  # issued before the revocation, used after
        for f in feeds + [bystander]:
            assert f.recv(5)["type"] == "subscribed"
        t0 = time.monotonic()
        assert httpx.delete(srv.api + f"/tokens/{tid}", headers=adm).status_code == 204
        for f in feeds:  # both feeds closed at once, policy violation
            code, took = _closed_code(f, 5)
            assert code == 1008 and time.monotonic() - t0 < 2.0, (code, took)
        from websockets.sync.client import connect

        from fluxprobe.client.http import _ws_url

        with connect(_ws_url(srv.url, ticket), open_timeout=5) as ws:
            with pytest.raises(Exception) as e:
                ws.recv(timeout=5)
            assert e.value.rcvd.code == 4401
        # the other user's feed lives on
        bystander.ws.send('{"subscribe": ["run", "job"]}')
        assert bystander.recv(5) == {"type": "subscribed", "topics": ["job", "run"]}
        bystander.close()


def test_a_token_revoked_outside_the_daemon_closes_its_feeds_too(srv):
    """``fluxprobe token revoke`` writes the database only: the feed's re-check
    (``ws_auth_recheck_s``, 0.5 s here) closes it."""
    from fluxprobe.client.http import Client

    fp = srv.app.state.fp
    row, secret = fp.tokens.create("wsoutside", "analyst")
    with Client(srv.url, secret) as c:
        feed = c.watch(["run"])
        assert feed.recv(5)["type"] == "subscribed"
        from fluxprobe.server.auth import TokenStore
        from fluxprobe.server.db import Database

        db = Database(srv.settings.db_path)  # another connection, as the CLI's
        assert TokenStore(db).revoke(row["id"])
        db.close()
        code, took = _closed_code(feed, 5)
        assert code == 1008 and took < 2.5, (code, took)


# -- slow headers and slow bodies are cut --------------------------------------------------


def _slow_loris(port: int, clients: list[tuple[bytes, bytes]], period_s: float, limit_s: float):
    """Open one connection per ``(first, rest)`` of ``clients``, send ``first`` at once,
    then one byte of ``rest`` every ``period_s`` (a slow-loris client: never silent for
    long), all from this one thread.  Returns, per connection, (seconds until the server
    closed it or None, the bytes the server answered)."""
    import selectors
    import socket

    sel = selectors.DefaultSelector()
    t0 = time.monotonic()
    conns = []
    for i, (first, rest) in enumerate(clients):
        s = socket.create_connection(("127.0.0.1", port))
        s.sendall(first)
        s.setblocking(False)
        conns.append({"s": s, "left": rest, "closed": None, "got": b""})
        sel.register(s, selectors.EVENT_READ, i)
    next_send = time.monotonic() + period_s
    while time.monotonic() - t0 < limit_s and any(c["closed"] is None for c in conns):
        for key, _ in sel.select(timeout=max(0.0, next_send - time.monotonic())):
            c = conns[key.data]
            try:
                chunk = c["s"].recv(65536)
            except (ConnectionResetError, BlockingIOError):
                chunk = b""
            c["got"] += chunk
            if not chunk:
                c["closed"] = time.monotonic() - t0
                sel.unregister(c["s"])
        if time.monotonic() >= next_send:
            next_send += period_s
            for c in conns:
                if c["closed"] is None and c["left"]:
                    try:
                        c["s"].send(c["left"][:1])
                        c["left"] = c["left"][1:]
                    except OSError:
                        pass
    for c in conns:
        c["s"].close()
    return [(c["closed"], c["got"]) for c in conns]


def test_slow_loris_headers_and_bodies_are_cut_and_health_stays_fast(srv):
    """60 clients trickling their headers and 60 trickling a body (a byte every 0.25 s,
    never silent for long): all are closed within the timeouts (1 s here) plus a margin
    — the bodies with a 408 — and ``/health`` answers meanwhile.  Before, slow bodies
    were held as long as the client kept trickling."""
    tok = srv.tokens["analyst"].encode()
    head = b"GET /api/v1/health HTTP/1.1\r\nHost: x\r\nX-Pad: " + b"a" * 200 + b"\r\n\r\n"
    body = (
        b"POST /api/v1/jobs HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer " + tok + b"\r\n"
        b"Content-Type: application/json\r\nContent-Length: 500\r\n\r\n"
    )
    upload = (
        b"POST /api/v1/datasets HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer " + tok + b"\r\n"
        b"Content-Type: multipart/form-data; boundary=b\r\nContent-Length: 100000\r\n\r\n--b"
    )
    clients = [(head[:10], head[10:])] * 60 + [(body + b'{"da', b"x" * 496)] * 60
    # an upload that falls silent is cut after body_timeout_s; one that trickles is not
    clients += [(upload, b""), (upload, b"\r\n" + b"C" * 1000)]
    with _HealthProbe(srv.url) as probe:
        time.sleep(0.5)
        n_idle = len(probe.lat)
        results = _slow_loris(srv.port, clients, 0.25, 5.0)
    (silent, silent_got), (trickle, _) = results[-2:]
    assert silent is not None and silent < 4.0 and silent_got.startswith(b"HTTP/1.1 408")
    assert trickle is None  # a slow upload that keeps coming is not cut (5 s here)
    results = results[:-2]
    closed = [t for t, _ in results]
    assert all(t is not None for t in closed), f"{closed.count(None)} still open after 5 s"
    print(
        f"slow-loris: 120 closed after {min(closed):.2f}-{max(closed):.2f} s; /health p99 "
        f"{_p(probe.lat[n_idle:], 0.99) * 1e3:.0f} ms ({len(probe.lat) - n_idle})"
    )
    assert max(closed) < 4.0, closed
    for _, got in results[60:]:
        assert got.startswith(b"HTTP/1.1 408"), got[:200]
        assert b"body_timeout_s" in got
    assert len(probe.lat) - n_idle > 5  # /health kept answering
    if os.getloadavg()[0] <= 2 * os.cpu_count():
        assert _p(probe.lat[n_idle:], 0.99) < 0.5


# -- GET /queue with 2000 queued jobs -----------------------------------------------------


def _reference_order(queued: list[dict], last_served: dict[str, int]) -> list[str]:
    """The fair order, the slow obvious way: at each step the user served longest ago (never
    served first; ties: the user whose oldest remaining job is oldest), that user's job of
    highest priority, then oldest."""
    left = list(queued)
    served = dict(last_served)
    counter = max(served.values(), default=0)
    out = []
    while left:
        users = {j["user_id"] for j in left}
        u = min(
            users,
            key=lambda u: (served.get(u, -1), min(j["seq"] for j in left if j["user_id"] == u)),
        )
        j = min((j for j in left if j["user_id"] == u), key=lambda j: (-j["priority"], j["seq"]))
        left.remove(j)
        out.append(j["id"])
        counter += 1
        served[u] = counter
    return out


def _jobs(n: int, n_users: int = 3) -> list[dict]:
    return [
        {"id": f"j{i}", "user_id": f"u{(i * 7) % 5 % n_users}", "priority": (i * 13) % 4, "seq": i}
        for i in range(n)
    ]


def test_fair_order_is_the_reference_order_and_not_quadratic():
    from fluxprobe.server.jobs import fair_next, fair_order

    for n, users, served in ((0, 1, {}), (1, 1, {"u0": 3}), (300, 3, {"u1": 4, "u2": 9})):
        q = _jobs(n, users)
        order = [j["id"] for j in fair_order(q, served)]
        assert order == _reference_order(q, served)
        assert (fair_next(q, served) or {}).get("id") == (order[0] if order else None)

    def cost(n: int) -> int:
        """Work done, counted, not timed (timing ratios failed on loaded CI machines): every
        read of a job's field and every Python line run inside ``fair_order``."""
        count = [0]

        class Counted(dict):
            def __getitem__(self, k):
                count[0] += 1
                return super().__getitem__(k)

        q = [Counted(j) for j in _jobs(n)]
        code = fair_order.__code__

        def tracer(frame, event, arg):
            if frame.f_code is not code:
                return None
            count[0] += event == "line"
            return tracer

        prev = sys.gettrace()  # coverage.py's tracer, when it measures: put back after
        sys.settrace(tracer)
        try:
            fair_order(q, {})
        finally:
            sys.settrace(prev)
        return count[0]

    # n log n: 8x the jobs cost ~8-9x in this count; a scan of the queue per step grows ~64x
    ratio = cost(16_000) / cost(2_000)
    assert ratio < 16, ratio


@pytest.fixture(scope="module")
def daemon(tmp_path_factory):
    """``fluxprobe serve`` in its own process: its latencies and RSS are its own."""
    data = tmp_path_factory.mktemp("misc-daemon")
    tokens = make_tokens(data)
    d = Daemon(data, free_port()).start()
    d.tokens = tokens
    try:
        yield d
    finally:
        d.stop()


def test_queue_of_2000_jobs_is_fast_fair_and_leaves_health_fast(daemon):
    """2000 queued jobs of three users (priorities mixed) in a ``fluxprobe serve`` process:
    ``GET /queue`` answers in the order of the slow reference; building its body takes
    < 0.4 s of CPU (the ordering alone took ~0.6 s before, quadratic; ~0.07-0.15 s in all
    now); the fastest of 7 requests is under 1 s (0.63-0.82 s before at load 3-6);
    ``/health`` p99 while it runs stays under 200 ms or 3x its p99 on the idle daemon just
    before.  The two wall-clock bounds hold only on a machine not overloaded (load average
    at most twice the cores): at load 15 on 2 cores, 0.1 s of CPU takes 0.7 s of wall."""
    from fluxprobe.server.db import Database
    from fluxprobe.server.jobs import JobQueue
    from fluxprobe.server.settings import load_settings

    users = [("u_a", "alice"), ("u_b", "bob"), ("u_c", "carol")]
    est = json.dumps({"n_frequencies": 10, "n_pixels": 1, "n_photons": 100, "runtime_s": 0.1})
    rows = []
    for i in range(2000):
        uid, name = users[(i * 7) % 5 % 3]
        rows.append((f"job_q{i:05d}", name, uid, (i * 13) % 4, est, 10_000 + i))
    db = Database(daemon.data_dir / "fluxprobe.db")  # another connection, as the CLI's
    db.set_meta("queue_paused", True)  # before the jobs: none may start
    with db._lock:
        db._conn.executemany(
            "INSERT INTO jobs(id, kind, state, user, user_id, priority, dataset_id, "
            "params_json, estimate_json, seq, created_utc) VALUES (?, 'probe', 'queued', ?, "
            "?, ?, 'ds_none', '{}', ?, ?, '2026-01-01T00:00:00.000+00:00')",
            rows,
        )
        db._conn.execute(  # bob was served last, alice before him, carol never
            "INSERT INTO jobs(id, kind, state, user, user_id, priority, dataset_id, "
            "params_json, seq, created_utc, start_seq) VALUES "
            "('job_qa', 'probe', 'done', 'alice', 'u_a', 0, 'ds_none', '{}', 1, 'x', 5), "
            "('job_qb', 'probe', 'done', 'bob', 'u_b', 0, 'ds_none', '{}', 2, 'x', 6)"
        )
    try:
        _queue_checks(
            daemon, db, rows, JobQueue(db, None, load_settings(data_dir=str(daemon.data_dir)))
        )
    finally:
        db.execute("DELETE FROM jobs WHERE id LIKE 'job_q%'")
        db.close()


def _queue_checks(d, db, rows, listing) -> None:
    queued = [{"id": r[0], "user_id": r[2], "priority": r[3], "seq": r[5]} for r in rows]
    expected = _reference_order(queued, {"u_a": 5, "u_b": 6})
    cpu = []  # the listing's own CPU time, s (this thread's: robust to the load)
    for _ in range(3):
        t0 = time.thread_time()
        body = json.loads(listing.listing_json())
        cpu.append(time.thread_time() - t0)
    assert [j["id"] for j in body["queued"]] == expected
    an = {"Authorization": f"Bearer {d.tokens['analyst']}"}
    took = []
    with httpx.Client(timeout=30) as c, _HealthProbe(d.url) as probe:
        assert c.get(d.url + "/api/v1/queue", headers=an).status_code == 200  # warm-up
        time.sleep(1.5)
        n_idle = len(probe.lat)
        for _ in range(7):
            t0 = time.perf_counter()
            r = c.get(d.url + "/api/v1/queue", headers=an)
            took.append(time.perf_counter() - t0)
            assert r.status_code == 200
        time.sleep(0.2)
    assert r.json()["paused"] is True and r.json()["running"] == []
    assert [j["id"] for j in r.json()["queued"]] == expected
    idle, during = _p(probe.lat[:n_idle], 0.99), _p(probe.lat[n_idle:], 0.99)
    print(
        f"GET /queue (2000 jobs): {[round(t * 1e3) for t in took]} ms, CPU "
        f"{min(cpu) * 1e3:.0f} ms; /health p99 {during * 1e3:.0f} ms "
        f"({len(probe.lat) - n_idle}), idle {idle * 1e3:.0f} ms"
    )
    assert min(cpu) < 0.4, cpu
    if os.getloadavg()[0] <= 2 * os.cpu_count():  # wall-clock bounds mean nothing beyond
        assert min(took) < 1.0, took
        assert during < max(0.2, 3 * idle), (during, idle)


# -- a large tick export is streamed ------------------------------------------------------


def _status_kb(pid: int, field: str) -> int:
    for line in open(f"/proc/{pid}/status"):
        if line.startswith(field + ":"):
            return int(line.split()[1])
    raise AssertionError(f"no {field} in /proc/{pid}/status")


def test_a_large_tick_export_is_streamed_in_bounded_memory(daemon, tmp_path):
    """4 M photons (a 32 MB .npy): the daemon's peak RSS (VmHWM, reset through
    /proc/PID/clear_refs) grows < 40 MB while the export downloads, as .npy and as .ptu
    (+144 MB for 6 M photons before, .npy: the file built whole, ~3 copies); the .npy is
    exactly the file uploaded, the .ptu reads back to the same ticks."""
    import numpy as np

    from fluxprobe.client.http import Client

    rng = np.random.default_rng(14)
    ticks = np.cumsum(rng.integers(1, 2000, 4_000_000, dtype=np.int64))
    src = tmp_path / "big.npy"
    np.save(src, ticks)
    del ticks
    with Client(daemon.url, daemon.tokens["analyst"]) as an:
        ds = an.upload_dataset(src, resolution_s="4e-12")
        assert ds.n_records == 4_000_000
    pid = daemon.proc.pid
    time.sleep(0.5)
    with open(f"/proc/{pid}/clear_refs", "w") as fh:
        fh.write("5")  # reset the peak RSS to the current RSS
    rss0 = _status_kb(pid, "VmHWM")
    h = {"Authorization": f"Bearer {daemon.tokens['analyst']}"}
    out = tmp_path / "back.npy"
    url = f"{daemon.url}/api/v1/datasets/{ds.id}/ticks"
    with httpx.stream("GET", url, headers=h, timeout=120) as r, open(out, "wb") as fh:
        assert r.status_code == 200
        assert int(r.headers["content-length"]) == src.stat().st_size
        for piece in r.iter_bytes(1 << 20):
            fh.write(piece)
    growth_mb = (_status_kb(pid, "VmHWM") - rss0) / 1024
    assert out.read_bytes() == src.read_bytes()
    # the same photons as PicoHarp T2 .ptu, streamed too
    with open(f"/proc/{pid}/clear_refs", "w") as fh:
        fh.write("5")
    rss0 = _status_kb(pid, "VmHWM")
    ptu = tmp_path / "back.ptu"
    with httpx.stream("GET", url, params={"format": "ptu"}, headers=h, timeout=120) as r:
        assert r.status_code == 200
        n_bytes = int(r.headers["content-length"])
        with open(ptu, "wb") as fh:
            for piece in r.iter_bytes(1 << 20):
                fh.write(piece)
    ptu_mb = (_status_kb(pid, "VmHWM") - rss0) / 1024
    print(
        f"tick export of 4 M photons: daemon peak RSS +{growth_mb:.0f} MB (.npy), "
        f"+{ptu_mb:.0f} MB (.ptu)"
    )
    assert growth_mb < 40 and ptu_mb < 40, (growth_mb, ptu_mb)
    assert ptu.stat().st_size == n_bytes
    from fluxprobe.storage import read_ptu

    assert np.array_equal(read_ptu(ptu).ticks, np.load(src, mmap_mode="r"))
    # one channel: counted first, then streamed (the upload's photons are all channel 0)
    import io

    r = httpx.get(url, params={"channel": 1}, headers=h)
    assert r.status_code == 200 and int(r.headers["content-length"]) == len(r.content)
    assert np.load(io.BytesIO(r.content)).shape == (0,)
    r = httpx.get(url, params={"channel": 1, "format": "ptu"}, headers=h)
    assert r.status_code == 200 and int(r.headers["content-length"]) == len(r.content)
    (tmp_path / "none.ptu").write_bytes(r.content)
    assert read_ptu(tmp_path / "none.ptu").ticks.size == 0


# -- channels and galvo positions are checked at submission -------------------------------


def test_channels_and_galvo_targets_are_refused_at_submission(srv):
    """The simulated galvo's limits are +-10 deg; the TDC's inputs 0..4.  Each bad request
    is a 422 naming the field, creates no run and leaves the lease free (before: 201, and
    the run failed when it started)."""
    op = _h(srv, "operator")

    def runs() -> int:
        return len(httpx.get(srv.api + "/acquisitions", headers=op).json()) + len(
            httpx.get(srv.api + "/scans", headers=op).json()
        )

    wait_until(lambda: srv.app.state.fp.devices.info, 60, "the device worker")
    n0 = runs()
    bad = [
        # the schema's bounds (0..4), as the document says
        (
            "/acquisitions",
            {"exposure_s": 0.01, "channels": [7]},
            "channels.0: Input should be less",
        ),
        ("/acquisitions", {"exposure_s": 0.01, "channels": [1, -1]}, "channels.1: Input should"),
        ("/acquisitions", {"exposure_s": 0.01, "position_deg": [50, 0]}, "beyond the limits"),
        ("/acquisitions", {"exposure_s": 0.01, "position_deg": [0, -10.5]}, "beyond the limits"),
        (
            "/scans",
            {"nx": 2, "ny": 2, "dwell_time_s": 0.01, "x_range_deg": [-20, 5]},
            "beyond the limits",
        ),
        (
            "/scans",
            {"nx": 2, "ny": 2, "dwell_time_s": 0.01, "y_range_deg": [0, 11]},
            "beyond the limits",
        ),
    ]
    for path, body, why in bad:
        r = httpx.post(srv.api + path, json=body, headers=op)
        assert r.status_code == 422 and why in r.json()["detail"], (body, r.text)
    assert runs() == n0
    lease = httpx.get(srv.api + "/devices", headers=op).json()["lease"]
    assert lease is None
    # within the limits: accepted, and the run completes
    from fluxprobe.client.http import Client

    with Client(srv.url, srv.tokens["operator"]) as c:
        a = c.acquire(0.01, channels=[1], position_deg=(9.5, -9.5))
        assert c.wait_acquisition(a.id, timeout_s=60).state == "complete"
        c.release_lease()
