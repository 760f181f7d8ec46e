"""storage.ingest: user files into acquisition stores, with the Stream checks, nothing left
behind on refusal.  Ground truth: the arrays written here and the real files' counts from
``/work/shared/data/real/README.md`` (two independent readers)."""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

from fluxprobe.errors import InputError, StreamError
from fluxprobe.storage import ingest, open_acquisition
from fluxprobe.storage.ingest import import_stream_file

REAL = Path("/work/shared/data/real")


@pytest.fixture
def small_blocks(monkeypatch):
    monkeypatch.setattr(ingest, "_BLOCK", 4)  # exercise the block boundaries


def test_npy_is_copied_exactly_in_blocks(tmp_path, small_blocks):
    ticks = np.cumsum(np.arange(1, 20, dtype=np.int64))  # 19 ticks: 5 blocks of 4
    np.save(tmp_path / "t.npy", ticks.astype(np.int32))  # any integer dtype
    r = import_stream_file(tmp_path / "t.npy", tmp_path / "s.zarr", resolution_s="1e-12")
    assert r.complete and r.resolution == Fraction(1, 10**12)
    assert np.array_equal(r.read_ticks(), ticks) and r.exposure_ticks == int(ticks[-1]) + 1
    s = import_stream_file(
        tmp_path / "t.npy", tmp_path / "w.zarr", resolution_s="1e-12", exposure_s=1e-9
    )
    assert s.exposure_ticks == 1000 and s.to_stream().exposure_s == 1e-9


@pytest.mark.parametrize(
    ("ticks", "match"),
    [
        ([0, 4, 8, 12, 11, 20], "tick 11 at index 4 follows 12"),  # across a block boundary
        ([0, 1, 2, 3, 4, -5], "negative tick -5 at index 5"),
        (np.array([1, 2**63 + 1], np.uint64), "index 1 exceeds the int64 range"),
        (np.zeros(0, np.int64), "stream is empty"),
        (np.zeros((2, 2), np.int64), "1-D array, got shape"),
        ([0.5, 1.0], "must be integers, got dtype float64"),
    ],
)
def test_bad_npy_ticks_are_refused_and_leave_nothing(tmp_path, small_blocks, ticks, match):
    np.save(tmp_path / "t.npy", np.asarray(ticks))
    with pytest.raises(StreamError, match=match):
        import_stream_file(tmp_path / "t.npy", tmp_path / "s.zarr", resolution_s=1e-12)
    assert not (tmp_path / "s.zarr").exists()


def test_exposure_must_cover_the_last_tick_and_npy_needs_a_resolution(tmp_path):
    np.save(tmp_path / "t.npy", np.array([0, 999], np.int64))
    with pytest.raises(
        StreamError, match=r"tick 999 lies beyond the exposure of 9.99e-10 s \(999 ticks\)"
    ):
        import_stream_file(
            tmp_path / "t.npy", tmp_path / "s.zarr", resolution_s=1e-12, exposure_s=0.999e-9
        )
    ok = import_stream_file(
        tmp_path / "t.npy", tmp_path / "ok.zarr", resolution_s=1e-12, exposure_s=1e-9
    )
    assert ok.exposure_ticks == 1000  # ceil(W/Q): 999 < 1000
    with pytest.raises(InputError, match="needs resolution_s"):
        import_stream_file(tmp_path / "t.npy", tmp_path / "s.zarr")
    with pytest.raises(InputError, match="resolution_s: not a number: 'fast'"):
        import_stream_file(tmp_path / "t.npy", tmp_path / "s.zarr", resolution_s="fast")
    (tmp_path / "p.npy").write_bytes(b"PK\x03\x04 a zip, not an array")
    with pytest.raises(InputError, match="not a .npy file"):
        import_stream_file(tmp_path / "p.npy", tmp_path / "s.zarr", resolution_s=1e-12)
    assert not (tmp_path / "s.zarr").exists()


def test_real_picoquant_files_keep_photons_channels_and_markers(tmp_path):
    r = import_stream_file(REAL / "microtime200_hh400_beads_t3_image.ptu", tmp_path / "b.zarr")
    assert r.n_records == 73_787 and r.n_markers == 100
    ch = r.read_channels()
    assert (ch == 0).sum() == 52_833 and (ch == 1).sum() == 20_954
    assert r.resolution == Fraction(16, 10**12) and r.attrs["source_file"]["mode"] == "T3"
    st = open_acquisition(tmp_path / "b.zarr").to_stream()
    assert st.n == 73_787
    with pytest.raises(InputError, match="records its resolution"):
        import_stream_file(REAL / "hydraharp_v20_t3.ptu", tmp_path / "h.zarr", resolution_s=1e-12)
    truncated = tmp_path / "cut.pt3"
    truncated.write_bytes((REAL / "picoharp300_single_emitter_trace1.pt3").read_bytes()[:50_000])
    with pytest.raises(InputError, match=r"^up/cut.pt3: file is truncated"):
        import_stream_file(truncated, tmp_path / "c.zarr", name="up/cut.pt3")
    assert not (tmp_path / "h.zarr").exists() and not (tmp_path / "c.zarr").exists()
