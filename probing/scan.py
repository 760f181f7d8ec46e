"""FLUXREC: frequency scan → CFAR detection → unbiased components (seed Fig. 3, C.1, E.2.1).

:func:`fluxrec` runs a multi-band plan over a stream and returns a :class:`ScanResult`; its
:meth:`~ScanResult.to_dict` is the RESULT.json contract of ``fluxprobe probe``::

    {"exposure", "resolution", "n_timestamps", "dc",
     "components": [{"frequency", "amplitude", "phase", "energy", "band", "kind"}, ...],
     "bands": [{"fmin", "fmax", "step", "window", "n_frequencies", "n_detected",
                "threshold", ...}], "runtime_seconds", "engine", "method"}

and the flux it describes is exactly ``dc + Σ amplitude·cos(2π·frequency·t + phase)``.
``threshold`` is the CFAR threshold of the band expressed as an amplitude ``2|p_f|``
(photons/s, directly comparable to the components' amplitudes); ``threshold_energy`` is the
χ²₂ quantile ``−2 ln α`` of Eq. 56a.  ``kind`` is ``"line"`` for a fitted line and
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

import numpy as np

from fluxprobe.errors import InputError, PlanError

from .cfar import energy_threshold
from .components import Component, extract_components
from .direct import probe_oracle
from .flux import FluxFunction
from .nufft import BandScan, NufftSettings, scan_band
from .plan import DEFAULT_STEP_FACTOR, Band, BandSpec, resolve_bands
from .stream import Stream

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

    def flux_function(self) -> FluxFunction:
        return FluxFunction.from_lines(
            self.dc, [(c.frequency, c.amplitude, c.phase) for _, c in self.components]
        )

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
        return out


def base_result(stream: Stream) -> dict:
    return {
        "exposure": stream.exposure_s,
        "resolution": stream.resolution_s,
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
            from .opencl import available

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
            from .opencl import available

            ok = available()
            if ok and getattr(ok.device, "is_gpu", False):
                return "opencl", f"GPU {ok.device.name}, M·K = {work:.3g} ≤ 1e11"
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


def fluxrec(
    stream: Stream,
    specs: list[BandSpec],
    *,
    alpha: float | None = None,
    settings: NufftSettings | None = None,
    engine: str = "auto",
    executor=None,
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
        Frequencies scanned so far, out of the plan's total.
    should_stop : callable() -> bool, optional
        Cancellation hook, polled between sub-bands.
    """
    t0 = time.perf_counter()
    settings = settings or NufftSettings()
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
        from .deadtime import renewal_fano_factor

        bands = [dataclasses.replace(b, noise_scale=renewal_fano_factor(b.window)) for b in bands]
    total = sum(b.count for b in bands)
    if max_frequencies is not None and total > max_frequencies:
        workers = getattr(executor, "workers", None) or os.cpu_count() or 1
        est = estimate_plan(bands, settings, int(workers))
        raise PlanError(
            f"plan needs {total:,} frequencies, more than --max-frequencies "
            f"{int(max_frequencies):,} (estimated {est['seconds']:.3g} s and "
            f"{est['bytes'] / 1e6:.0f} MB on this machine)"
        )
    done = 0

    def tick(n: int) -> None:
        nonlocal done
        done += n
        if progress is not None:
            progress(done, total)

    own_executor = executor is None
    if own_executor:
        from .parallel import ThreadExecutor

        executor = ThreadExecutor()
    scans, found, stats, engines = [], [], [], []
    try:
        for i, band in enumerate(bands):
            name, why = choose_engine(engine, band.window.n, band.count)
            bs = dataclasses.replace(settings, engine=name)
            sc = scan_band(band, bs, executor=executor, progress=tick, should_stop=should_stop)
            engines.append({"band": i, **bs.describe(), "reason": why})
            _collect(i, band, sc, scans, found, stats)
    finally:
        if own_executor:
            executor.close()
    comps = _dedupe(found, bands)
    dead = None
    dc = None
    if dead_time_s:
        comps, dc, dead = _compensate(stream, bands, comps, float(dead_time_s))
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


_GRID_COMPENSATION_ABOVE = 300


def _compensate(stream, bands, comps, d):
    """Dead-time compensation of each band's components on that band's window.

    Dead time distorts the *detected* flux nonlinearly (≈ φ/(1+φd)): harmonics and
    intermodulation products of strong lines are real detections of the detected stream
    but not lines of the incident flux.  After solving Eq. 85 for the incident
    coefficients, each line's compensated significance ``(a/σ_a)²`` (χ²₂ under the null,
    σ_a from the compensated error bars) is tested against the band's CFAR quantile; lines
    that fail are removed and the system re-solved (at most 4 passes).
    """
    from .deadtime import compensate

    out, infos = [], []
    dc = None
    for i, band in enumerate(bands):
        mine = {c.frequency: c for b, c in comps if b == i}
        freqs = np.array(sorted(mine), dtype=np.float64)
        grid = freqs.size > _GRID_COMPENSATION_ABOVE
        if grid:
            # many lines: solve on the band's 1/W grid (Toeplitz, fast) as Algorithm 1 does
            step = float(band.step_hz)
            freqs = np.unique(np.round(freqs / step)) * step
        thr_e = energy_threshold(band.alpha)
        pruned = 0
        for _ in range(4):
            r = compensate(
                band.window,
                freqs,
                d,
                regularization="drop",
                grid_step_hz=float(band.step_hz) if grid else None,
            )
            if r.amplitude_errors is None or r.frequencies.size == 0:
                break
            sig = (r.amplitudes / np.maximum(r.amplitude_errors, 1e-300)) ** 2
            weak = sig < thr_e
            if not weak.any():
                break
            pruned += int(weak.sum())
            freqs = r.frequencies[~weak]
        info = {
            "band": i,
            "on_grid": grid,
            "condition": float(r.condition),
            "method": r.method,
            "n_dropped": int(r.dropped.size),
            "n_pruned": pruned,
            "active_fraction": float(r.active_fraction),
            "dc_error": r.dc_error,
        }
        infos.append(info)
        if dc is None or band.window_s >= stream.exposure_s:
            dc = float(r.dc)
        errs = r.amplitude_errors
        for j, (f, cc) in enumerate(zip(r.frequencies, r.coefficients)):
            e = float((r.amplitudes[j] / errs[j]) ** 2) if errs is not None else 0.0
            out.append((i, Component(float(f), complex(cc), e)))
    worst = max((x.get("condition", 1.0) for x in infos), default=1.0)
    return out, dc, {"applied": True, "dead_time_s": d, "condition": worst, "bands": infos}


def _collect(i, band, sc, scans, found, stats, *, reprobe=None, engine=None) -> None:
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
    stats.append(d)


def oracle_result(
    stream: Stream, freqs_hz, *, allow_aliasing: bool = False, dead_time_s: float | None = None
) -> dict:
    """RESULT.json for known-frequency probing: every frequency, in order, raw ``2|p_f|``.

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
        from .deadtime import compensate

        pos = np.unique(o.frequencies[o.frequencies > 0])
        r = compensate(
            stream,
            pos,
            float(dead_time_s),
            regularization="tikhonov",
            allow_aliasing=allow_aliasing,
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
    ]
    out["bands"] = []
    # E|p_f − E p_f|² = N/W² (Proposition 3): the noise level of each coefficient
    out["noise_level"] = math.sqrt(stream.n) / stream.exposure_s
    out["runtime_seconds"] = time.perf_counter() - t0
    out["engine"] = {"engine": "direct"}
    out["method"] = "oracle"
    return out
