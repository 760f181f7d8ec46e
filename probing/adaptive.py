"""Scene-adaptive plans: probe what the scene has, not the whole axis (issue 3, item 6).

Given only ``fmax``, an exhaustive plan probes ``fmax·W/0.6`` frequencies.  The adaptive plan
instead

1. **coarse pass** — scans ``0 … fmax`` on a short leading window ``W_c`` (≈ W/10, or less so
   that the pass has at most ``coarse_max`` frequencies): cheap, and it finds every line
   whose amplitude clears the coarse CFAR threshold ``A_c``;
2. **low band** — scans ``0 … low_bins/W_c`` exhaustively at full resolution (the coarse pass
   cannot resolve what lies within a few 1/W_c of DC);
3. **refinement** — scans, at full resolution on the whole stream, a narrow band of
   ``±refine_bins/W_c`` around every coarse detection;
4. **comb completion** — finds fundamentals f₀ among the refined lines (≥ ``min_harmonics``
   of the first 2·``min_harmonics`` harmonics present), refines f₀ by least squares over
   its harmonics, and probes a narrow band around *every* harmonic up to 4× the highest
   one seen (capped at ``fmax`` and ``max_harmonics``) — plus the sums and
   differences ``n·f_b ± m·f_a`` (|m| ≤ ``cross_orders``) of pairs of fundamentals, as the
   seed does for the fan and the laser (E.3.1).

All narrow bands share one CFAR α (1/#frequencies probed in the refinement stage), so the
expected number of false alarms stays ≈ 1 per stage.  What is given up is reported: lines
outside the refined regions and combs are found only if their amplitude exceeds ``A_c``
instead of the exhaustive threshold ``A_f``; the result says both and how much of the axis
was skipped.  ``fluxrec`` with explicit bands remains the exhaustive mode.
"""

from __future__ import annotations

import math
import time

import numpy as np

from .cfar import power_threshold
from .errors import PlanError
from .plan import DEFAULT_STEP_FACTOR, BandSpec
from .scan import ScanResult, _dedupe, fluxrec
from .stream import Stream

__all__ = ["adaptive_fluxrec", "find_fundamentals"]


def _merge(intervals: list[tuple[float, float]]) -> list[tuple[float, float]]:
    out: list[list[float]] = []
    for lo, hi in sorted(intervals):
        if out and lo <= out[-1][1]:
            out[-1][1] = max(out[-1][1], hi)
        else:
            out.append([lo, hi])
    return [(a, b) for a, b in out]


def find_fundamentals(freqs_hz: np.ndarray, tol_hz: float, *, min_harmonics: int = 3,
                      max_candidates: int = 64) -> list[tuple[float, int]]:
    """Fundamentals ``(f₀, highest matched k)`` of combs among the given lines.

    A candidate (one of the lowest lines) is a fundamental if at least ``min_harmonics``
    of its first ``2·min_harmonics`` harmonics are present; f₀ is then refined by least
    squares ``f₀ = Σk·f_k / Σk²`` while its harmonics are followed upward (each match within
    ``tol`` of k·f₀ with the current f₀), so that the error of f₀ never grows with k; the
    walk stops at the first jump beyond ``2k + 8`` (a random line is within tol of *some*
    multiple of a low f₀ with probability 2·tol/f₀).
    Lines explained by an accepted fundamental are not used as candidates again.
    """
    f = np.sort(np.asarray(freqs_hz, dtype=np.float64))
    f = f[f > 0]
    used = np.zeros(f.size, bool)
    out = []
    for i in range(min(f.size, max_candidates)):
        if used[i]:
            continue
        f0 = f[i]
        ks, fs, idx = [], [], []
        for j in range(i, f.size):
            k = round(f[j] / f0)
            if k < 1 or abs(f[j] - k * f0) >= tol_hz:
                continue
            if ks and (k == ks[-1] or k > 2 * ks[-1] + 8):
                if k > 2 * ks[-1] + 8:
                    break  # a comb seen by CFAR is contiguous; far jumps are chance matches
                continue
            ks.append(k)
            fs.append(f[j])
            idx.append(j)
            ka, fa = np.array(ks, float), np.array(fs)
            f0 = float(np.sum(ka * fa) / np.sum(ka * ka))
        low = sum(1 for k in ks if k <= 2 * min_harmonics)
        if low >= min_harmonics:
            out.append((f0, int(max(ks))))
            used[idx] = True
    return out


