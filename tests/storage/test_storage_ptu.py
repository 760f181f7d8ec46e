"""PicoQuant files: our decoders against ptufile, real files, export, damaged files."""

from __future__ import annotations

import logging
from fractions import Fraction

import numpy as np
import ptufile
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fluxprobe.errors import InputError, StorageError, StreamError
from fluxprobe.storage import ptu_to_stream, read_ptu, write_ptu
from fluxprobe.storage.ptu import sync_ticks
from fluxprobe.storage.ptu_header import TagType, encode_tags
from fluxprobe.storage.tttr_records import RECORD_TYPES, decode_records

REAL_PTU = ["hydraharp_v10_t3.ptu", "hydraharp_v20_t3.ptu", "microtime200_hh400_beads_t3_image.ptu"]
PT3 = "picoharp300_single_emitter_trace1.pt3"

# Photon counts per channel and marker counts from /work/shared/data/real/README.md
README_COUNTS = {
    "hydraharp_v10_t3.ptu": ({0: 48_001, 1: 46_559}, 0),
    "hydraharp_v20_t3.ptu": ({0: 45_012, 1: 32_871}, 0),
    "microtime200_hh400_beads_t3_image.ptu": ({0: 52_833, 1: 20_954}, 100),
    PT3: ({0: 1_803, 1: 106_015}, 0),  # README's ch1/ch2 (1-based PicoHarp T3 channels)
}


@pytest.fixture(autouse=True)
def _quiet_ptufile():
    logging.getLogger("ptufile").setLevel(logging.ERROR)


def _ptufile_records(path):
    with ptufile.PtuFile(path) as f:
        return f.decode_records(), f.tags


def _ptufile_ticks(rec, tags, data):
    """Reference photon ticks from ptufile's decoding, with Python-int arithmetic for T3."""
    ph = rec[rec["channel"] >= 0]
    if "dtime" not in rec.dtype.names:
        return ph["time"].astype(np.int64), ph["channel"]
    ratio = data.sync_period / data.resolution
    ticks = np.array(
        [
            (2 * int(n) * ratio.numerator + ratio.denominator) // (2 * ratio.denominator) + int(d)
            for n, d in zip(ph["time"], ph["dtime"], strict=True)
        ],
        dtype=np.int64,
    )
    order = np.argsort(ticks, kind="stable")
    return ticks[order], ph["channel"][order]


@pytest.mark.parametrize("name", REAL_PTU)
def test_real_ptu_matches_ptufile(real_dir, name):
    path = real_dir / name
    data = read_ptu(path)
    rec, tags = _ptufile_records(path)
    ref_ticks, ref_channels = _ptufile_ticks(rec, tags, data)
    np.testing.assert_array_equal(data.ticks, ref_ticks)
    np.testing.assert_array_equal(data.channels, ref_channels)
    counts, n_markers = README_COUNTS[name]
    assert {
        int(c): int(n) for c, n in zip(*np.unique(data.channels, return_counts=True), strict=True)
    } == counts
    mk = rec[rec["marker"] > 0]
    assert data.marker_ticks.size == n_markers == mk.size
    np.testing.assert_array_equal(data.marker_channels, mk["marker"])
    np.testing.assert_array_equal(
        data.marker_ticks,
        sync_ticks(mk["time"].astype(np.int64), data.sync_period / data.resolution),
    )
    assert data.mode == 3 and data.n_invalid == 0
    assert data.sync_period == Fraction(1, tags["TTResult_SyncRate"])
    # float32 hardware resolutions come out exact
    assert data.resolution == Fraction(str(float(f"{tags['MeasDesc_Resolution']:.6g}")))
    s = ptu_to_stream(path, channel=1)
    assert s.n == counts[1] and s.resolution == data.resolution
    # the time the measurement ran (test_storage_exposure.py checks it against ptufile)
    assert s.exposure_s == pytest.approx(tags["TTResult_StopAfter"] / 1000, rel=1e-9)


def test_hydraharp_v10_sync_period_is_a_whole_number_of_ticks(real_dir):
    data = read_ptu(real_dir / "hydraharp_v10_t3.ptu")
    assert data.sync_period / data.resolution == 3125  # 400 ns / 128 ps: exact ticks
    np.testing.assert_array_equal(data.ticks, data.nsync * 3125 + data.dtime)


