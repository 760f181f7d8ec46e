"""Image stores: every pixel's flux on one common timeline, at one shared frequency set.

Layout (``format = "fluxprobe-image"``, see ``FORMAT.md``): ``frequencies`` [K] Hz,
``amplitude`` and ``phase`` [ny, nx, K] (photons/s, rad; phase relative to the common time
origin), ``dc`` [ny, nx] photons/s, ``offset`` [ny, nx] photons/s (the constant term of the
rendered series: ``dc`` less the lines' window means, so the series integrates to the photon
count over each pixel's dwell), ``counts`` [ny, nx], ``origins`` [ny, nx] (tick of common
time 0 in each pixel's own ticks), ``orders`` [K, F] (lattice orders of the fundamentals);
image order (row ``iy``, column ``ix``; a serpentine scan is undone).  Root attributes:
``alignment``, ``plan``, ``provenance``, ``fundamentals_hz``, ``resolution``/``resolution_s``,
``dwell_time_s``, ``nx``/``ny``.  The store is built beside its path and renamed into place:
it exists complete or not at all.
"""

from __future__ import annotations

import shutil
import uuid
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import zarr

from fluxprobe.errors import InputError, StorageError

from ._writer import exact_from_attrs, new_store, resolution_attrs
from ._zarrio import create_array, jsonable, open_array, open_root, software_version, utc_now
from .layout import FORMAT_VERSION

__all__ = ["IMAGE", "ImageData", "ImageReader", "open_image", "write_image"]

IMAGE = "fluxprobe-image"


@dataclass(frozen=True)
class ImageData:
    """What an image store holds (arrays already in image order).

    Attributes
    ----------
    frequencies : float64[K]
        Hz.
    coefficients : complex128[ny, nx, K]
        ``p_f`` relative to the common origin; stored as ``amplitude = 2|p|`` and
        ``phase = arg p``.
    dc : float64[ny, nx]
        photons/s.
    counts, origins : int64[ny, nx]
        Photons and the common-origin tick of each pixel.
    resolution_s : float, Fraction or str
        Tick Q (s).
    dwell_time_s : float
    alignment, plan, provenance : mapping
        JSON attributes (how the pixels were aligned, the frequency plan and what was
        discovered where, input and engine).
    offset : float64[ny, nx], optional
        The constant term of the rendered series (photons/s,
        :func:`probing.imaging.series_offset`); default ``dc``.
    orders : int64[K, F], optional
        Lattice orders.
    fundamentals_hz : sequence of float
    geometry : mapping, optional
        What one pixel spans, for a scale bar (:func:`storage.scalebar.scan_geometry`).
    filter : str, optional
        The colour filter the scan was taken through (``"none"``, ``"red"``, ...).
    """

    frequencies: Any
    coefficients: Any
    dc: Any
    counts: Any
    origins: Any
    resolution_s: Any
    dwell_time_s: float
    alignment: Mapping
    plan: Mapping
    provenance: Mapping
    offset: Any = None
    orders: Any = None
    fundamentals_hz: Any = ()
    geometry: Mapping | None = None
    filter: str | None = None


def _checked(image: ImageData) -> tuple[np.ndarray, np.ndarray, npt.ArrayLike, np.ndarray]:
    """``(coefficients, frequencies, offset, orders)`` as arrays, shapes checked."""
    c = np.asarray(image.coefficients, np.complex128)
    f = np.asarray(image.frequencies, np.float64).ravel()
    if c.ndim != 3 or c.shape[2] != f.size:
        raise InputError(f"coefficients must be [ny, nx, {f.size}], got {c.shape}")
    ny, nx, k = c.shape
    offset = image.dc if image.offset is None else image.offset
    named = (("dc", image.dc), ("offset", offset), ("counts", image.counts))
    for name, arr in (*named, ("origins", image.origins)):
        if np.shape(arr) != (ny, nx):
            raise InputError(f"{name} must be [{ny}, {nx}], got {np.shape(arr)}")
    orders = image.orders
    o = np.zeros((k, 0), np.int64) if orders is None else np.asarray(orders, np.int64)
    if o.shape[0] != k:
        raise InputError(f"orders must have {k} rows, got {o.shape}")
    return c, f, offset, o


