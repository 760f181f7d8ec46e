"""Timestamp streams: int64 ticks, the tick length and the exposure.

A :class:`Stream` is what every probing engine consumes.  It is validated once, at
construction: 1-D, integer dtype, non-negative, sorted ascending, all ticks inside the
exposure.  Errors name the problem and the index of the first offending element.  A stream
without timestamps is a measurement only when its exposure is given (a dark measurement of
known length: dc = 0); without an exposure it is refused.  The probing engines need photons
(:meth:`Stream.require_photons`); :func:`probing.pipeline.run_probe` answers an empty stream
itself (dc = 0, no components, a warning).

Streams of any size.  The ticks are held by a :class:`TickSource`: an array in memory
(:class:`ArraySource`), a memory-mapped ``.npy`` (:class:`ArraySource` over an
``np.memmap``: each range read is copied and its pages handed back to the kernel), or a
reader of a store or file that decodes ranges on demand (``storage`` implements those; a
source has ``n`` and ``read(start, stop)``).  A stream longer than its ``chunk_photons``
setting (:data:`DEFAULT_CHUNK_PHOTONS` unless given) is *chunked*: it is validated in one
pass over its chunks, and every stage of a probe reads it with :meth:`Stream.chunks`, one
chunk of at most ``chunk_photons`` ticks at a time, so memory is bounded by that setting
and not by the photon count.  A stream that fits in one chunk is one chunk, the array
itself: nothing changes for it.  :attr:`Stream.ticks` of a stream whose source is not an
array loads every tick (the way out for code that needs them all: it says so in the log).
"""

from __future__ import annotations

import ctypes
import logging
import math
import mmap
from collections.abc import Callable, Iterator
from fractions import Fraction
from typing import TypeVar

import numpy as np
from numpy.typing import ArrayLike

from fluxprobe.errors import StreamError

from .heap import trim
from .phase import exact_resolution, parse_exact

__all__ = [
    "DEFAULT_CHUNK_PHOTONS",
    "ArraySource",
    "FilteredSource",
    "Stream",
    "TickSource",
    "map_halves",
    "validate_ticks",
]

log = logging.getLogger(__name__)
T = TypeVar("T")

#: Photons a stage holds at once (the ``chunk_photons`` setting): 2^21 ticks, ~16 MB of
#: int64 and ~250 MB of a NUFFT pass's per-photon work arrays per worker thread.
DEFAULT_CHUNK_PHOTONS = 1 << 21
#: Smallest chunk setting accepted (tests use small ones to exercise the chunked paths).
MIN_CHUNK_PHOTONS = 16


def validate_ticks(ticks: object, *, name: str = "stream", allow_empty: bool = False) -> np.ndarray:
    """Check a tick array and return it as a contiguous int64 array.

    ``allow_empty``: an empty array (of any integer or float dtype: it holds no value to
    check) is returned as int64[0] instead of refused.

    Raises
    ------
    StreamError
        One line naming the problem and, where it applies, the first bad index.
    """
    arr = np.asarray(ticks)
    if arr.ndim != 1:
        raise StreamError(f"{name}: ticks must be a 1-D array, got shape {arr.shape}")
    if arr.size == 0:
        if allow_empty and arr.dtype.kind in "iuf":
            return np.zeros(0, np.int64)
        raise StreamError(_EMPTY.format(name=name))
    return _check_chunk(arr, 0, None, name)


_EMPTY = (
    "{name}: stream is empty (no timestamps); give its exposure to probe a measurement "
    "without photons (dc = 0)"
)


def _check_chunk(arr: np.ndarray, offset: int, prev: int | None, name: str) -> np.ndarray:
    """Validate ticks ``offset … offset+len`` of a stream (``prev``: the tick before them)."""
    if arr.dtype.kind not in "iu":
        raise StreamError(f"{name}: ticks must be integers, got dtype {arr.dtype}")
    if arr.dtype.kind == "u" and arr.dtype.itemsize == 8:
        big = np.flatnonzero(arr > np.iinfo(np.int64).max)
        if big.size:
            raise StreamError(f"{name}: tick at index {offset + big[0]} exceeds the int64 range")
    arr = np.ascontiguousarray(arr, dtype=np.int64)
    if arr.size == 0:
        return arr
    neg = np.flatnonzero(arr < 0)
    if neg.size:
        i = int(neg[0])
        raise StreamError(f"{name}: negative tick {arr[i]} at index {offset + i}")
    if prev is not None and int(arr[0]) < prev:
        raise StreamError(
            f"{name}: ticks not sorted ascending: tick {arr[0]} at index {offset} follows {prev}"
        )
    dec = np.flatnonzero(np.diff(arr) < 0)
    if dec.size:
        i = int(dec[0]) + 1
        raise StreamError(
            f"{name}: ticks not sorted ascending: tick {arr[i]} at index {offset + i} "
            f"follows {arr[i - 1]}"
        )
    return arr


