"""The daemon end to end over real HTTP and WebSocket: auth, acquisitions, scans, jobs."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from server_helpers import wait_until

from fluxprobe.client.http import Client
from fluxprobe.errors import (
    AliasingError,
    AuthenticationError,
    Conflict,
    InputError,
    LimitExceeded,
    PermissionDenied,
    PlanError,
)

TONES = (1234.5, 1251.0, 50003.3)  # probing/scenes/tones.json
AMPS = (150000.0, 90000.0, 40000.0)


@pytest.fixture(scope="module")
def acquisition(lab):
    with Client(lab.url, lab.tokens["operator"]) as c:
        acq = c.wait_acquisition(c.acquire(exposure_s=0.1).id, timeout_s=60)
    assert acq.state == "complete", acq
    return acq


def test_health_needs_no_token_and_everything_else_does(lab):
    h = lab.http.get(lab.url + "/api/v1/health").json()
    assert h["status"] == "ok" and h["version"] and h["devices"]["worker"] == "ready"
    for method, path in (
        ("GET", "/devices"),
        ("GET", "/datasets"),
        ("POST", "/jobs"),
        ("GET", "/queue"),
        ("POST", "/ws-ticket"),
        ("GET", "/history"),
    ):
        r = lab.http.request(method, lab.url + "/api/v1" + path)
        assert r.status_code == 401, (path, r.text)
        assert r.json()["error"] == "AuthenticationError"
    r = lab.http.get(lab.url + "/api/v1/devices", headers={"Authorization": "Bearer fp_nope"})
    assert r.status_code == 401
    with Client(lab.url, "fp_wrong") as c, pytest.raises(AuthenticationError):
        c.datasets()
    doc = lab.http.get(lab.url + "/openapi.json").json()
    assert {"/api/v1/jobs", "/api/v1/scans/{scan_id}/pause", "/api/v1/ws-ticket"} <= set(
        doc["paths"]
    )


def test_roles_and_the_hardware_lease(clients):
    an, op, op2, admin = (clients[k] for k in ("analyst", "operator", "operator2", "admin"))
    with pytest.raises(PermissionDenied) as e:
        an.acquire(exposure_s=0.01)
    assert e.value.status_code == 403
    with pytest.raises(PermissionDenied):
        an.move_galvo(1.0, 1.0)
    with pytest.raises(PermissionDenied):
        op.create_token("eve", "admin")
    assert an.devices().worker.state == "ready"  # analysts may look
    op.move_galvo(1.0, -1.0)
    dev = an.devices()
    assert dev.lease.holder == "operator" and dev.galvo["position_deg"] == [1.0, -1.0]
    with pytest.raises(Conflict):
        op2.move_galvo(0.0, 0.0)
    op.release_lease()
    op2.move_galvo(0.0, 0.0)
    admin.take_lease(force=True)
    assert an.devices().lease.holder == "admin"
    admin.release_lease()
    tok = admin.create_token("bob", "analyst")
    with Client(an.base_url, tok.token) as bob:
        assert bob.whoami().role == "analyst"
        admin.revoke_token(tok.id)
        with pytest.raises(AuthenticationError):
            bob.whoami()


def test_bad_requests_are_422_with_one_line(clients, acquisition):
    op, an = clients["operator"], clients["analyst"]
    with pytest.raises(InputError, match="exposure_s: .* multiple of 0.001"):
        op.acquire(exposure_s=0.0005)  # whole milliseconds, by the schema
    with pytest.raises(InputError) as e:
        op.scan(0, 4, 0.01)
    assert e.value.status_code == 422
    ds = acquisition.dataset_id
    with pytest.raises(PlanError, match="bad band"):
        an.submit_job(ds, bands=["1000-2000"])
    with pytest.raises(AliasingError):
        an.submit_job(ds, bands=["1e9:2e11"])
    with pytest.raises(LimitExceeded) as e:
        an.submit_job(ds, bands=["1:1e11"])
    est = e.value.estimate
    assert e.value.status_code == 422 and est["n_frequencies"] > 10**10 and est["runtime_s"] > 0
    with pytest.raises(InputError, match="either bands"):
        an.submit_job(ds)
    with pytest.raises(InputError, match="either bands"):
        an.submit_job(ds, bands=["1000:2000"], fmax_hz=1e5)
    with pytest.raises(AliasingError):
        an.submit_job(ds, fmax_hz=2e11)
    with pytest.raises(InputError, match="dead_time_s needs explicit bands"):
        an.submit_job(ds, fmax_hz=1e5, dead_time_s=1e-7)


def test_adaptive_job_finds_the_strong_tones(clients, acquisition):
    an = clients["analyst"]
    job = an.submit_job(acquisition.dataset_id, fmax_hz=1e5)
    assert job.estimate.n_frequencies <= 1e5 * 0.1 / 0.6 + 1
    job = an.wait_job(job.id, timeout_s=120)
    assert job.state == "done", job.error
    res = job.result
    assert res["adaptive"]["mode"] == "adaptive" and res["adaptive"]["fmax"] == 1e5
    for f in TONES[:2]:  # the two strong tones lie in the full-resolution low band
        assert any(abs(c["frequency"] - f) < 2.0 for c in res["components"]), f


def test_acquisition_then_probe_job_finds_the_scene(clients, acquisition, lab):
    an = clients["analyst"]
    ds = an.dataset(acquisition.dataset_id)
    assert ds.kind == "acquisition" and ds.complete and ds.owner == "operator"
    assert ds.resolution_s == 4e-12 and ds.exposure_s == pytest.approx(0.1)
    assert ds.n_records == acquisition.n_records > 30000  # 400 kcps for 0.1 s
    ticks = an.ticks(ds.id)
    assert ticks.dtype == np.int64 and ticks.size == ds.n_records
    assert np.all(np.diff(ticks) >= 0) and ticks[-1] * 4e-12 < 0.1
    assert an.ticks_bytes(ds.id, format="ptu")[:6] == b"PQTTTR"

    job = an.submit_job(ds.id, bands=["1000:1400", "49000:51000"])
    assert job.state == "queued" and job.user == "analyst" and job.estimate.n_frequencies > 100
    job = an.wait_job(job.id, timeout_s=120)
    assert job.state == "done", job.error
    res = job.result
    assert set(res) >= {"dc", "components", "bands", "exposure", "resolution", "n_timestamps"}
    assert res["dc"] == pytest.approx(ds.n_records / 0.1)
    strong = sorted(res["components"], key=lambda c: -c["amplitude"])[:3]
    for f, a in zip(TONES, AMPS):
        hit = [c for c in strong if abs(c["frequency"] - f) < 2.0]
        assert hit, (f, res["components"])
        noise = 5 * np.sqrt(ds.n_records) / 0.1  # 5 sigma of 2|p_f| (Prop. 3)
        assert abs(hit[0]["amplitude"] - a) < noise
    assert job.result_store and job.progress == 1.0
    from fluxprobe.storage import read_results

    store = read_results(lab.settings.data_dir / "results" / job.result_store)
    assert store.provenance["job_id"] == job.id and store.provenance["user"] == "analyst"
    assert store.n_pixels == 1 and store.provenance["parameters"]["bands"][0] == "1000:1400"


def test_scan_8x8_with_live_feed_then_per_pixel_job(clients, lab):
    op, an = clients["operator"], clients["analyst"]
    msgs: list[dict] = []
    stamps: list[float] = []
    with an.watch(["scan", "run", "rate"]) as feed:
        assert feed.hello["user"] == "analyst"
        assert feed.recv(5)["type"] == "subscribed"
        sc = op.scan(8, 8, 0.05, pattern="serpentine")
        assert sc.state == "queued" and sc.n_pixels == 64

        def pump():
            t_end = time.monotonic() + 60
            while time.monotonic() < t_end:
                try:
                    m = feed.recv(2)
                except TimeoutError:
                    continue
                msgs.append(m)
                stamps.append(time.monotonic())
                if m["type"] == "run" and m["id"] == sc.id and m["state"] == "complete":
                    t_end = min(t_end, time.monotonic() + 1.0)  # the last flush's states

        pump()
    assert op.scan_status(sc.id).counts is None  # per-pixel counts only when asked
    sc = op.scan_status(sc.id, counts=True)
    assert sc.state == "complete" and sc.pixels_done == 64 and len(sc.counts) == 64
    assert sc.n_records == sum(sc.counts)
    assert all(15000 < n < 25000 for n in sc.counts)  # ~400 kcps x 50 ms = 20000
    prog = [m for m in msgs if m["type"] == "scan_progress"]
    assert prog and prog[-1]["pixels_done"] == 64
    prev = prog[-1]["preview"]
    assert prev["nx"] == 8 and prev["ny"] == 8 and sum(map(sum, prev["counts"])) == sum(sc.counts)
    assert any(m["type"] == "rate" for m in msgs)
    # rate bound: the server flushes at most ws_max_rate_hz times a second, each flush
    # one message per key plus the events, so the feed never carries one message per pixel
    assert len(prog) < 64
    ds = an.dataset(sc.dataset_id)
    assert ds.kind == "scan" and ds.nx == 8 and ds.pixels_done == 64 and ds.complete
    pix = an.ticks(ds.id, pixel=5)
    assert pix.size == sc.counts[5]

    job = an.wait_job(an.submit_job(ds.id, bands=["49000:51000"]).id, timeout_s=120)
    assert job.state == "done", job.error
    res = job.result
    assert res["nx"] == 8 and res["pattern"] == "serpentine" and len(res["results"]) == 64
    found = sum(
        any(abs(c["frequency"] - TONES[2]) < 25 for c in r["components"]) for r in res["results"]
    )
    assert found == 64  # 40 kcps tone, noise sqrt(20000)/0.05 = 2.8 kcps: > 14 sigma


def test_two_users_queue_fairly_and_jobs_cancel(clients, acquisition):
    admin, a, b = clients["admin"], clients["analyst"], clients["analyst2"]
    ds = acquisition.dataset_id
    admin.set_queue_paused(True)
    try:
        ids: dict[str, list[str]] = {"analyst": [], "analyst2": []}

        def submit(c, name, n, prio_last):
            for k in range(n):
                prio = 5 if (prio_last and k == n - 1) else 0
                ids[name].append(c.submit_job(ds, bands=["1000:1100"], priority=prio).id)

        ta = threading.Thread(target=submit, args=(a, "analyst", 4, True))
        tb = threading.Thread(target=submit, args=(b, "analyst2", 2, False))
        ta.start()
        tb.start()
        ta.join()
        tb.join()
        q = a.queue()
        assert q.paused and len(q.queued) == 6
        users = [j.user for j in q.queued]
        # round-robin across users: neither user's jobs wait behind all of the other's
        assert users[:4] in (["analyst", "analyst2"] * 2, ["analyst2", "analyst"] * 2), users
        assert users[4:] == ["analyst", "analyst"]
        a_order = [j.id for j in q.queued if j.user == "analyst"]
        assert a_order[0] == ids["analyst"][3]  # priority 5 first within the user
        assert a_order[1:] == ids["analyst"][:3]  # then by age
        # cancel a queued job; someone else's is refused
        with pytest.raises(PermissionDenied):
            b.cancel_job(ids["analyst"][0])
        assert a.cancel_job(ids["analyst"][0]).state == "cancelled"
        expected = [j.id for j in a.queue().queued]
    finally:
        admin.set_queue_paused(False)
    done = [a.wait_job(i, timeout_s=120) for i in expected]
    assert all(j.state == "done" for j in done)
    started = [j.id for j in sorted(done, key=lambda j: j.started_utc)]
    assert started == expected
    hist = {j.id: j.state for j in a.history()}
    assert hist[ids["analyst"][0]] == "cancelled"

    # a running job is cancelled too (a long plan, stopped between sub-bands)
    big = a.submit_job(ds, bands=["1:4e8"])
    wait_until(lambda: a.job(big.id).state == "running", 30, "the big job to start")
    time.sleep(0.5)
    a.cancel_job(big.id)
    j = a.wait_job(big.id, timeout_s=30)
    assert j.state == "cancelled", (j.state, j.error)
    after = a.wait_job(a.submit_job(ds, bands=["1000:1100"]).id, timeout_s=60)
    assert after.state == "done"  # the queue moved on


def test_oracle_job_and_dataset_deletion(clients):
    op, an = clients["operator"], clients["analyst"]
    acq = op.wait_acquisition(op.acquire(exposure_s=0.02).id, timeout_s=60)
    ds = acq.dataset_id
    with pytest.raises(PermissionDenied):
        an.delete_dataset(ds)  # not the owner
    job = an.submit_job(ds, frequencies_hz=[1234.5, 1251.0])
    job = an.wait_job(job.id, timeout_s=60)
    assert job.state == "done" and job.result["method"] == "oracle"
    op.delete_dataset(ds)
    from fluxprobe.errors import NotFound

    with pytest.raises(NotFound):
        an.dataset(ds)
    assert ds not in {d.id for d in an.datasets()}
