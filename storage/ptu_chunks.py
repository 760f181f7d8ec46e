"""PicoQuant files of any size as streams read chunk by chunk.

:func:`read_ptu` decodes every record of a file into arrays (ticks, channels, markers, the
T3 sync counts and start-stop times): ~26 bytes per photon for T3.  For probing, a file
with more records than the stream's chunk setting is instead opened as a
:class:`PtuTickSource`: one pass decodes the (memory-mapped) records block by block and
keeps, per block, the overflow correction it starts with and how many photons of the chosen
channel it holds — a few integers per block; a range of ticks is then decoded again from
the blocks that hold it.  Ticks, exposure and channels are those :func:`read_ptu` gives
(the same decoders, :func:`sync_ticks`, :func:`measured_exposure`).

A file whose events go back in time (damaged records) or whose T3 photon ticks are not
sorted in file order needs :func:`read_ptu`'s sort of the whole file: it is read whole (and
said so in the log).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from fractions import Fraction
from pathlib import Path

import numpy as np

from fluxprobe.errors import StreamError
from fluxprobe.probing.stream import DEFAULT_CHUNK_PHOTONS, Stream, TickSource

from .exposure import measured_exposure
from .ptu import PICOHARP_T2, _open_header, read_ptu, sync_ticks
from .ptu_checks import check_dtimes
from .tttr_records import DecodedRecords, decode_records, is_t3

log = logging.getLogger(__name__)

__all__ = ["PtuTickSource", "ptu_stream"]


class _Unsorted(Exception):
    """The file needs the whole-file sort of :func:`read_ptu`."""


class PtuTickSource(TickSource):
    """The photon ticks of a PicoQuant file (one channel, or all), decoded on demand.

    Parameters
    ----------
    path : Path
    channel : int, optional
        Keep this 0-based detector channel only.
    block : int
        Records decoded at a time.

    Raises
    ------
    StorageError
        As :func:`read_ptu`.
    """

    has_channels = True

    def __init__(
        self, path: str | Path, channel: int | None = None, *, block: int = 1 << 21
    ) -> None:
        self.path = Path(path)
        self.channel = channel
        self.block = int(block)
        hdr, records, rectype, r, p, acq_ms, stop_ms = _open_header(self.path, False)
        self.records, self.rectype, self.resolution = records, rectype, r
        self.t3 = is_t3(rectype)
        self.ratio = p / r if p is not None else None  # T3: sync period / R
        self._carry = [0]  # overflow correction at the start of each block
        counts: list[int] = []
        per_channel: dict[int, int] = {}
        last_photon = last_event = -1
        last_marker_tick = -1
        n_events = n_invalid = 0
        shift = 4 if rectype == PICOHARP_T2 else 0
        carry = top_dtime = 0
        for a in range(0, records.size, self.block):
            dec = decode_records(
                np.asarray(records[a : a + self.block]), rectype, overflow_start=carry
            )
            carry = dec.overflow_end
            self._carry.append(carry)
            n_invalid += dec.n_invalid
            photon = dec.photon
            is_marker = (dec.marker > 0) | dec.sync
            events = dec.time[photon | is_marker] >> shift
            if events.size:
                if int(events[0]) < last_event or (np.diff(events) < 0).any():
                    raise _Unsorted
                last_event = int(events[-1])
            ch = dec.channel[photon]
            t = self._ticks(dec, photon)
            if t.size:
                if int(t[0]) < last_photon or (np.diff(t) < 0).any():
                    raise _Unsorted
                last_photon = int(t[-1])
            if dec.dtime is not None and photon.any():  # T3
                top_dtime = max(top_dtime, int(dec.dtime[photon].max()))
            for v, k in zip(*np.unique(ch, return_counts=True)):
                per_channel[int(v)] = per_channel.get(int(v), 0) + int(k)
            keep = t if channel is None else t[ch == int(channel)]
            counts.append(int(keep.size))
            mt = dec.time[is_marker]
            if mt.size:
                top = int(mt.max())
                if self.ratio is not None:  # T3
                    top = int(sync_ticks(np.array([top]), self.ratio)[0])
                last_marker_tick = max(last_marker_tick, top)
            n_events += int(photon.sum() + is_marker.sum())
        if p is not None:  # T3
            check_dtimes(self.path, np.array([top_dtime]), r, p)
        if n_invalid:
            log.warning(
                "%s: %d records fit no rule of record type 0x%08x and were skipped",
                self.path,
                n_invalid,
                rectype,
            )
        self.starts = np.concatenate([[0], np.cumsum(counts, dtype=np.int64)])
        self.n = int(self.starts[-1])
        self.channel_counts = per_channel
        wrapped = (
            int(sync_ticks(np.array([carry]), self.ratio)[0])
            if self.ratio is not None  # T3
            else int(carry)
        )
        record_end = max(last_photon + 1, last_marker_tick + 1, wrapped, 0)
        self.exposure = measured_exposure(
            self.path,
            resolution=r,
            record_end_ticks=record_end,
            last_photon_tick=last_photon if last_photon >= 0 else None,
            n_events=n_events,
            stop_after_ms=stop_ms,
            acquisition_ms=acq_ms,
        )
        self._cache: tuple[int, np.ndarray, np.ndarray] | None = None

    def _ticks(self, dec: DecodedRecords, photon: np.ndarray) -> np.ndarray:
        if self.ratio is not None:  # T3: its records carry dtime
            assert dec.dtime is not None
            return sync_ticks(dec.time[photon], self.ratio) + dec.dtime[photon]
        return dec.time[photon]

    def _block(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Photon ticks and channels (of the channel) of block i; the last one is kept."""
        cached = self._cache  # one read of the attribute: threads may replace it
        if cached is not None and cached[0] == i:
            return cached[1], cached[2]
        a = i * self.block
        dec = decode_records(
            np.asarray(self.records[a : a + self.block]),
            self.rectype,
            overflow_start=self._carry[i],
        )
        photon = dec.photon
        if self.channel is not None:
            photon &= dec.channel == int(self.channel)
        t = np.ascontiguousarray(self._ticks(dec, photon), dtype=np.int64)
        c = dec.channel[photon].astype(np.int16)
        self._cache = (i, t, c)
        return t, c

    def _range(self, start: int, stop: int, which: int) -> np.ndarray:
        out = []
        i = max(0, int(np.searchsorted(self.starts, start, side="right")) - 1)
        while i < self.starts.size - 1 and self.starts[i] < stop:
            lo = int(self.starts[i])
            v = self._block(i)[which]
            out.append(v[max(start, lo) - lo : min(stop, int(self.starts[i + 1])) - lo])
            i += 1
        if not out:
            return np.zeros(0, np.int64 if which == 0 else np.int16)
        return out[0] if len(out) == 1 else np.concatenate(out)

    def read(self, start: int, stop: int) -> np.ndarray:
        return self._range(start, stop, 0)

    def read_channels(self, start: int, stop: int) -> np.ndarray:
        return self._range(start, stop, 1)

    def __reduce__(self) -> tuple[Callable[..., PtuTickSource], tuple[str, int | None, int]]:
        # travels as the file's name (decoded again where it lands)
        return (_reopen, (str(self.path), self.channel, self.block))


