"""Open whatever a user points at: a store of any kind, or a photon stream from a file."""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import numpy as np

from fluxprobe.errors import InputError, StorageError
from fluxprobe.probing.stream import Stream

from ._zarrio import open_root
from .acquisition import AcquisitionReader
from .layout import ACQUISITION, KINDS, RESULTS, SCAN
from .ptu_chunks import ptu_stream
from .results import Results, read_results
from .scan import ScanReader

__all__ = ["PICOQUANT_SUFFIXES", "open_any", "open_input", "open_npy", "store_kind"]

PICOQUANT_SUFFIXES = (".ptu", ".pt2", ".pt3")


def store_kind(path: str | Path) -> str:
    """The ``format`` attribute of a fluxprobe store, or StorageError for anything else."""
    path = Path(path)
    group = open_root(path, mode="r")
    fmt = group.attrs.get("format")
    if fmt not in KINDS:
        raise StorageError(
            f"{path}: a Zarr store but not a fluxprobe store (format "
            f"attribute {fmt!r}; expected one of {', '.join(KINDS)})"
        )
    return fmt


def open_any(path: str | Path) -> AcquisitionReader | ScanReader | Results:
    """Open an acquisition, scan or results store, whichever ``path`` holds.

    Raises
    ------
    StorageError
        If ``path`` is missing, not a Zarr v3 store, or not a fluxprobe store.
    """
    kind = store_kind(path)
    if kind == ACQUISITION:
        return AcquisitionReader(path)
    if kind == SCAN:
        return ScanReader(path)
    return read_results(path)


def open_npy(
    path: str | Path,
    resolution_s: float | Fraction | str,
    exposure_s: float | Fraction | str | None = None,
    *,
    exposure_source: str | None = None,
    chunk_photons: int | None = None,
) -> Stream:
    """A ``.npy`` of integer ticks as a stream, memory-mapped (``np.load(mmap_mode="r")``):
    never read whole; a file longer than ``chunk_photons`` is probed chunk by chunk
    (:mod:`probing.stream`).

    Raises
    ------
    InputError
        Not a readable ``.npy`` array (one line).
    StreamError
        Ticks that are not a valid stream (the first bad index).
    """
    try:
        ticks = np.load(path, mmap_mode="r", allow_pickle=False)
    except Exception as exc:
        raise InputError(f"cannot read {str(path)!r} as a .npy array: {exc}") from None
    return Stream(
        ticks,
        resolution_s,
        exposure_s,
        exposure_source=exposure_source,
        chunk_photons=chunk_photons,
    )


def open_input(
    path: str | Path,
    *,
    pixel: int | None = None,
    channel: int | None = None,
    chunk_photons: int | None = None,
) -> Stream:
    """A photon stream from a PicoQuant file or a store.

    Parameters
    ----------
    path : str or Path
        A ``.ptu``/``.pt2``/``.pt3`` file, an acquisition store or a scan store.
    pixel : int, optional
        Scan-order pixel index; required for scan stores, refused otherwise.
    channel : int, optional
        Keep one detector channel (files and acquisition stores).
    chunk_photons : int, optional
        The stream's chunk setting (:mod:`probing.stream`): an acquisition store with more
        records is read chunk by chunk, never loaded whole.

    Raises
    ------
    StorageError
        Unreadable or unknown input.
    InputError
        A missing or meaningless ``pixel``/``channel``.
    """
    path = Path(path)
    if path.suffix.lower() in PICOQUANT_SUFFIXES and not path.is_dir():
        if pixel is not None:
            raise InputError(f"{path}: pixel selection is not supported for PicoQuant files")
        return ptu_stream(path, channel, chunk_photons=chunk_photons)
    if not path.exists():
        raise StorageError(f"{path}: no such file or store")
    if not path.is_dir():
        raise StorageError(
            f"{path}: unsupported input (expected a .ptu/.pt2/.pt3 file or "
            "a fluxprobe store directory)"
        )
    kind = store_kind(path)
    if kind == RESULTS:
        raise InputError(f"{path}: is a results store, not photon timestamps")
    if kind == ACQUISITION:
        if pixel is not None:
            raise InputError(f"{path}: an acquisition store has no pixels (drop pixel=)")
        return AcquisitionReader(path).to_stream(channel, chunk_photons=chunk_photons)
    scan = ScanReader(path)
    if pixel is None:
        raise InputError(
            f"{path}: a scan store of {scan.nx}x{scan.ny} pixels: choose one with pixel=<index>"
        )
    if channel is not None:
        raise InputError(f"{path}: scan stores hold one detector channel (drop channel=)")
    return scan.pixel_stream(pixel)
