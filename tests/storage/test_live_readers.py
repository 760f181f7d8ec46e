"""Stores read over and over while another process writes them as fast as it can.

The writer (``writer_proc.py scanrace``) flushes after every pixel, with small chunks, so
chunk files are replaced and the ticks array grows all the time.  Every read must be a
consistent prefix of what the writer wrote, checked exactly against
:func:`storage_helpers.race_pixel_ticks`, and never be called damaged.  A store damaged on
purpose must still be reported as damaged, in one line.
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np
import pytest
from storage_helpers import expected_ticks, race_pixel_markers, race_pixel_ticks, start_writer

from fluxprobe.errors import StorageError
from fluxprobe.storage import ScanWriter, open_acquisition, open_scan

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="POSIX file semantics")

NX, NY = 60, 50
ENOUGH_READS = 50  # a race stops after this many reads (or at its deadline)


_N = NX * NY
_COUNTS = np.array([race_pixel_ticks(i).size for i in range(_N)], np.int64)
_OFFSETS = np.concatenate([[0], np.cumsum(_COUNTS)])
_TICKS = np.concatenate([race_pixel_ticks(i) for i in range(_N)])
_MARKERS = [race_pixel_markers(i) for i in range(_N)]
_MOFFSETS = np.concatenate([[0], np.cumsum([m[0].size for m in _MARKERS])])
_MTICKS = np.concatenate([m[0] for m in _MARKERS])


def _check_read(r, prev_done: int) -> int:
    """Assert that a reader's snapshot is an exact prefix of the racing writer's scan."""
    done = r.pixels_done
    assert prev_done <= done <= _N  # the committed count never goes back
    np.testing.assert_array_equal(r.counts, _COUNTS[:done])
    np.testing.assert_array_equal(r.offsets, _OFFSETS[: done + 1])
    ticks = r.all_ticks()
    assert len(ticks) == done
    if done:
        np.testing.assert_array_equal(np.concatenate(ticks), _TICKS[: _OFFSETS[done]])
        markers = r.all_markers()
        mt = np.concatenate([m[0] for m in markers])
        np.testing.assert_array_equal(mt, _MTICKS[: _MOFFSETS[done]])
        assert all((m[1] == 1).all() for m in markers)
        np.testing.assert_array_equal(r.device_start_ticks, np.arange(done))
        np.testing.assert_array_equal(r.pixel_ticks(done - 1), race_pixel_ticks(done - 1))
    assert (r.pixel_state == 1).all()
    return done


def test_reads_racing_a_fast_scan_writer_are_consistent_prefixes(tmp_path):
    path = tmp_path / "race.zarr"
    proc = start_writer("scanrace", str(path), str(NX), str(NY))
    failures: list[str] = []
    n_reads, prev, seen = 0, 0, set()
    try:
        assert proc.stdout.readline().strip() == "started", proc.stderr.read()
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            try:
                r = open_scan(path)
            except StorageError as exc:
                failures.append(str(exc))
                continue
            finally:
                n_reads += 1
            prev = _check_read(r, prev)
            seen.add(prev)
            if r.complete or (n_reads >= ENOUGH_READS and len(seen) >= 10):
                break
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(timeout=10)
        proc.stdout.close()
        proc.stderr.close()
    assert not failures, f"{len(failures)} of {n_reads} reads failed, first: {failures[0]}"
    # the reader really raced a growing store: with the old per-key commit 17 of 106 reads
    # failed (16 %); 25 clean reads would happen by chance with probability 0.84**25 < 0.013
    # (the test's power; a loaded 2-core machine managed 49 reads in its 10 s once), the
    # ENOUGH_READS it stops at with 0.84**50 < 2e-4 (~3 s here, of 142 reads in 10 s)
    assert n_reads >= 25 and len(seen) >= 10, (n_reads, len(seen))


def _small_store(path, n_pixels: int = 20):
    with ScanWriter(path, n_pixels, 1, 4e-12, 1e-6, chunk_records=64, pixel_chunk=8) as w:
        for i in range(n_pixels):
            w.write_pixel(i, race_pixel_ticks(i))
    return path


def test_a_store_with_altered_offsets_is_still_reported_damaged(tmp_path):
    path = _small_store(tmp_path / "bad.zarr")
    r = open_scan(path)
    assert r.pixels_done == 20
    import zarr

    arr = zarr.open_array(store=zarr.storage.LocalStore(path / "offsets"), mode="r+")
    arr[5] = arr[5] + 1  # a pixel boundary moved: counts no longer match
    with pytest.raises(StorageError, match="damaged") as info:
        open_scan(path)
    assert "\n" not in str(info.value)


def test_a_store_with_truncated_offsets_is_still_reported_damaged(tmp_path):
    path = _small_store(tmp_path / "cut.zarr")
    (path / "offsets" / "c" / "1").unlink()  # rows 8..15 gone
    with pytest.raises(StorageError, match="damaged|missing") as info:
        open_scan(path)
    assert "\n" not in str(info.value)


def test_reads_racing_an_acquisition_writer_are_consistent(tmp_path):
    """Same race for acquisition stores: records, markers and exposure of one commit."""
    path = tmp_path / "acq.zarr"
    block = 200
    proc = start_writer("acquisition", str(path), "-1", str(block), "256")
    failures: list[str] = []
    n_reads, prev = 0, 0
    try:
        assert proc.stdout.readline().strip() == "started", proc.stderr.read()
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:
            n_reads += 1
            try:
                r = open_acquisition(path)
            except StorageError as exc:
                failures.append(str(exc))
                continue
            n = r.n_records
            assert n >= prev
            prev = n
            t = r.read_ticks()
            np.testing.assert_array_equal(t, expected_ticks(0, n))
            if n:
                # exposure is committed with the records: it covers the last one
                assert r.exposure_ticks == t[-1] + 1, (r.exposure_ticks, t[-1])
            # a marker at 5·a opens every 10th block (a = its first record); the commit
            # may fall between a block and its marker
            mt, mc = r.read_markers()
            blocks = -(-n // block)
            assert r.n_markers in (-(-blocks // 10) - 1, -(-blocks // 10)) or n == 0
            np.testing.assert_array_equal(mt, 5 * block * 10 * np.arange(r.n_markers))
            assert (mc == 1).all()
            if n_reads >= ENOUGH_READS and n > 0:
                break  # (~2.5 s here, of 110 reads in 5 s)
    finally:
        proc.kill()
        proc.wait(timeout=10)
        proc.stdout.close()
        proc.stderr.close()
    assert not failures, f"{len(failures)} of {n_reads} reads failed, first: {failures[0]}"
    assert n_reads >= 25 and prev > 0, (n_reads, prev)


def test_a_read_torn_by_a_commit_in_several_writes_is_read_again(tmp_path, monkeypatch):
    """A writer that commits key by key (fluxprobe before commit_attrs did) leaves, for a
    moment, ``pixels_done`` of the new commit beside ``n_ticks`` of the old one.  A reader
    that meets it while the writer finishes its commit reads the new commit instead."""
    import zarr

    from fluxprobe.storage.scan_reader import ScanReader

    path = _small_store(tmp_path / "torn.zarr")
    group = zarr.open_group(store=zarr.storage.LocalStore(path), mode="r+")
    good = int(group.attrs["n_ticks"])
    group.attrs["n_ticks"] = good - 1  # the first half of a commit
    calls = []
    load = ScanReader._load

    def racing_load(self):
        calls.append(1)
        try:
            return load(self)
        finally:
            if len(calls) == 1:  # the writer finishes its commit meanwhile
                group.attrs["n_ticks"] = good

    monkeypatch.setattr(ScanReader, "_load", racing_load)
    r = open_scan(path)
    assert len(calls) == 2 and r.pixels_done == 20
    for i, t in enumerate(r.all_ticks()):
        np.testing.assert_array_equal(t, race_pixel_ticks(i))


def test_overwrite_refuses_a_store_that_a_live_writer_holds(tmp_path):
    """``overwrite=True`` used to move a store aside under its live writer, which then went
    on writing into the new store at the same path: two writers in one store."""
    path = tmp_path / "held.zarr"
    proc = start_writer("scanrace", str(path), str(NX), str(NY))
    try:
        assert proc.stdout.readline().strip() == "started", proc.stderr.read()
        with pytest.raises(StorageError, match="another process is writing to it") as info:
            ScanWriter(path, 2, 2, 4e-12, 1e-6, overwrite=True)
        assert "\n" not in str(info.value)
        _check_read(open_scan(path), 0)  # still the live writer's store, untouched
        assert not list(tmp_path.glob(".held.zarr.*"))  # nothing left beside it
    finally:
        proc.kill()
        proc.wait(timeout=10)
        proc.stdout.close()
        proc.stderr.close()
    w = ScanWriter(path, 2, 1, 4e-12, 1e-6, overwrite=True)  # a dead writer's store: replaced
    w.close()
    assert open_scan(path).n_pixels == 2


def test_a_lock_won_on_a_file_unlinked_meanwhile_does_not_count(tmp_path, monkeypatch):
    """Writer A releases (unlinks the lock file, then closes it) just as B, which opened the
    old file, locks it, and C creates a new file and locks that: B must not hold the store
    beside C."""
    import fcntl

    from fluxprobe.storage import _zarrio

    tmp_path.joinpath("store").mkdir()
    real_flock = fcntl.flock
    c_lock = _zarrio.WriterLock(tmp_path / "store")
    state = {"first": True}

    def flock_after_a_release(fd, op):
        if state["first"]:
            state["first"] = False
            os.unlink(c_lock.path)  # A's release
            c_lock.acquire()  # C: a new lock file, locked
        return real_flock(fd, op)

    b_lock = _zarrio.WriterLock(tmp_path / "store")
    b_lock.path.touch()  # A's lock file, which B opens
    monkeypatch.setattr(fcntl, "flock", flock_after_a_release)
    with pytest.raises(StorageError, match="another process is writing to it"):
        b_lock.acquire()
    c_lock.release()
