"""The measured exposure of PicoQuant files: stop tag vs records, against ptufile.

Ground truth: ptufile's ``acquisition_time`` (the time of the last record, an independent
reader), the README's durations, and hand-encoded records whose times we chose.
"""

from __future__ import annotations

import logging
from fractions import Fraction

import numpy as np
import ptufile
import pytest

from fluxprobe.storage import read_ptu
from fluxprobe.storage.exposure import measured_exposure
from fluxprobe.storage.ptu_header import TagType, encode_tags
from fluxprobe.storage.tttr_records import RECORD_TYPES

REAL = {  # name: (TTResult_StopAfter / StopAfter in s, README duration in s)
    "hydraharp_v10_t3.ptu": (Fraction(30), 30.0),
    "hydraharp_v20_t3.ptu": (Fraction(10), 10.0),
    "microtime200_hh400_beads_t3_image.ptu": (Fraction(10559, 1000), 10.56),
    "picoharp300_single_emitter_trace1.pt3": (Fraction(120), 120.0),
}


@pytest.fixture(autouse=True)
def _quiet_ptufile():
    logging.getLogger("ptufile").setLevel(logging.ERROR)


def _ptufile_end(path, data) -> Fraction:
    """ptufile's acquisition time (last record's global time) as an exact Fraction."""
    with ptufile.PtuFile(path) as f:
        n = int(f._info.acquisition_time)
    return n * (data.sync_period if data.mode == 3 else data.resolution)


def _as_ptu(path, records, rectype, *, stop_ms=None, acq_ms=None, res=1e-12, glob=1e-7, rate=0):
    tags = [
        ("Measurement_Mode", -1, TagType.Int8, RECORD_TYPES[rectype][1]),
        ("Measurement_SubMode", -1, TagType.Int8, 0),
        ("MeasDesc_Resolution", -1, TagType.Float8, res),
        ("MeasDesc_GlobalResolution", -1, TagType.Float8, glob),
        ("TTResult_SyncRate", -1, TagType.Int8, rate),
        ("TTResult_NumberOfRecords", -1, TagType.Int8, len(records)),
        ("TTResultFormat_TTTRRecType", -1, TagType.Int8, rectype),
        ("TTResultFormat_BitsPerRecord", -1, TagType.Int8, 32),
    ]
    if acq_ms is not None:
        tags.append(("MeasDesc_AcquisitionTime", -1, TagType.Int8, acq_ms))
    if stop_ms is not None:
        tags.append(("TTResult_StopAfter", -1, TagType.Int8, stop_ms))
    path.write_bytes(encode_tags(tags) + np.asarray(records, "<u4").tobytes())
    return path


def _encode(rectype: int, times, channels) -> np.ndarray:
    """Records of one type for ascending event times (T2: time tags; T3: sync counts, with
    dtime = channel + 1), overflow records inserted as the format wants them."""
    t3 = RECORD_TYPES[rectype][1] == 3
    if rectype == 0x00010203:
        wrap, ovf = 210698240, lambda n: [15 << 28] * n
        rec = lambda t, c: (c << 28) | t  # noqa: E731
    elif rectype == 0x00010303:
        wrap, ovf = 65536, lambda n: [15 << 28] * n
        rec = lambda t, c: ((c + 1) << 28) | ((c + 1) << 16) | t  # noqa: E731
    else:
        v1 = (rectype >> 24) == 0 and (rectype & 0xFF) == 0x04
        wrap = 1024 if t3 else (33552000 if v1 else 33554432)
        if v1:
            ovf = lambda n: [(1 << 31) | (63 << 25)] * n  # noqa: E731
        else:
            ovf = lambda n: [(1 << 31) | (63 << 25) | n] if n else []  # noqa: E731
        if t3:
            rec = lambda t, c: (c << 25) | ((c + 1) << 10) | t  # noqa: E731
        else:
            rec = lambda t, c: (c << 25) | t  # noqa: E731
    out, done = [], 0
    for t, c in zip(times, channels, strict=True):
        w, low = divmod(int(t), wrap)
        out += ovf(w - done)
        done = w
        out.append(rec(low, int(c)))
    return np.array(out, np.uint32)


@pytest.mark.parametrize("name", sorted(REAL))
def test_real_file_exposure_is_the_stop_tag_and_covers_the_records(real_dir, tmp_path, name):
    path = real_dir / name
    data = read_ptu(path)
    stop, duration = REAL[name]
    assert data.exposure_source == "TTResult_StopAfter"
    assert data.exposure_ticks * data.resolution == stop  # whole ticks: Q divides 1 ms
    assert data.exposure_s == pytest.approx(duration, rel=1e-3)
    if name.endswith(".pt3"):  # ptufile reads PTU only: the same records in a PTU header
        raw = path.read_bytes()
        recs = np.frombuffer(raw[len(raw) - 4 * data.header["Records"] :], "<u4")
        rate = data.header["CntRate0"]
        path = _as_ptu(
            tmp_path / "pt3.ptu", recs, 0x00010303, res=float(data.resolution), glob=1 / rate,
            rate=rate,
        )  # fmt: skip
    ref = _ptufile_end(path, data)
    end = data.record_end_ticks * data.resolution
    # ptufile gives the last event's sync; ours adds its start-stop time and one tick
    assert 0 <= end - ref <= data.sync_period + data.resolution
    assert end <= stop + Fraction(1, 1000)


