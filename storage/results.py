"""Results stores: the flux reconstruction of every pixel, with its provenance.

A pixel's result is a dict ``{"dc": float, "components": [{"frequency", "amplitude",
"phase", ...}, ...], "bands": [{...}, ...], ...}`` describing the flux
``dc + Σ amplitude·cos(2π·frequency·t + phase)`` (Hz, photons/s, rad, t in seconds from tick
0).  :func:`write_results` stores a list of them column-wise (layout in
:mod:`storage.layout`); :func:`read_results` gives them back.
"""

from __future__ import annotations

import json
import logging
import math
import os
import shutil
import uuid
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from numbers import Integral, Real
from pathlib import Path
from typing import Any, TypeGuard

import numpy as np
import numpy.typing as npt
import zarr

from fluxprobe.errors import InputError, StorageError

from ._zarrio import (
    check_chunks_present,
    create_array,
    jsonable,
    open_array,
    open_root,
    read_slice,
    software_version,
    utc_now,
)
from .layout import FORMAT_VERSION, RESULTS

log = logging.getLogger(__name__)

__all__ = ["Results", "read_results", "write_results"]

_REQUIRED_COMPONENT = ("frequency", "amplitude", "phase")
_UNITS = {"frequency": "Hz", "amplitude": "photons/s", "phase": "rad", "dc": "photons/s"}
_PIXEL_SKIP = ("dc", "components", "bands", "spectrum")  # spectrum: plots of one file only


def _is_bool(v: object) -> bool:
    return isinstance(v, (bool, np.bool_))


def _is_int(v: object) -> bool:
    return isinstance(v, Integral) and not _is_bool(v)


def _is_num(v: object) -> TypeGuard[Real]:
    return isinstance(v, Real) and not _is_bool(v)


def _column(values: list, what: str) -> tuple[np.ndarray | None, Any]:
    """Encode one field's values as an array, or (None, json) when they are not numeric.

    ``values`` holds one entry per row; ``_MISSING`` marks a row without the field.
    """
    present = [v for v in values if v is not _MISSING]
    if present and all(_is_bool(v) for v in present) and len(present) == len(values):
        return np.array(values, dtype=bool), None
    if present and all(_is_int(v) for v in present) and len(present) == len(values):
        arr = np.array([int(v) for v in values], dtype=object)
        if all(-(2**63) <= v < 2**63 for v in arr):
            return arr.astype(np.int64), None
    if all(v is None or v is _MISSING or _is_num(v) for v in values):
        return np.array(
            [np.nan if v is None or v is _MISSING else float(v) for v in values], dtype=np.float64
        ), None
    seqs = [v for v in present if v is not None]
    if seqs and all(isinstance(v, (list, tuple, np.ndarray)) for v in seqs):
        lens = {len(v) for v in seqs}
        if len(lens) == 1 and all(_is_num(x) for v in seqs for x in v):
            n = lens.pop()
            arr = np.full((len(values), n), np.nan)
            for i, v in enumerate(values):
                if v is not None and v is not _MISSING:
                    arr[i] = [float(x) for x in v]
            return arr, None
    return None, jsonable([None if v is _MISSING else v for v in values], what=what)


class _Missing:
    def __repr__(self) -> str:
        return "<missing>"


_MISSING = _Missing()


def _decode(
    v: np.generic | np.ndarray, kind: str
) -> bool | int | float | list[float | None] | None:
    """One stored value back to Python (NaN → None for float columns)."""
    if kind == "b":
        return bool(v)
    if kind in "iu":
        return int(v)
    if isinstance(v, np.ndarray):
        return [None if math.isnan(x) else float(x) for x in v.tolist()]
    x = float(v)
    return None if math.isnan(x) else x


