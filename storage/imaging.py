"""Scan store → image store → frames: the orchestration behind ``fluxprobe image`` / ``render``.

:func:`image_scan` reads a scan store, chooses the shared frequency set (given, expanded
from given fundamentals, or discovered on the brightest pixels), aligns the pixels on one
common timeline from the scan's sync and marker records where the store has them
(:func:`probing.imaging.align_pixels`), probes every pixel (:func:`probing.imaging.probe_pixels`)
and writes an image store (:mod:`storage.image`).  :func:`render_image` turns an image
store (or, for ``method="histogram"``, its scan) into frames [N, ny, nx].

Alignment inputs read from the scan store, when its reader offers them:
``pixel_markers(i) -> (ticks int64[M], codes uint8[M])`` (code 0: sync; 1–15: marker bits,
the acquisition store's convention) and ``device_start_ticks`` (each pixel's start on the
TDC's free-running clock, where the store's ``start_clock`` is ``"device"``; host-clock
starts are never used).  A simulated scan
with ``scene.start_phase == "aligned"`` has every pixel start at lab time 0 (a common origin
by construction), and so does an array store (``array.clock == "common"``, a SPAD array
on one clock, :mod:`storage.array`): ``"common-clock"``.  Anything else is recorded as not
aligned.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from fluxprobe.errors import InputError, StorageError
from fluxprobe.probing.deadtime import compensate
from fluxprobe.probing.display import lattice_weights
from fluxprobe.probing.imaging import (
    Alignment,
    DiscoveryPlan,
    FrequencySet,
    PixelEngine,
    align_pixels,
    discover_frequencies,
    discover_set,
    expand_lattice,
    frame_means,
    frame_times,
    histogram_frames,
    origin_rotation,
    probe_pixels,
    refine_set,
    series_offset,
)
from fluxprobe.probing.phase import cycles_words

from .image import ImageData, open_image, write_image
from .scalebar import scan_geometry
from .scan import ScanReader, open_scan, scan_order

log = logging.getLogger(__name__)

__all__ = [
    "ImagePlan",
    "image_scan",
    "scan_alignment",
    "render_image",
    "render_frames",
    "DEFAULT_HARMONIC_MAX_HZ",
]

#: alignment modes of :func:`scan_alignment`
ALIGNMENTS = ("auto", "device-clock", "none")

#: the seed's fan limits (E.3.1): laser harmonics to 15 GHz, slower ones to 100 kHz
DEFAULT_HARMONIC_MAX_HZ = (15e9, 1e5, 1e5)

#: an exact time or rate: a float, a Fraction or a decimal string (``"1e-9"``)
Exact = float | Fraction | str
#: what :func:`_probe_scan` gives: engine, coefficients, dc, offset, the dead-time block
_Probed = tuple[dict[str, Any], np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]


class ScanRecords(Protocol):
    """What :func:`scan_alignment` reads of a scan reader (a :class:`ScanReader`); the
    optional ``pixel_markers``, ``all_markers`` and ``device_start_ticks`` (module
    docstring) are looked up by name."""

    @property
    def path(self) -> Path: ...
    @property
    def n_pixels(self) -> int: ...
    @property
    def resolution(self) -> Fraction: ...
    @property
    def attrs(self) -> Mapping[str, Any]: ...


def _pixel_ticks(scan: ScanReader) -> list[np.ndarray]:
    bulk = getattr(scan, "all_ticks", None)  # one read, split by offsets
    if callable(bulk):
        return bulk()
    return [scan.pixel_ticks(i) for i in range(scan.n_pixels)]


def scan_alignment(
    scan: ScanRecords, *, sync_hz: float | None = None, marker_mask: int = 1, mode: str = "auto"
) -> Alignment:
    """The alignment a scan store's records allow (see the module docstring).

    ``mode``: ``"auto"`` (what the store has: sync and markers first, then the device
    clock of a store whose ``start_clock`` is ``"device"``, then markers alone),
    ``"device-clock"`` (the device clock even where there are markers), ``"none"`` (leave
    every pixel at its start).  The notes say where the pixel starts came from (the
    store's ``pixel_timing``: the galvo controller's pixel markers, or each pixel's own
    measurement).
    """
    al = _scan_alignment(scan, sync_hz=sync_hz, marker_mask=marker_mask, mode=mode)
    timing = scan.attrs.get("pixel_timing")
    if isinstance(timing, dict) and timing.get("source") == "tdc-markers" and al.method != "none":
        where = timing.get("pixel_marker_input", "?")
        if getattr(scan, "device_start_ticks", None) is not None:
            al.notes.append(
                f"pixel starts from the galvo controller's pixel markers (TDC marker input "
                f"{where}) in one continuous measurement: ticks of the TDC's clock"
            )
        else:
            al.notes.append(
                f"pixel markers on {where} were recorded, but a resumed run restarted the "
                "TDC's clock: pixel starts are on the host clock only"
            )
    return al


def _scan_alignment(
    scan: ScanRecords, *, sync_hz: float | None, marker_mask: int, mode: str
) -> Alignment:
    n = scan.n_pixels
    if mode == "none":
        return Alignment.none(n, "alignment not requested: every pixel from its own start")
    if mode not in ALIGNMENTS:
        raise InputError(f"alignment must be one of {ALIGNMENTS}, got {mode!r}")
    starts = getattr(scan, "device_start_ticks", None)
    if mode == "device-clock" and starts is None:
        raise InputError(
            f"scan {scan.path}: its pixel starts are on the host clock only "
            f"(start_clock {scan.attrs.get('start_clock', 'host')!r}): no device-clock alignment"
        )
    arr = scan.attrs.get("array")
    if isinstance(arr, dict) and arr.get("clock") == "common":
        z = np.ones(n, bool)
        return Alignment(
            np.zeros(n, np.int64), z, z.copy(), np.full(n, -1, np.int64), "common-clock",
            None, None,
            ["array store: every pixel's tick 0 is the same instant of one clock"],
        )  # fmt: skip
    markers = getattr(scan, "pixel_markers", None)
    if callable(markers):
        bulk = getattr(scan, "all_markers", None)
        per_pixel = bulk() if callable(bulk) else [markers(i) for i in range(n)]
        sync, mt, mb = [], [], []
        for t, c in per_pixel:
            t, c = np.asarray(t, np.int64), np.asarray(c, np.int64)
            sync.append(t[c == 0])
            mt.append(t[c != 0])
            mb.append(c[c != 0])
        # host-clock starts (~1 ms) are no help within a laser period or a fan turn; a
        # device clock's are exact: they anchor pulse 0 where no marker does
        has_sync = any(s.size for s in sync)
        # markers anchor pulse 0 on the scene's own slow process; without a sync they leave
        # the laser phase open, which a device clock closes: then the clock wins
        use_marks = (
            mode == "auto"
            and any(((b & marker_mask) != 0).any() for b in mb)
            and (has_sync or starts is None)
        )
        if use_marks or has_sync or starts is not None:
            return align_pixels(
                n,
                scan.resolution,
                sync_hz=sync_hz,
                sync_ticks=sync if has_sync else None,
                start_ticks=None if use_marks else starts,
                marker_ticks=mt if use_marks else None,
                marker_bits=mb if use_marks else None,
                marker_mask=marker_mask,
            )
    elif starts is not None:
        return align_pixels(n, scan.resolution, sync_hz=sync_hz, start_ticks=starts)
    scene = scan.attrs.get("scene") or {}
    if isinstance(scene, dict) and scene.get("start_phase") == "aligned":
        z = np.ones(n, bool)
        return Alignment(
            np.zeros(n, np.int64), z, z.copy(), np.full(n, -1, np.int64), "common-start",
            None, None,
            ["simulated lab with start_phase 'aligned': every pixel starts at lab time 0"],
        )  # fmt: skip
    return Alignment.none(
        n, "the scan store holds no sync or marker records: pixels are not aligned"
    )


def _brightest(counts: np.ndarray, n: int) -> list[int]:
    return [int(i) for i in np.argsort(-counts, kind="stable")[:n]]


def _refine_discovered(
    fset: FrequencySet,
    scan: ScanReader,
    counts: np.ndarray,
    refine_pixels: int,
    max_pixels: int | None = None,
) -> FrequencySet:
    """Joint refinement (:func:`probing.imaging.refine_set`) over the ``refine_pixels``
    brightest pixels and those a pooled discovery found each comb in (each fundamental
    over at most ``max_pixels`` of them, the most significant)."""
    if int(refine_pixels) < 0:
        raise InputError(f"refine_pixels must be ≥ 0, got {refine_pixels}")
    if not refine_pixels or not fset.fundamentals.size:
        return fset
    cand = _brightest(counts, int(refine_pixels))
    disc = fset.provenance.get("discovery")
    if isinstance(disc, dict):
        for fd in disc.get("fundamentals", []):
            cand += [p for p in fd.get("comb_pixels", []) if p not in cand]
    cand = [p for p in cand if counts[p] >= 2]
    return refine_set(fset, [scan.pixel_stream(p) for p in cand], cand, max_pixels=max_pixels)


@dataclass(frozen=True)
class ImagePlan:
    """What :func:`image_scan` computes: the frequency set, alignment, engine, workers.

    Give one of ``frequencies``, ``fundamentals``, ``fmax_hz`` or ``bands``.

    Attributes
    ----------
    frequencies : float64[K], optional
        Probe exactly these (Hz).
    fundamentals : float64[F], optional
        Expand these (Hz) to the lattice (:func:`probing.imaging.expand_lattice`).
    discovery : {"pooled", "pixels"}
        Otherwise discover the set: ``"pooled"`` (the default with ``fmax_hz`` alone) from
        the whole scan (:func:`probing.imaging.discover_set`: the slow band's power summed
        over the pixels, the whole axis to ``fmax_hz`` on a short window of the brightest,
        harmonics never taken for fundamentals); ``"pixels"`` (always with ``bands``) by
        scanning the discovery pixels (adaptive to ``fmax_hz`` and/or exhaustive ``bands``).
    discovery_pixels : int or list of int
        ``"pixels"`` discovery: the N brightest pixels (or these scan indices).
    refine_pixels : int
        Discovered fundamentals are then refined jointly over the pixels among this many
        brightest whose comb is significant (:func:`probing.imaging.refine_set`; the
        store's plan attrs record ``joint_refinement``: pixels, before and after); 0: no
        joint refinement.
    fmax_hz : float, optional
        Discovery up to this frequency (Hz).
    bands : list of BandSpec, optional
        Discovery by exhaustive scans of these bands on the discovery pixels.
    harmonic_max_hz : float or sequence
        Harmonic limit per fundamental, fastest first (default 15 GHz, 100 kHz, 100 kHz).
    cross_orders : int
        Orders of the cross products ``n·f_b ± m·f_a`` in the lattice.
    dead_time_s : float, optional
        Dead-time compensation per pixel (seed E.5, :func:`probing.deadtime.compensate`).
    dead_time_noise : float, optional
        On a ≤ 2-fundamental lattice, each pixel's solve stops once its error (ℓ2 over the
        whole coefficient vector) is below this fraction of the pixel's shot noise σ =
        √(N/2)/W (:func:`probing.imaging.deadtime.compensate_pixels`); None: the relative
        residual 1e-9 (several times slower).
    alignment : {"auto", "device-clock", "none"}
        See :func:`scan_alignment` (with ``sync_hz`` and ``marker_mask``).
    engine : str
        :func:`probing.imaging.probe_pixels`' engine.
    workers : int
        Threads probing the pixels.
    """

    frequencies: Sequence[float] | None = None
    fundamentals: Sequence[float] | None = None
    discovery_pixels: int | Sequence[int] = 1
    discovery: str = "pooled"
    refine_pixels: int = 16
    fmax_hz: float | None = None
    bands: Sequence | None = None
    harmonic_max_hz: float | Sequence[float] | None = None
    cross_orders: int = 2
    dead_time_s: float | None = None
    dead_time_noise: float | None = 1e-2
    alignment: str = "auto"
    sync_hz: float | None = None
    marker_mask: int = 1
    engine: str = "lattice"
    workers: int = 1


def _frequency_set(
    scan: ScanReader, ticks: list[np.ndarray], counts: np.ndarray, plan: ImagePlan
) -> FrequencySet:
    """The shared frequency set: given, expanded from given fundamentals, or discovered
    (pooled or on pixels) and refined jointly; refused above the scan's Nyquist limit."""
    hmax = plan.harmonic_max_hz if plan.harmonic_max_hz is not None else DEFAULT_HARMONIC_MAX_HZ
    if plan.frequencies is not None:
        fset = FrequencySet.from_frequencies(plan.frequencies, {"source": "given frequencies"})
    elif plan.fundamentals is not None:
        nf = len(np.ravel(plan.fundamentals))
        fset = expand_lattice(
            plan.fundamentals,
            harmonic_max_hz=np.broadcast_to(np.ravel(hmax)[:nf], (nf,)),
            cross_orders=plan.cross_orders,
            provenance={"source": "given fundamentals"},
        )
    elif plan.discovery not in ("pooled", "pixels"):
        raise InputError(f"discovery must be 'pooled' or 'pixels', got {plan.discovery!r}")
    elif plan.discovery == "pooled" and not plan.bands:
        if plan.fmax_hz is None:
            raise InputError("pooled discovery needs fmax_hz")
        discovery = DiscoveryPlan(
            fmax_hz=plan.fmax_hz,
            harmonic_max_hz=hmax,
            cross_orders=plan.cross_orders,
            workers=plan.workers,
            # the joint refinement over many pixels follows: a short comb is enough here
            refine_k_max=32 if plan.refine_pixels else 1024,
        )
        fset = discover_set(
            ticks,
            resolution_s=scan.resolution,
            dwell_ticks=scan.dwell_ticks,
            plan=discovery,
            counts=counts,
        )
        fset = _refine_discovered(fset, scan, counts, plan.refine_pixels, max_pixels=12)
    else:
        if isinstance(plan.discovery_pixels, int):
            pix = _brightest(counts, plan.discovery_pixels)
        else:
            pix = [int(p) for p in plan.discovery_pixels]
        fset = discover_frequencies(
            [scan.pixel_stream(p) for p in pix],
            pix,
            fmax_hz=plan.fmax_hz,
            bands=plan.bands,
            harmonic_max_hz=hmax,
            cross_orders=plan.cross_orders,
        )
        fset = _refine_discovered(fset, scan, counts, plan.refine_pixels)
    nyq = float(1 / (2 * scan.resolution))
    if fset.frequencies.max() > nyq:
        raise InputError(
            f"the frequency set reaches {fset.frequencies.max():.4g} Hz, above the Nyquist "
            f"limit {nyq:.4g} Hz of the scan's tick"
        )
    return fset


