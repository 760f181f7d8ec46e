"""Turn a user's photon file into an acquisition store (what the daemon's uploads do).

Two kinds of source, validated as the command line's readers validate them:

* a PicoQuant ``.ptu``/``.pt2``/``.pt3`` file, read by :func:`storage.ptu.read_ptu`
  (photons with their channels, markers, the exact resolution and the exposure);
* a ``.npy`` array of int64 ticks (any integer dtype, 1-D), with the tick length given by
  the caller; channel 0 for every record.

The checks are those of :class:`probing.stream.Stream`: integers, 1-D, non-empty,
non-negative, sorted ascending, every tick inside the exposure.  A ``.npy`` source is
memory-mapped and checked and copied block by block, so memory stays bounded whatever its
size.  The store is written to ``dest`` and closed complete; on any refusal ``dest`` is
removed, so nothing is left behind.  Errors about the source are :class:`InputError`
(``StreamError`` for the tick checks) naming the source by ``name``, never by a temporary
path; errors writing ``dest`` stay :class:`StorageError`.

Example::

    import_npy("ticks.npy", "run.zarr", resolution_s="4e-12", name="ticks.npy")
    import_picoquant("beads.ptu", "beads.zarr")
    open_acquisition("run.zarr").to_stream()
"""

from __future__ import annotations

import math
import shutil
from collections.abc import Mapping
from fractions import Fraction
from pathlib import Path

import numpy as np

from fluxprobe.errors import InputError, StorageError, StreamError
from fluxprobe.probing.phase import exact_resolution

from .acquisition import AcquisitionReader, AcquisitionWriter
from .exposure import LAST_RECORD
from .inputs import PICOQUANT_SUFFIXES
from .ptu import header_summary, read_ptu
from .ptu_header import MAGIC

__all__ = [
    "NPY_SUFFIX",
    "check_stream_file_name",
    "import_npy",
    "import_picoquant",
    "import_stream_file",
]

NPY_SUFFIX = ".npy"
_NPY_MAGIC = b"\x93NUMPY"
_BLOCK = 1 << 20  # ticks checked and appended at a time (8 MiB)


def _exposure_ticks(exposure_s: float, q: Fraction, last: int, name: str) -> int:
    """``ceil(W/Q)`` from the decimal value of W, as :class:`probing.stream.Stream` does."""
    e = float(exposure_s)
    if not math.isfinite(e) or e <= 0:
        raise StreamError(f"{name}: exposure must be a positive number of seconds, got {e!r}")
    n_exp = math.ceil(Fraction(repr(e)) / q)
    if last >= n_exp:
        raise StreamError(
            f"{name}: the last tick {last} lies beyond the exposure of {e!r} s ({n_exp} ticks)"
        )
    return n_exp


def _check_block(block: np.ndarray, start: int, prev: int | None, name: str) -> np.ndarray:
    """One block of ticks as int64, with the Stream checks (indices in the whole file)."""
    t = np.asarray(block)
    if t.dtype.kind == "u" and t.dtype.itemsize == 8:
        big = np.flatnonzero(t > np.iinfo(np.int64).max)
        if big.size:
            i = start + int(big[0])
            raise StreamError(f"{name}: tick at index {i} exceeds the int64 range")
    t = np.ascontiguousarray(t, dtype=np.int64)
    neg = np.flatnonzero(t < 0)
    if neg.size:
        i = int(neg[0])
        raise StreamError(f"{name}: negative tick {t[i]} at index {start + i}")
    if prev is not None and t.size and t[0] < prev:
        raise StreamError(
            f"{name}: ticks not sorted ascending: tick {t[0]} at index {start} follows {prev}"
        )
    dec = np.flatnonzero(np.diff(t) < 0)
    if dec.size:
        i = int(dec[0]) + 1
        raise StreamError(
            f"{name}: ticks not sorted ascending: tick {t[i]} at index {start + i} "
            f"follows {t[i - 1]}"
        )
    return t


