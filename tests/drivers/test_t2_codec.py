"""PicoHarp T2 record layout: decoding against hand-built records and Python integers."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fluxprobe.drivers import picoharp_protocol as php
from fluxprobe.errors import DeviceError

WRAP = 210698240  # PicoQuant demo code's T2WRAPAROUND for the PicoHarp 300


def rec(channel: int, timetag: int) -> int:
    return (channel << 28) | timetag


def reference_decode(words: list[int]) -> tuple[list[int], list[int], list[tuple[int, int]]]:
    """Straight transcription of PicoQuant's ProcessPHT2 demo, in Python integers."""
    ofl, ticks, chans, markers = 0, [], [], []
    for w in words:
        ch, t = w >> 28, w & 0x0FFFFFFF
        if ch == 0xF:
            if t & 0xF == 0:
                ofl += WRAP
            else:
                markers.append((ofl + (t & ~0xF), t & 0xF))
        else:
            ticks.append(ofl + t)
            chans.append(ch)
    return ticks, chans, markers


def test_wraparound_constant_is_picoquants() -> None:
    assert php.T2_WRAPAROUND == 210698240
    assert php.T2_WRAPAROUND < 2**28  # the 28-bit counter wraps early


def test_decode_hand_built_records() -> None:
    words = [
        rec(1, 5),
        rec(0, 1000),
        rec(0xF, 0),  # overflow
        rec(1, 7),
        php.encode_marker(0x123450, 0b0101),
        rec(0xF, 0),
        rec(0xF, 0),
        rec(1, WRAP - 1),
    ]
    dec = php.T2Decoder().decode(np.array(words, np.uint32))
    assert dec.ticks.dtype == np.int64 and dec.channels.dtype == np.uint8
    assert dec.ticks.tolist() == [5, 1000, WRAP + 7, 3 * WRAP + WRAP - 1]
    assert dec.channels.tolist() == [1, 0, 1, 1]
    assert dec.marker_ticks.tolist() == [WRAP + 0x123450]
    assert dec.marker_bits.tolist() == [0b0101]
    assert dec.n_overflows == 3


def test_decode_beyond_int32_and_state_carries_over() -> None:
    dec = php.T2Decoder()
    n_ovf = 50  # 50 wraps = 1.05e10 ticks, past 2^32
    out = dec.decode(np.full(n_ovf, php.OVERFLOW_RECORD, np.uint32))
    assert out.ticks.size == 0 and out.n_overflows == n_ovf
    out = dec.decode(np.array([rec(1, 3)], np.uint32))
    assert out.ticks.tolist() == [n_ovf * WRAP + 3]
    assert out.ticks[0] > 2**32


def test_corrupt_channel_is_a_device_error_naming_the_record() -> None:
    with pytest.raises(DeviceError, match=r"corrupt T2 record 0x70000005 .* record 1"):
        php.T2Decoder().decode(np.array([rec(1, 1), rec(7, 5)], np.uint32))


@settings(max_examples=60, deadline=None)
@given(
    gaps=st.lists(st.integers(0, 3 * WRAP), min_size=0, max_size=60),
    cuts=st.lists(st.integers(0, 200), max_size=5),
    seed=st.integers(0, 2**16),
)
def test_encode_decode_roundtrip_any_chunking(gaps: list[int], cuts: list[int], seed: int) -> None:
    ticks = np.cumsum(np.array(gaps, np.int64)) if gaps else np.empty(0, np.int64)
    chans = np.random.default_rng(seed).integers(0, 2, ticks.size).astype(np.uint8)
    stop = int(ticks[-1]) + 1 if ticks.size else 1
    words = php.T2Encoder().encode(ticks, chans, stop)
    # reference: PicoQuant's algorithm in Python integers
    ref_ticks, ref_chans, _ = reference_decode([int(w) for w in words])
    assert ref_ticks == ticks.tolist()
    assert ref_chans == chans.tolist()
    # our decoder, fed in arbitrary pieces
    dec = php.T2Decoder()
    bounds = sorted({min(c, words.size) for c in cuts} | {0, words.size})
    parts = [dec.decode(words[a:b]) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
    got = np.concatenate([p.ticks for p in parts]) if parts else np.empty(0, np.int64)
    assert got.tolist() == ticks.tolist()
    assert sum(p.n_overflows for p in parts) == (stop - 1) // WRAP


def test_encoder_interval_by_interval_equals_one_shot() -> None:
    rng = np.random.default_rng(3)
    ticks = np.sort(rng.integers(0, 10 * WRAP, 2000)).astype(np.int64)
    chans = np.ones(ticks.size, np.uint8)
    one = php.T2Encoder().encode(ticks, chans, 10 * WRAP)
    enc = php.T2Encoder()
    edges = [0, WRAP, WRAP + 1, 4 * WRAP - 3, 7 * WRAP, 10 * WRAP]
    pieces = []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        m = (ticks >= a) & (ticks < b)
        pieces.append(enc.encode(ticks[m], chans[m], b))
    assert np.array_equal(np.concatenate(pieces), one)


def test_usb_wire_structs_roundtrip() -> None:
    s = php.Status(php.FLAG_ACTIVE | php.FLAG_FIFOFULL, 10, 2**40, 7, 2**50)
    assert php.Status.unpack(s.pack()) == s and len(s.pack()) == 32
    w = php.DeviceSettingsWire(3, 2, 0b10, (120, 800), (0, 20))
    assert php.DeviceSettingsWire.unpack(w.pack()) == w and not w.problems()
    assert php.unpack_get_config(php.pack_get_config(w, 4000)) == (w, 4000)
    bad = php.DeviceSettingsWire(9, 0, 0b100, (900, 0), (0, 21))
    assert len(bad.problems()) == 5
    with pytest.raises(DeviceError, match="STATUS reply has 3 bytes, expected 32"):
        php.Status.unpack(b"abc")
