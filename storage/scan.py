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

import numpy as np

from fluxprobe.errors import InputError, StorageError, StreamError
from fluxprobe.probing.stream import Stream

from ._writer import (
    StoreWriter,
    check_chunk,
    exact_from_attrs,
    new_store,
    resolution_attrs,
    split_metadata,
)
from ._zarrio import (
    AppendColumns,
    check_chunks_present,
    check_sentinel,
    create_array,
    fsync_chunks,
    open_array,
    open_root,
    read_slice,
    software_version,
)
from .layout import (
    CHUNK_RECORDS,
    FORMAT_VERSION,
    PATTERNS,
    PIXEL_CHUNK,
    PIXEL_DONE,
    PIXEL_PENDING,
    SCAN,
    SCAN_RESERVED,
    TICK_FILL,
)

log = logging.getLogger(__name__)

__all__ = ["ScanReader", "ScanWriter", "grid_positions", "open_scan", "scan_order"]

_PIXEL_ARRAYS = ("offsets", "counts", "positions", "pixel_state")


def scan_order(nx: int, ny: int, pattern: str = "raster") -> tuple[np.ndarray, np.ndarray]:
    """Column and row of every pixel in scan order.

    Returns
    -------
    ix, iy : int64[nx·ny]
        Pixel ``i`` lies in column ``ix[i]``, row ``iy[i]``.  ``"raster"`` runs every row
        left to right; ``"serpentine"`` runs odd rows right to left.
    """
    if pattern not in PATTERNS:
        raise InputError(f"scan pattern must be one of {PATTERNS}, got {pattern!r}")
    i = np.arange(nx * ny, dtype=np.int64)
    iy, ix = np.divmod(i, nx)
    if pattern == "serpentine":
        odd = (iy % 2) == 1
        ix[odd] = nx - 1 - ix[odd]
    return ix, iy


def grid_positions(nx: int, ny: int, pattern: str, x_range, y_range) -> np.ndarray:
    """Nominal scanner (x, y) of every pixel in scan order: float64[nx·ny, 2].

    Column ``ix`` of ``nx`` lies at ``linspace(x_range[0], x_range[1], nx)[ix]`` (rows
    likewise); a coordinate whose range is None is NaN.
    """
    pos = np.full((nx * ny, 2), np.nan)
    ix, iy = scan_order(nx, ny, pattern)
    if x_range is not None:
        pos[:, 0] = np.linspace(x_range[0], x_range[1], nx)[ix]
    if y_range is not None:
        pos[:, 1] = np.linspace(y_range[0], y_range[1], ny)[iy]
    return pos


