"""Real processes: a reader following a live writer, SIGKILLed writers, resuming after a crash."""

from __future__ import annotations

import signal
import sys
import time

import numpy as np
import pytest
from storage_helpers import expected_channels, expected_ticks, start_writer

from fluxprobe.storage import AcquisitionWriter, ScanWriter, open_acquisition, open_scan

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="needs SIGKILL")


def _wait_committed(proc, target: int, timeout: float = 30.0) -> int:
    """Read the child's 'committed n' lines until n >= target; return the last n."""
    deadline = time.monotonic() + timeout
    last = 0
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            raise AssertionError(f"writer exited early: {proc.stderr.read()}")
        if line.startswith("committed"):
            last = int(line.split()[1])
            if last >= target:
                return last
    raise AssertionError("writer too slow")


def _kill(proc) -> None:
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=10)
    proc.stdout.close()
    proc.stderr.close()


def _check_store(path, at_least: int) -> int:
    r = open_acquisition(path)
    assert not r.complete
    assert r.n_records >= at_least
    np.testing.assert_array_equal(r.read_ticks(), expected_ticks(0, r.n_records))
    np.testing.assert_array_equal(r.read_channels(), expected_channels(0, r.n_records))
    assert r.exposure_ticks > r.read_ticks()[-1]
    mt, mc = r.read_markers()
    assert (mc == 1).all() and (np.diff(mt) >= 0).all()
    return r.n_records


def test_reader_follows_a_live_writer_in_another_process(tmp_path):
    path = tmp_path / "live.zarr"
    n_total = 300_000
    proc = start_writer("acquisition", str(path), str(n_total), "1500", "4096")
    try:
        assert proc.stdout.readline().strip() == "started"
        seen, prev = set(), 0
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            r = open_acquisition(path)
            n = r.n_records
            assert n >= prev  # the committed count never goes back
            t = r.read_ticks()
            np.testing.assert_array_equal(t, expected_ticks(0, n))
            seen.add(n)
            prev = n
            if r.complete:
                break
        assert r.complete and r.n_records == n_total
        assert len(seen) >= 3  # the reader really saw the store grow
        assert proc.wait(timeout=30) == 0
    finally:
        if proc.poll() is None:
            _kill(proc)


@pytest.mark.parametrize("target", [3_000, 40_000])
def test_sigkill_leaves_a_consistent_incomplete_store_that_resumes(tmp_path, target):
    path = tmp_path / "killed.zarr"
    proc = start_writer("acquisition", str(path), "-1", "997", "2048")
    try:
        committed = _wait_committed(proc, target)
    finally:
        _kill(proc)
    n = _check_store(path, committed)

    # a second crash after resuming, then a clean finish
    proc = start_writer("acquisition", str(path), "-1", "997", "2048", "resume")
    try:
        committed = _wait_committed(proc, n + 5_000)
    finally:
        _kill(proc)
    n2 = _check_store(path, committed)
    assert n2 > n
    kinds = [e["kind"] for e in open_acquisition(path).events]
    assert kinds == ["resumed"]

    w = AcquisitionWriter.resume(path)
    w.append(expected_ticks(n2, n2 + 10_000), expected_channels(n2, n2 + 10_000))
    w.close()
    r = open_acquisition(path)
    assert r.complete and r.n_records == n2 + 10_000
    np.testing.assert_array_equal(r.read_ticks(), expected_ticks(0, n2 + 10_000))
    assert not list(path.rglob("*.partial"))


def test_sigkill_during_a_scan_then_resume(tmp_path):
    path = tmp_path / "scan.zarr"
    nx, ny = 12, 10
    proc = start_writer("scan", str(path), str(nx), str(ny))
    try:
        assert proc.stdout.readline().strip() == "started"
        committed = _wait_committed(proc, 40)
    finally:
        _kill(proc)
    r = open_scan(path)
    assert not r.complete and r.pixels_done >= committed
    done = r.pixels_done
    for i in range(done):
        np.testing.assert_array_equal(r.pixel_ticks(i), np.arange(i % 50) * 1000 + i)
    assert r.counts.tolist() == [i % 50 for i in range(done)]

    w = ScanWriter.resume(path)
    for i in range(done, nx * ny):
        w.write_pixel(i, np.arange(i % 50, dtype=np.int64) * 1000 + i)
    w.close()
    r = open_scan(path)
    assert r.complete and r.pixels_done == nx * ny
    assert r.counts.tolist() == [i % 50 for i in range(nx * ny)]
    np.testing.assert_array_equal(
        r.pixel_ticks(nx * ny - 1), np.arange((nx * ny - 1) % 50) * 1000 + nx * ny - 1
    )