def _validate(per_pixel: Sequence[Mapping]) -> int | None:
    """Check every pixel's result; the number of bands per pixel, or None when pixels have
    different numbers of bands (a plan per pixel, e.g. adaptive)."""
    if isinstance(per_pixel, Mapping) or not isinstance(per_pixel, Sequence):
        raise InputError("per_pixel_results must be a list of per-pixel dicts")
    counts = set()
    for i, r in enumerate(per_pixel):
        if not isinstance(r, Mapping):
            raise InputError(f"result of pixel {i} is {type(r).__name__}, expected a dict")
        dc = r.get("dc")
        if not _is_num(dc) or not math.isfinite(float(dc)):
            raise InputError(f"result of pixel {i}: 'dc' must be a finite number, got {dc!r}")
        comps = r.get("components", [])
        if not isinstance(comps, Sequence):
            raise InputError(f"result of pixel {i}: 'components' must be a list")
        for j, c in enumerate(comps):
            for key in _REQUIRED_COMPONENT:
                v = c.get(key) if isinstance(c, Mapping) else None
                if not _is_num(v) or not math.isfinite(float(v)):
                    raise InputError(
                        f"result of pixel {i}, component {j}: {key!r} must be "
                        f"a finite number, got {v!r}"
                    )
        bands = r.get("bands", [])
        if not isinstance(bands, Sequence) or not all(isinstance(b, Mapping) for b in bands):
            raise InputError(f"result of pixel {i}: 'bands' must be a list of dicts")
        counts.add(len(bands))
    if len(counts) > 1:
        return None
    return counts.pop() if counts else 0


def _keys(dicts: Iterable[Mapping[str, Any]]) -> list[str]:
    keys: dict[str, None] = {}
    for d in dicts:
        for k in d:
            keys[str(k)] = None
    return list(keys)


def write_results(
    path: str | Path,
    per_pixel_results: Sequence[Mapping],
    provenance: Mapping,
    *,
    nx: int | None = None,
    ny: int | None = None,
    pattern: str | None = None,
    overwrite: bool = False,
) -> Path:
    """Write per-pixel flux reconstructions to a results store.

    The store is built in a temporary directory beside ``path`` and renamed into place, so
    it either exists complete or not at all.

    Parameters
    ----------
    path : str or Path
        Store directory to create.
    per_pixel_results : list of dict
        One dict per pixel in scan order: ``"dc"`` (photons/s), ``"components"`` (list of
        dicts with ``"frequency"`` Hz, ``"amplitude"`` photons/s, ``"phase"`` rad and
        optional further fields), ``"bands"`` (list of dicts; pixels may have different
        numbers of bands, e.g. one adaptive plan per pixel: the store is then "ragged",
        with ``band_offsets``) and optional further per-pixel fields.
    provenance : mapping
        How the results were made: ``engine``, ``parameters``, ``input`` (the input store or
        file), ...; ``software_version`` and ``created_utc`` are added when absent.
    nx, ny, pattern : optional
        Scan geometry, to arrange the pixels as an image.
    overwrite : bool
        Replace an existing store.

    Returns
    -------
    Path
        The store's path.
    """
    path = Path(path)
    if not isinstance(provenance, Mapping):
        raise InputError("provenance must be a dict (engine, parameters, input, ...)")
    n_bands = _validate(per_pixel_results)
    prov = {
        "software_version": software_version(),
        "created_utc": utc_now(),
        **jsonable(dict(provenance), what="provenance"),
    }
    if path.exists() and not overwrite:
        raise StorageError(f"store {path}: already exists (pass overwrite=True)")
    n = len(per_pixel_results)
    comps = [c for r in per_pixel_results for c in r.get("components", [])]
    offsets = np.zeros(n + 1, np.int64)
    offsets[1:] = np.cumsum([len(r.get("components", [])) for r in per_pixel_results])
    json_fields: dict[str, Any] = {}

    tmp = path.parent / f".{path.name}.{uuid.uuid4().hex}.partial"
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        group = zarr.create_group(store=zarr.storage.LocalStore(tmp), zarr_format=3)

        def put(
            g: zarr.Group,
            name: str,
            arr: npt.ArrayLike,
            units: str | None = None,
            fill: object = None,
        ) -> None:
            arr = np.asarray(arr)
            if fill is None:
                fill = np.nan if arr.dtype.kind == "f" else (False if arr.dtype.kind == "b" else -1)
            chunks = (max(1, min(len(arr), 1 << 16)),) + arr.shape[1:]
            a = create_array(
                g,
                name,
                shape=arr.shape,
                chunks=chunks,
                dtype=arr.dtype,
                fill_value=fill,
                attributes={"units": units} if units else None,
            )
            if arr.size:
                a.with_config({"write_empty_chunks": True})[...] = arr

        put(group, "dc", [float(r["dc"]) for r in per_pixel_results], "photons/s")
        put(group, "component_offsets", offsets)
        cg = group.create_group("components")
        for key in _keys(comps):
            col, js = _column([c.get(key, _MISSING) for c in comps], f"component field {key}")
            if col is None:
                json_fields[f"components/{key}"] = js
            else:
                put(cg, key, col, _UNITS.get(key))
        for key in _REQUIRED_COMPONENT:
            if not comps:
                put(cg, key, np.zeros(0), _UNITS[key])
        pg = group.create_group("pixels")
        extra = [{k: v for k, v in r.items() if k not in _PIXEL_SKIP} for r in per_pixel_results]
        for key in _keys(extra):
            col, js = _column([e.get(key, _MISSING) for e in extra], f"pixel field {key}")
            if col is None:
                json_fields[f"pixels/{key}"] = js
            else:
                put(pg, key, col)
        bg = group.create_group("bands")
        bands = [b for r in per_pixel_results for b in r.get("bands", [])]
        if n_bands is None:  # ragged: pixel i owns bands band_offsets[i]:band_offsets[i+1]
            b_off = np.zeros(n + 1, np.int64)
            b_off[1:] = np.cumsum([len(r.get("bands", [])) for r in per_pixel_results])
            put(group, "band_offsets", b_off)
        for key in _keys(bands):
            col, js = _column([b.get(key, _MISSING) for b in bands], f"band field {key}")
            if col is None:
                json_fields[f"bands/{key}"] = js
            elif n_bands is None:
                put(bg, key, col)
            else:
                put(bg, key, col.reshape((n, n_bands) + col.shape[1:]))
        group.attrs.update(
            {
                "format": RESULTS,
                "format_version": FORMAT_VERSION,
                "n_pixels": n,
                "n_components": len(comps),
                "n_bands": n_bands,
                "nx": None if nx is None else int(nx),
                "ny": None if ny is None else int(ny),
                "pattern": pattern,
                "complete": True,
                "provenance": prov,
                "json_fields": json_fields,
            }
        )
        if path.exists():
            old = path.parent / f".{path.name}.{uuid.uuid4().hex}.old"
            os.replace(path, old)
            os.replace(tmp, path)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, path)
    except OSError as exc:
        raise StorageError(f"store {path}: cannot write results: {exc}") from None
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    log.info("results store %s written (%d pixels, %d components)", path, n, len(comps))
    return path