# ---------------------------------------------------------------------------- sources
class TickSource:
    """Where a stream's ticks live: ``n`` ticks, read by ranges.

    Subclasses implement :meth:`read` (int64 ticks ``start:stop``, sorted; the caller does
    not keep the array beyond its chunk) and, when they know detector channels,
    :meth:`read_channels`; :meth:`head` gives the leading ``stop`` ticks as a source.
    """

    n: int = 0
    has_channels: bool = False

    def read(self, start: int, stop: int) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def read_channels(self, start: int, stop: int) -> np.ndarray | None:
        return None

    def head(self, stop: int) -> TickSource:
        return _HeadSource(self, stop)

    def tick(self, i: int) -> int:
        """The tick at index ``i``."""
        return int(self.read(i, i + 1)[0])

    def searchsorted(self, value: int, side: str = "left") -> int:
        """Index at which ``value`` would be inserted (numpy's rule), by bisection."""
        lo, hi = 0, self.n
        while lo < hi:
            mid = (lo + hi) // 2
            t = self.tick(mid)
            if t < value or (side == "right" and t == value):
                lo = mid + 1
            else:
                hi = mid
        return lo


class _HeadSource(TickSource):
    def __init__(self, base: TickSource, stop: int) -> None:
        self.base, self.n = base, int(stop)
        self.has_channels = base.has_channels

    def read(self, start: int, stop: int) -> np.ndarray:
        return self.base.read(start, min(stop, self.n))

    def read_channels(self, start: int, stop: int) -> np.ndarray | None:
        return self.base.read_channels(start, min(stop, self.n))

    def head(self, stop: int) -> TickSource:
        return _HeadSource(self.base, min(int(stop), self.n))


_LIBC: ctypes.CDLL | None = None


def _release_pages(view: np.ndarray) -> None:
    """Hand the pages under a memory-mapped range back to the kernel (``MADV_DONTNEED``):
    read pages of a file mapping stay in the process's resident set until then."""
    global _LIBC
    if view.size == 0:
        return
    try:
        if _LIBC is None:
            _LIBC = ctypes.CDLL(None, use_errno=True)
            _LIBC.madvise.argtypes = [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_int]
        page = mmap.PAGESIZE
        a = view.ctypes.data
        b = a + view.nbytes
        a0 = (a + page - 1) // page * page  # whole pages inside the range only
        b0 = b // page * page
        if b0 > a0:
            _LIBC.madvise(a0, b0 - a0, 4)  # MADV_DONTNEED (Linux)
    except (OSError, AttributeError):  # pragma: no cover - not Linux: pages stay
        pass


class ArraySource(TickSource):
    """Ticks in an array: in memory (ranges are views) or an ``np.memmap`` (ranges are
    copied and their pages released, so a mapped file never becomes resident as a whole).

    The array must hold sorted non-negative integer ticks; :class:`Stream` checks that.
    """

    def __init__(self, ticks: np.ndarray, channels: np.ndarray | None = None) -> None:
        self.array = ticks
        self.channels = channels
        self.n = int(ticks.shape[0])
        self.has_channels = channels is not None
        self.mapped = isinstance(ticks, np.memmap) or isinstance(
            getattr(ticks, "base", None), mmap.mmap
        )

    def read(self, start: int, stop: int) -> np.ndarray:
        v = self.array[start:stop]
        if not self.mapped:
            return v
        out = np.array(v, dtype=np.int64)
        _release_pages(v)
        return out

    def read_channels(self, start: int, stop: int) -> np.ndarray | None:
        return None if self.channels is None else self.channels[start:stop]

    def head(self, stop: int) -> TickSource:
        ch = None if self.channels is None else self.channels[:stop]
        return ArraySource(self.array[:stop], ch)

    def tick(self, i: int) -> int:
        return int(self.array[i])

    def searchsorted(self, value: int, side: str = "left") -> int:
        return int(np.searchsorted(self.array, value, side=side))  # type: ignore[call-overload]  # side: "left" or "right", as numpy's

    def __reduce__(self) -> tuple[Callable[..., ArraySource], tuple[object, ...]]:
        a = self.array
        if isinstance(a, np.memmap) and getattr(a, "filename", None) and a.base is not None:
            # a mapped file travels as its name (Dask workers map it again)
            return (_remap, (a.filename, a.dtype.str, a.offset, a.shape, self.channels))
        return (ArraySource, (np.asarray(a), self.channels))


