"""PicoHarp 300 T2 marker records: our encoder's stream, checked by ptufile.

A marker-timed scan's record stream (photons on inputs 0 and 1, the galvo controller's
pixel markers on M4 with line markers on M2 at the first pixel of a row, a chopper on
M1), encoded interval by interval as the simulated PicoHarp streams it, is exported with
``write_ptu``; ptufile (PicoQuant's format, independently decoded) must read back the
same records and the same markers: channel 0xF, lines in the low 4 bits of the time tag,
overflow when those bits are 0.  Expected values are Python integers.
"""

from __future__ import annotations

import logging

import numpy as np
import ptufile
import pytest

from fluxprobe.drivers import picoharp_protocol as php
from fluxprobe.storage import read_ptu, write_ptu

WRAP = 210698240
PIXEL, LINE, CHOPPER = 8, 2, 1  # M4, M2, M1


@pytest.fixture(autouse=True)
def _quiet_ptufile():
    logging.getLogger("ptufile").setLevel(logging.ERROR)


def scan_stream(seed: int = 3):
    """Photons and markers of a 4x3 marker-timed scan, 5 ms pixels, 1 ms moves."""
    rng = np.random.default_rng(seed)
    dwell, move, nx, ny = 1_250_000_000, 250_000_000, 4, 3  # ticks of 4 ps
    starts = [k * (dwell + move) + int(rng.integers(0, 1000)) for k in range(nx * ny)]
    mt = [s for s in starts]
    mb = [PIXEL | (LINE if k % nx == 0 else 0) for k in range(nx * ny)]
    end = starts[-1] + dwell
    chop = sorted(int(v) for v in rng.integers(0, end, 40))
    mt, mb = mt + chop, mb + [CHOPPER] * len(chop)
    order = np.argsort(mt, kind="stable")
    mt, mb = np.array(mt, np.int64)[order], np.array(mb, np.uint8)[order]
    ticks = np.sort(rng.integers(0, end, 20_000)).astype(np.int64)
    chans = rng.integers(0, 2, ticks.size).astype(np.uint8)
    return ticks, chans, mt, mb, end, starts


def device_records(ticks, chans, mt, mb, end, chunk: int) -> np.ndarray:
    """The records as the simulated PicoHarp produces them: interval after interval."""
    enc, out = php.T2Encoder(), []
    for a in range(0, end + 1, chunk):
        b = min(a + chunk, end + 1)
        p = (ticks >= a) & (ticks < b)
        m = (mt >= a) & (mt < b)
        out.append(enc.encode(ticks[p], chans[p], b, mt[m], mb[m]))
    return np.concatenate(out)


def test_marker_records_by_hand() -> None:
    # channel 0xF, time tag with its low 4 bits replaced by the lines; 0 lines = overflow
    assert php.encode_marker(0x0ABCDE7, PIXEL | LINE) == 0xF0ABCDEA
    dec = php.T2Decoder().decode(np.array([0xF0ABCDEA, 0xF0000000, 0x10000005], np.uint32))
    assert dec.marker_ticks.tolist() == [0x0ABCDE0] and dec.marker_bits.tolist() == [10]
    assert dec.ticks.tolist() == [WRAP + 5] and dec.n_overflows == 1
    assert dec.time_reached == WRAP + 5


@pytest.mark.parametrize("chunk", [7_000_003, 300_000_001])
def test_scan_stream_written_by_our_encoder_reads_back_in_ptufile(tmp_path, chunk) -> None:
    ticks, chans, mt, mb, end, starts = scan_stream()
    words = device_records(ticks, chans, mt, mb, end, chunk)
    path = write_ptu(
        tmp_path / "scan.ptu", ticks, 4e-12, channels=chans, marker_ticks=mt, marker_channels=mb
    )
    with ptufile.PtuFile(path) as f:
        assert f.record_type == ptufile.PtuRecordType.PicoHarpT2
        raw = np.asarray(f.read_records(), np.uint32)
        rec = f.decode_records()
        assert f.number_markers == mt.size and f.number_photons == ticks.size
    # the exported file is the device's stream, record for record
    np.testing.assert_array_equal(raw, words)
    # ptufile's markers: lines, and the raw time tag (its low 4 bits are the lines)
    mk = rec[rec["marker"] > 0]
    assert mk["marker"].tolist() == [int(b) for b in mb]
    mk_time = mk["time"].astype(np.int64)
    assert mk_time.tolist() == [(int(t) & ~0xF) | int(b) for t, b in zip(mt, mb)]
    mk_floor = (mk_time & ~0xF).tolist()
    ph = rec[rec["channel"] >= 0]
    np.testing.assert_array_equal(ph["time"].astype(np.int64), ticks)
    np.testing.assert_array_equal(ph["channel"], chans)
    # pixel markers, and line markers at the first pixel of each row
    pix = mk[(mk["marker"] & PIXEL) != 0]
    assert (pix["time"].astype(np.int64) & ~0xF).tolist() == [s & ~0xF for s in starts]
    assert [(int(m) & LINE) != 0 for m in pix["marker"]] == [k % 4 == 0 for k in range(12)]
    # our decoders (the USB/PHLib backends' and the PTU reader's) say the same
    dec = php.T2Decoder().decode(words)
    assert dec.marker_ticks.tolist() == mk_floor
    assert dec.marker_bits.tolist() == mk["marker"].tolist()
    assert dec.n_overflows == end // WRAP
    back = read_ptu(path)  # the PTU reader keeps the raw time tag, as ptufile does
    assert back.marker_ticks.tolist() == mk_time.tolist()
    assert back.marker_channels.tolist() == dec.marker_bits.tolist()


def test_time_reached_never_runs_ahead_of_the_records() -> None:
    """What a marker-timed scan waits on: the device time the stream proves, chunk by
    chunk, is the last record's time or the last wrap, never later."""
    ticks, chans, mt, mb, end, _ = scan_stream(5)
    words = device_records(ticks, chans, mt, mb, end, 50_000_000)
    dec, seen, n = php.T2Decoder(), [], 0
    for piece in np.array_split(words, 37):
        seen.append(dec.decode(piece).time_reached)
        n += piece.size
        got = words[:n]  # Python-int transcription of the records so far
        ch, tag = got >> 28, (got & 0x0FFFFFFF).astype(np.int64)
        overflow = (ch == 15) & ((tag & 0xF) == 0)
        wraps = np.cumsum(overflow)
        times = tag + wraps * WRAP
        times = np.where(ch == 15, times & ~0xF, times)  # a marker's time: 16 ticks
        assert seen[-1] == max(int(times[~overflow].max()), int(wraps[-1]) * WRAP)
    assert seen == sorted(seen)
