"""A disk that fills during an acquisition and is freed (issue 14, finding 3).

The daemon runs on a real 16 MiB tmpfs in a user + mount namespace of its own
(``unshare -rm``, see ``fullfs_ns.py``); the test drives it over loopback and has the
namespace's helper fill the tmpfs to ENOSPC during an acquisition, then free it.

Before the fix: the failed database write of the run's final event left the run
``running`` and every later run ``queued`` for good, API writes were 500s and ``/health``
said ``ok``.  Now: the run ends ``failed`` with the reason, its store keeps every photon
up to its last flush, writes answer 507, ``/health`` says ``degraded`` / ``disk: full``,
queued runs wait, and the next acquisition completes once space returns.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
from server_helpers import ROOT, free_port, wait_until

HERE = Path(__file__).resolve().parent
API = "/api/v1"


def _unshare_reason() -> str | None:
    """Why a user + mount namespace with a tmpfs cannot be made here (None: it can)."""
    if shutil.which("unshare") is None:
        return "unshare (util-linux) is not installed"
    try:
        r = subprocess.run(
            ["unshare", "-rm", "sh", "-c", "mount -t tmpfs -o size=1m none /mnt"],
            capture_output=True,
            text=True,
            timeout=20,
        )
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f"unshare -rm failed: {exc}"
    if r.returncode != 0:
        return f"unprivileged user+mount namespaces are not permitted: {r.stderr.strip()}"
    return None


class NsDaemon:
    def __init__(self, tmp_path: Path) -> None:
        self.mount = tmp_path / "mnt"
        self.mount.mkdir()
        self.log = tmp_path / "daemon.log"
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        env = {
            **os.environ,
            "PYTHONPATH": str(ROOT),
            "FLUXPROBE_LAB_SCENE": "tones",
            "FLUXPROBE_SIM_PACED": "true",  # the acquisition takes real time
            "FLUXPROBE_FLUSH_INTERVAL_S": "0.2",
            "FLUXPROBE_DISK_RESERVE_BYTES": str(4 * 1024**2),
            "FLUXPROBE_DISK_FULL_BYTES": str(256 * 1024),
            "FLUXPROBE_LOG_LEVEL": "INFO",
        }
        self.proc = subprocess.Popen(
            ["unshare", "-rm", sys.executable, str(HERE / "fullfs_ns.py")]
            + [str(self.mount), "16m", str(self.port), str(self.log)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            env=env,
            cwd=ROOT,
            start_new_session=True,  # its own process group: close() can end all of it
        )
        self.tokens = json.loads(self.proc.stdout.readline())

    def cmd(self, line: str) -> str:
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()
        return self.proc.stdout.readline().strip()

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.cmd("quit")  # the helper stops the daemon (SIGTERM) and exits
                self.proc.wait(30)
            except (OSError, ValueError, subprocess.TimeoutExpired):
                pass
        try:  # whatever is left of the group this test started (helper, daemon, worker)
            os.killpg(self.proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        self.proc.wait()


@pytest.fixture
def nsd(tmp_path):
    reason = _unshare_reason()
    if reason:
        pytest.skip(reason)
    d = NsDaemon(tmp_path)
    try:
        yield d
    finally:
        d.close()


def test_a_full_disk_fails_the_run_with_the_reason_and_the_queue_moves_on(nsd):
    op = httpx.Client(
        base_url=nsd.url + API, headers={"Authorization": f"Bearer {nsd.tokens['operator']}"}
    )

    def health():
        return httpx.get(nsd.url + API + "/health", timeout=5).json()

    wait_until(
        lambda: _get(health) and health()["devices"].get("worker") == "ready", 60, "the daemon"
    )
    t0 = time.monotonic()  # the daemon's start (~20 s on a loaded 2-core machine) aside
    h = health()
    assert h["status"] == "ok" and h["disk"]["state"] == "ok", h

    a = op.post("/acquisitions", json={"exposure_s": 20.0}).json()

    def committed():
        r = op.get(f"/acquisitions/{a['id']}").json()
        if not r["dataset_id"]:
            return 0
        return op.get(f"/datasets/{r['dataset_id']}").json()["n_records"]

    before = wait_until(committed, 45, "photons committed to the store")
    assert nsd.cmd("fill").startswith("filled ")

    # the run ends failed with the reason; health says why the daemon cannot work
    run = wait_until(
        lambda: (r := op.get(f"/acquisitions/{a['id']}").json())["state"] != "running" and r,
        45,
        "the acquisition to end",
    )
    assert run["state"] == "failed", run
    assert "cannot be written" in run["error"] and "No space left" in run["error"], run
    h = health()
    assert h["status"] == "degraded" and h["disk"]["state"] == "full", h
    assert any(p.startswith("disk full") for p in h["problems"]), h

    # API writes on the full disk: 507 with the reason (or taken, then waiting), never 500
    b = op.post("/acquisitions", json={"exposure_s": 0.5})
    assert b.status_code in (201, 507), b.text
    if b.status_code == 507:
        assert b.json()["error"] == "DiskFull" and "disk is full" in b.json()["detail"]
        b = None
    else:
        b = b.json()
    admin = {"Authorization": f"Bearer {nsd.tokens['admin']}"}
    codes = [
        httpx.post(
            nsd.url + API + "/tokens", json={"name": f"t{i}", "role": "analyst"}, headers=admin
        ).status_code
        for i in range(5)
    ]
    assert set(codes) <= {201, 507} and 507 in codes, codes
    if b is not None:  # queued while the disk is full: it waits
        time.sleep(1.0)
        assert op.get(f"/acquisitions/{b['id']}").json()["state"] == "queued"

    # space returns: the queue moves on, the next acquisition completes
    assert nsd.cmd("free").startswith("freed ")
    if b is None:
        b = op.post("/acquisitions", json={"exposure_s": 0.5}).json()
    done = wait_until(
        lambda: (
            (r := op.get(f"/acquisitions/{b['id']}").json())["state"] in ("complete", "failed")
            and r
        ),
        45,
        "the next acquisition",
    )
    assert done["state"] == "complete" and done["n_records"] > 0, done
    h = health()
    assert h["status"] == "ok" and h["disk"]["state"] == "ok", h

    # the failed run's store: every photon up to its last flush, marked incomplete
    run = op.get(f"/acquisitions/{a['id']}").json()
    assert run["state"] == "failed"
    ds = op.get(f"/datasets/{run['dataset_id']}").json()
    assert ds["n_records"] >= before and not ds["complete"], ds
    assert f"{ds['n_records']} up to the last flush kept" in run["error"], run

    assert time.monotonic() - t0 < 120  # 6-20 s here at load 4-10; bounded for CI

    # the errors reached the daemon's log (worker and daemon), with the reason
    nsd.close()
    log = nsd.log.read_text()
    assert "No space left on device" in log and f"run {a['id']} failed" in log, log[-3000:]
    assert "the data disk is full: no run starts until space returns" in log, log[-3000:]
    assert "the data disk has space again" in log, log[-3000:]
    if "cannot be written to the database" in log:  # the final event's write failed too
        assert f"run {a['id']}: its state 'failed' is written now" in log, log[-3000:]


def _get(health):
    try:
        return health()
    except httpx.HTTPError:
        return None