def _probe_scan(
    scan: ScanReader,
    ticks: list[np.ndarray],
    fset: FrequencySet,
    al: Alignment,
    plan: ImagePlan,
    progress: Callable[[int, int], None] | None,
) -> _Probed:
    """Every pixel's coefficients, dc and offset on the shared set (dead-time compensated
    when the plan says so), and the dead-time block of the store's plan."""
    from fluxprobe.probing.imaging.deadtime import lattice_applicable  # deferred: scipy

    w_exact = scan.dwell_ticks * scan.resolution  # Fraction s
    lattice_dead = (
        plan.dead_time_s is not None and lattice_applicable(fset, float(plan.dead_time_s)) is None
    )
    # the lattice dead-time solve probes every pixel with >= 2 photons itself (p is among its
    # sums): the plain probe then runs only on the others
    run = np.arange(len(ticks))
    if lattice_dead:
        run = np.flatnonzero([t.size < 2 for t in ticks])
        run = run if run.size else np.zeros(1, np.int64)
    pc = probe_pixels(
        [ticks[i] for i in run] if lattice_dead else ticks,
        fset,
        resolution_s=scan.resolution,
        window_s=w_exact,
        origins=al.origins[run],
        engine=PixelEngine(plan.engine, workers=plan.workers),
        progress=None if lattice_dead else progress,
    )
    coef, dc, offset = pc.coefficients, pc.dc, pc.offset
    if lattice_dead:
        coef = np.zeros((len(ticks), fset.size), np.complex128)
        dc = np.array([t.size for t in ticks], np.float64) / float(w_exact)
        coef[run], dc[run] = pc.coefficients, pc.dc
    dead = {"applied": False}
    if plan.dead_time_s is not None:
        coef, dc, dead = _compensate(
            scan, ticks, fset, al, plan, coef, dc, progress if lattice_dead else None
        )
        offset = series_offset(
            dc, fset.frequencies, coef, window_s=w_exact, origins=al.origins,
            resolution_s=scan.resolution,
        )  # fmt: skip
    return pc.engine, coef, dc, offset, dead


