"""The PicoHarp 300 T2 record codec, once, for the drivers and for the file readers.

Pure arrays in, arrays out: :mod:`drivers.picoharp_protocol` (the device stream) and
:mod:`storage.tttr_records` (PTU/PT2 files) both use it.

Each record is one little-endian ``uint32``::

    bits 31..28  channel   0..4 = input channel (0 = sync input in T2 mode,
                           1..4 = input 1 / router channels); 0xF = special
    bits 27..0   time tag  ticks of the base resolution (4 ps) since the last wrap

A special record (channel 0xF) whose low 4 time-tag bits are zero is an *overflow*: the
time-tag counter wrapped, add :data:`T2_WRAPAROUND` = 210698240 ticks to every later
record (the constant ``T2WRAPAROUND`` of PicoQuant's PHLib demos and of every PTU reader
for record type PicoHarpT2, 0x00010203).  A special record with non-zero low bits is an
external *marker*: the low 4 bits are the marker lines, the rest of the time tag is the
marker time, whose low 4 bits are therefore not a time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "T2_WRAPAROUND",
    "SPECIAL_CHANNEL",
    "TIME_MASK",
    "OVERFLOW_RECORD",
    "MAX_INPUT_CHANNEL",
    "T2Fields",
    "split_t2",
    "T2Encoder",
    "encode_marker",
]

T2_WRAPAROUND = 210698240
SPECIAL_CHANNEL = 0xF
TIME_MASK = 0x0FFFFFFF
OVERFLOW_RECORD = SPECIAL_CHANNEL << 28
MAX_INPUT_CHANNEL = 4


@dataclass(frozen=True)
class T2Fields:
    """The fields of a block of T2 records, one entry per record.

    Attributes
    ----------
    channel : uint8[N]
        Bits 31..28 (0xF for special records).
    time : int64[N]
        Overflow-corrected time tag in ticks (for a marker the low 4 bits hold its lines;
        meaningless for overflow records).
    overflow, marker : bool[N]
        Overflow records; marker records.
    bits : uint8[N]
        Marker lines of marker records, 0 otherwise.
    n_overflows : int
        Overflow records in the block.
    overflow_end : int
        Overflow correction in ticks after the last record (pass it as
        ``overflow_ticks`` when splitting the next block of the same stream).
    """

    channel: np.ndarray
    time: np.ndarray
    overflow: np.ndarray
    marker: np.ndarray
    bits: np.ndarray
    n_overflows: int
    overflow_end: int

    @property
    def photon(self) -> np.ndarray:
        """bool[N]: records of an input channel (0..15 but 0xF)."""
        return self.channel != SPECIAL_CHANNEL


def split_t2(words: np.ndarray, overflow_ticks: int = 0) -> T2Fields:
    """Split T2 records into their fields, correcting for overflows.

    Parameters
    ----------
    words : uint32[N]
        Records in stream order.
    overflow_ticks : int
        Overflow correction accumulated by the records before these.
    """
    w = np.asarray(words, dtype=np.uint32)
    channel = (w >> np.uint32(28)).astype(np.uint8)
    tag = (w & np.uint32(TIME_MASK)).astype(np.int64)
    special = channel == SPECIAL_CHANNEL
    low = tag & 0xF
    overflow = special & (low == 0)
    marker = special & (low != 0)
    n_ovf = np.cumsum(overflow, dtype=np.int64)
    time = tag + (int(overflow_ticks) + n_ovf * T2_WRAPAROUND)
    n = int(n_ovf[-1]) if n_ovf.size else 0
    return T2Fields(
        channel=channel,
        time=time,
        overflow=overflow,
        marker=marker,
        bits=np.where(marker, low, 0).astype(np.uint8),
        n_overflows=n,
        overflow_end=int(overflow_ticks) + n * T2_WRAPAROUND,
    )


class T2Encoder:
    """Stateful T2 encoder (what a device does): photons to records plus overflows.

    The measurement time is produced in consecutive intervals ``[start, stop)``; for every
    wrap boundary ``k·T2_WRAPAROUND`` (k ≥ 1) inside an interval an overflow record is
    emitted before the first record at or after it.
    """

    def __init__(self) -> None:
        self.wraps_emitted = 0

    def encode(
        self,
        ticks: np.ndarray,
        channels: np.ndarray,
        stop_tick: int,
        marker_ticks: np.ndarray | None = None,
        marker_bits: np.ndarray | None = None,
    ) -> np.ndarray:
        """Encode photons (and markers) of the interval ending (exclusive) at ``stop_tick``.

        Parameters
        ----------
        ticks : int64[N]
            Sorted absolute photon times, all ≥ the previous interval's stop and
            < ``stop_tick``.
        channels : uint8[N]
            Input channels (0..4).
        stop_tick : int
            End of the interval (exclusive); overflows for boundaries below it are emitted.
        marker_ticks, marker_bits : int64[K], uint8[K], optional
            External marker events (bits 1..15) in the same interval; as on the hardware
            their time tag loses its low 4 bits, where the bit mask goes.

        Returns
        -------
        uint32[N + K + n_overflows]
        """
        ticks = np.asarray(ticks, dtype=np.int64)
        words = (np.asarray(channels, dtype=np.uint32) << np.uint32(28)) | (
            ticks % T2_WRAPAROUND
        ).astype(np.uint32)
        times = ticks
        if marker_ticks is not None and np.size(marker_ticks):
            mt = np.asarray(marker_ticks, dtype=np.int64)
            mb = np.asarray(marker_bits, dtype=np.uint32) & np.uint32(0xF)
            if np.any(mb == 0):
                raise ValueError("marker bits must be 1..15")
            mwords = (
                (np.uint32(SPECIAL_CHANNEL) << np.uint32(28))
                | ((mt % T2_WRAPAROUND).astype(np.uint32) & np.uint32(TIME_MASK & ~0xF))
                | mb
            )
            # marker times are truncated to 16 ticks; order records by their encoded time
            times = np.concatenate([ticks, mt & ~np.int64(0xF)])
            order = np.argsort(times, kind="stable")
            words = np.concatenate([words, mwords])[order]
            times = times[order]
        last_k = (stop_tick - 1) // T2_WRAPAROUND if stop_tick > 0 else 0
        ks = np.arange(self.wraps_emitted + 1, last_k + 1, dtype=np.int64)
        if ks.size:
            pos = np.searchsorted(times, ks * T2_WRAPAROUND, side="left")
            words = np.insert(words, pos, np.uint32(OVERFLOW_RECORD))
            self.wraps_emitted = int(ks[-1])
        return words.astype(np.uint32, copy=False)


def encode_marker(tick_in_wrap: int, bits: int) -> int:
    """One marker record: ``bits`` (1..15) at time tag ``tick_in_wrap`` (< T2_WRAPAROUND)."""
    if not 1 <= bits <= 0xF:
        raise ValueError("marker bits must be 1..15")
    return (SPECIAL_CHANNEL << 28) | ((tick_in_wrap & ~0xF) & TIME_MASK) | bits