@dataclass
class Results:
    """Per-pixel flux reconstructions read from a results store.

    Attributes
    ----------
    path : Path
    dc : float64[n_pixels]
        DC flux of each pixel, photons/s.
    component_offsets : int64[n_pixels + 1]
        Pixel ``i`` owns components ``component_offsets[i]:component_offsets[i+1]``.
    components : dict of str to ndarray
        ``"frequency"`` (Hz), ``"amplitude"`` (photons/s), ``"phase"`` (rad) and any
        further per-component columns, each [n_components].
    pixel_fields, band_fields : dict of str to ndarray
        Further per-pixel columns [n_pixels] and per-band columns [n_pixels, n_bands, ...]
        (ragged stores: [n_bands_total, ...], pixel ``i`` owning rows
        ``band_offsets[i]:band_offsets[i+1]``).
    provenance : dict
    attrs : dict
        All root attributes.
    band_offsets : int64[n_pixels + 1] or None
        Only when pixels have different numbers of bands (``n_bands`` is then None).
    """

    path: Path
    dc: np.ndarray
    component_offsets: np.ndarray
    components: dict
    pixel_fields: dict
    band_fields: dict
    provenance: dict
    attrs: dict
    json_fields: dict = field(default_factory=dict)

    @property
    def n_pixels(self) -> int:
        return int(self.dc.size)

    band_offsets: np.ndarray | None = None

    @property
    def n_bands(self) -> int | None:
        """Bands per pixel; None when pixels have different numbers (``band_offsets``)."""
        v = self.attrs.get("n_bands", 0)
        return None if v is None else int(v)

    def _band_range(self, i: int) -> tuple[int, int, bool]:
        """Rows ``a:b`` of pixel i's bands and whether the band columns are flat."""
        if self.band_offsets is not None:
            return int(self.band_offsets[i]), int(self.band_offsets[i + 1]), True
        nb = self.n_bands or 0
        return i * nb, (i + 1) * nb, False

    def __len__(self) -> int:
        return self.n_pixels

    def pixel(self, index: int) -> dict:
        """The result of one pixel as a dict of the form given to :func:`write_results`."""
        i = int(index)
        if not 0 <= i < self.n_pixels:
            raise InputError(f"store {self.path}: pixel {i} outside 0..{self.n_pixels - 1}")
        a, b = int(self.component_offsets[i]), int(self.component_offsets[i + 1])
        comps = []
        for j in range(a, b):
            c = {k: _decode(v[j], v.dtype.kind) for k, v in self.components.items()}
            for k, js in self.json_fields.items():
                if k.startswith("components/"):
                    c[k.split("/", 1)[1]] = js[j]
            comps.append(c)
        bands = []
        b0, b1, flat = self._band_range(i)
        for m, row in enumerate(range(b0, b1)):
            d = {
                k: _decode(v[row] if flat else v[i, m], v.dtype.kind)
                for k, v in self.band_fields.items()
            }
            for k, js in self.json_fields.items():
                if k.startswith("bands/"):
                    d[k.split("/", 1)[1]] = js[row]
            bands.append(d)
        out = {"dc": float(self.dc[i]), "components": comps, "bands": bands}
        for k, v in self.pixel_fields.items():
            out[k] = _decode(v[i], v.dtype.kind)
        for k, js in self.json_fields.items():
            if k.startswith("pixels/"):
                out[k.split("/", 1)[1]] = js[i]
        return out

    def to_list(self) -> list[dict]:
        """Every pixel's result (see :meth:`pixel`)."""
        return [self.pixel(i) for i in range(self.n_pixels)]

    def __getitem__(self, index: int) -> dict:
        return self.pixel(index)