def _write_store(
    out_path: str | Path,
    scan: ScanReader,
    fset: FrequencySet,
    counts: np.ndarray,
    al: Alignment,
    probed: _Probed,
    overwrite: bool,
    provenance: Mapping[str, Any] | None,
) -> None:
    """The image store: every per-pixel array laid out on the scan's grid, the plan, the
    alignment, the scan's geometry, filter and provenance."""
    engine, coef, dc, offset, dead = probed
    ix, iy = scan_order(scan.nx, scan.ny, scan.pattern)

    def img(v: np.ndarray, fill: float) -> np.ndarray:
        out = np.full((scan.ny, scan.nx) + v.shape[1:], fill, dtype=v.dtype)
        out[iy, ix] = v
        return out

    attrs = {
        "n_frequencies": fset.size,
        "fundamentals_hz": fset.fundamentals.tolist(),
        **fset.provenance,
        "engine": engine,
        "dead_time": dead,
    }
    image = ImageData(
        frequencies=fset.frequencies,
        coefficients=img(coef, 0),
        dc=img(dc, np.nan),
        offset=img(offset, np.nan),
        counts=img(counts, -1),
        origins=img(al.origins, 0),
        orders=fset.orders,
        fundamentals_hz=fset.fundamentals,
        resolution_s=scan.resolution,
        dwell_time_s=float(scan.dwell_ticks * scan.resolution),
        alignment=al.to_attrs(),
        plan=attrs,
        geometry=scan_geometry(scan.attrs),
        filter=_scan_filter(scan.attrs),
        provenance={
            "input": str(Path(scan.path).resolve()),
            "scan_pattern": scan.pattern,
            **(provenance or {}),
        },
    )
    write_image(out_path, image, overwrite=overwrite)