def _remap(
    filename: str, dtype: str, offset: int, shape: tuple[int, ...], channels: np.ndarray | None
) -> ArraySource:
    return ArraySource(
        np.memmap(filename, dtype=dtype, mode="r", offset=offset, shape=shape), channels
    )


class FilteredSource(TickSource):
    """The ticks of one detector channel of another source, found in one pass over it.

    ``index`` keeps, per chunk of the base source, how many ticks of the channel precede
    it (one int64 per chunk), so a range is read from the base chunks that hold it.
    """

    def __init__(self, base: TickSource, channel: int, chunk: int) -> None:
        self.base, self.channel, self.chunk = base, int(channel), int(chunk)
        counts = []
        for a in range(0, base.n, self.chunk):
            c = base.read_channels(a, min(base.n, a + self.chunk))
            counts.append(int(np.count_nonzero(c == self.channel)))
        self.starts = np.concatenate([[0], np.cumsum(counts, dtype=np.int64)])
        self.n = int(self.starts[-1])
        self.has_channels = True

    def _parts(self, start: int, stop: int) -> Iterator[tuple[int, int, np.ndarray, int, int]]:
        i = max(0, int(np.searchsorted(self.starts, start, side="right")) - 1)
        while i < len(self.starts) - 1 and self.starts[i] < stop:
            a = i * self.chunk
            b = min(self.base.n, a + self.chunk)
            keep = np.asarray(self.base.read_channels(a, b)) == self.channel
            lo, hi = int(self.starts[i]), int(self.starts[i + 1])
            yield a, b, keep, max(start, lo) - lo, min(stop, hi) - lo
            i += 1

    def read(self, start: int, stop: int) -> np.ndarray:
        out = [self.base.read(a, b)[keep][s0:s1] for a, b, keep, s0, s1 in self._parts(start, stop)]
        return np.concatenate(out) if out else np.zeros(0, np.int64)

    def read_channels(self, start: int, stop: int) -> np.ndarray:
        return np.full(max(0, stop - start), self.channel, np.int16)


def map_halves(stream: Stream, fn: Callable[[int, int], T], *, threads: int = 2) -> list[T]:
    """``[fn(start, stop) for (start, stop) in stream.halves()]``, the halves in ``threads``
    threads (numpy and finufft release the GIL): a pass over a chunked stream uses two
    cores, with the memory of two chunks."""
    ranges = stream.halves()
    if threads <= 1 or len(ranges) == 1:
        out = [fn(a, b) for a, b in ranges]
    else:
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(max_workers=len(ranges), thread_name_prefix="fluxprobe-half") as ex:
            out = list(ex.map(lambda r: fn(*r), ranges))
    if len(ranges) > 1:
        trim()  # the chunks' freed work arrays back to the system (glibc's malloc_trim)
    return out