def test_beads_stopped_early_warns(real_dir, caplog):
    with caplog.at_level(logging.WARNING, logger="fluxprobe"):
        data = read_ptu(real_dir / "microtime200_hh400_beads_t3_image.ptu")
    assert data.header["MeasDesc_AcquisitionTime"] == 21000 and data.exposure_s == 10.559
    msgs = [r.getMessage() for r in caplog.records if r.name.startswith("fluxprobe")]
    assert len(msgs) == 1 and "set to 21 s" in msgs[0] and "stopped after 10.559 s" in msgs[0]


@pytest.mark.parametrize("rectype", sorted(RECORD_TYPES), ids=lambda r: f"0x{r:08x}")
def test_every_record_type_exposure_against_ptufile(tmp_path, rectype, caplog):
    t3 = RECORD_TYPES[rectype][1] == 3
    rng = np.random.default_rng(rectype & 0xFFFF)
    gaps = rng.integers(1, 40_000 if t3 else 10**8, 400)  # spans many wraps of every format
    times = np.cumsum(gaps)
    chans = rng.integers(0, 2, times.size)
    recs = _encode(rectype, times, chans)
    # sync period 100 ns, R = 1 ps (T3); T2 ticks of 1 ps
    unit = Fraction(1, 10**7) if t3 else Fraction(1, 10**12)
    last_dtime = int(chans[-1]) + 1 if t3 else 0
    last_s = int(times[-1]) * unit + Fraction(last_dtime + 1, 10**12)
    stop_ms = int(np.ceil(float(last_s) * 1000))
    kw = {"res": 1e-12, "glob": 1e-7 if t3 else 1e-12, "rate": 10_000_000 if t3 else 0}
    good = read_ptu(_as_ptu(tmp_path / "a.ptu", recs, rectype, stop_ms=stop_ms, **kw))
    ref = _ptufile_end(tmp_path / "a.ptu", good)
    assert ref == int(times[-1]) * unit  # ptufile reads the last event where we wrote it
    end = good.record_end_ticks * good.resolution
    assert end == last_s  # the last event's tick + 1
    assert good.exposure_source == "TTResult_StopAfter"
    assert good.exposure_ticks * good.resolution == Fraction(stop_ms, 1000)
    with caplog.at_level(logging.WARNING, logger="fluxprobe"):
        none = read_ptu(_as_ptu(tmp_path / "b.ptu", recs, rectype, **kw))
        early = read_ptu(_as_ptu(tmp_path / "c.ptu", recs, rectype, stop_ms=stop_ms // 2, **kw))
    assert none.exposure_source == early.exposure_source == "last record"
    assert none.exposure_ticks == early.exposure_ticks == good.record_end_ticks
    msgs = [r.getMessage() for r in caplog.records if r.name.startswith("fluxprobe")]
    assert len(msgs) == 2 and "no usable TTResult_StopAfter" in msgs[0]
    assert "disagrees with the records" in msgs[1]


def test_rule_silence_after_the_records():
    q = Fraction(1, 10**12)
    end = 10**12  # 1 s of records, 1000 events: mean interval 1 ms
    kw = {"resolution": q, "record_end_ticks": end, "last_photon_tick": end - 1, "n_events": 1000}
    # 1 ms rounding + 30 mean intervals = 31 ms of silence allowed after the last record
    ok = measured_exposure("f", stop_after_ms=1030, **kw)
    assert (ok.source, ok.ticks) == ("TTResult_StopAfter", 1030 * 10**9)
    bad = measured_exposure("f", stop_after_ms=1032, acquisition_ms=1000, **kw)
    assert (bad.source, bad.ticks) == ("MeasDesc_AcquisitionTime", end)
    before = measured_exposure("f", stop_after_ms=998, **kw)  # records 2 ms after the stop
    assert (before.source, before.ticks) == ("last record", end)
    rounding = measured_exposure("f", stop_after_ms=1000, **{**kw, "last_photon_tick": end + 5})
    assert rounding.source == "TTResult_StopAfter" and rounding.ticks == end + 6  # covers it


def test_legacy_pt2_exposure_against_ptufile(real_dir, tmp_path):
    """A PT2 file (the real PT3 header switched to T2: StopAfter 120 s) of PicoHarp T2
    records ending just before 120 s; ptufile reads the same records in a PTU header."""
    pt3 = "picoharp300_single_emitter_trace1.pt3"
    raw = (real_dir / pt3).read_bytes()
    header = bytearray(raw[: len(raw) - 4 * read_ptu(real_dir / pt3).header["Records"]])
    rng = np.random.default_rng(3)
    times = np.sort(rng.integers(0, 3 * 10**13, 400))  # 4 ps ticks: up to 120 s
    recs = _encode(0x00010203, times, rng.integers(0, 2, times.size))
    header[348:352] = (2).to_bytes(4, "little")  # MeasurementMode
    header[-8:-4] = len(recs).to_bytes(4, "little")  # Records (ImgHdrSize is 0)
    pt2 = tmp_path / "synthetic.pt2"
    pt2.write_bytes(bytes(header) + recs.astype("<u4").tobytes())
    data = read_ptu(pt2)
    assert data.mode == 2 and data.header["StopAfter"] == 120_000
    assert data.exposure_source == "TTResult_StopAfter"
    assert data.exposure_ticks * data.resolution == 120
    wrapped = _as_ptu(
        tmp_path / "pt2.ptu", recs, 0x00010203, stop_ms=120_000, res=4e-12, glob=4e-12
    )
    assert _ptufile_end(wrapped, data) == int(times[-1]) * data.resolution
    assert data.record_end_ticks == int(times[-1]) + 1 == read_ptu(wrapped).record_end_ticks
