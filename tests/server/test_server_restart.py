"""Daemon restarts (a real process, SIGKILL and SIGTERM): queued jobs and half-done scans
both continue."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest
from server_helpers import ROOT, Daemon, free_port, wait_until

from fluxprobe.client.http import Client


def _token(data_dir, role: str, name: str) -> str:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "fluxprobe.cli",
            "token",
            "create",
            "--role",
            role,
            "--name",
            name,
            "--data-dir",
            str(data_dir),
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
        timeout=60,
    )
    assert res.returncode == 0, res.stderr
    tok = res.stdout.strip()
    assert tok.startswith("fp_") and len(tok.splitlines()) == 1
    return tok


def _half_done(c: Client, scan_id: str, at_least: int) -> int:
    return wait_until(
        lambda: (n := c.scan_status(scan_id).pixels_done) >= at_least and n,
        60,
        f"{at_least} pixels of {scan_id}",
    )


@pytest.fixture(scope="module")
def daemon(tmp_path_factory):
    """One ``fluxprobe serve`` process for the module, its tokens made by the CLI; each test
    kills and restarts it, and leaves it running (the next test starts from its data)."""
    data = tmp_path_factory.mktemp("restart")
    tokens = {role: _token(data, role, name) for role, name in _USERS}
    db_rows = (data / "fluxprobe.db").read_bytes()
    assert all(t.encode() not in db_rows for t in tokens.values())  # stored hashed
    d = Daemon(data, free_port()).start()
    d.tokens = tokens
    try:
        yield d
    finally:
        d.stop()


_USERS = (("admin", "root"), ("operator", "olga"), ("analyst", "ana"))


def _running(d: Daemon) -> Daemon:
    """The module's daemon, started again if a failed test left it down."""
    if d.proc is None or d.proc.poll() is not None:
        d.start()
    return d


@pytest.mark.timeout(300)
def test_restart_keeps_queued_jobs_and_resumes_half_done_scans(daemon):
    d = _running(daemon)
    admin, op, an = (Client(d.url, d.tokens[role]) for role, _ in _USERS)
    acq = op.wait_acquisition(op.acquire(exposure_s=0.05).id, timeout_s=60)
    assert acq.state == "complete"
    admin.set_queue_paused(True)
    jobs = [an.submit_job(acq.dataset_id, bands=["1000:1400"]).id for _ in range(2)]
    sc = op.scan(8, 8, 0.02, settle_time_s=0.03)
    n1 = _half_done(op, sc.id, 8)
    worker_pid = an.devices().worker.pid

    # 1. SIGKILL: nothing runs at exit; the stores and the database are all there is
    assert d.signal(signal.SIGKILL) == -signal.SIGKILL
    wait_until(lambda: not _alive(worker_pid), 10, "the orphaned device worker to exit")
    d.start()
    q = an.queue()
    assert q.paused and [j.id for j in q.queued] == jobs  # nothing lost, still paused
    s = op.wait_scan(sc.id, timeout_s=120)
    assert s.state == "complete" and s.pixels_done == 64
    ds = an.dataset(s.dataset_id)
    assert ds.complete and ds.pixels_done == 64
    assert len(an.scan_status(sc.id, counts=True).counts) == 64

    # 2. SIGTERM: a graceful stop interrupts the scan and leaves it resumable
    sc2 = op.scan(8, 8, 0.02, settle_time_s=0.03)
    n2 = _half_done(op, sc2.id, 8)
    log = d.log.name
    assert d.signal(signal.SIGTERM) in (0, -signal.SIGTERM)  # uvicorn re-raises it
    assert "daemon stopped cleanly" in open(log).read()
    d.start()
    s2 = op.wait_scan(sc2.id, timeout_s=120)
    assert s2.state == "complete" and s2.pixels_done == 64, s2
    assert n1 >= 8 and n2 >= 8

    admin.set_queue_paused(False)
    for j in jobs:
        job = an.wait_job(j, timeout_s=120)
        assert job.state == "done", job.error
        assert any(abs(c["frequency"] - 1234.5) < 3 for c in job.result["components"])
    assert {j.id for j in an.history()} >= set(jobs)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie still answers kill(0); check its state
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] != "Z"
    except OSError:
        return False


def test_serve_refuses_bad_settings_in_one_line(tmp_path):
    cfg = tmp_path / "bad.json"
    cfg.write_text('{"port": "eighty", "nonsense": 1}')
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    t0 = time.monotonic()
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "fluxprobe.cli",
            "serve",
            "--config",
            str(cfg),
            "--data-dir",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
        timeout=60,
    )
    assert res.returncode == 2 and "Traceback" not in res.stderr
    err = res.stderr.strip()
    assert len(err.splitlines()) == 1 and "port" in err and "nonsense" in err, err
    assert time.monotonic() - t0 < 60


@pytest.mark.timeout(300)
def test_sigkill_during_a_running_job_runs_it_again_once(daemon):
    """A job that was *running* when the daemon was SIGKILLed is queued again on restart
    and runs to ``done`` once: one history row, one result, the tones found."""
    d = _running(daemon)
    op, an = Client(d.url, d.tokens["operator"]), Client(d.url, d.tokens["analyst"])
    admin = Client(d.url, d.tokens["admin"])
    admin.set_queue_paused(False)  # as a daemon of its own would be
    acq = op.wait_acquisition(op.acquire(exposure_s=0.2).id, timeout_s=60)
    assert acq.state == "complete"
    # ~3·10⁷ frequencies: ~2 s of CPU (1000:3e8, 10⁸, took ~6 s; the kill needs 0.5 s)
    job = an.submit_job(acq.dataset_id, bands=["1000:1e8"])
    wait_until(lambda: an.job(job.id).state == "running", 60, "the job to start")
    time.sleep(0.5)
    assert an.job(job.id).state == "running", "the job must still run for the kill"
    assert d.signal(signal.SIGKILL) == -signal.SIGKILL
    d.start()
    done = an.wait_job(job.id, timeout_s=240)
    assert done.state == "done", done.error
    assert any(abs(c["frequency"] - 1234.5) < 3 for c in done.result["components"])
    assert [j.id for j in an.history()].count(job.id) == 1
    assert an.queue().queued == [] and an.queue().running == []