def _write_arrays(
    group: zarr.Group,
    image: ImageData,
    c: np.ndarray,
    f: np.ndarray,
    offset: npt.ArrayLike,
    o: np.ndarray,
) -> None:
    ny, nx, k = c.shape
    kc = max(1, min(k, 1 << 16))
    rows = max(1, min(ny, (1 << 22) // max(1, nx * kc)))
    for name, fn in (("amplitude", lambda b: 2.0 * np.abs(b)), ("phase", np.angle)):
        arr = create_array(
            group, name, shape=c.shape, chunks=(rows, nx, kc), dtype=np.float64,
            fill_value=np.nan,
        )  # fmt: skip
        for r0 in range(0, ny if c.size else 0, rows):  # a row of chunks at a time
            arr[r0 : r0 + rows] = fn(c[r0 : r0 + rows])
    arrays = {
        "frequencies": (f, (max(1, k),), np.nan),
        "dc": (np.asarray(image.dc, np.float64), (ny, nx), np.nan),
        "offset": (np.asarray(offset, np.float64), (ny, nx), np.nan),
        "counts": (np.asarray(image.counts, np.int64), (ny, nx), -1),
        "origins": (np.asarray(image.origins, np.int64), (ny, nx), np.iinfo(np.int64).min),
        "orders": (o, (max(1, k), max(1, o.shape[1])), 0),
    }
    for name, (data, chunks, fill) in arrays.items():
        arr = create_array(
            group, name, shape=data.shape, chunks=chunks, dtype=data.dtype, fill_value=fill
        )
        if data.size:
            arr[...] = data


def _root_attrs(image: ImageData, shape: tuple[int, int, int], res: dict) -> dict:
    ny, nx, k = shape
    geometry = image.geometry
    return {
        "format": IMAGE,
        "format_version": FORMAT_VERSION,
        "nx": nx,
        "ny": ny,
        "n_frequencies": k,
        "fundamentals_hz": [float(v) for v in np.ravel(image.fundamentals_hz)],
        **res,
        "dwell_time_s": float(image.dwell_time_s),
        "alignment": jsonable(dict(image.alignment), what="alignment"),
        "plan": jsonable(dict(image.plan), what="plan"),
        "provenance": {
            "software_version": software_version(),
            "created_utc": utc_now(),
            **jsonable(dict(image.provenance), what="provenance"),
        },
        "geometry": None if geometry is None else jsonable(dict(geometry), what="geo"),
        "filter": image.filter,
        "complete": True,
    }


def write_image(path: str | Path, image: ImageData, *, overwrite: bool = False) -> Path:
    """Write an image store: built beside ``path`` and renamed into place.

    Raises
    ------
    InputError
        Arrays of the wrong shapes.
    StorageError
        ``path`` exists and not ``overwrite``.
    """
    path = Path(path)
    c, f, offset, o = _checked(image)
    if path.exists() and not overwrite:
        raise StorageError(f"store {path}: already exists (pass overwrite=True)")
    _, res = resolution_attrs(image.resolution_s)
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        group = new_store(tmp, overwrite=False)
        _write_arrays(group, image, c, f, offset, o)
        group.attrs.update(_root_attrs(image, c.shape, res))
        if path.exists():
            shutil.rmtree(path) if path.is_dir() else path.unlink()
        tmp.rename(path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return path


class ImageReader:
    """Read an image store.

    Attributes
    ----------
    path : Path
    attrs : dict
    nx, ny, n_frequencies : int
    resolution : Fraction
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        group = open_root(self.path, mode="r", kind=IMAGE)
        attrs: dict[str, Any] = dict(group.attrs)
        version = attrs.get("format_version")
        if not isinstance(version, int) or version > FORMAT_VERSION:
            raise StorageError(f"store {self.path}: format_version {version!r} is not readable")
        try:
            self.nx, self.ny = int(attrs["nx"]), int(attrs["ny"])
            self.n_frequencies = int(attrs["n_frequencies"])
        except (KeyError, TypeError, ValueError) as exc:
            msg = f"store {self.path}: attribute {exc} is missing or invalid"
            raise StorageError(msg) from None
        self.resolution = exact_from_attrs(attrs, self.path)
        self.attrs = attrs
        self._group = group

    def _read(self, name: str) -> np.ndarray:
        arr = open_array(self._group, name, self.path)
        return np.asarray(arr[...])

    @property
    def frequencies(self) -> np.ndarray:
        """float64[K] Hz."""
        return self._read("frequencies")

    @property
    def amplitude(self) -> np.ndarray:
        """float64[ny, nx, K] photons/s."""
        return self._read("amplitude")

    @property
    def phase(self) -> np.ndarray:
        """float64[ny, nx, K] rad, relative to the common time origin."""
        return self._read("phase")

    @property
    def dc(self) -> np.ndarray:
        """float64[ny, nx] photons/s."""
        return self._read("dc")

    @property
    def offset(self) -> np.ndarray:
        """float64[ny, nx] photons/s: the constant term of the rendered series.

        ``dc`` less the window means of the lines over the pixel's dwell, so that the series
        integrates to the photon count over it; stores written before it existed: ``dc``.
        """
        if "offset" not in self._group:
            return self.dc
        return self._read("offset")

    @property
    def counts(self) -> np.ndarray:
        return self._read("counts")

    @property
    def origins(self) -> np.ndarray:
        """int64[ny, nx]: tick of common time 0 in each pixel's own ticks."""
        return self._read("origins")

    @property
    def orders(self) -> np.ndarray:
        return self._read("orders")

    @property
    def fundamentals_hz(self) -> list[float]:
        return list(self.attrs.get("fundamentals_hz", []))

    @property
    def alignment(self) -> dict:
        return dict(self.attrs.get("alignment", {}))

    @property
    def geometry(self) -> dict | None:
        """What one pixel spans (units, pitch_x, pitch_y, basis), or None."""
        g = self.attrs.get("geometry")
        return dict(g) if g else None

    @property
    def filter(self) -> str | None:
        """The colour filter of the scan (None: not recorded)."""
        return self.attrs.get("filter")

    @property
    def dwell_time_s(self) -> float:
        return float(self.attrs["dwell_time_s"])

    def coefficients(self) -> np.ndarray:
        """complex128[ny, nx, K]: ``(amplitude/2)·exp(i·phase)``."""
        return 0.5 * self.amplitude * np.exp(1j * self.phase)

    def __repr__(self) -> str:
        return f"ImageReader({str(self.path)!r}, {self.nx}x{self.ny}, K={self.n_frequencies})"


def open_image(path: str | Path) -> ImageReader:
    """Open an image store for reading."""
    return ImageReader(path)