# ---------------------------------------------------------------------------- the stream
class Stream:
    """A validated photon timestamp stream.

    Parameters
    ----------
    ticks : int64[M] or TickSource
        Detection times in ticks from the start of the exposure, sorted ascending: an
        array (in memory or an ``np.memmap``) or a :class:`TickSource`.
    resolution_s : float or Fraction
        Tick length Q in seconds (read exactly, see :func:`probing.phase.exact_resolution`).
    exposure_s : float, Fraction or str, optional
        Exposure W in seconds; defaults to ``(last tick + 1)·Q``.  Every tick must satisfy
        ``tick·Q < W``.  A float is read as its shortest decimal, a Fraction or decimal
        string exactly; the exposure in ticks is ``ceil(W/Q)``.
    channels : uint8[M], optional
        Detector channel of each timestamp (a source brings its own).
    exposure_source : str, optional
        Where the exposure came from (``"TTResult_StopAfter"``, ``"last record"``,
        ``"--exposure"``, ...), recorded in results; default ``"last record"`` when
        ``exposure_s`` is not given, else None (unknown).
    chunk_photons : int, optional
        Ticks per chunk for the stages that read the stream (module docstring); default
        :data:`DEFAULT_CHUNK_PHOTONS`.
    """

    __slots__ = (
        "_source",
        "_array",
        "_channel_counts",
        "resolution",
        "resolution_s",
        "exposure_ticks",
        "exposure_s",
        "exposure_source",
        "chunk_photons",
        "first_tick",
        "last_tick",
    )
    _source: TickSource
    _array: np.ndarray | None
    _channel_counts: dict[int, int] | None
    resolution: Fraction
    resolution_s: float
    exposure_ticks: int
    exposure_s: float
    exposure_source: str | None
    chunk_photons: int
    first_tick: int
    last_tick: int

    def __init__(
        self,
        ticks: np.ndarray | TickSource | ArrayLike,
        resolution_s: float | Fraction | str,
        exposure_s: float | Fraction | str | None = None,
        channels: ArrayLike | None = None,
        *,
        exposure_source: str | None = None,
        chunk_photons: int | None = None,
    ) -> None:
        chunk = DEFAULT_CHUNK_PHOTONS if chunk_photons is None else int(chunk_photons)
        if chunk < MIN_CHUNK_PHOTONS:
            raise StreamError(f"chunk_photons must be at least {MIN_CHUNK_PHOTONS}, got {chunk}")
        q = exact_resolution(resolution_s)
        counts = None
        if isinstance(ticks, TickSource):
            src = ticks
            if channels is not None:
                raise StreamError("stream: a tick source brings its own channels")
            counts = self._validate_source(src, chunk)
            array = src.array if isinstance(src, ArraySource) else None
        else:
            arr = np.asarray(ticks) if not isinstance(ticks, np.memmap) else ticks
            if arr.ndim != 1:
                raise StreamError(f"stream: ticks must be a 1-D array, got shape {arr.shape}")
            ch = self._check_channels(channels, arr.shape)
            mapped = isinstance(arr, np.memmap) and arr.size > 0
            if (mapped and arr.dtype.kind in "iu") or (arr.size > chunk and arr.dtype == np.int64):
                # checked chunk by chunk, never copied whole
                src = ArraySource(arr, ch)
                counts = self._validate_source(src, chunk)
            else:  # an empty array is a dark measurement: only of a known length
                arr = validate_ticks(arr, allow_empty=exposure_s is not None)
                src = ArraySource(arr, ch)
            array = src.array
        if src.n == 0 and exposure_s is None:
            raise StreamError(_EMPTY.format(name="stream"))
        first, last = (src.tick(0), src.tick(src.n - 1)) if src.n else (0, -1)
        if exposure_s is None:
            n_exp = last + 1
            exposure_source = exposure_source or "last record"
        else:
            if isinstance(exposure_s, (Fraction, str)):
                w_exact = parse_exact(exposure_s, name="exposure")
                ok = w_exact > 0
            else:
                e = float(exposure_s)
                ok = math.isfinite(e) and e > 0
                w_exact = Fraction(repr(e)) if ok else Fraction(0)
            if not ok:
                raise StreamError(
                    f"exposure must be a positive number of seconds, got {exposure_s!r}"
                )
            # Exposure in ticks: ceil(W/Q) computed exactly from the decimal value of W.
            n_exp = math.ceil(w_exact / q)
            if last >= n_exp:
                bad = src.searchsorted(n_exp)
                raise StreamError(
                    f"stream: tick {src.tick(bad)} at index {bad} lies beyond the exposure "
                    f"of {float(w_exact)!r} s ({n_exp} ticks)"
                )
        s = object.__setattr__
        s(self, "_source", src)
        s(self, "_array", array)
        s(self, "_channel_counts", counts)
        s(self, "resolution", q)
        s(self, "resolution_s", float(q))
        s(self, "exposure_ticks", int(n_exp))
        s(self, "exposure_s", float(n_exp * q))
        s(self, "exposure_source", exposure_source)
        s(self, "chunk_photons", chunk)
        s(self, "first_tick", first)
        s(self, "last_tick", last)

    def __setattr__(self, name: str, value: object) -> None:
        raise AttributeError(f"Stream is immutable (cannot set {name!r})")

    def __getstate__(self) -> dict[str, object]:
        state = {k: getattr(self, k) for k in self.__slots__}
        state["_array"] = None  # the source carries it (a mapped file: as its name)
        return state

    def __setstate__(self, state: dict[str, object]) -> None:
        for k, v in state.items():
            object.__setattr__(self, k, v)
        if isinstance(self._source, ArraySource):
            object.__setattr__(self, "_array", self._source.array)

    def __repr__(self) -> str:
        return (
            f"Stream(n={self.n}, resolution_s={self.resolution_s!r}, "
            f"exposure_s={self.exposure_s!r}, chunked={self.chunked})"
        )

    @staticmethod
    def _check_channels(channels: ArrayLike | None, shape: tuple[int, ...]) -> np.ndarray | None:
        if channels is None:
            return None
        ch = np.asarray(channels)
        if ch.shape != shape:
            raise StreamError(f"stream: channels has shape {ch.shape}, ticks has shape {shape}")
        if ch.dtype.kind not in "iu":
            raise StreamError(f"stream: channels must be integers, got dtype {ch.dtype}")
        return np.ascontiguousarray(ch, dtype=np.int16)

    @staticmethod
    def _validate_source(src: TickSource, chunk: int) -> dict[int, int] | None:
        """One pass over a source: sorted, non-negative ticks; channel counts."""
        if src.n <= 0:  # a dark measurement (Stream.__init__ asks for its exposure)
            return {} if src.has_channels else None
        prev = None
        counts: dict[int, int] = {}
        for a in range(0, src.n, chunk):
            b = min(src.n, a + chunk)
            t = _check_chunk(np.asarray(src.read(a, b)), a, prev, "stream")
            if t.size != b - a:
                raise StreamError(f"stream: source gave {t.size} ticks for range {a}..{b}")
            prev = int(t[-1])
            if src.has_channels:
                c = np.asarray(src.read_channels(a, b))
                if c.dtype.kind not in "iu":
                    raise StreamError(f"stream: channels must be integers, got dtype {c.dtype}")
                for v, k in zip(*np.unique(c, return_counts=True)):
                    counts[int(v)] = counts.get(int(v), 0) + int(k)
        return counts if src.has_channels else None

    # ------------------------------------------------------------------ properties
    def __len__(self) -> int:
        return self._source.n

    @property
    def n(self) -> int:
        """Number of timestamps M."""
        return self._source.n

    def require_photons(self, what: str = "probing") -> None:
        """Raise :class:`StreamError` when the stream holds no timestamps: ``what`` needs
        photons (the probing pipeline answers an empty stream with dc = 0 instead)."""
        if self.n == 0:
            raise StreamError(
                f"stream: no timestamps in {self.exposure_s:g} s: {what} needs photons "
                "(dc = 0; probing.pipeline.run_probe answers such a stream)"
            )

    @property
    def source(self) -> TickSource:
        return self._source

    @property
    def chunked(self) -> bool:
        """Whether the stages read this stream in more than one chunk."""
        return self._source.n > self.chunk_photons

    @property
    def ticks(self) -> np.ndarray:
        """All ticks as one array (a memory map for mapped files; a source that is not an
        array is read whole: prefer :meth:`chunks`)."""
        if self._array is not None:
            a = self._array
            return a if a.dtype == np.int64 else np.asarray(a, dtype=np.int64)
        log.warning(
            "reading all %d ticks of a chunked stream into memory (%.3g GB)",
            self.n,
            8e-9 * self.n,
        )
        return np.asarray(self._source.read(0, self.n), dtype=np.int64)

    @property
    def channels(self) -> np.ndarray | None:
        """Detector channel of each timestamp (int16[M]) or None."""
        src = self._source
        if not src.has_channels:
            return None
        if isinstance(src, ArraySource):
            return src.channels
        return np.asarray(src.read_channels(0, self.n), dtype=np.int16)

    def chunks(
        self, start: int = 0, stop: int | None = None, size: int | None = None
    ) -> Iterator[tuple[int, np.ndarray]]:
        """``(offset, int64 ticks)`` for consecutive chunks of ticks ``start:stop``.

        At most ``size`` (default :attr:`chunk_photons`) ticks each; a stream in memory
        that fits in one chunk yields the array itself.
        """
        stop = self.n if stop is None else min(int(stop), self.n)
        size = self.chunk_photons if size is None else max(1, int(size))
        src = self._source
        for a in range(int(start), stop, size):
            b = min(stop, a + size)
            yield a, np.asarray(src.read(a, b), dtype=np.int64)

    def halves(self) -> list[tuple[int, int]]:
        """The stream as two ranges of whole chunks (one range when it is one chunk):
        fixed by the stream and its chunk setting, so sums over them, added in this order,
        do not depend on how many threads computed them (:func:`map_halves`)."""
        n, c = self.n, self.chunk_photons
        if n <= c:
            return [(0, n)]
        h = (n // c + 1) // 2 * c
        return [(0, h), (h, n)]

    def searchsorted(self, tick: int, side: str = "left") -> int:
        """Number of ticks below ``tick`` (``side="right"``: at most ``tick``)."""
        return self._source.searchsorted(int(tick), side=side)

    @property
    def nyquist_hz(self) -> float:
        """Highest recoverable frequency 1/(2Q) in Hz (Proposition 2)."""
        return float(1 / (2 * self.resolution))

    @property
    def exposure(self) -> Fraction:
        """Exposure W = exposure_ticks·Q in seconds, exact."""
        return self.exposure_ticks * self.resolution

    def channels_present(self) -> list[int] | None:
        """Sorted distinct channel numbers of the timestamps, or None without channels."""
        if not self._source.has_channels:
            return None
        if self._channel_counts is not None:
            return sorted(k for k, v in self._channel_counts.items() if v)
        return [int(c) for c in np.unique(np.asarray(self.channels))]

    def channel_counts(self) -> dict[int, int] | None:
        """Photons per detector channel, or None without channels."""
        if not self._source.has_channels:
            return None
        if self._channel_counts is not None:
            return dict(sorted(self._channel_counts.items()))
        v, k = np.unique(np.asarray(self.channels), return_counts=True)
        return {int(a): int(b) for a, b in zip(v, k)}

    @property
    def mean_rate(self) -> float:
        """Mean detected flux N/W in photons per second."""
        return self.n / self.exposure_s

    def seconds(self) -> np.ndarray:
        """Timestamps in seconds (float64) — for display and short spans only."""
        return self.ticks * self.resolution_s

    # ------------------------------------------------------------------ derived streams
    def window(self, window_s: float) -> Stream:
        """The leading part of the stream: timestamps in [0, window_s), exposure window_s.

        Raises
        ------
        StreamError
            If the window is not positive, exceeds the exposure, or holds no timestamp.
        """
        w = float(window_s)
        if not math.isfinite(w) or w <= 0:
            raise StreamError(f"window must be a positive number of seconds, got {w!r}")
        n_w = math.ceil(Fraction(repr(w)) / self.resolution)
        if n_w > self.exposure_ticks:
            raise StreamError(f"window of {w!r} s exceeds the exposure of {self.exposure_s!r} s")
        if n_w == self.exposure_ticks:
            return self
        m = self.searchsorted(n_w)
        if m == 0:
            raise StreamError(f"window of {w!r} s holds no timestamp")
        src = self._source
        if isinstance(src, ArraySource) and not src.mapped and m <= self.chunk_photons:
            ch = None if src.channels is None else src.channels[:m]
            return Stream(
                src.array[:m],
                self.resolution,
                n_w * self.resolution,
                ch,
                exposure_source="window",
                chunk_photons=self.chunk_photons,
            )
        return Stream(
            src.head(m),
            self.resolution,
            n_w * self.resolution,
            exposure_source="window",
            chunk_photons=self.chunk_photons,
        )

    def thin(self, p: float, seed: int | np.random.Generator | None = None) -> Stream:
        """Bernoulli thinning: keep each timestamp independently with probability p."""
        p = float(p)
        if not 0.0 < p <= 1.0:
            raise StreamError(f"thinning probability must be in (0, 1], got {p!r}")
        rng = np.random.default_rng(seed)
        keep = rng.random(self.n) < p
        if not keep.any():
            raise StreamError("thinning removed every timestamp")
        ch = self.channels
        return Stream(
            self.ticks[keep],
            self.resolution,
            self.exposure,
            None if ch is None else ch[keep],
            exposure_source=self.exposure_source,
            chunk_photons=self.chunk_photons,
        )

    def select_channel(self, channel: int) -> Stream:
        """Only the timestamps of one detector channel (a chunked stream stays chunked)."""
        if not self._source.has_channels:
            raise StreamError("stream has no channel information")
        counts = self.channel_counts() or {}
        if not counts.get(int(channel)):
            present = sorted(k for k, v in counts.items() if v)
            raise StreamError(f"no timestamps on channel {channel}; channels present: {present}")
        if self.chunked or not isinstance(self._source, ArraySource):
            return Stream(
                FilteredSource(self._source, int(channel), self.chunk_photons),
                self.resolution,
                self.exposure,
                exposure_source=self.exposure_source,
                chunk_photons=self.chunk_photons,
            )
        ch = np.asarray(self.channels)  # has_channels: an array
        keep = ch == int(channel)
        return Stream(
            self.ticks[keep],
            self.resolution,
            self.exposure,
            ch[keep],
            exposure_source=self.exposure_source,
            chunk_photons=self.chunk_photons,
        )