def _check_range(r, name: str):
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
    ):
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
        group = new_store(path, overwrite=overwrite)
        lock = self._acquire(path)
        try:
            create_array(
                group,
                "ticks",
                shape=(16 * chunk,),
                chunks=(chunk,),
                dtype=np.int64,
                fill_value=TICK_FILL,
                attributes={"units": "ticks"},
            )
            create_array(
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
                "complete": False,
                "utc_end": None,
                "software_version": software_version(),
                "events": [],
                "chunk_records": chunk,
                **md,
            }
            group.attrs.update(attrs)
        except BaseException:
            lock.release()
            raise
        self._setup(path, group, q, attrs, flush_interval_s, durable, lock)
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

    def _setup(self, path, group, q, attrs, flush_interval_s, durable, lock) -> None:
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

    def write_pixel(self, index: int, ticks, position: Sequence[float] | None = None) -> None:
        """Store the photons of one pixel.

        Parameters
        ----------
        index : int
            Scan-order index of the pixel; must be the next one (pixels come in order).
        ticks : int[M]
            The pixel's photon times in ticks from the pixel's own start, sorted,
            ``0 <= tick < dwell_ticks``.  May be empty.
        position : (float, float), optional
            Measured galvo position (x, y); default the nominal grid position.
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
            t = np.asarray(ticks)
            what = f"store {self.path} pixel {i}"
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
                        f"{what}: tick {t[-1]} lies beyond the dwell time of "
                        f"{self.dwell_ticks} ticks"
                    )
            if position is not None:
                try:
                    x, y = (float(v) for v in position)
                except (TypeError, ValueError):
                    raise InputError(f"{what}: position must be (x, y), got {position!r}") from None
                self._positions[i] = (x, y)
            self._ticks.extend([t])
            self._counts[i] = t.size
            self._offsets[i + 1] = self._offsets[i] + t.size
            self._state[i] = PIXEL_DONE
            self._done = i + 1
            if self._ticks.n_pending >= 8 * self._ticks.chunk:
                self._flush_locked()

    # ------------------------------------------------------------------ StoreWriter hooks
    def _write_data(self) -> dict | None:
        if self._done == self._flushed:
            return None
        n_ticks = self._ticks.write()
        pc = self._arrays["counts"].chunks[0]
        a = (self._flushed // pc) * pc
        b = min(math.ceil(self._done / pc) * pc, self.n_pixels)
        bo = min(((self._done // pc) + 1) * pc, self.n_pixels + 1)
        for name, mem, hi in (
            ("offsets", self._offsets, bo),
            ("counts", self._counts, b),
            ("positions", self._positions, b),
            ("pixel_state", self._state, b),
        ):
            try:
                self._arrays[name][a:hi] = mem[a:hi]
            except Exception as exc:
                raise StorageError(
                    f"store {self.path}: writing array {name!r} failed: {type(exc).__name__}: {exc}"
                ) from None
            if self._durable:
                fsync_chunks(self.path, name, mem.ndim, a // pc, math.ceil(hi / pc))
        return {"pixels_done": self._done, "n_ticks": n_ticks}

    def _after_commit(self) -> None:
        self._ticks.committed(self._ticks.n_total)
        self._flushed = self._done

    def _trim(self) -> None:
        self._ticks.trim()

    def _complete_value(self, complete: bool) -> bool:
        if complete and self._done < self.n_pixels:
            log.warning(
                "store %s: closed with %d of %d pixels; marked incomplete",
                self.path,
                self._done,
                self.n_pixels,
            )
        return bool(complete) and self._done == self.n_pixels


class ScanReader:
    """Read a scan store (also while it is being written).

    Attributes
    ----------
    path : Path
    attrs : dict
        Root attributes of the snapshot taken at opening / :meth:`refresh`.
    nx, ny, n_pixels : int
    pattern : str
    resolution : Fraction
        Exact tick length in seconds.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.refresh()

    def refresh(self) -> ScanReader:
        """Re-read the committed state."""
        group = open_root(self.path, mode="r", kind=SCAN)
        attrs = dict(group.attrs)
        version = attrs.get("format_version")
        if not isinstance(version, int) or version > FORMAT_VERSION:
            raise StorageError(
                f"store {self.path}: format_version {version!r} is newer than "
                f"this software reads ({FORMAT_VERSION})"
            )
        try:
            self.nx, self.ny = int(attrs["nx"]), int(attrs["ny"])
            done, n_ticks = int(attrs["pixels_done"]), int(attrs["n_ticks"])
            self.dwell_ticks = int(attrs["dwell_ticks"])
        except (KeyError, TypeError, ValueError) as exc:
            raise StorageError(
                f"store {self.path}: attribute {exc} is missing or invalid"
            ) from None
        self.n_pixels = self.nx * self.ny
        self.pattern = attrs.get("pattern", "raster")
        self.resolution = exact_from_attrs(attrs, self.path)
        arrays = {}
        for name, count in (
            ("ticks", n_ticks),
            ("offsets", done + 1),
            ("counts", done),
            ("positions", done),
            ("pixel_state", done),
        ):
            arr = open_array(group, name, self.path)
            check_chunks_present(self.path, name, arr, count)
            arrays[name] = arr
        p = self.path
        offsets = read_slice(p, "offsets", arrays["offsets"], 0, done + 1)
        counts = read_slice(p, "counts", arrays["counts"], 0, done)
        state = read_slice(p, "pixel_state", arrays["pixel_state"], 0, done)
        pc = arrays["counts"].chunks[0]
        check_sentinel(p, "offsets", offsets, offsets < 0, 0, pc)
        check_sentinel(p, "counts", counts, counts < 0, 0, pc)
        check_sentinel(p, "pixel_state", state, state != PIXEL_DONE, 0, pc)
        if offsets[-1] != n_ticks or not np.array_equal(np.diff(offsets), counts):
            raise StorageError(
                f"store {p}: offsets, counts and n_ticks disagree; the store is damaged"
            )
        self._arrays = arrays
        self._offsets, self._counts, self._state = offsets, counts, state
        self._positions = read_slice(p, "positions", arrays["positions"], 0, done)
        self.attrs = attrs
        self._done = done
        return self

    @property
    def pixels_done(self) -> int:
        """Committed pixels, a prefix of the scan order."""
        return self._done

    @property
    def complete(self) -> bool:
        """Whether every pixel was written and the writer closed the store normally."""
        return bool(self.attrs.get("complete", False))

    @property
    def resolution_s(self) -> float:
        """Tick length in seconds."""
        return float(self.resolution)

    @property
    def dwell_time_s(self) -> float:
        """Exposure of each pixel in seconds."""
        return float(self.attrs["dwell_time_s"])

    @property
    def offsets(self) -> np.ndarray:
        """int64[pixels_done + 1]: pixel ``i`` owns ``ticks[offsets[i]:offsets[i+1]]``."""
        return self._offsets

    @property
    def counts(self) -> np.ndarray:
        """int64[pixels_done]: photons per committed pixel."""
        return self._counts

    @property
    def positions(self) -> np.ndarray:
        """float64[pixels_done, 2]: galvo position (x, y) of each committed pixel."""
        return self._positions

    @property
    def pixel_state(self) -> np.ndarray:
        """uint8[pixels_done]: 1 for every committed pixel (0 = not acquired)."""
        return self._state

    def pixel_xy(self, index: int) -> tuple[int, int]:
        """Column and row (ix, iy) of scan-order pixel ``index``."""
        ix, iy = scan_order(self.nx, self.ny, self.pattern)
        return int(ix[index]), int(iy[index])

    def to_image(self, values) -> np.ndarray:
        """Arrange per-pixel values (scan order, length ≤ n_pixels) as a [ny, nx] image.

        Pixels without a value are NaN.
        """
        v = np.asarray(values, dtype=np.float64)
        if v.ndim != 1 or v.size > self.n_pixels:
            raise InputError(f"values must be 1-D with at most {self.n_pixels} entries")
        img = np.full((self.ny, self.nx), np.nan)
        ix, iy = scan_order(self.nx, self.ny, self.pattern)
        img[iy[: v.size], ix[: v.size]] = v
        return img

    def _check_pixel(self, index: int) -> int:
        i = int(index)
        if not 0 <= i < self.n_pixels:
            raise InputError(f"store {self.path}: pixel {i} outside 0..{self.n_pixels - 1}")
        if i >= self._done:
            raise InputError(
                f"store {self.path}: pixel {i} not acquired yet "
                f"({self._done} of {self.n_pixels} pixels done)"
            )
        return i

    def pixel_ticks(self, index: int) -> np.ndarray:
        """int64 ticks of one pixel, from the pixel's own start."""
        i = self._check_pixel(index)
        a, b = int(self._offsets[i]), int(self._offsets[i + 1])
        t = read_slice(self.path, "ticks", self._arrays["ticks"], a, b)
        check_sentinel(self.path, "ticks", t, t < 0, a, self._arrays["ticks"].chunks[0])
        return t

    def pixel_stream(self, index: int) -> Stream:
        """One pixel as a :class:`probing.stream.Stream` with exposure ``dwell_time_s``."""
        t = self.pixel_ticks(index)
        if t.size == 0:
            raise StreamError(f"store {self.path}: pixel {index} holds no photons")
        return Stream(t, self.resolution, float(self.dwell_ticks * self.resolution))

    def __repr__(self) -> str:
        state = "complete" if self.complete else "incomplete"
        return (
            f"ScanReader({str(self.path)!r}, {self.nx}x{self.ny}, "
            f"pixels_done={self._done}, {state})"
        )


def open_scan(path: str | Path) -> ScanReader:
    """Open a scan store for reading."""
    return ScanReader(path)