def adaptive_fluxrec(
    stream: Stream,
    fmax_hz: float,
    *,
    coarse_window_s: float | None = None,
    coarse_max: float = 2e8,
    low_bins: float = 20.0,
    refine_bins: float = 3.0,
    min_harmonics: int = 3,
    cross_orders: int = 2,
    max_harmonics: int = 5000,
    max_bands: int = 20_000,
    alpha: float | None = None,
    settings=None,
    executor=None,
    allow_aliasing: bool = False,
    progress=None,
) -> ScanResult:
    """Adaptive FLUXREC up to ``fmax_hz`` (see the module docstring).

    Returns a :class:`ScanResult` whose ``engine["adaptive"]`` block reports the coarse
    window, both thresholds, the fundamentals found, and the fraction of the axis probed.
    """
    t0 = time.perf_counter()
    w = stream.exposure_s
    if fmax_hz <= 0:
        raise PlanError("fmax must be positive")
    wc = coarse_window_s or min(w / 10.0, float(DEFAULT_STEP_FACTOR) * coarse_max / fmax_hz)
    wc = min(wc, w)
    win_c = stream.window(wc)
    if win_c.n < 50:
        raise PlanError(
            f"the coarse window of {wc:g} s holds only {win_c.n} timestamps; give a longer "
            f"coarse window or scan bands exhaustively"
        )
    stages = {}
    # 1. coarse pass
    coarse = fluxrec(stream, [BandSpec(0.0, fmax_hz, None, wc)], alpha=alpha, settings=settings,
                     executor=executor, allow_aliasing=allow_aliasing, progress=progress)
    stages["coarse"] = coarse
    # 2.–3. low band + refinement bands at full resolution
    low = min(fmax_hz, low_bins / wc)
    intervals = [(0.0, low)]
    for _, c in coarse.components:
        intervals.append((max(0.0, c.frequency - refine_bins / wc),
                          min(fmax_hz, c.frequency + refine_bins / wc)))
    fine_iv = _merge(intervals)
    step = float(DEFAULT_STEP_FACTOR) / w
    n_fine = sum(int((b - a) / step) + 1 for a, b in fine_iv)
    a_fine = alpha if alpha is not None else 1.0 / max(n_fine, 2)
    fine = fluxrec(stream, [BandSpec(a, b) for a, b in fine_iv], alpha=a_fine,
                   settings=settings, executor=executor, allow_aliasing=allow_aliasing)
    stages["fine"] = fine
    # 4. comb completion
    found_f = np.array([c.frequency for _, c in fine.components])
    fund = find_fundamentals(found_f, 2.0 / w, min_harmonics=min_harmonics)
    comb_iv = []
    for f0, k_seen in fund:
        # complete the comb up to 4× its highest harmonic already seen (a projector's frame
        # rate does not have harmonics up to GHz; a laser's comb seen to fmax does)
        kmax = int(min(fmax_hz, 4.0 * k_seen * f0) // f0)
        kmax = min(kmax, max_harmonics)
        ks = np.arange(1, kmax + 1)
        half = 2.0 / w
        comb_iv.extend(zip((ks * f0 - half).tolist(), (ks * f0 + half).tolist()))
    for i, (fa, _) in enumerate(fund):
        for fb, _ in fund[i + 1:]:
            lo_f, hi_f = sorted((fa, fb))
            if hi_f < 10 * lo_f:
                continue
            n_hi = next(k for f0, k in fund if f0 == hi_f)
            for n in range(1, min(int(fmax_hz // hi_f), 4 * n_hi, max_harmonics) + 1):
                for m in range(1, cross_orders + 1):
                    for sgn in (-1, 1):
                        c = n * hi_f + sgn * m * lo_f
                        if 0 < c < fmax_hz:
                            comb_iv.append((c - 2.0 / w, c + 2.0 / w))
    comb_iv = [(max(0.0, a), min(fmax_hz, b)) for a, b in _merge(comb_iv)]
    # skip what the fine stage already covered
    comb_iv = [(a, b) for a, b in comb_iv
               if not any(fa <= a and b <= fb for fa, fb in fine_iv) and b > a]
    if len(comb_iv) > max_bands:
        comb_iv = comb_iv[:max_bands]
    comps = list(fine.components)
    scans, bands, stats = list(fine.scans), list(fine.bands), list(fine.band_stats)
    n_comb = sum(int((b - a) / step) + 1 for a, b in comb_iv)
    if comb_iv:
        a_comb = alpha if alpha is not None else 1.0 / max(n_comb, 2)
        comb = fluxrec(stream, [BandSpec(a, b) for a, b in comb_iv], alpha=a_comb,
                       settings=settings, executor=executor, allow_aliasing=allow_aliasing)
        off = len(bands)
        comps.extend((b + off, c) for b, c in comb.components)
        scans += comb.scans
        bands += comb.bands
        stats += comb.band_stats
    comps = _dedupe(comps, bands)
    exhaustive = fmax_hz / step
    thr_c = 2.0 * math.sqrt(power_threshold(1.0 / max(coarse.bands[-1].count, 2), win_c.n, wc))
    thr_f = 2.0 * math.sqrt(power_threshold(1.0 / max(exhaustive, 2), stream.n, w))
    probed = sum(b.count for b in coarse.bands) + n_fine + n_comb
    report = {
        "mode": "adaptive",
        "fmax": fmax_hz,
        "coarse_window": wc,
        "coarse_timestamps": win_c.n,
        "coarse_threshold_amplitude": thr_c,
        "exhaustive_threshold_amplitude": thr_f,
        "fundamentals": [{"frequency": f0, "highest_harmonic_seen": n} for f0, n in fund],
        "n_refine_bands": len(fine_iv),
        "n_comb_bands": len(comb_iv),
        "frequencies_probed": int(probed),
        "exhaustive_frequencies": int(exhaustive),
        "fraction_skipped": max(0.0, 1.0 - (n_fine + n_comb) / exhaustive),
        "given_up": (
            f"outside the {len(fine_iv)} refined regions and {len(comb_iv)} comb bands, lines "
            f"are found only above {thr_c:.4g} photons/s (coarse pass on {wc:g} s) instead of "
            f"{thr_f:.4g} photons/s (exhaustive scan of the full {w:g} s)"
        ),
    }
    return ScanResult(
        stream=stream, bands=bands, scans=scans, components=comps, band_stats=stats,
        runtime_s=time.perf_counter() - t0,
        engine={**fine.engine, "adaptive": report},
    )
