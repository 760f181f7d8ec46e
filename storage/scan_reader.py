"""Reading scan stores (also while they are written): :class:`ScanReader`, :func:`open_scan`.

Layout: see :mod:`storage.layout` and ``FORMAT.md``.
"""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from fluxprobe.errors import InputError, StorageError, StreamError
from fluxprobe.probing.stream import Stream

from ._writer import exact_from_attrs
from ._zarrio import (
    check_chunks_present,
    check_sentinel,
    open_array,
    open_root,
    read_committed,
    read_slice,
)
from .layout import FORMAT_VERSION, PIXEL_DONE, SCAN
from .scan_grid import scan_order

__all__ = ["ScanReader", "open_scan"]

_NS = Fraction(1, 10**9)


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

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.refresh()

    def refresh(self) -> ScanReader:
        """Re-read the committed state (a consistent prefix, see
        :func:`storage._zarrio.read_committed`)."""
        return read_committed(self.path, self._load)

    def _load(self) -> ScanReader:
        group = open_root(self.path, mode="r", kind=SCAN)
        attrs: dict[str, Any] = dict(group.attrs)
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
        self._moffsets = self._start_ns = None
        if "marker_offsets" in group:  # stores written before per-pixel markers lack them
            n_markers = int(attrs.get("n_markers", 0))
            for name, count in (
                ("markers/ticks", n_markers),
                ("markers/channels", n_markers),
                ("marker_offsets", done + 1),
                ("pixel_start_ns", done),
            ):
                arr = open_array(group, name, p)
                check_chunks_present(p, name, arr, count)
                arrays[name] = arr
            self._moffsets = read_slice(p, "marker_offsets", arrays["marker_offsets"], 0, done + 1)
            check_sentinel(p, "marker_offsets", self._moffsets, self._moffsets < 0, 0, pc)
            if self._moffsets[-1] != n_markers:
                raise StorageError(f"store {p}: marker_offsets and n_markers disagree")
            self._start_ns = read_slice(p, "pixel_start_ns", arrays["pixel_start_ns"], 0, done)
        self._start_ticks = None
        if attrs.get("start_clock") == "device" and "pixel_start_ticks" in group:
            arr = open_array(group, "pixel_start_ticks", p)
            check_chunks_present(p, "pixel_start_ticks", arr, done)
            self._start_ticks = read_slice(p, "pixel_start_ticks", arr, 0, done)
            check_sentinel(p, "pixel_start_ticks", self._start_ticks, self._start_ticks < 0, 0, pc)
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

    def to_image(self, values: ArrayLike) -> np.ndarray:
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

    @property
    def has_markers(self) -> bool:
        """Whether the store keeps per-pixel marker records and start times."""
        return self._moffsets is not None

    def pixel_markers(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        """One pixel's marker records: (ticks int64[K] from the pixel's own start, codes
        uint8[K]: 0 = sync event, 1..15 = external-marker bit mask); empty for a store
        written before per-pixel markers."""
        i = self._check_pixel(index)
        if self._moffsets is None:
            return np.empty(0, np.int64), np.empty(0, np.uint8)
        a, b = int(self._moffsets[i]), int(self._moffsets[i + 1])
        arr_t, arr_c = self._arrays["markers/ticks"], self._arrays["markers/channels"]
        t = read_slice(self.path, "markers/ticks", arr_t, a, b)
        c = read_slice(self.path, "markers/channels", arr_c, a, b)
        check_sentinel(self.path, "markers/ticks", t, t < 0, a, arr_t.chunks[0])
        return t, c

    def pixel_start_ns(self, index: int) -> int | None:
        """Host clock at the start of one pixel's measurement (UTC ns since the epoch;
        None: not recorded).  A host clock: good to about a millisecond, not to a tick."""
        i = self._check_pixel(index)
        if self._start_ns is None or self._start_ns[i] < 0:
            return None
        return int(self._start_ns[i])

    def pixel_start_tick(self, index: int) -> int | None:
        """One pixel's start in ticks after pixel 0's start, from :meth:`pixel_start_ns`
        (exact integer arithmetic; as coarse as the host clock)."""
        t0, ti = self.pixel_start_ns(0), self.pixel_start_ns(index)
        if t0 is None or ti is None:
            return None
        return round((ti - t0) * _NS / self.resolution)

    @property
    def start_clock(self) -> str:
        """``"device"``: every pixel's start is known on the TDC's free-running clock
        (:attr:`device_start_ticks`, exact); ``"host"``: only the host clock dates them."""
        return "device" if self._start_ticks is not None else "host"

    @property
    def device_start_ticks(self) -> np.ndarray | None:
        """int64[pixels_done]: each pixel's tick 0 on the TDC's free-running clock, or None
        (``start_clock == "host"``).  Pixel ``i``'s tick τ is device tick ``start + τ``."""
        return None if self._start_ticks is None else self._start_ticks.copy()

    def all_ticks(self) -> list[np.ndarray]:
        """Every committed pixel's ticks (one read of the whole array, split by offsets)."""
        if not self._done:
            return []
        n = int(self._offsets[self._done])
        t = read_slice(self.path, "ticks", self._arrays["ticks"], 0, n)
        check_sentinel(self.path, "ticks", t, t < 0, 0, self._arrays["ticks"].chunks[0])
        return np.split(t, self._offsets[1 : self._done])

    def all_markers(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Every committed pixel's :meth:`pixel_markers` (one read of each array)."""
        if self._moffsets is None:
            e = (np.empty(0, np.int64), np.empty(0, np.uint8))
            return [e] * self._done
        n = int(self._moffsets[self._done]) if self._done else 0
        arr_t, arr_c = self._arrays["markers/ticks"], self._arrays["markers/channels"]
        t = read_slice(self.path, "markers/ticks", arr_t, 0, n)
        c = read_slice(self.path, "markers/channels", arr_c, 0, n)
        check_sentinel(self.path, "markers/ticks", t, t < 0, 0, arr_t.chunks[0])
        cut = self._moffsets[1 : self._done]
        return list(zip(np.split(t, cut), np.split(c, cut)))

    def pixel_stream(self, index: int) -> Stream:
        """One pixel as a :class:`probing.stream.Stream` with exposure ``dwell_time_s``."""
        t = self.pixel_ticks(index)
        if t.size == 0:
            raise StreamError(f"store {self.path}: pixel {index} holds no photons")
        return Stream(
            t, self.resolution, self.dwell_ticks * self.resolution, exposure_source="dwell time"
        )

    def __repr__(self) -> str:
        state = "complete" if self.complete else "incomplete"
        return (
            f"ScanReader({str(self.path)!r}, {self.nx}x{self.ny}, "
            f"pixels_done={self._done}, {state})"
        )


def open_scan(path: str | Path) -> ScanReader:
    """Open a scan store for reading."""
    return ScanReader(path)
