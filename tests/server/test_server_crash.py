"""A driver crash (the device worker process killed) that the API and the queue survive."""

from __future__ import annotations

import os
import signal

import httpx
from server_helpers import wait_until


def test_device_worker_killed_mid_scan_is_reported_and_the_scan_resumes(clients, lab):
    op, an = clients["operator"], clients["analyst"]
    pid = an.devices().worker.pid
    assert pid and pid != os.getpid()
    sc = op.scan(8, 8, 0.05, settle_time_s=0.02)
    wait_until(lambda: op.scan_status(sc.id).pixels_done >= 10, 60, "10 pixels")
    os.kill(pid, signal.SIGKILL)  # a segfaulting driver, a hung libusb call ...

    st = wait_until(
        lambda: (s := op.scan_status(sc.id)).state == "failed" and s, 30, "the scan to be failed"
    )
    assert "crashed" in st.error and "resume" in st.error
    kept = op.scan_status(sc.id, counts=True).counts
    assert 10 <= len(kept) < 64
    h = httpx.get(lab.url + "/api/v1/health").json()  # the API is alive and says so
    assert h["devices"]["crashes"] == 1
    if h["devices"]["worker"] != "ready":  # not "ok" while the worker is down
        assert h["status"] == "degraded", h
        assert any(p.startswith("device worker") for p in h["problems"]), h
    dev = wait_until(
        lambda: (d := an.devices()).worker.state == "ready" and d, 60, "the worker to restart"
    )
    assert httpx.get(lab.url + "/api/v1/health").json()["status"] == "ok"
    assert dev.worker.crashes == 1 and dev.worker.exitcode == -signal.SIGKILL
    assert dev.worker.pid != pid and dev.worker.last_crash_utc

    # the store kept every finished pixel; resume continues from the last one
    op.resume_scan(sc.id)
    done = op.wait_scan(sc.id, timeout_s=120)
    assert done.state == "complete" and done.pixels_done == 64
    done = op.scan_status(sc.id, counts=True)
    assert done.counts[: len(kept)] == kept
    ds = an.dataset(done.dataset_id)
    assert ds.complete and ds.pixels_done == 64
    # the job queue never noticed
    job = an.wait_job(an.submit_job(ds.id, bands=["49000:51000"], pixels=[0, 63]).id, timeout_s=60)
    assert job.state == "done" and job.result["pixels"] == [0, 63]
