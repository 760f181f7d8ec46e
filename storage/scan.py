"""Scan stores: one photon stream per pixel of a 2-D galvo scan, written pixel by pixel.

Layout: see :mod:`storage.layout` and ``FORMAT.md``.  Pixels are committed in scan order,
so a store left by a crash holds a prefix of the scan (``pixels_done`` pixels) and
:meth:`ScanWriter.resume` continues with the next pixel.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import zarr

from fluxprobe.errors import InputError, StorageError, StreamError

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
    create_array,
    create_event_arrays,
    fsync_chunks,
    open_array,
    read_slice,
    software_version,
)
from .layout import (
    CHANNEL_FILL,
    CHUNK_RECORDS,
    FORMAT_VERSION,
    MARKER_CHUNK_RECORDS,
    PATTERNS,
    PIXEL_CHUNK,
    PIXEL_DONE,
    PIXEL_PENDING,
    SCAN,
    SCAN_RESERVED,
    TICK_FILL,
)
from .scan_grid import grid_positions, scan_order
from .scan_reader import ScanReader, open_scan  # re-exported: ``storage.scan`` stays one door

log = logging.getLogger(__name__)

__all__ = ["ScanReader", "ScanWriter", "grid_positions", "open_scan", "scan_order"]

_PIXEL_ARRAYS = ("offsets", "counts", "positions", "pixel_state")
#: per-pixel marker records and start times (absent in stores written before them)
_MARKER_ARRAYS = ("markers/ticks", "markers/channels")
_PIXEL_MARKER_ARRAYS = ("marker_offsets", "pixel_start_ns")


def _check_range(r: Sequence[float] | None, name: str) -> list[float] | None:
    if r is None:
        return None
    try:
        a, b = (float(v) for v in r)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a pair (start, stop), got {r!r}") from None
    if not (math.isfinite(a) and math.isfinite(b)):
        raise InputError(f"{name} must be finite, got {r!r}")
    return [a, b]


def _dwell_ticks(dwell_time_s: float, q: Fraction) -> int:
    d = float(dwell_time_s)
    if not math.isfinite(d) or d <= 0:
        raise InputError(f"dwell_time_s must be a positive number of seconds, got {d!r}")
    return math.ceil(Fraction(repr(d)) / q)


class ScanWriter(StoreWriter):
    """Write a 2-D scan to a scan store, one pixel at a time, in scan order.

    Parameters
    ----------
    path : str or Path
        Store directory to create.
    nx, ny : int
        Pixels per row and number of rows.
    resolution_s : float, Fraction or str
        Tick length in seconds.
    dwell_time_s : float
        Exposure of each pixel in seconds; every pixel tick is below it.
    pattern : {"raster", "serpentine"}
        Order in which the galvos visit the pixels (see :func:`scan_order`).
    x_range, y_range : (float, float), optional
        Nominal galvo coordinates of the first and last column / row; they give each
        pixel's default position.
    metadata : mapping, optional
        ``device``, ``dead_time_s``, ``scene``, ``utc_start`` and further JSON keys.
    flush_interval_s : float
        Longest time in seconds that a written pixel stays uncommitted.
    chunk_records, pixel_chunk : int
        Rows per chunk of ``ticks`` and of the per-pixel arrays.
    durable : bool
        fsync data before committing it.
    overwrite : bool
        Replace an existing store.
    """

    kind = SCAN
    _reserved = SCAN_RESERVED

    def __init__(
        self,
        path: str | Path,
        nx: int,
        ny: int,
        resolution_s: float | Fraction | str,
        dwell_time_s: float,
        *,
        pattern: str = "raster",
        x_range: Sequence[float] | None = None,
        y_range: Sequence[float] | None = None,
        metadata: Mapping | None = None,
        flush_interval_s: float = 0.5,
        chunk_records: int = CHUNK_RECORDS,
        pixel_chunk: int = PIXEL_CHUNK,
        durable: bool = True,
        overwrite: bool = False,
    ) -> None:
        path = Path(path)
        nx = check_chunk(nx, "nx")
        ny = check_chunk(ny, "ny")
        if pattern not in PATTERNS:
            raise InputError(f"scan pattern must be one of {PATTERNS}, got {pattern!r}")
        q, res_attrs = resolution_attrs(resolution_s)
        dwell_ticks = _dwell_ticks(dwell_time_s, q)
        x_range = _check_range(x_range, "x_range")
        y_range = _check_range(y_range, "y_range")
        chunk = check_chunk(chunk_records, "chunk_records")
        pchunk = check_chunk(pixel_chunk, "pixel_chunk")
        md = split_metadata(metadata, SCAN_RESERVED, path)
        n = nx * ny

        def build(group: zarr.Group) -> dict[str, Any]:
            create_array(
                group,
                "ticks",
                shape=(16 * chunk,),
                chunks=(chunk,),
                dtype=np.int64,
                fill_value=TICK_FILL,
                attributes={"units": "ticks"},
            )
            offsets = create_array(
                group,
                "offsets",
                shape=(n + 1,),
                chunks=(pchunk,),
                dtype=np.int64,
                fill_value=TICK_FILL,
            )
            create_array(
                group, "counts", shape=(n,), chunks=(pchunk,), dtype=np.int64, fill_value=TICK_FILL
            )
            create_array(
                group,
                "positions",
                shape=(n, 2),
                chunks=(pchunk, 2),
                dtype=np.float64,
                fill_value=float("nan"),
            )
            create_array(
                group,
                "pixel_state",
                shape=(n,),
                chunks=(pchunk,),
                dtype=np.uint8,
                fill_value=PIXEL_PENDING,
            )
            markers = group.create_group("markers")
            create_event_arrays(markers, 4 * MARKER_CHUNK_RECORDS, MARKER_CHUNK_RECORDS)
            marker_offsets = create_array(
                group,
                "marker_offsets",
                shape=(n + 1,),
                chunks=(pchunk,),
                dtype=np.int64,
                fill_value=TICK_FILL,
            )
            create_array(
                group,
                "pixel_start_ns",
                shape=(n,),
                chunks=(pchunk,),
                dtype=np.int64,
                fill_value=TICK_FILL,
                attributes={"units": "ns", "clock": "host UTC"},
            )
            create_array(
                group,
                "pixel_start_ticks",
                shape=(n,),
                chunks=(pchunk,),
                dtype=np.int64,
                fill_value=TICK_FILL,
                attributes={"units": "ticks", "clock": "device (free-running)"},
            )
            for arr in (offsets, marker_offsets):  # pixel 0 starts at row 0: a
                arr[0:1] = np.zeros(1, np.int64)  # reader finds the chunk it checks
            attrs = {
                "format": SCAN,
                "format_version": FORMAT_VERSION,
                "nx": nx,
                "ny": ny,
                "n_pixels": n,
                "pattern": pattern,
                "x_range": x_range,
                "y_range": y_range,
                "dwell_time_s": float(dwell_time_s),
                "dwell_ticks": dwell_ticks,
                **res_attrs,
                "pixels_done": 0,
                "n_ticks": 0,
                "n_markers": 0,
                "start_clock": "host",
                "complete": False,
                "utc_end": None,
                "software_version": software_version(),
                "events": [],
                "chunk_records": chunk,
                **md,
            }
            return attrs

        self._create(
            path,
            SCAN,
            build,
            q=q,
            flush_interval_s=flush_interval_s,
            durable=durable,
            overwrite=overwrite,
        )
        log.info("scan store %s created (%d x %d pixels)", path, nx, ny)

    @classmethod
    def resume(
        cls, path: str | Path, *, flush_interval_s: float = 0.5, durable: bool = True
    ) -> ScanWriter:
        """Reopen a scan store to write its remaining pixels (e.g. after a crash)."""
        path = Path(path)
        group, lock = cls._reopen(path, SCAN)
        try:
            attrs = dict(group.attrs)
            q = exact_from_attrs(attrs, path)
            self = cls.__new__(cls)
            self._setup(path, group, q, attrs, flush_interval_s, durable, lock)
        except BaseException:
            lock.release()
            raise
        self.record_event("resumed", {"pixels_done": self._done})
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
        self.nx, self.ny = int(attrs["nx"]), int(attrs["ny"])
        self.n_pixels = self.nx * self.ny
        self.pattern = attrs["pattern"]
        self.dwell_ticks = int(attrs["dwell_ticks"])
        done = int(attrs.get("pixels_done", 0))
        n_ticks = int(attrs.get("n_ticks", 0))
        self._ticks = AppendColumns(path, group, ("ticks",), (TICK_FILL,), n_ticks, durable=durable)
        self._arrays = {
            name: open_array(group, name, path, for_writing=True) for name in _PIXEL_ARRAYS
        }
        n = self.n_pixels
        self._offsets = np.full(n + 1, TICK_FILL, np.int64)
        self._counts = np.full(n, TICK_FILL, np.int64)
        self._positions = grid_positions(
            self.nx, self.ny, self.pattern, attrs.get("x_range"), attrs.get("y_range")
        )
        self._state = np.zeros(n, np.uint8)
        self._offsets[0] = 0
        self._has_markers = "marker_offsets" in group
        self._moffsets = np.full(n + 1, TICK_FILL, np.int64)
        self._start_ns = np.full(n, TICK_FILL, np.int64)
        self._start_ticks = np.full(n, TICK_FILL, np.int64)
        self._has_device_starts = "pixel_start_ticks" in group  # older stores lack it
        if self._has_device_starts:
            self._arrays["pixel_start_ticks"] = open_array(
                group, "pixel_start_ticks", path, for_writing=True
            )
            if done:
                self._start_ticks[:done] = read_slice(
                    path, "pixel_start_ticks", self._arrays["pixel_start_ticks"], 0, done
                )
        self._moffsets[0] = 0
        if self._has_markers:
            n_markers = int(attrs.get("n_markers", 0))
            self._markers = AppendColumns(
                path, group, _MARKER_ARRAYS, (TICK_FILL, CHANNEL_FILL), n_markers, durable=durable
            )
            for name in _PIXEL_MARKER_ARRAYS:
                self._arrays[name] = open_array(group, name, path, for_writing=True)
            if done:
                self._moffsets[: done + 1] = read_slice(
                    path, "marker_offsets", self._arrays["marker_offsets"], 0, done + 1
                )
                self._start_ns[:done] = read_slice(
                    path, "pixel_start_ns", self._arrays["pixel_start_ns"], 0, done
                )
        if done:
            self._offsets[: done + 1] = read_slice(
                path, "offsets", self._arrays["offsets"], 0, done + 1
            )
            self._counts[:done] = read_slice(path, "counts", self._arrays["counts"], 0, done)
            self._positions[:done] = read_slice(
                path, "positions", self._arrays["positions"], 0, done
            )
            self._state[:done] = read_slice(
                path, "pixel_state", self._arrays["pixel_state"], 0, done
            )
            if self._offsets[done] != n_ticks or (self._state[:done] != PIXEL_DONE).any():
                raise StorageError(
                    f"store {path}: per-pixel arrays disagree with "
                    "'pixels_done'; the store is damaged"
                )
        self._done = done  # pixels accepted
        self._flushed = done  # pixels committed
        self._start(path, group, flush_interval_s, durable, lock)

    # ------------------------------------------------------------------ writing
    @property
    def pixels_done(self) -> int:
        """Pixels accepted so far (committed or buffered)."""
        return self._done

    @property
    def pixels_committed(self) -> int:
        """Pixels committed to disk (what readers see, what a resume continues from)."""
        return self._flushed

    def write_pixel(
        self,
        index: int,
        ticks: npt.ArrayLike,
        position: Sequence[float] | None = None,
        *,
        marker_ticks: npt.ArrayLike | None = None,
        marker_channels: npt.ArrayLike | None = None,
        start_ns: int | None = None,
        start_tick: int | None = None,
    ) -> None:
        """Store the photons (and marker records) of one pixel.

        Parameters
        ----------
        index : int
            Scan-order index of the pixel; must be the next one (pixels come in order).
        ticks : int[M]
            The pixel's photon times in ticks from the pixel's own start, sorted,
            ``0 <= tick < dwell_ticks``.  May be empty.
        position : (float, float), optional
            Measured galvo position (x, y); default the nominal grid position.
        marker_ticks : int[K], optional
            The pixel's marker records, ticks from the pixel's own start, sorted,
            ``0 <= tick < dwell_ticks``.
        marker_channels : int[K], optional
            Their codes: 0 = sync event, 1..15 = external-marker bit mask.
        start_ns : int, optional
            Host clock (UTC, ns since the Unix epoch) at the start of the pixel's
            measurement; -1 or None: unknown.
        start_tick : int, optional
            The TDC's free-running clock (ticks) at the start of the pixel's measurement
            (:attr:`drivers.tdc.Tdc.start_tick`); None: the device keeps no such clock.
            The store's ``start_clock`` is ``"device"`` while every pixel has one.
        """
        with self._mutex:
            self._check_open()
            i = int(index)
            if self._done >= self.n_pixels:
                raise InputError(
                    f"store {self.path}: all {self.n_pixels} pixels are already written"
                )
            if i != self._done:
                raise InputError(
                    f"store {self.path}: pixels must be written in scan "
                    f"order: expected pixel {self._done}, got {i}"
                )
            what = f"store {self.path} pixel {i}"
            t = self._check_ticks(what, ticks)
            if position is not None:
                try:
                    x, y = (float(v) for v in position)
                except (TypeError, ValueError):
                    raise InputError(f"{what}: position must be (x, y), got {position!r}") from None
                self._positions[i] = (x, y)
            if start_tick is not None and int(start_tick) < 0:
                raise InputError(f"{what}: start_tick must be >= 0, got {start_tick}")
            mt, mc = self._check_markers(what, marker_ticks, marker_channels)
            self._ticks.extend([t])
            if self._has_markers:
                if mt.size:
                    self._markers.extend([mt, mc])
                self._moffsets[i + 1] = self._moffsets[i] + mt.size
                self._start_ns[i] = -1 if start_ns is None else int(start_ns)
            elif mt.size:
                log.warning("store %s predates per-pixel markers: pixel %d's dropped", self.path, i)
            self._start_ticks[i] = -1 if start_tick is None else int(start_tick)
            self._counts[i] = t.size
            self._offsets[i + 1] = self._offsets[i] + t.size
            self._state[i] = PIXEL_DONE
            self._done = i + 1
            if self._ticks.n_pending >= 8 * self._ticks.chunk:
                self._flush_locked()

    def _check_ticks(self, what: str, ticks: npt.ArrayLike) -> np.ndarray:
        """A pixel's photon ticks as int64, or one clear error: 1-D integers, sorted,
        ``0 <= tick < dwell_ticks``."""
        t = np.asarray(ticks)
        if t.ndim != 1 or (t.size and t.dtype.kind not in "iu"):
            raise InputError(f"{what}: ticks must be a 1-D integer array")
        t = np.ascontiguousarray(t, dtype=np.int64)
        if t.size:
            if t.min() < 0:
                raise StreamError(f"{what}: negative tick {t.min()}")
            dec = np.flatnonzero(np.diff(t) < 0)
            if dec.size:
                j = int(dec[0]) + 1
                raise StreamError(f"{what}: ticks not sorted at index {j}")
            if t[-1] >= self.dwell_ticks:
                raise StreamError(
                    f"{what}: tick {t[-1]} lies beyond the dwell time of {self.dwell_ticks} ticks"
                )
        return t

    def _check_markers(
        self, what: str, ticks: npt.ArrayLike | None, channels: npt.ArrayLike | None
    ) -> tuple[np.ndarray, np.ndarray]:
        if ticks is None or np.size(ticks) == 0:
            return np.empty(0, np.int64), np.empty(0, np.uint8)
        t = np.asarray(ticks)
        c = np.asarray(channels) if channels is not None else None
        if t.ndim != 1 or t.dtype.kind not in "iu" or c is None or c.shape != t.shape:
            raise InputError(f"{what}: marker ticks and codes must be 1-D integer arrays alike")
        if c.dtype.kind not in "iu" or c.min() < 0 or c.max() > 254:
            raise InputError(f"{what}: marker codes must be 0..254")
        t = np.ascontiguousarray(t, dtype=np.int64)
        if t[0] < 0 or t[-1] >= self.dwell_ticks or np.any(np.diff(t) < 0):
            raise StreamError(f"{what}: marker ticks must be sorted within 0..dwell_ticks")
        return t, c.astype(np.uint8)

    # ------------------------------------------------------------------ StoreWriter hooks
    def _write_data(self) -> dict | None:
        if self._done == self._flushed:
            return None
        n_ticks = self._ticks.write()
        out: dict[str, Any] = {"pixels_done": self._done, "n_ticks": n_ticks}
        arrays = [
            ("offsets", self._offsets, True),
            ("counts", self._counts, False),
            ("positions", self._positions, False),
            ("pixel_state", self._state, False),
        ]
        if self._has_markers:
            out["n_markers"] = self._markers.write()
            arrays += [
                ("marker_offsets", self._moffsets, True),
                ("pixel_start_ns", self._start_ns, False),
            ]
        if self._has_device_starts:
            arrays.append(("pixel_start_ticks", self._start_ticks, False))
            dev = bool(self._done) and bool((self._start_ticks[: self._done] >= 0).all())
            out["start_clock"] = "device" if dev else "host"
        pc = self._arrays["counts"].chunks[0]
        a = (self._flushed // pc) * pc
        b = min(math.ceil(self._done / pc) * pc, self.n_pixels)
        bo = min(((self._done // pc) + 1) * pc, self.n_pixels + 1)
        for name, mem, edges in arrays:
            hi = bo if edges else b
            try:
                self._arrays[name][a:hi] = mem[a:hi]
            except Exception as exc:
                raise StorageError(
                    f"store {self.path}: writing array {name!r} failed: {type(exc).__name__}: {exc}"
                ) from None
            if self._durable:
                fsync_chunks(self.path, name, mem.ndim, a // pc, math.ceil(hi / pc))
        return out

    def _after_commit(self) -> None:
        self._ticks.committed(self._ticks.n_total)
        if self._has_markers:
            self._markers.committed(self._markers.n_total)
        self._flushed = self._done

    def _trim(self) -> None:
        self._ticks.trim()
        if self._has_markers:
            self._markers.trim()

    def _complete_value(self, complete: bool) -> bool:
        if complete and self._done < self.n_pixels:
            log.warning(
                "store %s: closed with %d of %d pixels; marked incomplete",
                self.path,
                self._done,
                self.n_pixels,
            )
        return bool(complete) and self._done == self.n_pixels
