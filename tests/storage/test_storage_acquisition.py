"""Acquisition stores: round trips, plain-zarr readability, validation, damage detection."""

from __future__ import annotations

import json
import os
import time

import numpy as np
import pytest
import zarr
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from storage_helpers import expected_channels, expected_ticks

from fluxprobe.errors import InputError, StorageError, StreamError
from fluxprobe.probing.stream import Stream
from fluxprobe.storage import AcquisitionWriter, open_acquisition


def _fill(path, n, *, chunk=1000, block=777, close=True, **kw):
    w = AcquisitionWriter(path, 4e-12, chunk_records=chunk, **kw)
    for a in range(0, n, block):
        b = min(a + block, n)
        w.append(expected_ticks(a, b), expected_channels(a, b))
    if close:
        w.close()
    return w


def test_round_trip_and_attributes(tmp_path):
    path = tmp_path / "run.zarr"
    md = {
        "device": {"model": "PicoHarp 300", "serial": "1013244", "sync_divider": 8},
        "dead_time_s": 95e-9,
        "scene": None,
        "operator": "ada",
    }
    w = AcquisitionWriter(path, 4e-12, metadata=md, chunk_records=1000)
    w.append(expected_ticks(0, 2500), expected_channels(0, 2500))
    w.append_markers([10, 4000], [1, 2])
    w.add_overflows(3)
    w.add_lost_records(7)
    w.record_event("usb_disconnect", {"block": 12})
    w.set_exposure(20_000)
    w.close()

    r = open_acquisition(path)
    assert r.complete
    assert r.n_records == 2500 and r.n_markers == 2
    np.testing.assert_array_equal(r.read_ticks(), expected_ticks(0, 2500))
    np.testing.assert_array_equal(r.read_channels(), expected_channels(0, 2500))
    np.testing.assert_array_equal(
        r.read_ticks(100, 2100, channel=1),
        expected_ticks(100, 2100)[expected_channels(100, 2100) == 1],
    )
    mt, mc = r.read_markers()
    assert mt.tolist() == [10, 4000] and mc.tolist() == [1, 2]
    a = r.attrs
    assert a["format"] == "fluxprobe-acquisition" and a["format_version"] == 1
    assert a["resolution_s"] == 4e-12 and a["resolution"] == "1/250000000000"
    assert a["device"] == md["device"] and a["dead_time_s"] == 95e-9 and a["scene"] is None
    assert a["operator"] == "ada" and a["n_overflows"] == 3 and a["n_lost_records"] == 7
    assert a["exposure_ticks"] == 20_000 and a["exposure_s"] == pytest.approx(8e-8)
    assert [e["kind"] for e in r.events] == ["usb_disconnect"]
    assert r.events[0]["detail"] == {"block": 12} and r.events[0]["utc"].endswith("Z")
    assert a["utc_start"] <= a["utc_end"]
    s = r.to_stream(channel=0)
    assert isinstance(s, Stream) and s.exposure_ticks == 20_000
    np.testing.assert_array_equal(s.ticks, expected_ticks(0, 2500)[::2])


def test_plain_zarr_and_dask_read_a_closed_store(tmp_path):
    path = tmp_path / "run.zarr"
    _fill(path, 5000)
    g = zarr.open_group(str(path), mode="r")
    assert g["ticks"].shape == (5000,)  # closed stores are trimmed to their data
    np.testing.assert_array_equal(g["ticks"][:], expected_ticks(0, 5000))
    assert g["ticks"].dtype == np.int64 and g["channels"].dtype == np.uint8
    da = pytest.importorskip("dask.array")
    d = da.from_zarr(str(path), component="ticks")
    assert int(d.sum().compute()) == int(expected_ticks(0, 5000).sum())
    meta = json.loads((path / "zarr.json").read_text())
    assert meta["attributes"]["n_records"] == 5000


def test_readers_trust_n_records_not_the_shape(tmp_path):
    path = tmp_path / "run.zarr"
    w = _fill(path, 2500, close=False)
    w.flush()
    g = zarr.open_group(str(path), mode="r")
    assert g["ticks"].shape[0] > 2500  # pre-sized while writing
    assert g.attrs["n_records"] == 2500 and g.attrs["complete"] is False
    r = open_acquisition(path)
    assert r.n_records == 2500 and not r.complete
    w.append(expected_ticks(2500, 2600))
    r.refresh()
    assert r.n_records == 2500  # nothing visible before the flush
    w.flush()
    assert r.refresh().n_records == 2600
    w.close()


