"""FLUXREC: frequency scan → CFAR detection → unbiased components (seed Fig. 3, C.1, E.2.1).

:func:`fluxrec` runs a multi-band plan over a stream and returns a :class:`ScanResult`; its
:meth:`~ScanResult.to_dict` is the RESULT.json contract of ``fluxprobe probe``::

    {"exposure", "exposure_source", "resolution", "channels", "n_timestamps", "dc",
     "components": [{"frequency", "amplitude", "phase", "energy", "band", "kind"}, ...],
     "bands": [{"fmin", "fmax", "step", "window", "n_frequencies", "n_detected",
                "threshold", ...}], "runtime_seconds", "engine", "method"}

and the flux it describes is exactly ``dc + Σ amplitude·cos(2π·frequency·t + phase)``.
``threshold`` is the CFAR threshold of the band expressed as an amplitude ``2|p_f|``
(photons/s, directly comparable to the components' amplitudes); ``threshold_energy`` is the
χ²₂ quantile ``−2 ln α`` of Eq. 56a.  ``exposure`` is W in seconds and ``exposure_source``
where it came from (the stream's :attr:`~probing.stream.Stream.exposure_source`);
``channels`` lists the detector channels the stream holds (null: no channel information).
``spectrum`` keeps, per band, the max-pooled ``2|p_f|`` envelope (at most
:data:`SPECTRUM_POINTS` points) for plots of a saved result.
``kind`` is ``"line"`` for a fitted line and
``"continuum"`` for a probing coefficient on a 1/W grid that stands for a continuous
spectrum (blinking, drift: :mod:`probing.components`); both are terms of the same sum.

Components found in several bands (a line at a band edge, or bands on different windows
that overlap) are kept once: from the band with the longer window, else the stronger one.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from fractions import Fraction
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from fluxprobe.errors import InputError, PlanError

from .cfar import energy_threshold
from .components import Component, extract_components
from .deadtime import DeadTimeSolver, compensate, renewal_fano_factor
from .direct import probe_oracle
from .display import LowGroup, build_display, low_band_kde, membership_tolerance, shown_timescales
from .flux import FluxFunction
from .kernel import window_kernel
from .lowband import near_dc
from .nufft import BandScan, NufftSettings, scan_band
from .opencl import available
from .parallel import ThreadExecutor
from .plan import DEFAULT_STEP_FACTOR, Band, BandSpec, resolve_bands
from .reprobe import probe_many
from .stream import Stream

if TYPE_CHECKING:
    from .display import Display
    from .parallel import Executor

#: a band's component list: (band index, component)
_Found = list[tuple[int, Component]]

__all__ = ["ScanResult", "choose_engine", "fluxrec", "oracle_result", "base_result"]


@dataclass
class ScanResult:
    stream: Stream
    bands: list[Band]
    scans: list[BandScan]
    components: list[tuple[int, Component]]
    band_stats: list[dict]
    runtime_s: float
    engine: dict = field(default_factory=dict)
    dead_time: dict | None = None
    dc_override: float | None = None

    @property
    def dc(self) -> float:
        if self.dc_override is not None:
            return self.dc_override
        return self.stream.n / self.stream.exposure_s

    def flux_function(self, *, sharp: bool = False) -> FluxFunction:
        """The result's flux: shown under the non-negative kernels of :meth:`display`
        unless ``sharp`` (the unbiased components' plain sum, which may ring below zero);
        either way ``evaluate(..., sharp=True)`` gives the plain sum."""
        f = np.array([c.frequency for _, c in self.components], dtype=np.float64)
        a = np.array([c.amplitude for _, c in self.components], dtype=np.float64)
        p = np.array([c.phase for _, c in self.components], dtype=np.float64)
        if sharp:
            return FluxFunction(self.dc, f, a, p, kernel=("sharp",))
        return FluxFunction.with_display(self.dc, f, a, p, self.display())

    def display(self) -> Display:
        """How the result is shown (:func:`probing.display.build_display`), with the
        photons at hand: combs completed to their extent, the low band's full series.
        Behind a dead time the components describe the incident flux, not the detected
        photons: nothing is completed."""
        cached = getattr(self, "_display", None)
        if cached is not None:
            return cached

        comps = self.components
        bidx = np.array([b for b, _ in comps], dtype=np.int64)
        f = np.array([c.frequency for _, c in comps], dtype=np.float64)
        cc = np.array([c.coefficient for _, c in comps], dtype=np.complex128)
        kinds = [c.kind for _, c in comps]
        bvar = [b.noise_scale * b.window.n / b.window.exposure_s**2 for b in self.bands]
        wins = np.array([self.bands[b].window.exposure_s for b in bidx.tolist()])
        var = np.array([bvar[b] for b in bidx.tolist()])
        photons = not self.dead_time or not self.dead_time.get("applied", False)
        groups: dict[int, list] = {}
        for i, band in enumerate(self.bands):
            if near_dc(band, band.window.exposure_s):
                groups.setdefault(id(band.window), []).append(i)
        low = []
        for members in groups.values():
            win = self.bands[members[0]].window
            w = win.exposure_s
            idx = np.flatnonzero(np.isin(bidx, members))

            def kde(deg: int, win: Stream = win, w: float = w) -> np.ndarray:
                return low_band_kde(win.ticks, win.exposure_ticks, w, deg)

            low.append(
                LowGroup(
                    idx,
                    w,
                    float(win.exposure_ticks * win.resolution),
                    max(float(self.bands[i].alpha) for i in members),
                    bvar[members[0]],
                    kde if photons else None,
                    max(float(self.bands[i].spec.fmax_hz) for i in members),
                )
            )

        def comb_probe(
            members: np.ndarray,
        ) -> Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]:
            b = int(np.bincount(bidx[members]).argmax())
            win = self.bands[b].window
            w_exact = float(win.exposure_ticks * win.resolution)

            def probe(freqs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
                p = probe_many(win, freqs) - (win.n / win.exposure_s) * window_kernel(
                    np.asarray(freqs) * w_exact
                )
                return p, np.full(np.size(freqs), bvar[b])

            return probe

        cands = [float(x["frequency"]) for x in self.engine.get("fundamentals", [])]
        disp = build_display(
            self.dc,
            f,
            cc,
            kinds,
            var,
            tol_hz=membership_tolerance(f, wins),
            windows_s=wins,
            edge_hz=max((float(b.spec.fmax_hz) for b in self.bands), default=0.0),
            exposure_s=self.stream.exposure_s,
            dc_variance=self.stream.n / self.stream.exposure_s**2,
            low_groups=low,
            candidates=cands,
            comb_probe=comb_probe if photons else None,
        )
        object.__setattr__(self, "_display", disp)
        return disp

    def to_dict(self) -> dict:
        out = base_result(self.stream)
        out["dc"] = self.dc
        out["components"] = [
            {
                "frequency": c.frequency,
                "amplitude": c.amplitude,
                "phase": c.phase,
                "energy": c.energy,
                "band": b,
                "kind": c.kind,
            }
            for b, c in self.components
        ]
        out["bands"] = self.band_stats
        out["runtime_seconds"] = self.runtime_s
        out["engine"] = self.engine
        out["method"] = "fluxrec-lobe-fit"
        out["dead_time"] = self.dead_time or {"applied": False}
        out["spectrum"] = [
            spectrum_record(next((i for i, b in enumerate(self.bands) if b is sc.band), j), sc)
            for j, sc in enumerate(self.scans)
        ]

        disp = self.display()
        out["display"] = disp.record()
        out["display"]["timescales"] = shown_timescales(
            FluxFunction.with_display(
                self.dc,
                np.array([c["frequency"] for c in out["components"]], dtype=np.float64),
                np.array([c["amplitude"] for c in out["components"]], dtype=np.float64),
                np.array([c["phase"] for c in out["components"]], dtype=np.float64),
                disp,
            ),
            self.stream.exposure_s,
        )
        return out


#: Envelope points per band kept in RESULT.json's ``spectrum``.
SPECTRUM_POINTS = 1024


def spectrum_record(index: int, scan: BandScan, points: int = SPECTRUM_POINTS) -> dict:
    """A band's envelope for RESULT.json: max-pooled further to at most ``points`` points.

    Returns ``{"band", "frequency": [Hz…], "amplitude": [photons/s…], "threshold"}``; each
    frequency is the start of its pool (a lower edge), each amplitude the pool's maximum.
    """
    f = np.asarray(scan.env_freq, dtype=np.float64)
    a = np.asarray(scan.env_amp, dtype=np.float64)
    g = max(1, math.ceil(f.size / points))
    if g > 1 and f.size:
        starts = np.arange(0, f.size, g)
        f, a = f[starts], np.maximum.reduceat(a, starts)
    return {
        "band": index,
        "frequency": f.tolist(),
        "amplitude": [float(f"{x:.5g}") for x in a.tolist()],
        "threshold": scan.band.threshold_amplitude,
    }


def base_result(stream: Stream) -> dict:
    """The stream's part of RESULT.json: exposure (and its source), resolution, channels."""
    return {
        "exposure": stream.exposure_s,
        "exposure_source": stream.exposure_source,
        "resolution": stream.resolution_s,
        "resolution_exact": str(stream.resolution),
        "channels": stream.channels_present(),
        "n_timestamps": stream.n,
    }


def _dedupe(found: list[tuple[int, Component]], bands: list[Band]) -> list[tuple[int, Component]]:
    found = sorted(found, key=lambda bc: bc[1].frequency)
    out: list[tuple[int, Component]] = []
    for b, c in found:
        if out:
            pb, pc = out[-1]
            if pb != b:
                tol = 0.5 / min(bands[b].window_s, bands[pb].window_s)
                if abs(c.frequency - pc.frequency) < tol:
                    better = (bands[b].window_s, c.energy) > (bands[pb].window_s, pc.energy)
                    if better:
                        out[-1] = (b, c)
                    continue
        out.append((b, c))
    return out


# measured on the project's 2-core machine (fluxprobe bench): nufft ≈ 12 ns per frequency
# per core at small M plus spreading ≈ 0.3 ns per timestamp per frequency-block; direct sums
# ≈ 50 ns per frequency × timestamp
_NS_PER_FREQ_NUFFT = 12.0
_NS_PER_ELEMENT_DIRECT = 50.0


def choose_engine(requested: str, n_timestamps: int, n_frequencies: int) -> tuple[str, str]:
    """Pick an engine for a band: ``(engine, reason)``.

    ``auto``: exact direct sums where their cost model (50 ns per element) beats the
    NUFFT's (set-up + spreading per timestamp + FFT per frequency); the OpenCL direct sum on
    a GPU while ``M·K ≤ 10¹¹``; otherwise the banded NUFFT, whose cost grows like
    K log K + M·w per sub-band instead of M·K.
    """
    if requested != "auto":
        if requested == "opencl":
            ok = available()
            if not ok:
                raise InputError(f"--engine opencl: {ok.reason}")
        return requested, "requested"
    work = float(n_timestamps) * float(n_frequencies)
    # cost models (ns, measured on the 2-core machine): direct 50 per element; NUFFT
    # ≈ 5 ms set-up + 32 per timestamp (spreading, phase words) + 25 per frequency
    direct_ns = _NS_PER_ELEMENT_DIRECT * work
    nufft_ns = 5e6 + 32.0 * n_timestamps + 25.0 * n_frequencies
    if direct_ns <= nufft_ns:
        return "direct", f"direct {direct_ns / 1e9:.2g} s ≤ NUFFT {nufft_ns / 1e9:.2g} s"
    if work <= 1e11:
        try:
            ok = available()
            if ok and ok.info is not None and ok.info.is_gpu:
                return "opencl", f"GPU {ok.info.name}, M·K = {work:.3g} ≤ 1e11"
        except Exception:  # pragma: no cover - OpenCL absent or broken: fall through
            pass
    return "nufft", f"M·K = {work:.3g}"


def estimate_plan(bands: list[Band], settings: NufftSettings, workers: int) -> dict:
    """Rough time and memory of a plan, for refusing oversized requests up front."""
    secs = 0.0
    for b in bands:
        m = b.window.n
        if m * b.count <= 2e7 or settings.engine == "direct":
            secs += b.count * m * _NS_PER_ELEMENT_DIRECT * 1e-9 / workers
        else:
            sb = settings.block_size(b.count, m)
            per_block = sb * _NS_PER_FREQ_NUFFT + 16 * m * 2.0
            secs += math.ceil(b.count / sb) * per_block * 1e-9 / workers
    m_max = max(b.window.n for b in bands)
    mem = 64 * m_max + workers * settings.block_size(10**12, m_max) * 16 * 6 + 200e6
    return {"seconds": secs, "bytes": mem}


#: progress share of a band's fit, in units of its frequencies: fitting takes 55–95 % of
#: a run on real files (90 % and 97 % for two 3.3e6-frequency bands of
#: hydraharp_v20_t3.ptu), so the scan is a quarter of the bar; the dead-time solve a
#: quarter of the plan's frequencies
FIT_SHARE = 3.0
DEAD_TIME_SHARE = 0.25


def fluxrec(
    stream: Stream,
    specs: list[BandSpec],
    *,
    alpha: float | None = None,
    settings: NufftSettings | None = None,
    engine: str = "auto",
    executor: Executor | None = None,
    allow_aliasing: bool = False,
    max_frequencies: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    dead_time_s: float | None = None,
) -> ScanResult:
    """Scan, detect and reconstruct over a multi-band plan.

    Parameters
    ----------
    stream : Stream
    specs : list of BandSpec
        Bands as parsed from ``FMIN:FMAX[:STEP][@WINDOW]``.
    alpha : float, optional
        CFAR false-alarm probability per frequency (default ``1/#freqs`` per band).
    settings : NufftSettings
        Engine settings (tolerance, sub-band size …); its ``engine`` is overridden by
        ``engine`` unless that is ``"auto"`` and settings name one explicitly.
    engine : {"auto", "direct", "nufft", "opencl"}
        See :func:`choose_engine`; the choice per band is reported in the result.
    executor : probing.parallel executor, optional
        Where chunks run (default: threads in this process, one per core).
    dead_time_s : float, optional
        Non-paralyzable dead time: bands default to ``Δf = 1/W`` (Algorithm 1) and each
        band's components are re-solved for the incident flux (:mod:`probing.deadtime`,
        Eq. 83–85); the result says how well conditioned that was.
    progress : callable(done, total), optional
        Progress of the whole run: frequencies scanned, plus :data:`FIT_SHARE` of a band's
        frequencies when its fit is done and :data:`DEAD_TIME_SHARE` of the plan's for the
        dead-time solve; monotone, and the last call has ``done == total``.
    should_stop : callable() -> bool, optional
        Cancellation hook, polled between sub-bands.
    """
    stream.require_photons("a frequency scan")
    t0 = time.perf_counter()
    settings = settings or NufftSettings()
    bands = _plan_bands(stream, specs, alpha, allow_aliasing, dead_time_s)
    total = sum(b.count for b in bands)
    if max_frequencies is not None and total > max_frequencies:
        _refuse_plan(bands, settings, executor, total, max_frequencies)
    # progress units: every frequency scanned, plus a share of them for its band's fit
    # (and for the dead-time solve), so the bar covers the whole run
    fit_units = [math.ceil(FIT_SHARE * b.count) for b in bands]
    dead_units = math.ceil(DEAD_TIME_SHARE * total) if dead_time_s else 0
    tick = _Ticker(total + sum(fit_units) + dead_units, progress)
    tick(0)
    own_executor = executor is None
    if executor is None:
        executor = ThreadExecutor()
    try:
        scans, found, stats, engines = _scan_bands(
            bands, settings, engine, executor, tick, fit_units, should_stop
        )
    finally:
        if own_executor:
            executor.close()
    comps = _dedupe(found, bands)
    dead = None
    dc = None
    if dead_time_s:
        comps, dc, dead = _compensate(stream, bands, comps, float(dead_time_s))
    tick(tick.units - tick.done)
    return ScanResult(
        stream=stream,
        bands=bands,
        scans=scans,
        components=comps,
        band_stats=stats,
        runtime_s=time.perf_counter() - t0,
        engine={"bands": engines, **executor.describe()},
        dead_time=dead,
        dc_override=dc,
    )


def _scan_bands(
    bands: list[Band],
    settings: NufftSettings,
    engine: str,
    executor: Executor,
    tick: _Ticker,
    fit_units: list[int],
    should_stop: Callable[[], bool] | None,
) -> tuple[list[BandScan], _Found, list[dict[str, Any]], list[dict[str, Any]]]:
    """Scan and fit every band on its engine; returns ``(scans, components found, band
    statistics, engine per band)``."""
    scans: list[BandScan] = []
    found: list[tuple[int, Component]] = []
    stats: list[dict[str, Any]] = []
    engines: list[dict[str, Any]] = []
    for i, band in enumerate(bands):
        name, why = choose_engine(engine, band.window.n, band.count)
        bs = dataclasses.replace(settings, engine=name)
        sc = scan_band(band, bs, executor=executor, progress=tick, should_stop=should_stop)
        engines.append({"band": i, **bs.describe(), "reason": why})
        _collect(i, band, sc, scans, found, stats)
        tick(fit_units[i])
    return scans, found, stats, engines


def _plan_bands(
    stream: Stream,
    specs: list[BandSpec],
    alpha: float | None,
    allow_aliasing: bool,
    dead_time_s: float | None,
) -> list[Band]:
    """The bands of a plan on this stream (:func:`resolve_bands`); behind a dead time on
    the Algorithm 1 grid, with the renewal process's noise scale."""
    bands = resolve_bands(
        stream,
        specs,
        alpha=alpha,
        allow_aliasing=allow_aliasing,
        step_factor=Fraction(1) if dead_time_s else DEFAULT_STEP_FACTOR,
    )
    if dead_time_s:
        # behind a dead time detections are more regular than Poisson: the coefficient
        # noise is (N/W²)·CV² (renewal process), so Eq. 56's threshold is rescaled
        bands = [dataclasses.replace(b, noise_scale=renewal_fano_factor(b.window)) for b in bands]
    return bands


def _refuse_plan(
    bands: list[Band],
    settings: NufftSettings,
    executor: Executor | None,
    total: int,
    max_frequencies: int,
) -> None:
    """Raise :class:`PlanError` for a plan over ``max_frequencies``, with its estimate."""
    workers = getattr(executor, "workers", None) or os.cpu_count() or 1
    est = estimate_plan(bands, settings, int(workers))
    raise PlanError(
        f"plan needs {total:,} frequencies, more than --max-frequencies "
        f"{int(max_frequencies):,} (estimated {est['seconds']:.3g} s and "
        f"{est['bytes'] / 1e6:.0f} MB on this machine)"
    )


class _Ticker:
    """Adds units done and reports ``progress(min(done, units), units)``."""

    def __init__(self, units: int, progress: Callable[[int, int], None] | None):
        self.units, self.done, self.progress = units, 0, progress

    def __call__(self, n: int) -> None:
        self.done += n
        if self.progress is not None:
            self.progress(min(self.done, self.units), self.units)


_GRID_COMPENSATION_ABOVE = 300


def _compensate(
    stream: Stream, bands: list[Band], comps: _Found, d: float
) -> tuple[_Found, float | None, dict[str, Any]]:
    """Dead-time compensation of the components, jointly per window.

    Every band on the same window (a user's band is split into a 1/W grid next to DC and
    the rest; bands without ``@WINDOW`` share the whole stream) is solved as one system:
    dead time couples every line of the incident flux (Eq. 83–85), so a strong line left
    out of the model leaks into the others and into the dc.

    Dead time distorts the *detected* flux nonlinearly (≈ φ/(1+φd)): harmonics and
    intermodulation products of strong lines are real detections of the detected stream
    but not lines of the incident flux.  After solving Eq. 85 for the incident
    coefficients, each line's compensated significance ``(a/σ_a)²`` (χ²₂ under the null,
    σ_a from the compensated error bars) is tested against its band's CFAR quantile; lines
    that fail are removed and the system re-solved (at most 4 passes).
    """
    groups: dict[int, list[int]] = {}
    for i, band in enumerate(bands):
        groups.setdefault(int(band.window.exposure_ticks), []).append(i)
    out: list[tuple[int, Component]] = []
    infos: list[dict[str, Any]] = []
    dc, dc_ticks = None, -1
    for ticks, members in groups.items():
        win = bands[members[0]].window
        mine = sorted((c.frequency, b) for b, c in comps if b in members)
        freqs = np.array([f for f, _ in mine], dtype=np.float64)
        steps = {bands[i].step_hz for i in members}
        grid = freqs.size > _GRID_COMPENSATION_ABOVE and len(steps) == 1
        step = float(next(iter(steps)))
        if grid:
            # many lines: solve on the 1/W grid (Toeplitz, fast) as Algorithm 1 does
            freqs = np.unique(np.round(freqs / step)) * step

        def owner(f: float, members: list[int] = members) -> int:
            for i in members:
                if bands[i].owns(f):
                    return i
            return min(members, key=lambda i: abs(bands[i].own_lo_hz - f))

        pruned = 0
        for _ in range(4):
            r = compensate(
                win,
                freqs,
                d,
                solver=DeadTimeSolver(regularization="drop", grid_step_hz=step if grid else None),
            )
            if r.amplitude_errors is None or r.frequencies.size == 0:
                break
            thr_e = np.array([energy_threshold(bands[owner(f)].alpha) for f in r.frequencies])
            sig = (r.amplitudes / np.maximum(r.amplitude_errors, 1e-300)) ** 2
            weak = sig < thr_e
            if not weak.any():
                break
            pruned += int(weak.sum())
            freqs = r.frequencies[~weak]
        infos.append(
            {
                "bands": members,
                "window": float(win.exposure_s),
                "on_grid": grid,
                "condition": float(r.condition),
                "method": r.method,
                "n_dropped": int(r.dropped.size),
                "n_pruned": pruned,
                "active_fraction": float(r.active_fraction),
                "dc_error": r.dc_error,
            }
        )
        if ticks > dc_ticks:  # the dc of the longest window
            dc, dc_ticks = float(r.dc), ticks
        errs = r.amplitude_errors
        for j, (f, cc) in enumerate(zip(r.frequencies, r.coefficients)):
            e = float((r.amplitudes[j] / errs[j]) ** 2) if errs is not None else 0.0
            out.append((owner(float(f)), Component(float(f), complex(cc), e)))
    out.sort(key=lambda bc: bc[1].frequency)
    worst = max((x.get("condition", 1.0) for x in infos), default=1.0)
    return out, dc, {"applied": True, "dead_time_s": d, "condition": worst, "windows": infos}


def _collect(
    i: int,
    band: Band,
    sc: BandScan,
    scans: list[BandScan],
    found: _Found,
    stats: list[dict[str, Any]],
    *,
    reprobe: Callable[[np.ndarray], np.ndarray] | None = None,
    engine: str | None = None,
) -> None:
    """Fit a band's components and append its scan, components and stats (band index i)."""
    t1 = time.perf_counter()
    bc = extract_components(sc, reprobe=reprobe)
    scans.append(sc)
    found.extend((i, c) for c in bc.components)
    d = band.describe()
    d.update(
        {
            "n_detected": sc.n_detected,
            "n_components": len(bc.components),
            "n_clusters": bc.n_clusters,
            "n_dropped": bc.n_dropped,
            "n_continuum_clusters": bc.n_continuum_clusters,
            "n_continuum": sum(1 for c in bc.components if c.kind == "continuum"),
            "n_unphysical": bc.n_unphysical,
            "max_condition": bc.max_condition,
            "threshold": band.threshold_amplitude,
            "threshold_energy": energy_threshold(band.alpha),
            "dc_aligned": band.dc_aligned,
            "engine": engine or sc.settings.get("engine"),
            "scan_seconds": sc.runtime_s,
            "fit_seconds": time.perf_counter() - t1,
        }
    )
    if sc.settings.get("precision") == "float32":  # the detection tier: what it re-tested
        d["precision"] = "float32"
        d["tier"] = {k: v for k, v in (sc.stats or {}).items() if k != "layout"}
    stats.append(d)


def oracle_result(
    stream: Stream,
    freqs_hz: ArrayLike,
    *,
    allow_aliasing: bool = False,
    dead_time_s: float | None = None,
) -> dict[str, Any]:
    """RESULT.json for known-frequency probing: every frequency, in order, raw ``2|p_f|``.

    A requested 0 Hz is the dc term (``dc``), not a component: it is left out of
    ``components`` so that the flux ``dc + Σ components`` counts it once.

    With ``dead_time_s`` the coefficients are solved jointly for the incident flux (Eq. 85,
    Tikhonov-regularised when ill-conditioned so that every frequency keeps a value); the
    result's ``dead_time`` block reports the condition number.
    """
    t0 = time.perf_counter()
    o = probe_oracle(stream, freqs_hz, allow_aliasing=allow_aliasing)
    out = base_result(stream)
    out["dc"] = o.dc
    amps, phases = o.amplitudes, o.phases
    out["dead_time"] = {"applied": False}
    if dead_time_s:
        pos = np.unique(o.frequencies[o.frequencies > 0])
        r = compensate(
            stream,
            pos,
            float(dead_time_s),
            allow_aliasing=allow_aliasing,
            solver=DeadTimeSolver(regularization="tikhonov"),
        )
        lut = {float(f): c for f, c in zip(r.frequencies, r.coefficients)}
        coef = np.array([lut.get(float(f), 0j) for f in o.frequencies])
        amps = 2.0 * np.abs(coef)
        phases = np.angle(coef)
        zero = o.frequencies == 0
        amps[zero] = r.dc
        phases[zero] = 0.0
        out["dc"] = r.dc
        out["dead_time"] = {
            "applied": True,
            "dead_time_s": float(dead_time_s),
            "condition": float(r.condition),
            "method": r.method,
            "regularization": r.regularization,
        }
    out["components"] = [
        {"frequency": float(f), "amplitude": float(a), "phase": float(p)}
        for f, a, p in zip(o.frequencies, amps, phases)
        if f != 0
    ]
    out["bands"] = []
    # E|p_f − E p_f|² = N/W² (Proposition 3): the noise level of each coefficient
    out["noise_level"] = math.sqrt(stream.n) / stream.exposure_s
    out["runtime_seconds"] = time.perf_counter() - t0
    out["engine"] = {"engine": "direct"}
    out["method"] = "oracle"
    return out
