"""Acquisition stores: a photon stream written while it is acquired, read while it grows.

Layout and the crash-safe append protocol: see :mod:`storage.layout` and ``FORMAT.md``.

Example::

    with AcquisitionWriter("run.zarr", 4e-12, metadata={"device": {"model": "PicoHarp"}}) as w:
        w.append(block_ticks, block_channels)        # as USB blocks arrive
    stream = open_acquisition("run.zarr").to_stream(channel=1)
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator, Mapping
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import zarr

from fluxprobe.errors import InputError, StorageError, StreamError
from fluxprobe.probing.stream import DEFAULT_CHUNK_PHOTONS, Stream, TickSource

from ._writer import (
    StoreWriter,
    check_chunk,
    exact_from_attrs,
    resolution_attrs,
    split_metadata,
)
from ._zarrio import (
    AppendColumns,
    WriterLock,
    check_chunks_present,
    check_sentinel,
    create_event_arrays,
    open_array,
    open_root,
    read_committed,
    read_slice,
    software_version,
)
from .layout import (
    ACQUISITION,
    ACQUISITION_RESERVED,
    CHANNEL_FILL,
    CHUNK_RECORDS,
    FORMAT_VERSION,
    MARKER_CHUNK_RECORDS,
    MAX_CHANNEL,
    TICK_FILL,
)

log = logging.getLogger(__name__)

__all__ = ["AcquisitionReader", "AcquisitionWriter", "StoreTickSource", "open_acquisition"]

_RECORD_ARRAYS = ("ticks", "channels")
_MARKER_ARRAYS = ("markers/ticks", "markers/channels")


def _check_block(
    ticks: npt.ArrayLike, channels: npt.ArrayLike | None, last: int | None, what: str
) -> tuple[np.ndarray, np.ndarray]:
    """Validate one appended block: int64 ticks, non-negative, non-decreasing; uint8 codes."""
    t = np.asarray(ticks)
    if t.ndim != 1:
        raise InputError(f"{what}: ticks must be 1-D, got shape {t.shape}")
    if t.size and t.dtype.kind not in "iu":
        raise InputError(f"{what}: ticks must be integers, got dtype {t.dtype}")
    if (
        t.dtype.kind == "u"
        and t.dtype.itemsize == 8
        and t.size
        and t.max() > np.iinfo(np.int64).max
    ):
        raise InputError(f"{what}: a tick exceeds the int64 range")
    t = np.ascontiguousarray(t, dtype=np.int64)
    if channels is None:
        c = np.zeros(t.size, np.uint8)
    else:
        c = np.asarray(channels)
        if c.shape != t.shape:
            raise InputError(f"{what}: channels has shape {c.shape}, ticks has {t.shape}")
        if c.size and c.dtype.kind not in "iu":
            raise InputError(f"{what}: channels must be integers, got dtype {c.dtype}")
        if c.size and (c.min() < 0 or c.max() > MAX_CHANNEL):
            raise InputError(f"{what}: channels must lie in 0..{MAX_CHANNEL}")
        c = np.ascontiguousarray(c, dtype=np.uint8)
    if t.size == 0:
        return t, c
    if t[0] < 0 or (t.size > 1 and t.min() < 0):
        i = int(np.flatnonzero(t < 0)[0])
        raise StreamError(f"{what}: negative tick {t[i]} at index {i}")
    dec = np.flatnonzero(np.diff(t) < 0)
    if dec.size:
        i = int(dec[0]) + 1
        raise StreamError(f"{what}: ticks not sorted: tick {t[i]} at index {i} follows {t[i - 1]}")
    if last is not None and t[0] < last:
        raise StreamError(f"{what}: first tick {t[0]} precedes the last stored tick {last}")
    return t, c


class AcquisitionWriter(StoreWriter):
    """Write a photon stream to an acquisition store while it is being acquired.

    Records are buffered in memory and committed every ``flush_interval_s`` seconds by a
    background thread (and on :meth:`flush` / :meth:`close`): whole chunks are written
    first, then the committed count ``n_records``.  A writer killed at any moment leaves a
    store that opens, says ``complete: false`` and holds every record up to the last flush;
    :meth:`resume` continues it.

    Parameters
    ----------
    path : str or Path
        Store directory to create (must not exist unless ``overwrite``).
    resolution_s : float, Fraction or str
        Tick length in seconds (read exactly, see :func:`probing.phase.exact_resolution`).
    metadata : mapping, optional
        ``device`` (dict), ``dead_time_s`` (float, s), ``scene`` (dict, simulated runs),
        ``utc_start`` (ISO 8601, default now) and any further JSON-serialisable keys.
    flush_interval_s : float
        Longest time, in seconds, that an appended record stays uncommitted.
    chunk_records, marker_chunk_records : int
        Rows per chunk of the record and marker arrays.
    durable : bool
        fsync each chunk and the attributes before committing (survives power loss, not
        only process death).
    overwrite : bool
        Replace an existing store at ``path``.
    """

    kind = ACQUISITION
    _reserved = ACQUISITION_RESERVED

    def __init__(
        self,
        path: str | Path,
        resolution_s: float | Fraction | str,
        *,
        metadata: Mapping | None = None,
        flush_interval_s: float = 0.5,
        chunk_records: int = CHUNK_RECORDS,
        marker_chunk_records: int = MARKER_CHUNK_RECORDS,
        durable: bool = True,
        overwrite: bool = False,
    ) -> None:
        path = Path(path)
        q, res_attrs = resolution_attrs(resolution_s)
        chunk = check_chunk(chunk_records, "chunk_records")
        mchunk = check_chunk(marker_chunk_records, "marker_chunk_records")
        md = split_metadata(metadata, ACQUISITION_RESERVED, path)

        def build(group: zarr.Group) -> dict[str, Any]:
            create_event_arrays(group, 16 * chunk, chunk)
            markers = group.create_group("markers")
            create_event_arrays(markers, 4 * mchunk, mchunk)
            attrs = {
                "format": ACQUISITION,
                "format_version": FORMAT_VERSION,
                **res_attrs,
                "n_records": 0,
                "n_markers": 0,
                "exposure_ticks": 0,
                "exposure_s": 0.0,
                "complete": False,
                "utc_end": None,
                "software_version": software_version(),
                "n_overflows": 0,
                "n_lost_records": 0,
                "events": [],
                "chunk_records": chunk,
                **md,
            }
            return attrs

        self._create(
            path,
            ACQUISITION,
            build,
            q=q,
            flush_interval_s=flush_interval_s,
            durable=durable,
            overwrite=overwrite,
        )
        log.info("acquisition store %s created (Q = %s s)", path, q)

    @classmethod
    def resume(
        cls, path: str | Path, *, flush_interval_s: float = 0.5, durable: bool = True
    ) -> AcquisitionWriter:
        """Reopen an acquisition store for appending (e.g. after a crash).

        The store is marked incomplete again until :meth:`close`; records written after its
        last commit are discarded (they were never visible to readers).
        """
        path = Path(path)
        group, lock = cls._reopen(path, ACQUISITION)
        try:
            attrs: dict[str, Any] = dict(group.attrs)
            q = exact_from_attrs(attrs, path)
            self = cls.__new__(cls)
            self._setup(path, group, q, attrs, flush_interval_s, durable, lock)
        except BaseException:
            lock.release()
            raise
        self.record_event("resumed", {"n_records": self._records.n_committed})
        self._commit({"complete": False, "utc_end": None})
        return self

    def _setup(
        self,
        path: Path,
        group: zarr.Group,
        q: Fraction,
        attrs: dict[str, Any],
        flush_interval_s: float,
        durable: bool,
        lock: WriterLock,
    ) -> None:
        self.resolution = q
        n = int(attrs.get("n_records", 0))
        m = int(attrs.get("n_markers", 0))
        self._records = AppendColumns(
            path, group, _RECORD_ARRAYS, (TICK_FILL, CHANNEL_FILL), n, durable=durable
        )
        self._markers = AppendColumns(
            path, group, _MARKER_ARRAYS, (TICK_FILL, CHANNEL_FILL), m, durable=durable
        )
        for cols, names in ((self._records, _RECORD_ARRAYS), (self._markers, _MARKER_ARRAYS)):
            tail = cols._tail[0]
            check_sentinel(path, names[0], tail, tail < 0, cols.tail_start, cols.chunk)
        last = self._records.last_value(0)
        self._last_tick = None if last is None else int(last)
        last_m = self._markers.last_value(0)
        self._last_marker = None if last_m is None else int(last_m)
        self._exposure_ticks = int(attrs.get("exposure_ticks", 0))
        self._n_overflows = int(attrs.get("n_overflows", 0))
        self._n_lost = int(attrs.get("n_lost_records", 0))
        self._max_pending = 8 * self._records.chunk
        self._start(path, group, flush_interval_s, durable, lock)

    # ------------------------------------------------------------------ appending
    @property
    def n_records(self) -> int:
        """Records accepted so far (committed or buffered)."""
        return self._records.n_total

    @property
    def n_committed(self) -> int:
        """Records committed to disk (what readers see)."""
        return self._records.n_committed

    @property
    def exposure_ticks(self) -> int:
        """Exposure so far in ticks (every tick is below it)."""
        return self._exposure_ticks

    def append(
        self,
        ticks: npt.ArrayLike,
        channels: npt.ArrayLike | None = None,
        *,
        exposure_ticks: int | None = None,
    ) -> None:
        """Buffer a block of photon records.

        Parameters
        ----------
        ticks : int[M]
            Detection times in ticks, non-decreasing, not before the last appended tick.
        channels : int[M], optional
            Detector channel of each record, 0..254 (default 0).
        exposure_ticks : int, optional
            Length of the acquisition so far in ticks (> last tick); default: unchanged or
            last tick + 1, whichever is larger.
        """
        with self._mutex:
            self._check_open()
            t, c = _check_block(ticks, channels, self._last_tick, f"store {self.path}")
            if t.size:
                self._records.extend([t, c])
                self._last_tick = int(t[-1])
                self._exposure_ticks = max(self._exposure_ticks, self._last_tick + 1)
            if exposure_ticks is not None:
                self.set_exposure(exposure_ticks)
            if self._records.n_pending >= self._max_pending:
                self._flush_locked()

    def set_exposure(self, exposure_ticks: int) -> None:
        """Declare that the acquisition has covered ``exposure_ticks`` ticks so far."""
        e = int(exposure_ticks)
        with self._mutex:
            self._check_open()
            floor = 0 if self._last_tick is None else self._last_tick + 1
            if e < floor:
                raise InputError(
                    f"store {self.path}: exposure of {e} ticks does not cover "
                    f"the last tick {self._last_tick}"
                )
            if e > self._exposure_ticks:
                self._exposure_ticks = e
                self._dirty_attrs["exposure_ticks"] = e

    def append_markers(self, ticks: npt.ArrayLike, channels: npt.ArrayLike) -> None:
        """Buffer marker records (sync = 0, external markers 1..15, see the format).

        Parameters
        ----------
        ticks : int[K]
            Marker times in ticks, non-decreasing across calls.
        channels : int[K]
            Marker codes 0..254.
        """
        with self._mutex:
            self._check_open()
            t, c = _check_block(ticks, channels, self._last_marker, f"store {self.path} markers")
            if t.size:
                self._markers.extend([t, c])
                self._last_marker = int(t[-1])

    def add_overflows(self, n: int) -> None:
        """Count TDC overflow (time-tag wrap) records seen by the driver."""
        with self._mutex:
            self._check_open()
            self._n_overflows += int(n)
            self._dirty_attrs["n_overflows"] = self._n_overflows

    def add_lost_records(self, n: int) -> None:
        """Count records the device reported lost (FIFO overrun, dropped USB blocks)."""
        with self._mutex:
            self._check_open()
            self._n_lost += int(n)
            self._dirty_attrs["n_lost_records"] = self._n_lost

    # ------------------------------------------------------------------ StoreWriter hooks
    def _write_data(self) -> dict | None:
        if not (
            self._records.n_pending
            or self._markers.n_pending
            or "exposure_ticks" in self._dirty_attrs
        ):
            return None
        n = self._records.write()
        m = self._markers.write()
        e = self._exposure_ticks
        return {
            "n_records": n,
            "n_markers": m,
            "exposure_ticks": e,
            "exposure_s": float(e * self.resolution),
        }

    def _after_commit(self) -> None:
        self._records.committed(self._records.n_total)
        self._markers.committed(self._markers.n_total)

    def _trim(self) -> None:
        self._records.trim()
        self._markers.trim()


class AcquisitionReader:
    """Read an acquisition store, also while another process is still writing it.

    Every accessor works on the snapshot taken at opening or at the last :meth:`refresh`.

    Attributes
    ----------
    path : Path
    attrs : dict
        The root attributes of the snapshot.
    resolution : Fraction
        Exact tick length in seconds.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.refresh()

    def refresh(self) -> AcquisitionReader:
        """Re-read the committed counts and attributes (to follow a growing store; a
        consistent commit, see :func:`storage._zarrio.read_committed`)."""
        return read_committed(self.path, self._load)

    def _load(self) -> AcquisitionReader:
        group = open_root(self.path, mode="r", kind=ACQUISITION)
        attrs: dict[str, Any] = dict(group.attrs)
        version = attrs.get("format_version")
        if not isinstance(version, int) or version > FORMAT_VERSION:
            raise StorageError(
                f"store {self.path}: format_version {version!r} is newer than "
                f"this software reads ({FORMAT_VERSION})"
            )
        self.resolution = exact_from_attrs(attrs, self.path)
        try:
            n = int(attrs["n_records"])
            m = int(attrs.get("n_markers", 0))
        except (KeyError, TypeError, ValueError):
            raise StorageError(f"store {self.path}: attribute 'n_records' is missing") from None
        self._arrays = {}
        for name, count in (
            ("ticks", n),
            ("channels", n),
            ("markers/ticks", m),
            ("markers/channels", m),
        ):
            arr = open_array(group, name, self.path)
            if arr.shape[0] < count:
                raise StorageError(
                    f"store {self.path}: array {name!r} holds {arr.shape[0]} "
                    f"rows but {count} are committed"
                )
            check_chunks_present(self.path, name, arr, count)
            self._arrays[name] = arr
        self.attrs = attrs
        self._n, self._m = n, m
        return self

    # ------------------------------------------------------------------ metadata
    @property
    def n_records(self) -> int:
        """Committed photon records."""
        return self._n

    @property
    def n_markers(self) -> int:
        """Committed marker records."""
        return self._m

    @property
    def complete(self) -> bool:
        """Whether the writer closed the store normally."""
        return bool(self.attrs.get("complete", False))

    @property
    def resolution_s(self) -> float:
        """Tick length in seconds (float; see :attr:`resolution` for the exact value)."""
        return float(self.resolution)

    @property
    def exposure_ticks(self) -> int:
        """Exposure in ticks: at least one past the last committed tick."""
        return int(self.attrs.get("exposure_ticks", 0))

    @property
    def exposure_s(self) -> float:
        """Exposure in seconds (display only)."""
        return float(self.exposure_ticks * self.resolution)

    @property
    def events(self) -> list:
        """Fault records ``{"utc", "kind", "detail"}``."""
        return list(self.attrs.get("events", []))

    # ------------------------------------------------------------------ data
    def _range(self, start: int, stop: int | None, n: int) -> tuple[int, int]:
        start = int(start)
        stop = n if stop is None else int(stop)
        if not 0 <= start <= stop <= n:
            raise InputError(
                f"store {self.path}: range {start}..{stop} outside the {n} committed records"
            )
        return start, stop

    def _read(self, name: str, start: int, stop: int, fill: int) -> np.ndarray:
        arr = self._arrays[name]
        out = read_slice(self.path, name, arr, start, stop)
        check_sentinel(self.path, name, out, out == fill, start, arr.chunks[0])
        return out

    def read_ticks(
        self, start: int = 0, stop: int | None = None, *, channel: int | None = None
    ) -> np.ndarray:
        """Photon ticks of records ``start:stop`` (int64), optionally of one channel only."""
        a, b = self._range(start, stop, self._n)
        t = self._read("ticks", a, b, TICK_FILL)
        if channel is None:
            return t
        return t[self._read("channels", a, b, CHANNEL_FILL) == int(channel)]

    def read_channels(self, start: int = 0, stop: int | None = None) -> np.ndarray:
        """Channels (uint8) of records ``start:stop``."""
        a, b = self._range(start, stop, self._n)
        return self._read("channels", a, b, CHANNEL_FILL)

    def read_markers(self) -> tuple[np.ndarray, np.ndarray]:
        """All committed markers: (ticks int64[K], codes uint8[K])."""
        return (
            self._read("markers/ticks", 0, self._m, TICK_FILL),
            self._read("markers/channels", 0, self._m, CHANNEL_FILL),
        )

    def iter_chunks(self) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
        """Yield ``(start, ticks, channels)`` one chunk at a time (bounded memory)."""
        c = self._arrays["ticks"].chunks[0]
        for a in range(0, self._n, c):
            b = min(a + c, self._n)
            yield (
                a,
                self._read("ticks", a, b, TICK_FILL),
                self._read("channels", a, b, CHANNEL_FILL),
            )

    def to_stream(self, channel: int | None = None, *, chunk_photons: int | None = None) -> Stream:
        """The committed records as a :class:`probing.stream.Stream`.

        Parameters
        ----------
        channel : int, optional
            Keep only this detector channel.
        chunk_photons : int, optional
            The stream's chunk setting (:mod:`probing.stream`, default
            :data:`~probing.stream.DEFAULT_CHUNK_PHOTONS`).  A store with more records is
            not loaded: the stream reads it chunk by chunk (:class:`StoreTickSource`).
        """
        chunk = DEFAULT_CHUNK_PHOTONS if chunk_photons is None else int(chunk_photons)
        if self._n > chunk:
            return self._chunked_stream(channel, chunk)
        t = self.read_ticks()
        c = self.read_channels()
        if t.size == 0 and self.exposure_ticks > 0:
            # a measurement without photons of a known exposure: dc = 0 (on every channel)
            return Stream(
                t, self.resolution, self.exposure_ticks * self.resolution,
                exposure_source="store exposure",
            )  # fmt: skip
        if channel is not None:
            keep = c == int(channel)
            if not keep.any():
                present = sorted(np.unique(c).tolist())
                raise StreamError(
                    f"store {self.path}: no photons on channel {channel}; "
                    f"channels present: {present}"
                )
            t, c = t[keep], c[keep]
        if t.size == 0:
            raise StreamError(f"store {self.path}: holds no photon records")
        exposure = max(self.exposure_ticks, int(t[-1]) + 1)
        source = "store exposure" if exposure == self.exposure_ticks else "last record"
        return Stream(
            t,
            self.resolution,
            exposure * self.resolution,
            c,
            exposure_source=source,
            chunk_photons=chunk_photons,
        )

    def _chunked_stream(self, channel: int | None, chunk: int) -> Stream:
        last = int(self.read_ticks(self._n - 1, self._n)[0])
        exposure = max(self.exposure_ticks, last + 1)
        source = "store exposure" if exposure == self.exposure_ticks else "last record"
        try:
            s = Stream(
                StoreTickSource(self),
                self.resolution,
                exposure * self.resolution,
                exposure_source=source,
                chunk_photons=chunk,
            )
            return s if channel is None else s.select_channel(int(channel))
        except StreamError as exc:
            raise StreamError(f"store {self.path}: {exc}") from None

    def __repr__(self) -> str:
        state = "complete" if self.complete else "incomplete"
        return (
            f"AcquisitionReader({str(self.path)!r}, n_records={self._n}, "
            f"resolution_s={self.resolution_s!r}, {state})"
        )


class StoreTickSource(TickSource):
    """The committed records of an acquisition store as a
    :class:`~probing.stream.TickSource`: ranges are read (and decompressed) on demand,
    so a stream of any length is probed in the memory of one chunk."""

    has_channels = True

    def __init__(self, reader: AcquisitionReader) -> None:
        self.reader = reader
        self.n = reader.n_records

    def read(self, start: int, stop: int) -> np.ndarray:
        return self.reader.read_ticks(start, stop)

    def read_channels(self, start: int, stop: int) -> np.ndarray:
        return self.reader.read_channels(start, stop)

    def __reduce__(self) -> tuple[Callable[..., StoreTickSource], tuple[str, int]]:
        # travels as the store's path (Dask workers open it again)
        return (_reopen_source, (str(self.reader.path), self.n))


def _reopen_source(path: str, n: int) -> StoreTickSource:
    src = StoreTickSource(AcquisitionReader(path))
    src.n = n
    return src


def open_acquisition(path: str | Path) -> AcquisitionReader:
    """Open an acquisition store for reading (works while a writer appends to it)."""
    return AcquisitionReader(path)