def read_results(path: str | Path) -> Results:
    """Read a results store written by :func:`write_results`."""
    path = Path(path)
    group = open_root(path, mode="r", kind=RESULTS)
    attrs: dict[str, Any] = dict(group.attrs)
    version = attrs.get("format_version")
    if not isinstance(version, int) or version > FORMAT_VERSION:
        raise StorageError(
            f"store {path}: format_version {version!r} is newer than this "
            f"software reads ({FORMAT_VERSION})"
        )

    def load(name: str) -> np.ndarray:
        arr = open_array(group, name, path)
        check_chunks_present(path, name, arr, arr.shape[0])
        return read_slice(path, name, arr, 0, arr.shape[0])

    def load_group(name: str) -> dict[str, np.ndarray]:
        try:
            g = group[name]
        except KeyError:
            return {}
        if not isinstance(g, zarr.Group):
            raise StorageError(f"store {path}: '{name}' is an array, not a group; damaged")
        return {k: load(f"{name}/{k}") for k in sorted(g.array_keys())}

    dc = load("dc")
    offsets = load("component_offsets")
    n = int(attrs.get("n_pixels", dc.size))
    if dc.size != n or offsets.size != n + 1 or offsets[-1] != attrs.get("n_components"):
        raise StorageError(
            f"store {path}: 'dc', 'component_offsets' and the attributes "
            "disagree; the store is damaged"
        )
    comps = load_group("components")
    for key in _REQUIRED_COMPONENT:
        if key not in comps:
            raise StorageError(f"store {path}: array 'components/{key}' is missing")
    band_offsets = None
    if attrs.get("n_bands", 0) is None:
        band_offsets = load("band_offsets")
        if band_offsets.size != n + 1:
            raise StorageError(
                f"store {path}: 'band_offsets' has {band_offsets.size} entries for {n} "
                "pixels; the store is damaged"
            )
    json_fields = attrs.get("json_fields") or {}
    try:
        json.dumps(json_fields)
    except (TypeError, ValueError):  # pragma: no cover - attrs are JSON by construction
        raise StorageError(f"store {path}: attribute 'json_fields' is invalid") from None
    return Results(
        path=path,
        dc=dc,
        component_offsets=offsets,
        components=comps,
        pixel_fields=load_group("pixels"),
        band_fields=load_group("bands"),
        provenance=dict(attrs.get("provenance") or {}),
        attrs=attrs,
        json_fields=json_fields,
        band_offsets=band_offsets,
    )