def _wrap_as_ptu(
    path, records, rectype, *, resolution=4e-12, global_resolution=None, sync_rate=0, n_records=None
):
    mode = RECORD_TYPES[rectype][1]
    g = resolution if global_resolution is None else global_resolution
    tags = [
        ("Measurement_Mode", -1, TagType.Int8, mode),
        ("Measurement_SubMode", -1, TagType.Int8, 0),
        ("MeasDesc_Resolution", -1, TagType.Float8, resolution),
        ("MeasDesc_GlobalResolution", -1, TagType.Float8, g),
        ("MeasDesc_AcquisitionTime", -1, TagType.Int8, 1000),
        ("TTResult_SyncRate", -1, TagType.Int8, sync_rate),
        (
            "TTResult_NumberOfRecords",
            -1,
            TagType.Int8,
            len(records) if n_records is None else n_records,
        ),
        ("TTResultFormat_TTTRRecType", -1, TagType.Int8, rectype),
        ("TTResultFormat_BitsPerRecord", -1, TagType.Int8, 32),
    ]
    path.write_bytes(encode_tags(tags) + np.asarray(records, "<u4").tobytes())
    return path


def test_legacy_pt3_matches_ptufile_decoder(real_dir, tmp_path):
    """The PT3 records, re-wrapped in a PTU header, decode the same in ptufile."""
    data = read_ptu(real_dir / PT3)
    counts, _ = README_COUNTS[PT3]
    assert np.bincount(data.channels).tolist() == [counts[0], counts[1]]
    assert data.record_type == 0x00010303 and data.resolution == Fraction(4, 10**12)
    assert data.sync_period == Fraction(1, data.header["CntRate0"])
    assert data.header["Board_SyncDivider"] == 8 and data.exposure_s == 120.0
    raw = (real_dir / PT3).read_bytes()
    records = np.frombuffer(raw[len(raw) - 4 * data.header["Records"] :], "<u4")
    wrapped = _wrap_as_ptu(
        tmp_path / "pt3.ptu",
        records,
        0x00010303,
        resolution=float(data.resolution),
        global_resolution=1 / data.header["CntRate0"],
        sync_rate=data.header["CntRate0"],
    )
    rec, tags = _ptufile_records(wrapped)
    ref_ticks, ref_channels = _ptufile_ticks(rec, tags, data)
    np.testing.assert_array_equal(data.ticks, ref_ticks)
    np.testing.assert_array_equal(data.channels, ref_channels)
    np.testing.assert_array_equal(read_ptu(wrapped).ticks, data.ticks)


def _random_records(rectype, rng, n=3000):
    """Valid records of a type: photons, overflows (incl. multi-count) and markers."""
    kind = rng.choice(3, n, p=[0.8, 0.15, 0.05])
    if rectype == 0x00010203:
        t = rng.integers(0, 1 << 28, n)
        ch = rng.integers(0, 5, n)
        mk = rng.integers(1, 16, n)
        rec = np.where(kind == 0, (ch << 28) | t, 0)
        rec = np.where(kind == 1, (15 << 28) | (t & ~0xF), rec)
        rec = np.where(kind == 2, (15 << 28) | (t & ~0xF) | mk, rec)
    elif rectype == 0x00010303:
        ns = rng.integers(0, 1 << 16, n)
        dt = rng.integers(0, 1 << 12, n)
        ch = rng.integers(1, 5, n)
        mk = rng.integers(1, 16, n)
        rec = np.where(kind == 0, (ch << 28) | (dt << 16) | ns, 0)
        rec = np.where(kind == 1, (15 << 28) | ns, rec)
        rec = np.where(kind == 2, (15 << 28) | (mk << 16) | ns, rec)
    else:
        t3 = RECORD_TYPES[rectype][1] == 3
        low = rng.integers(0, 1 << 10, n) if t3 else rng.integers(0, 1 << 25, n)
        dt = rng.integers(0, 1 << 15, n) if t3 else 0
        ch = rng.integers(0, 8, n)
        mk = rng.integers(1, 16, n)
        count = rng.integers(0, 4, n)  # multi-count overflow (v2 semantics)
        body = (dt << 10) | low if t3 else low
        rec = np.where(kind == 0, (ch << 25) | body, 0)
        rec = np.where(kind == 1, (1 << 31) | (63 << 25) | count, rec)
        rec = np.where(kind == 2, (1 << 31) | (mk << 25) | body, rec)
    return rec.astype(np.uint32)


