"""Vectorised decoders of PicoQuant TTTR records (PTU, PT2, PT3 files).

Every record is a little-endian uint32.  The layouts follow PicoQuant's published demo
readers (``Read_PTU``, ``Read_PT2``, ``Read_PT3``):

=================================  ==========  ===============================================
record type                        code        bits (high → low)
=================================  ==========  ===============================================
PicoHarp 300 T2                    0x00010203  chan:4 | time:28; chan 15 = special, time&15:
                                               0 overflow (+210698240), else marker bits
PicoHarp 300 T3                    0x00010303  chan:4 | dtime:12 | nsync:16; chan 1..4 photon
                                               (channel chan-1), chan 15 special: dtime&15
                                               0 overflow (+65536), else marker bits
HydraHarp v1 T2                    0x00010204  special:1 | chan:6 | time:25; overflow
                                               (special, chan 63) adds 33552000
HydraHarp v2, TimeHarp 260 N/P,    0x01010204  as HydraHarp v1 T2, but an overflow adds
MultiHarp / PicoHarp 330 T2        0x00010205  33554432·time (time 0 counts as 1)
                                   0x00010206
                                   0x00010207
HydraHarp v1 T3                    0x00010304  special:1 | chan:6 | dtime:15 | nsync:10;
                                               overflow adds 1024
HydraHarp v2, TimeHarp 260 N/P,    0x01010304  as HydraHarp v1 T3, but an overflow adds
MultiHarp / PicoHarp 330 T3        0x00010305  1024·nsync (nsync 0 counts as 1)
                                   0x00010306
                                   0x00010307
=================================  ==========  ===============================================

For the HydraHarp family a special record with channel 1..15 is a marker (bit mask), with
channel 0 (T2 only) a sync event; photons keep their channel number.  Records that fit no
rule (e.g. PicoHarp T3 channel 0) are counted as invalid and skipped.  PicoHarp T2
records are split by the one T2 codec, :func:`probing.t2codec.split_t2`, that the drivers
use too.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fluxprobe.errors import StorageError
from fluxprobe.probing.t2codec import T2_WRAPAROUND, split_t2

__all__ = ["RECORD_TYPES", "DecodedRecords", "decode_records", "is_t3"]

#: Record type code → (name, measurement mode 2/3).
RECORD_TYPES = {
    0x00010203: ("PicoHarp 300 T2", 2),
    0x00010303: ("PicoHarp 300 T3", 3),
    0x00010204: ("HydraHarp v1 T2", 2),
    0x00010304: ("HydraHarp v1 T3", 3),
    0x01010204: ("HydraHarp v2 T2", 2),
    0x01010304: ("HydraHarp v2 T3", 3),
    0x00010205: ("TimeHarp 260 N T2", 2),
    0x00010305: ("TimeHarp 260 N T3", 3),
    0x00010206: ("TimeHarp 260 P T2", 2),
    0x00010306: ("TimeHarp 260 P T3", 3),
    0x00010207: ("MultiHarp / PicoHarp 330 T2", 2),
    0x00010307: ("MultiHarp / PicoHarp 330 T3", 3),
}

PICOHARP_T2_WRAP = T2_WRAPAROUND  # the codec of probing.t2codec
PICOHARP_T3_WRAP = 65536
HYDRAHARP_V1_T2_WRAP = 33552000
HYDRAHARP_T2_WRAP = 33554432
HYDRAHARP_T3_WRAP = 1024


def is_t3(rectype: int) -> bool:
    """Whether a record type holds T3 (sync count + start-stop time) records."""
    return RECORD_TYPES[rectype][1] == 3


@dataclass
class DecodedRecords:
    """Decoded records, one entry per input record.

    Attributes
    ----------
    time : int64[N]
        T2: overflow-corrected time tag in units of the global resolution.  T3:
        overflow-corrected sync count.  Meaningless for overflow and invalid records.
    dtime : int64[N] or None
        T3 only: start-stop time in units of the TCSPC resolution.
    channel : int16[N]
        Detector channel of photon records (0-based), -1 otherwise.
    marker : uint8[N]
        Marker bit mask of marker records, 0 otherwise.
    sync : bool[N]
        Sync events (HydraHarp-family T2 only).
    n_overflows : int
        Overflow (wrap) records.
    n_invalid : int
        Records that fit no rule of the format.
    overflow_end : int
        Running overflow correction after the last record (pass it as ``overflow_start``
        when decoding the next block of the same file).
    """

    time: np.ndarray
    dtime: np.ndarray | None
    channel: np.ndarray
    marker: np.ndarray
    sync: np.ndarray
    n_overflows: int
    n_invalid: int
    overflow_end: int = 0

    @property
    def photon(self) -> np.ndarray:
        """bool[N]: photon records."""
        return self.channel >= 0


def decode_records(records: np.ndarray, rectype: int, *, overflow_start: int = 0) -> DecodedRecords:
    """Decode TTTR records of a known record type (see the module docstring).

    Parameters
    ----------
    records : uint32[N]
        Raw records in file order.
    rectype : int
        ``TTResultFormat_TTTRRecType`` code.
    overflow_start : int
        Overflow correction accumulated by the records before these (block decoding).

    Raises
    ------
    StorageError
        For an unknown record type.
    """
    if rectype not in RECORD_TYPES:
        raise StorageError(f"unsupported TTTR record type 0x{rectype:08x}")
    r = np.asarray(records, dtype=np.uint32).astype(np.int64)
    if rectype == 0x00010203:
        out = _picoharp_t2(r)
    elif rectype == 0x00010303:
        out = _picoharp_t3(r)
    else:
        v1 = (rectype >> 24) == 0 and (rectype & 0xFF) == 0x04
        out = _hydraharp_t3(r, v1) if is_t3(rectype) else _hydraharp_t2(r, v1)
    out.time += np.int64(overflow_start)
    out.overflow_end += int(overflow_start)
    return out


def _finish(
    time: np.ndarray,
    dtime: np.ndarray | None,
    channel: np.ndarray,
    marker: np.ndarray,
    sync: np.ndarray,
    overflow: np.ndarray,
    invalid: np.ndarray,
    step: np.ndarray,
) -> DecodedRecords:
    channel = np.where(invalid | overflow, -1, channel).astype(np.int16)
    marker = np.where(invalid | overflow, 0, marker).astype(np.uint8)
    return DecodedRecords(
        time=time,
        dtime=dtime,
        channel=channel,
        marker=marker,
        sync=sync & ~invalid,
        n_overflows=int(overflow.sum()),
        n_invalid=int(invalid.sum()),
        overflow_end=int(step.sum()),
    )


def _picoharp_t2(r: np.ndarray) -> DecodedRecords:
    f = split_t2(r.astype(np.uint32))
    photon = f.channel <= 4
    invalid = ~(f.photon & photon) & ~(f.overflow | f.marker)
    channel = np.where(photon, f.channel.astype(np.int16), -1)
    step = f.overflow.astype(np.int64) * PICOHARP_T2_WRAP
    return _finish(f.time, None, channel, f.bits, np.zeros(r.size, bool), f.overflow, invalid, step)


def _picoharp_t3(r: np.ndarray) -> DecodedRecords:
    chan = r >> 28
    dtime = (r >> 16) & 0xFFF
    nsync = r & 0xFFFF
    special = chan == 15
    overflow = special & ((dtime & 0xF) == 0)
    step = overflow.astype(np.int64) * PICOHARP_T3_WRAP
    time = np.cumsum(step) + nsync
    is_marker = special & ~overflow
    photon = (chan >= 1) & (chan <= 4)
    invalid = ~(special | photon)
    channel = np.where(photon, chan - 1, -1)
    marker = np.where(is_marker, dtime & 0xF, 0)
    return _finish(
        time,
        np.where(photon, dtime, 0),
        channel,
        marker,
        np.zeros(r.size, bool),
        overflow,
        invalid,
        step,
    )


def _hh_overflow_steps(
    special: np.ndarray, chan: np.ndarray, count: np.ndarray, v1: bool, wrap: int
) -> tuple[np.ndarray, np.ndarray]:
    overflow = special & (chan == 63)
    if v1:
        step = overflow.astype(np.int64) * wrap
    else:
        step = np.where(overflow, np.where(count == 0, 1, count), 0) * wrap
    return overflow, step


def _hydraharp_t2(r: np.ndarray, v1: bool) -> DecodedRecords:
    special = (r >> 31) == 1
    chan = (r >> 25) & 0x3F
    tt = r & 0x1FFFFFF
    overflow, step = _hh_overflow_steps(
        special, chan, tt, v1, HYDRAHARP_V1_T2_WRAP if v1 else HYDRAHARP_T2_WRAP
    )
    time = np.cumsum(step) + tt
    sync = special & (chan == 0)
    is_marker = special & (chan >= 1) & (chan <= 15)
    invalid = special & ~(overflow | sync | is_marker)
    channel = np.where(special, -1, chan)
    marker = np.where(is_marker, chan, 0)
    return _finish(time, None, channel, marker, sync, overflow, invalid, step)


def _hydraharp_t3(r: np.ndarray, v1: bool) -> DecodedRecords:
    special = (r >> 31) == 1
    chan = (r >> 25) & 0x3F
    dtime = (r >> 10) & 0x7FFF
    nsync = r & 0x3FF
    overflow, step = _hh_overflow_steps(special, chan, nsync, v1, HYDRAHARP_T3_WRAP)
    time = np.cumsum(step) + nsync
    is_marker = special & (chan >= 1) & (chan <= 15)
    invalid = special & ~(overflow | is_marker)
    channel = np.where(special, -1, chan)
    marker = np.where(is_marker, chan, 0)
    return _finish(
        time,
        np.where(special, 0, dtime),
        channel,
        marker,
        np.zeros(r.size, bool),
        overflow,
        invalid,
        step,
    )