def _reopen(path: str, channel: int | None, block: int) -> PtuTickSource:
    return PtuTickSource(path, channel, block=block)


def ptu_stream(
    path: str | Path, channel: int | None = None, *, chunk_photons: int | None = None
) -> Stream:
    """A PicoQuant file's photons as a stream: read whole by :func:`read_ptu` when its
    records fit in one chunk, else chunk by chunk through a :class:`PtuTickSource`."""
    chunk = DEFAULT_CHUNK_PHOTONS if chunk_photons is None else int(chunk_photons)
    try:  # at most size/4 records: a file that cannot hold more than a chunk is read whole
        size = Path(path).stat().st_size
    except OSError:
        size = 0  # read_ptu says what is wrong with it
    if size // 4 > chunk:
        try:
            src = PtuTickSource(path, channel, block=max(chunk, 1 << 16))
        except _Unsorted:
            log.warning("%s: records out of time order: the file is read whole to sort it", path)
        else:
            if src.n == 0:
                present = sorted(k for k, v in src.channel_counts.items() if v)
                if channel is not None and present:
                    raise StreamError(
                        f"{path}: no photons on channel {channel}; channels present: {present}"
                    )
                raise StreamError(f"{path}: file holds no photons")
            ex = src.exposure
            return Stream(
                src,
                src.resolution,
                Fraction(ex.ticks) * src.resolution,
                exposure_source=ex.source,
                chunk_photons=chunk,
            )
    data = read_ptu(path)
    s = data.to_stream(channel)
    if chunk_photons is None:
        return s
    return Stream(
        s.source, s.resolution, s.exposure, exposure_source=s.exposure_source, chunk_photons=chunk
    )