def image_scan(
    scan_path: str | Path,
    out_path: str | Path,
    plan: ImagePlan,
    *,
    overwrite: bool = False,
    progress: Callable[[int, int], None] | None = None,
    provenance: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Make an image store from a scan store (see the module docstring).

    Parameters
    ----------
    scan_path : str or Path
        A complete scan store.
    out_path : str or Path
        The image store to write.
    plan : ImagePlan
        Frequency set, alignment, dead time, engine, workers, e.g.
        ``image_scan("s.zarr", "i.zarr", ImagePlan(fundamentals=[20e6, 108.0]))``.
    overwrite : bool
        Replace an existing image store.
    progress : callable(done, total), optional
        Called after every probed pixel (it may raise to stop the run).
    provenance : dict, optional
        Added to the store's provenance (e.g. the daemon's job, user and parameters).

    Returns
    -------
    dict
        Summary: pixels, frequencies, alignment, seconds per stage, store path.
    """
    t0 = time.perf_counter()
    scan = open_scan(scan_path)
    if scan.pixels_done < scan.n_pixels:
        raise StorageError(
            f"scan {scan.path}: only {scan.pixels_done} of {scan.n_pixels} pixels acquired"
        )
    ticks = _pixel_ticks(scan)
    counts = np.array([t.size for t in ticks], np.int64)
    seconds = {"read": time.perf_counter() - t0}
    fset = _frequency_set(scan, ticks, counts, plan)
    seconds["plan"] = time.perf_counter() - t0 - sum(seconds.values())
    al = scan_alignment(
        scan, sync_hz=plan.sync_hz, marker_mask=plan.marker_mask, mode=plan.alignment
    )
    t1 = time.perf_counter()
    probed = _probe_scan(scan, ticks, fset, al, plan, progress)
    seconds["probe"] = time.perf_counter() - t1
    t2 = time.perf_counter()
    _write_store(out_path, scan, fset, counts, al, probed, overwrite, provenance)
    seconds["write"] = time.perf_counter() - t2
    seconds["total"] = time.perf_counter() - t0
    return {
        "image": str(out_path),
        "nx": scan.nx,
        "ny": scan.ny,
        "n_frequencies": fset.size,
        "fundamentals_hz": fset.fundamentals.tolist(),
        "alignment": al.to_attrs(),
        "discovery": fset.provenance.get("discovery"),
        "joint_refinement": fset.provenance.get("joint_refinement"),
        "seconds": seconds,
    }


def _scan_filter(attrs: Mapping[str, Any]) -> str | None:
    """The colour filter a scan records (its scene's ``filter``; None: not recorded)."""
    scene = attrs.get("scene")
    if isinstance(scene, dict) and scene.get("filter") is not None:
        return str(scene["filter"])
    return attrs.get("filter")


def _compensate(
    scan: ScanReader,
    ticks: list[np.ndarray],
    fset: FrequencySet,
    al: Alignment,
    plan: ImagePlan,
    coef: np.ndarray,
    dc: np.ndarray,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """Dead-time compensated coefficients per pixel (the incident flux, E.5): on a lattice
    of ≤ 2 fundamentals every pixel's system is solved matrix-free
    (:func:`probing.imaging.deadtime.compensate_pixels`), otherwise densely, pixel by pixel
    (:func:`probing.deadtime.compensate`)."""
    workers, noise = plan.workers, plan.dead_time_noise
    dead_time_s = float(plan.dead_time_s or 0.0)  # the caller comes with a dead time
    # deferred: heavy (pulls scipy)
    from fluxprobe.probing.imaging.deadtime import compensate_pixels, lattice_applicable

    hi, lo = cycles_words(fset.frequencies, scan.resolution)
    out, dco = coef.copy(), dc.copy()
    conds: list[float] = []
    method = "per-pixel"
    t0 = time.perf_counter()
    if lattice_applicable(fset, float(dead_time_s)) is None:
        method = "lattice"
        res = compensate_pixels(
            ticks, fset, float(dead_time_s), resolution_s=scan.resolution,
            window_ticks=scan.dwell_ticks, workers=workers, noise=noise,
            progress=progress,
        )  # fmt: skip
        for p0 in range(0, len(ticks), 256):
            sl = slice(p0, min(p0 + 256, len(ticks)))
            ok = np.array([t.size >= 2 for t in ticks[sl]])
            rot = origin_rotation(al.origins[sl], hi, lo)
            out[sl][ok] = (res.coefficients[sl] * rot)[ok]
            dco[sl][ok] = res.dc[sl][ok]
        conds = [float(v) for v in res.condition if np.isfinite(v)]
    else:
        for i, t in enumerate(ticks):
            if t.size < 2:
                continue
            one = compensate(scan.pixel_stream(i), fset.frequencies, float(dead_time_s))
            idx = np.searchsorted(fset.frequencies, one.frequencies)
            row = np.zeros(fset.size, np.complex128)
            row[idx] = one.coefficients
            rot = origin_rotation(al.origins[i : i + 1], hi, lo)[0]
            out[i] = row * rot
            dco[i] = one.dc
            conds.append(one.condition)
    return (
        out,
        dco,
        {
            "applied": True,
            "dead_time_s": float(dead_time_s),
            "method": method,
            **({"noise": noise} if method == "lattice" else {}),
            "max_condition": float(max(conds)) if conds else None,
            "seconds": time.perf_counter() - t0,
        },
    )


def render_image(
    image_path: str | Path,
    *,
    fps: Exact,
    start_s: Exact = 0,
    n_frames: int,
    method: str = "probing",
    scan_path: str | Path | None = None,
    bin_s: float = 4e-12,
    sync_hz: float | None = None,
) -> np.ndarray:
    """Frames float64[N, ny, nx] (mean photons/s over each frame).

    ``method="probing"`` integrates the stored flux functions exactly, each shown under
    the non-negative kernel of its complete lattice (:func:`probing.display.lattice_weights`:
    Fejér per fundamental); ``"sharp"`` the plain sums (may ring below zero);
    ``"histogram"`` renders the TCSPC baseline from the scan's ticks (``scan_path``, default
    the image's input), aligned with the image's origins, over the sync period
    (``sync_hz``, default the image's fastest fundamental).
    """
    im = open_image(image_path)
    if method in ("probing", "sharp"):
        dc = im.offset.reshape(-1)  # the series' constant: it integrates to N over the dwell
        c = im.coefficients().reshape(dc.size, -1)
        if method == "probing":
            orders = im.orders
            if orders.shape[0] == c.shape[1]:
                wk = lattice_weights(orders)
                cut = np.flatnonzero(wk < 1.0)
                if cut.size:
                    # the series' constant keeps each pixel's photons over its dwell: the
                    # tapered part's leak into the dwell mean goes back into it
                    # (:func:`probing.imaging.series_offset` of what the kernel removed)
                    d0 = np.nan_to_num(im.dc.reshape(-1))
                    removed = series_offset(
                        d0, im.frequencies[cut], c[:, cut] * (1.0 - wk[cut])[None, :],
                        window_s=repr(im.dwell_time_s), origins=im.origins.reshape(-1),
                        resolution_s=im.resolution,
                    )  # fmt: skip
                    dc = dc + (d0 - removed)
                    c = c * wk[None, :]
        fr = frame_means(
            np.nan_to_num(dc), im.frequencies, c, start_s=start_s, fps=fps, n_frames=n_frames
        )
        return fr.reshape(-1, im.ny, im.nx)
    if method != "histogram":
        raise InputError(f"method must be 'probing', 'sharp' or 'histogram', got {method!r}")
    src = scan_path or im.attrs.get("provenance", {}).get("input")
    if not src:
        raise InputError("the histogram baseline needs the scan store (--scan)")
    scan = open_scan(src)
    if (scan.nx, scan.ny) != (im.nx, im.ny):
        raise InputError(f"scan {src} is {scan.nx}x{scan.ny}, the image {im.nx}x{im.ny}")
    if sync_hz is None:
        if not im.fundamentals_hz:
            raise InputError("the image has no fundamental: give the sync frequency")
        sync_hz = max(im.fundamentals_hz)
    ix, iy = scan_order(scan.nx, scan.ny, scan.pattern)
    origins = im.origins[iy, ix]
    fr = histogram_frames(
        _pixel_ticks(scan),
        origins,
        resolution_s=scan.resolution,
        window_s=float(scan.dwell_ticks * scan.resolution),
        sync_hz=sync_hz,
        start_s=start_s,
        fps=fps,
        n_frames=n_frames,
        bin_s=bin_s,
    )
    out = np.full((fr.shape[0], scan.ny, scan.nx), np.nan)
    out[:, iy, ix] = fr
    return out


def render_frames(
    image_path: str | Path,
    *,
    fps: Exact,
    start_s: Exact = 0,
    n_frames: int,
    step_s: Exact | None = None,
    method: str = "probing",
    scan_path: str | Path | None = None,
    bin_s: float = 4e-12,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Frames and their start times: what ``fluxprobe render`` renders at one frame rate.

    ``step_s`` (s, exact) spaces the starts of frames of ``1/fps`` each; ``None`` or
    ``1/fps`` renders consecutive frames in one exact pass (:func:`render_image`).

    Returns
    -------
    frames : float64[N, ny, nx]
        Mean photons/s over each frame.
    times_s : float64[N]
        Start of each frame in common time (s).
    """

    def frames(start: Exact, n: int) -> np.ndarray:
        return render_image(
            image_path, fps=fps, start_s=start, n_frames=n, method=method, scan_path=scan_path,
            bin_s=bin_s,
        )  # fmt: skip

    if step_s is None or Fraction(step_s) == 1 / Fraction(fps):
        fr = frames(start_s, n_frames)
        if progress is not None:
            progress(n_frames, n_frames)
        return fr, frame_times(start_s, fps, n_frames)[0]
    start, step = Fraction(start_s), Fraction(step_s)
    parts = []
    for k in range(n_frames):
        parts.append(frames(start + k * step, 1))
        if progress is not None:
            progress(k + 1, n_frames)
    return np.concatenate(parts), np.array([float(start + k * step) for k in range(n_frames)])