def test_growth_beyond_initial_capacity(tmp_path):
    path = tmp_path / "run.zarr"
    n = 16 * 100 * 3 + 17  # initial capacity is 16 chunks
    _fill(path, n, chunk=100, block=1234)
    np.testing.assert_array_equal(open_acquisition(path).read_ticks(), expected_ticks(0, n))


def test_resume_in_process_and_reopen_closed(tmp_path):
    path = tmp_path / "run.zarr"
    _fill(path, 1500)
    w = AcquisitionWriter.resume(path)
    assert not open_acquisition(path).complete  # incomplete again while resumed
    w.append(expected_ticks(1500, 4000), expected_channels(1500, 4000))
    w.close()
    r = open_acquisition(path)
    assert r.complete and r.n_records == 4000
    np.testing.assert_array_equal(r.read_ticks(), expected_ticks(0, 4000))
    assert [e["kind"] for e in r.events] == ["resumed"]


def test_exception_in_context_marks_incomplete(tmp_path):
    path = tmp_path / "run.zarr"
    with pytest.raises(RuntimeError), AcquisitionWriter(path, 1e-12) as w:
        w.append([1, 2, 3])
        raise RuntimeError("usb gone")
    r = open_acquisition(path)
    assert not r.complete and r.n_records == 3
    assert r.events[-1]["kind"] == "writer_error" and "usb gone" in r.events[-1]["detail"]


def test_second_writer_is_refused(tmp_path):
    path = tmp_path / "run.zarr"
    w = AcquisitionWriter(path, 4e-12)
    with pytest.raises(StorageError, match="another process"):
        AcquisitionWriter.resume(path)
    w.close()
    AcquisitionWriter.resume(path).close()
    with pytest.raises(StorageError, match="already exists"):
        AcquisitionWriter(path, 4e-12)


@pytest.mark.parametrize(
    "ticks, channels, match",
    [
        ([3, 2], None, "not sorted"),
        ([-1, 2], None, "negative"),
        ([1.5], None, "integers"),
        ([[1, 2]], None, "1-D"),
        ([1, 2], [0, 255], "0..254"),
        ([1, 2], [0], "shape"),
    ],
)
def test_append_validation(tmp_path, ticks, channels, match):
    with AcquisitionWriter(tmp_path / "run.zarr", 4e-12) as w:
        with pytest.raises(InputError, match=match):
            w.append(np.asarray(ticks), channels)
        w.append([10, 20])
        with pytest.raises(StreamError, match="precedes"):
            w.append([15])
        with pytest.raises(InputError, match="does not cover"):
            w.set_exposure(5)


def test_bad_arguments(tmp_path):
    with pytest.raises(InputError):
        AcquisitionWriter(tmp_path / "a.zarr", -1.0)
    with pytest.raises(InputError, match="reserved"):
        AcquisitionWriter(tmp_path / "b.zarr", 1e-12, metadata={"n_records": 5})
    with pytest.raises(InputError, match="JSON"):
        AcquisitionWriter(tmp_path / "c.zarr", 1e-12, metadata={"x": object()})
    with pytest.raises(InputError, match="flush_interval_s"):
        AcquisitionWriter(tmp_path / "d.zarr", 1e-12, flush_interval_s=0)


def test_missing_chunk_is_reported(tmp_path):
    path = tmp_path / "run.zarr"
    _fill(path, 5000)
    os.remove(path / "ticks" / "c" / "2")
    with pytest.raises(StorageError) as exc:
        open_acquisition(path)
    msg = str(exc.value)
    assert str(path) in msg and "'ticks'" in msg and "chunk 2" in msg and "\n" not in msg


def test_chunk_deleted_under_an_open_reader_is_not_read_as_zeros(tmp_path):
    path = tmp_path / "run.zarr"
    _fill(path, 5000)
    r = open_acquisition(path)
    os.remove(path / "channels" / "c" / "4")
    with pytest.raises(StorageError, match=r"'channels' chunk 4"):
        r.read_channels()
    with pytest.raises(StorageError, match=r"'channels' chunk 4"):
        r.to_stream()


def test_corrupt_chunk_is_reported(tmp_path):
    path = tmp_path / "run.zarr"
    _fill(path, 5000)
    (path / "ticks" / "c" / "1").write_bytes(b"garbage" * 10)
    r = open_acquisition(path)
    with pytest.raises(StorageError, match=r"'ticks' rows 0\.\.4999 cannot be read"):
        r.read_ticks()


