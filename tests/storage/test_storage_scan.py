"""Scan stores: pixel order, positions, per-pixel streams, validation, damage detection."""

from __future__ import annotations

import os

import numpy as np
import pytest
import zarr

from fluxprobe.errors import InputError, StorageError, StreamError
from fluxprobe.storage import ScanWriter, open_scan, scan_order


def _pixel_ticks(i: int) -> np.ndarray:
    return np.arange(i % 7, dtype=np.int64) * 60 + i


def test_scan_order_patterns():
    ix, iy = scan_order(3, 2, "raster")
    assert ix.tolist() == [0, 1, 2, 0, 1, 2] and iy.tolist() == [0, 0, 0, 1, 1, 1]
    ix, iy = scan_order(3, 2, "serpentine")
    assert ix.tolist() == [0, 1, 2, 2, 1, 0] and iy.tolist() == [0, 0, 0, 1, 1, 1]
    with pytest.raises(InputError, match="pattern"):
        scan_order(3, 2, "spiral")


@pytest.mark.parametrize("pattern", ["raster", "serpentine"])
def test_scan_round_trip(tmp_path, pattern):
    path = tmp_path / "scan.zarr"
    nx, ny = 7, 5
    w = ScanWriter(
        path,
        nx,
        ny,
        4e-12,
        2e-9,
        pattern=pattern,
        x_range=(-1.0, 1.0),
        y_range=(0.0, 2.0),
        metadata={"device": {"galvo": "sim"}},
        chunk_records=8,
        pixel_chunk=4,
    )
    for i in range(nx * ny):
        pos = (0.123, 0.456) if i == 3 else None
        w.write_pixel(i, _pixel_ticks(i), position=pos)
        if i == 10:
            w.flush()
            mid = open_scan(path)
            assert mid.pixels_done == 11 and not mid.complete
    w.close()
    r = open_scan(path)
    assert r.complete and r.pixels_done == nx * ny and r.pattern == pattern
    assert r.attrs["format"] == "fluxprobe-scan" and r.attrs["device"] == {"galvo": "sim"}
    assert r.counts.tolist() == [i % 7 for i in range(nx * ny)]
    assert r.offsets[0] == 0 and r.offsets[-1] == sum(i % 7 for i in range(nx * ny))
    assert (r.pixel_state == 1).all()
    for i in range(nx * ny):
        np.testing.assert_array_equal(r.pixel_ticks(i), _pixel_ticks(i))
    ix, iy = scan_order(nx, ny, pattern)
    expect = np.stack([np.linspace(-1, 1, nx)[ix], np.linspace(0, 2, ny)[iy]], axis=1)
    expect[3] = (0.123, 0.456)
    np.testing.assert_allclose(r.positions, expect)
    s = r.pixel_stream(6)
    assert s.exposure_ticks == 500 and s.resolution_s == 4e-12
    img = r.to_image(r.counts)
    assert img.shape == (ny, nx)
    assert img[iy[12], ix[12]] == 12 % 7
    assert r.pixel_xy(nx) == ((nx - 1, 1) if pattern == "serpentine" else (0, 1))
    # plain zarr sees the same layout
    g = zarr.open_group(str(path), mode="r")
    off = g["offsets"][:]
    np.testing.assert_array_equal(g["ticks"][off[9] : off[10]], _pixel_ticks(9))


def test_scan_validation(tmp_path):
    w = ScanWriter(tmp_path / "s.zarr", 2, 2, 1e-12, 1e-9)
    with pytest.raises(InputError, match="expected pixel 0, got 1"):
        w.write_pixel(1, [1])
    with pytest.raises(StreamError, match="beyond the dwell time"):
        w.write_pixel(0, [1000])
    with pytest.raises(StreamError, match="not sorted"):
        w.write_pixel(0, [5, 3])
    with pytest.raises(InputError, match="position"):
        w.write_pixel(0, [1], position=(1.0,))
    for i in range(4):
        w.write_pixel(i, [] if i == 2 else [i])
    with pytest.raises(InputError, match="already written"):
        w.write_pixel(4, [1])
    w.close()
    r = open_scan(tmp_path / "s.zarr")
    assert r.complete and r.counts.tolist() == [1, 1, 0, 1]
    with pytest.raises(StreamError, match="pixel 2 holds no photons"):
        r.pixel_stream(2)
    with pytest.raises(InputError, match="outside"):
        r.pixel_ticks(4)
    for bad in ({"nx": 0}, {"pattern": "spiral"}, {"dwell_time_s": -1.0}, {"x_range": (1,)}):
        kw = {"nx": 2, "ny": 2, "resolution_s": 1e-12, "dwell_time_s": 1e-9, **bad}
        with pytest.raises(InputError):
            ScanWriter(tmp_path / "bad.zarr", **kw)


def test_partial_scan_is_incomplete(tmp_path):
    path = tmp_path / "s.zarr"
    w = ScanWriter(path, 3, 3, 1e-12, 1e-9)
    for i in range(4):
        w.write_pixel(i, [i])
    w.close()
    r = open_scan(path)
    assert not r.complete and r.pixels_done == 4
    with pytest.raises(InputError, match="not acquired yet"):
        r.pixel_ticks(5)
    w = ScanWriter.resume(path)
    for i in range(4, 9):
        w.write_pixel(i, [i])
    w.close()
    assert open_scan(path).complete


def test_scan_missing_chunk(tmp_path):
    path = tmp_path / "s.zarr"
    w = ScanWriter(path, 4, 4, 1e-12, 1e-9, chunk_records=4, pixel_chunk=4)
    for i in range(16):
        w.write_pixel(i, np.arange(3) + i)
    w.close()
    os.remove(path / "counts" / "c" / "1")
    with pytest.raises(StorageError, match=r"'counts' chunk 1"):
        open_scan(path)
    os.remove(path / "ticks" / "c" / "3")
    with pytest.raises(StorageError, match=r"'ticks' chunk 3"):
        open_scan(path)