@pytest.mark.parametrize("rectype", sorted(RECORD_TYPES), ids=lambda r: f"0x{r:08x}")
def test_decoder_matches_ptufile_for_every_record_type(tmp_path, rectype):
    rng = np.random.default_rng(rectype & 0xFFFF)
    records = _random_records(rectype, rng)
    path = _wrap_as_ptu(
        tmp_path / "syn.ptu",
        records,
        rectype,
        sync_rate=10_000_000,
        resolution=1e-12,
        global_resolution=1e-7,
    )
    ref, _ = _ptufile_records(path)
    dec = decode_records(records, rectype)
    ph = ref["channel"] >= 0
    np.testing.assert_array_equal(dec.photon, ph)
    np.testing.assert_array_equal(dec.channel[ph], ref["channel"][ph])
    np.testing.assert_array_equal(dec.time[ph], ref["time"][ph].astype(np.int64))
    if dec.dtime is not None:
        np.testing.assert_array_equal(dec.dtime[ph], ref["dtime"][ph])
    mk = ref["marker"] > 0
    np.testing.assert_array_equal(dec.marker > 0, mk)
    np.testing.assert_array_equal(dec.marker[mk], ref["marker"][mk])
    np.testing.assert_array_equal(dec.time[mk], ref["time"][mk].astype(np.int64))
    assert dec.n_invalid == 0 and dec.n_overflows > 0


def test_hydraharp_t2_sync_events_become_marker_code_0(tmp_path):
    rec = np.array(
        [
            (0 << 31) | (1 << 25) | 10,  # photon ch1 at 10
            (1 << 31) | (0 << 25) | 20,  # sync at 20
            (1 << 31) | (63 << 25) | 2,  # 2 overflows (v2)
            (1 << 31) | (4 << 25) | 5,  # marker 4 at 2·2^25 + 5
            (0 << 31) | (0 << 25) | 7,
        ],
        np.uint32,
    )
    path = _wrap_as_ptu(tmp_path / "t2.ptu", rec, 0x01010204, resolution=1e-12)
    d = read_ptu(path)
    assert d.ticks.tolist() == [10, 2 * 33554432 + 7] and d.channels.tolist() == [1, 0]
    assert d.marker_ticks.tolist() == [20, 2 * 33554432 + 5]
    assert d.marker_channels.tolist() == [0, 4]
    assert d.mode == 2 and d.resolution == Fraction(1, 10**12) and d.n_overflows == 1


def test_t3_photons_out_of_order_are_sorted_stably(tmp_path):
    # HydraHarp v2 T3, P/R = 10: dtime 25 at sync 0 comes after dtime 3 at sync 1
    def rec(ch, dt, ns):
        return (ch << 25) | (dt << 10) | ns

    records = np.array([rec(0, 25, 0), rec(1, 3, 1), rec(0, 5, 1), rec(1, 15, 1)], np.uint32)
    path = _wrap_as_ptu(
        tmp_path / "t3.ptu",
        records,
        0x01010304,
        resolution=1e-9,
        global_resolution=1e-8,
        sync_rate=100_000_000,
    )
    d = read_ptu(path)
    assert d.ticks.tolist() == [13, 15, 25, 25] and d.channels.tolist() == [1, 0, 0, 1]
    assert d.nsync.tolist() == [1, 1, 0, 1] and d.dtime.tolist() == [3, 5, 25, 15]