def test_not_an_acquisition_store(tmp_path):
    with pytest.raises(StorageError, match="does not exist"):
        open_acquisition(tmp_path / "nope.zarr")
    (tmp_path / "dir").mkdir()
    with pytest.raises(StorageError, match="not a Zarr v3 store"):
        open_acquisition(tmp_path / "dir")
    zarr.create_group(str(tmp_path / "other.zarr"), attributes={"format": "something"})
    with pytest.raises(StorageError, match="format is 'something'"):
        open_acquisition(tmp_path / "other.zarr")


def test_empty_store_and_stream_errors(tmp_path):
    path = tmp_path / "run.zarr"
    AcquisitionWriter(path, 4e-12).close()
    r = open_acquisition(path)
    assert r.n_records == 0 and r.read_ticks().size == 0
    with pytest.raises(StreamError, match="no photon records"):
        r.to_stream()
    _fill(tmp_path / "b.zarr", 100)
    with pytest.raises(StreamError, match="channels present: \\[0, 1\\]"):
        open_acquisition(tmp_path / "b.zarr").to_stream(channel=3)
    with pytest.raises(InputError, match="outside"):
        open_acquisition(tmp_path / "b.zarr").read_ticks(0, 101)


def test_iter_chunks_covers_everything(tmp_path):
    path = tmp_path / "run.zarr"
    _fill(path, 3456)
    r = open_acquisition(path)
    parts = list(r.iter_chunks())
    assert [p[0] for p in parts] == [0, 1000, 2000, 3000]
    np.testing.assert_array_equal(np.concatenate([p[1] for p in parts]), expected_ticks(0, 3456))


@settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    chunk=st.integers(1, 50),
    ops=st.lists(st.tuples(st.integers(0, 120), st.booleans()), min_size=1, max_size=25),
    reopen_at=st.integers(0, 25),
)
def test_any_append_and_flush_pattern_reads_back(tmp_path_factory, chunk, ops, reopen_at):
    """Property: whatever the block sizes, flush points and a resume, the data reads back."""
    path = tmp_path_factory.mktemp("prop") / "run.zarr"
    w = AcquisitionWriter(path, 1e-12, chunk_records=chunk, durable=False, flush_interval_s=60)
    n = 0
    for k, (size, flush) in enumerate(ops):
        w.append(expected_ticks(n, n + size), expected_channels(n, n + size))
        n += size
        if flush:
            w.flush()
            assert open_acquisition(path).n_records == n
        if k == reopen_at:
            w.close(complete=False)
            w = AcquisitionWriter.resume(path, flush_interval_s=60, durable=False)
    w.close()
    r = open_acquisition(path)
    assert r.complete and r.n_records == n
    np.testing.assert_array_equal(r.read_ticks(), expected_ticks(0, n))
    np.testing.assert_array_equal(r.read_channels(), expected_channels(0, n))


def test_background_flush_commits_without_being_asked(tmp_path):
    path = tmp_path / "run.zarr"
    w = AcquisitionWriter(path, 4e-12, flush_interval_s=0.05)
    w.append(expected_ticks(0, 1234))
    w.record_event("fifo_overrun", "lost 3 blocks")
    deadline = time.monotonic() + 10
    while open_acquisition(path).n_records < 1234:
        assert time.monotonic() < deadline, "background flush never happened"
        time.sleep(0.02)
    assert open_acquisition(path).events[0]["kind"] == "fifo_overrun"
    assert w.flush_stats[0] >= 1
    w.close()


def test_metadata_updates_and_event_cap(tmp_path):
    from fluxprobe.storage._writer import MAX_EVENTS

    path = tmp_path / "run.zarr"
    w = AcquisitionWriter(path, 4e-12, metadata={"device": {"bin": 1}})
    w.update_metadata(device={"bin": 2}, temperature_k=4.2)
    with pytest.raises(InputError, match="managed by the writer"):
        w.update_metadata(n_records=3)
    for k in range(MAX_EVENTS + 5):
        w.record_event("overflow_burst", k)
    w.close()
    a = open_acquisition(path).attrs
    assert a["device"] == {"bin": 2} and a["temperature_k"] == 4.2
    assert len(a["events"]) == MAX_EVENTS and a["n_events_dropped"] == 5
    with pytest.raises(StorageError, match="writer is closed"):
        w.append([1])