def _open_npy(src: Path, name: str, *, allow_empty: bool = False) -> np.ndarray:
    """Memory-map a .npy file of ticks after checking its header (no pickles).

    ``allow_empty``: an empty array (any integer or float dtype) is a measurement without
    photons (its exposure is given) and comes back as int64[0]."""
    try:
        with open(src, "rb") as fh:
            head = fh.read(len(_NPY_MAGIC))
    except OSError as exc:
        raise StorageError(f"{name}: cannot open: {exc.strerror or exc}") from None
    if head != _NPY_MAGIC:
        raise InputError(f"{name}: not a .npy file (starts with {head!r})")
    try:
        arr = np.load(src, mmap_mode="r", allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:
        text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputError(f"{name}: cannot read as a .npy array: {text}") from None
    if arr.ndim != 1:
        raise StreamError(f"{name}: ticks must be a 1-D array, got shape {arr.shape}")
    if arr.size == 0:
        if allow_empty and arr.dtype.kind in "iuf":
            return np.zeros(0, np.int64)
        raise StreamError(
            f"{name}: stream is empty (no timestamps); give its exposure to keep a "
            "measurement without photons (dc = 0)"
        )
    if arr.dtype.kind not in "iu":
        raise StreamError(f"{name}: ticks must be integers, got dtype {arr.dtype}")
    return arr


def _cleanup(dest: Path) -> None:
    shutil.rmtree(dest, ignore_errors=True)


def import_npy(
    src: str | Path,
    dest: str | Path,
    *,
    resolution_s: float | Fraction | str,
    exposure_s: float | None = None,
    metadata: Mapping | None = None,
    name: str | None = None,
) -> AcquisitionReader:
    """Copy a ``.npy`` array of ticks into a new acquisition store.

    Parameters
    ----------
    src : str or Path
        ``.npy`` file of integer ticks ``int[M]``, sorted ascending, non-negative.
    dest : str or Path
        Store directory to create (must not exist).
    resolution_s : float, Fraction or str
        Tick length Q in seconds (a decimal string or Fraction is exact).
    exposure_s : float, optional
        Exposure W in seconds; default ``(last tick + 1)·Q``.  Every tick must lie below it.
        With it, an empty array is a measurement without photons (a store of no records
        and this exposure); without it, an empty array is refused.
    metadata : mapping, optional
        Further store attributes (see :class:`AcquisitionWriter`).
    name : str, optional
        How errors name the source (default: ``src``).

    Returns
    -------
    AcquisitionReader
        The complete store.

    Raises
    ------
    InputError
        Not a .npy array, bad resolution or exposure; ``StreamError`` for bad ticks.
    StorageError
        ``src`` unreadable or ``dest`` not writable.
    """
    src, dest = Path(src), Path(dest)
    name = name or str(src)
    try:
        q = exact_resolution(resolution_s, name="resolution_s")
    except (ValueError, ZeroDivisionError, TypeError) as exc:
        if isinstance(exc, InputError):
            raise
        raise InputError(
            f"resolution_s must be a number of seconds, got {resolution_s!r}"
        ) from None
    arr = _open_npy(src, name, allow_empty=exposure_s is not None)
    try:
        with AcquisitionWriter(dest, q, metadata=metadata, flush_interval_s=5.0) as w:
            prev = None
            for a in range(0, arr.size, _BLOCK):
                t = _check_block(arr[a : a + _BLOCK], a, prev, name)
                w.append(t)
                prev = int(t[-1])
            last = -1 if prev is None else prev
            n_exp = last + 1 if exposure_s is None else _exposure_ticks(exposure_s, q, last, name)
            w.set_exposure(n_exp)
    except BaseException:
        _cleanup(dest)
        raise
    finally:
        del arr
    return AcquisitionReader(dest)


def import_picoquant(
    src: str | Path,
    dest: str | Path,
    *,
    exposure_s: float | None = None,
    metadata: Mapping | None = None,
    name: str | None = None,
) -> AcquisitionReader:
    """Copy a PicoQuant PTU/PT2/PT3 file (photons, channels, markers) into an acquisition store.

    Parameters
    ----------
    src : str or Path
        The file (its kind is read from its first bytes).
    dest : str or Path
        Store directory to create (must not exist).
    exposure_s : float, optional
        Exposure W in seconds, instead of the file's (which covers its last photon).
    metadata : mapping, optional
        Further store attributes; ``source_file`` defaults to the file's name, record type,
        mode and resolution (:func:`storage.ptu.header_summary`).
    name : str, optional
        How errors name the source (default: ``src``).

    Raises
    ------
    InputError
        Not a PicoQuant time-tag file, corrupt or truncated (the reader's one line, with
        ``name`` for the path), bad exposure; no photons and no exposure (neither
        ``exposure_s`` nor a header time: a file without photons is a measurement only
        when something says how long it ran).
    StorageError
        ``dest`` not writable.
    """
    src, dest = Path(src), Path(dest)
    name = name or str(src)
    try:
        data = read_ptu(src)
    except (StorageError, InputError) as exc:
        text = str(exc).splitlines()[0].replace(str(src), name)
        raise InputError(text) from None
    if data.ticks.size == 0 and exposure_s is None and data.exposure_source == LAST_RECORD:
        raise StreamError(
            f"{name}: file holds no photons and no measurement time (TTResult_StopAfter); "
            "give its exposure to keep a measurement without photons"
        )
    last = int(data.ticks[-1]) if data.ticks.size else -1
    n_exp = (
        data.exposure_ticks
        if exposure_s is None
        else _exposure_ticks(exposure_s, data.resolution, last, name)
    )
    info = {**header_summary(data), "file": name}
    md = {"source_file": info, **dict(metadata or {})}
    try:
        with AcquisitionWriter(dest, data.resolution, metadata=md, flush_interval_s=5.0) as w:
            for a in range(0, data.ticks.size, _BLOCK):
                w.append(data.ticks[a : a + _BLOCK], data.channels[a : a + _BLOCK])
            if data.marker_ticks.size:
                w.append_markers(data.marker_ticks, data.marker_channels)
            if data.n_overflows:
                w.add_overflows(data.n_overflows)
            w.set_exposure(n_exp)
    except BaseException:
        _cleanup(dest)
        raise
    return AcquisitionReader(dest)


def import_stream_file(
    src: str | Path,
    dest: str | Path,
    *,
    name: str | None = None,
    resolution_s: float | Fraction | str | None = None,
    exposure_s: float | None = None,
    metadata: Mapping | None = None,
) -> AcquisitionReader:
    """:func:`import_npy` or :func:`import_picoquant`, by the suffix of ``name`` (or ``src``).

    Raises
    ------
    InputError
        An unsupported suffix, a ``.npy`` without ``resolution_s``, a PicoQuant file with
        ``resolution_s`` (its header has the resolution), or the readers' refusals.
    """
    name = name or str(src)
    suffix = check_stream_file_name(name)
    if suffix == NPY_SUFFIX:
        if resolution_s is None:
            raise InputError(f"{name}: a .npy file needs resolution_s (the tick length, seconds)")
        return import_npy(
            src,
            dest,
            resolution_s=resolution_s,
            exposure_s=exposure_s,
            metadata=metadata,
            name=name,
        )
    if resolution_s is not None:
        raise InputError(f"{name}: a PicoQuant file records its resolution; drop resolution_s")
    return import_picoquant(src, dest, exposure_s=exposure_s, metadata=metadata, name=name)


#: the photon file types :func:`import_stream_file` takes (``format`` of an upload)
STREAM_FORMATS = ("npy", "ptu", "pt2", "pt3")


def stream_file_type(name: str, path: str | Path, format: str | None = None) -> str:
    """The suffix a photon file is read as: ``format`` when given, else the suffix of
    ``name`` when it is a known type, else what the file's first bytes say (a ``.npy``
    or a PTU magic).

    Raises
    ------
    InputError
        None of these names a photon file type (one line).
    """
    if format is not None:
        if format not in STREAM_FORMATS:
            raise InputError(f"format must be one of {', '.join(STREAM_FORMATS)}, got {format!r}")
        return "." + format
    suffix = Path(name).suffix.lower()
    if suffix == NPY_SUFFIX or suffix in PICOQUANT_SUFFIXES:
        return suffix

    with open(path, "rb") as fh:
        head = fh.read(max(len(MAGIC), len(_NPY_MAGIC)))
    if head.startswith(_NPY_MAGIC):
        return NPY_SUFFIX
    if head.startswith(MAGIC):
        return ".ptu"
    raise InputError(
        f"{name}: unsupported file type {suffix or '(no suffix)'!r}, and its content is "
        f"neither a .npy nor a PicoQuant .ptu (expected .npy, {', '.join(PICOQUANT_SUFFIXES)}; "
        "a .pt2/.pt3 of another name: give format)"
    )


def check_stream_file_name(name: str) -> str:
    """The lower-case suffix of a file :func:`import_stream_file` takes, or InputError."""
    suffix = Path(name).suffix.lower()
    if suffix != NPY_SUFFIX and suffix not in PICOQUANT_SUFFIXES:
        raise InputError(
            f"{name}: unsupported file type {suffix or '(no suffix)'!r} "
            f"(expected .npy, {', '.join(PICOQUANT_SUFFIXES)})"
        )
    return suffix