@settings(max_examples=200, deadline=None)
@given(
    nsync=st.lists(st.integers(0, 2**40), min_size=1, max_size=20),
    num=st.integers(1, 10**12),
    den=st.integers(1, 10**10),
)
def test_sync_ticks_is_exact_rounding(nsync, num, den):
    ratio = Fraction(num, den)
    if max(nsync) * (ratio.numerator // ratio.denominator + 1) >= 2**62:
        return
    got = sync_ticks(np.array(nsync, np.int64), ratio)
    want = [(2 * n * ratio.numerator + ratio.denominator) // (2 * ratio.denominator) for n in nsync]
    assert got.tolist() == want


def test_export_reads_back_identically_in_ptufile(tmp_path):
    rng = np.random.default_rng(7)
    ticks = np.cumsum(rng.integers(0, 3 * 10**8, 30_000))
    ticks[20_000:] += 5 * 10**11  # a gap of ~2400 wraps
    ticks[100:110] = ticks[100]  # equal ticks
    channels = rng.integers(0, 2, ticks.size)
    mt = np.sort(rng.integers(0, ticks[-1], 20))
    path = write_ptu(
        tmp_path / "out.ptu",
        ticks,
        4e-12,
        channels=channels,
        marker_ticks=mt,
        marker_channels=np.full(20, 4),
        sync_rate_hz=80_000_000,
        comment="fluxprobe export test",
    )
    with ptufile.PtuFile(path) as f:
        assert f.record_type == ptufile.PtuRecordType.PicoHarpT2
        assert f.global_resolution == 4e-12 and f.tags["Measurement_Mode"] == 2
        assert f.number_photons == ticks.size and f.number_markers == 20
        assert f.tags["File_Comment"] == "fluxprobe export test"
        assert f.syncrate == 80_000_000
        rec = f.decode_records()
    ph = rec[rec["channel"] >= 0]
    np.testing.assert_array_equal(ph["time"].astype(np.int64), ticks)
    np.testing.assert_array_equal(ph["channel"], channels)
    mk = rec[rec["marker"] > 0]
    assert (mk["marker"] == 4).all()
    assert np.abs(mk["time"].astype(np.int64) - mt).max() <= 15  # low 4 bits hold the mask
    back = read_ptu(path)
    np.testing.assert_array_equal(back.ticks, ticks)
    np.testing.assert_array_equal(back.channels, channels)
    assert back.n_overflows == int(ticks[-1]) // 210698240


def test_export_validation(tmp_path):
    with pytest.raises(StreamError):
        write_ptu(tmp_path / "a.ptu", [3, 2])
    with pytest.raises(InputError, match="0..4"):
        write_ptu(tmp_path / "a.ptu", [1, 2], channels=[0, 9])
    with pytest.raises(InputError, match="1..15"):
        write_ptu(tmp_path / "a.ptu", [1, 2], marker_ticks=[1], marker_channels=[0])
    write_ptu(tmp_path / "a.ptu", [1, 2])
    with pytest.raises(StorageError, match="already exists"):
        write_ptu(tmp_path / "a.ptu", [1, 2])


def _one_line(exc) -> str:
    msg = str(exc.value)
    assert "\n" not in msg
    return msg


def test_truncated_ptu(real_dir, tmp_path):
    raw = (real_dir / "hydraharp_v20_t3.ptu").read_bytes()
    cut = tmp_path / "cut.ptu"
    cut.write_bytes(raw[: len(raw) - 4001])
    with pytest.raises(StorageError) as exc:
        read_ptu(cut)
    msg = _one_line(exc)
    assert str(cut) in msg and "truncated" in msg
    part = read_ptu(cut, allow_truncated=True)
    full = read_ptu(real_dir / "hydraharp_v20_t3.ptu")
    assert 0 < part.ticks.size < full.ticks.size
    np.testing.assert_array_equal(part.ticks, full.ticks[: part.ticks.size])
    head = tmp_path / "head.ptu"
    head.write_bytes(raw[:300])
    with pytest.raises(StorageError, match="header is truncated"):
        read_ptu(head)


def test_corrupt_files(tmp_path, real_dir):
    cases = {
        "empty.ptu": b"",
        "text.ptu": b"hello, this is not a PTU file at all" * 10,
        "badtag.ptu": b"PQTTTR\x00\x001.0.00\x00\x00" + b"X" * 32 + b"\xff" * 16,
        "hugestr.ptu": encode_tags([]).replace(b"Header_End", b"Header_Xnd")[:16]
        + b"File_Comment".ljust(32, b"\x00")
        + b"\xff\xff\xff\xff"
        + (0x4001FFFF).to_bytes(4, "little")
        + (10**9).to_bytes(8, "little"),
    }
    for name, blob in cases.items():
        p = tmp_path / name
        p.write_bytes(blob)
        with pytest.raises(StorageError) as exc:
            read_ptu(p)
        assert str(p) in _one_line(exc)
    hist = _wrap_as_ptu(tmp_path / "hist.ptu", [], 0x00010203)
    hist.write_bytes(
        hist.read_bytes().replace(
            (0x00010203).to_bytes(8, "little"), (0x00000000).to_bytes(8, "little")
        )
    )
    with pytest.raises(StorageError, match="record type 0x00000000"):
        read_ptu(hist)
    raw = bytearray((real_dir / PT3).read_bytes())
    off = 16 + 6 + 18 + 12 + 18 + 2 + 256 + 12  # NumberOfBoards
    raw[off : off + 4] = (99).to_bytes(4, "little")
    bad = tmp_path / "boards.pt3"
    bad.write_bytes(bytes(raw))
    with pytest.raises(StorageError, match="NumberOfBoards = 99"):
        read_ptu(bad)
    bad.write_bytes(bytes(raw[:400]))
    with pytest.raises(StorageError, match="header is truncated"):
        read_ptu(bad)
    with pytest.raises(StorageError, match="no such file"):
        read_ptu(tmp_path / "missing.ptu")


def test_channel_selection_errors(real_dir):
    with pytest.raises(StreamError, match=r"channels present: \[0, 1\]"):
        read_ptu(real_dir / "hydraharp_v10_t3.ptu", channel=5)
    d = read_ptu(real_dir / "hydraharp_v10_t3.ptu", channel=1)
    assert (d.channels == 1).all() and d.ticks.size == 46_559


@pytest.mark.parametrize("rectype", sorted(RECORD_TYPES), ids=lambda r: f"0x{r:08x}")
def test_block_decoding_carries_the_overflow_correction(rectype):
    records = _random_records(rectype, np.random.default_rng(rectype >> 8), n=5000)
    whole = decode_records(records, rectype)
    carry, times = 0, []
    for cut in np.split(records, [7, 1000, 1001, 4000]):
        part = decode_records(cut, rectype, overflow_start=carry)
        carry = part.overflow_end
        times.append(part.time)
    np.testing.assert_array_equal(np.concatenate(times)[whole.photon], whole.time[whole.photon])
    assert carry == whole.overflow_end


def test_read_ptu_in_small_blocks_equals_one_block(real_dir, monkeypatch):
    import fluxprobe.storage.ptu as ptu_module

    path = real_dir / "microtime200_hh400_beads_t3_image.ptu"
    whole = read_ptu(path)
    monkeypatch.setattr(ptu_module, "_BLOCK", 1000)
    blocks = read_ptu(path)
    np.testing.assert_array_equal(blocks.ticks, whole.ticks)
    np.testing.assert_array_equal(blocks.marker_ticks, whole.marker_ticks)
    assert blocks.n_overflows == whole.n_overflows


def test_legacy_pt2_reads_like_ptufile(real_dir, tmp_path):
    """A PT2 file: the real PT3 header switched to T2 mode, holding PicoHarp T2 records."""
    raw = (real_dir / PT3).read_bytes()
    n_pt3 = read_ptu(real_dir / PT3).header["Records"]
    header = bytearray(raw[: len(raw) - 4 * n_pt3])
    records = _random_records(0x00010203, np.random.default_rng(2), n=4000)
    header[348:352] = (2).to_bytes(4, "little")  # MeasurementMode
    header[-8:-4] = len(records).to_bytes(4, "little")  # Records (ImgHdrSize is 0)
    pt2 = tmp_path / "synthetic.pt2"
    pt2.write_bytes(bytes(header) + records.astype("<u4").tobytes())
    data = read_ptu(pt2)
    assert data.mode == 2 and data.record_type == 0x00010203
    assert data.resolution == Fraction(4, 10**12)
    wrapped = _wrap_as_ptu(tmp_path / "pt2.ptu", records, 0x00010203)
    rec, _ = _ptufile_records(wrapped)
    ph = rec[rec["channel"] >= 0]
    order = np.argsort(ph["time"], kind="stable")
    np.testing.assert_array_equal(data.ticks, ph["time"][order].astype(np.int64))
    np.testing.assert_array_equal(data.channels, ph["channel"][order])
    mk = rec[rec["marker"] > 0]
    morder = np.argsort(mk["time"], kind="stable")
    np.testing.assert_array_equal(data.marker_ticks, mk["time"][morder].astype(np.int64))
    np.testing.assert_array_equal(data.marker_channels, mk["marker"][morder])


def test_time_order_check_keeps_picoharp_t2_markers_quiet(tmp_path, caplog):
    """PicoHarp T2 markers carry their bits in the low 4 bits of the time tag, so a marker
    3 ticks after a photon can read up to 15 ticks before it: not a damaged record.  A
    photon record really moved back in time is (one warning, events sorted)."""
    photons = np.arange(1, 401, dtype=np.int64) * 1000 + 12  # low bits 12
    recs = []
    for t in photons:
        recs.append((1 << 28) | int(t))  # channel 1
        recs.append((15 << 28) | ((int(t) + 3) & ~0xF) | 1)  # marker bit 1: reads t - 11
    path = _wrap_as_ptu(tmp_path / "m.ptu", np.array(recs, np.uint32), 0x00010203)
    with caplog.at_level(logging.WARNING, logger="fluxprobe"):
        data = read_ptu(path)
    assert data.marker_ticks.size == 400 and data.ticks.size == 400
    assert not [r for r in caplog.records if "back in time" in r.getMessage()]
    recs[20] = (1 << 28) | 5  # photon 10 now at tick 5
    path = _wrap_as_ptu(tmp_path / "b.ptu", np.array(recs, np.uint32), 0x00010203)
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="fluxprobe"):
        back = read_ptu(path)
    msgs = [r.getMessage() for r in caplog.records if "back in time" in r.getMessage()]
    assert len(msgs) == 1 and ": 1 records go back in time" in msgs[0], msgs
    assert (np.diff(back.ticks) >= 0).all() and back.ticks[0] == 5
