"""Refine a shared set's fundamentals jointly over several pixels (seed E.3, issue 12).

A fundamental read off one discovery pixel is only as good as that pixel's comb: a fan's
blade comb significant to ~30 harmonics gives the blade rate to ~1/(30·W), and its 926th
harmonic (100 kHz) then lies bins away from the probed frequency.  Summing the comb power
of many pixels that see the same source lengthens the significant comb and narrows the
estimate.

The statistic maximised is the noise-normalised comb power

    S(F) = Σ_p Σ_{n≤k} |p_p(n·F)|² / (N_p / W²),

(``N_p/W²`` is ``E|p|²`` at a line-free frequency, so each term is ~Exp(1) without a line):
the concentrated likelihood of lines of unknown amplitude and phase in white noise, summed
incoherently over pixels (the pixels need no common time origin).  Every trial is an exact
probing sum (one 1-D lattice NUFFT per pixel, 128-bit phase words).
"""

from __future__ import annotations

import math

import numpy as np

from fluxprobe.errors import InputError

from .frequencies import FrequencySet

__all__ = ["refine_fundamental_joint", "refine_set", "comb_significance"]

#: σ above the noise a comb (or its newly added harmonics) must reach to count
SIGMA = 4.0


def _comb_power(ticks, f: float, k: int, q, w: float, engine: str) -> np.ndarray:
    """float64[P, k]: ``|p_p(n·f)|²·W²/N_p``, n = 1…k."""
    from .engine import probe_pixels

    fs = FrequencySet(np.array([f]), np.arange(1, k + 1)[:, None], f * np.arange(1, k + 1))
    c = probe_pixels(ticks, fs, resolution_s=q, window_s=w, engine=engine)
    n = np.maximum(c.n_timestamps.astype(np.float64), 1.0)
    return np.abs(c.coefficients) ** 2 * (w**2 / n[:, None])


def _common(streams) -> tuple[list, object, float, float]:
    if not streams:
        raise InputError("refinement needs at least one pixel stream")
    q, w = streams[0].resolution, streams[0].exposure_s
    for s in streams[1:]:
        if s.resolution != q or s.exposure_s != w:
            raise InputError("refinement pixels must share the tick and the dwell")
    return [s.ticks for s in streams], q, float(w), float(streams[0].nyquist_hz)


def comb_significance(streams, f0_hz: float, k: int, *, engine: str = "lattice") -> np.ndarray:
    """float64[P]: each pixel's comb excess ``(S_p − k)/√k`` in σ of the noise at the first
    ``k`` harmonics of ``f0_hz`` (S_p the pixel's normalised comb power)."""
    ticks, q, w, nyq = _common(streams)
    k = max(1, min(int(k), int(nyq / f0_hz)))
    s = _comb_power(ticks, float(f0_hz), k, q, w, engine).sum(axis=1)
    return (s - k) / math.sqrt(k)


def refine_fundamental_joint(
    streams, f0_hz: float, span_hz: float, *, k_max: int = 1024, engine: str = "lattice"
) -> tuple[float, dict]:
    """Maximise the joint comb power ``S(F)`` (module docstring) over ``F ∈ f0 ± span``.

    The comb is lengthened k = 8, 32, 128, … (up to the first stage ≥ ``k_max``) and the
    span narrowed to ±2/(W·k) at each stage (21 trials ≤ a quarter of the peak width
    1/(W·k) apart, then a parabolic vertex), so that the k-th harmonic of the result stays
    within a fraction of a bin.  A stage whose new harmonics (k/4 < n ≤ k) carry no power
    ``SIGMA`` σ above the noise ends the refinement at the last significant estimate.

    Parameters
    ----------
    streams : list of Stream
        Pixels sharing tick and dwell W (s).
    f0_hz, span_hz : float
        Start value and half-width of the first search (Hz).
    k_max : int
        Comb length at which to stop.

    Returns
    -------
    f : float
        Refined fundamental (Hz).
    info : dict
        ``harmonics``: the comb length of the last significant stage; ``stages``: per stage
        the comb length, the estimate and the new harmonics' excess in σ.
    """
    ticks, q, w, nyq = _common(streams)
    p = len(ticks)
    f = float(f0_hz)
    half = min(max(float(span_hz), 1.0 / (w * 8)), f / 4)  # never reach a subharmonic
    k = 8
    stages = []
    used = 0
    while True:
        k_use = max(1, min(k, int(nyq / (f + half))))
        n_trial = max(int(min(4001, math.ceil(8 * half * w * k_use))) | 1, 21)
        grid = f + np.linspace(-half, half, n_trial)
        grid = grid[grid > 0]
        power = np.array([_comb_power(ticks, g, k_use, q, w, engine).sum() for g in grid])
        j = int(np.argmax(power))
        if k > 8:  # did the new harmonics k/4 < n ≤ k carry power above the noise?
            new = _comb_power(ticks, float(grid[j]), k_use, q, w, engine)[:, k // 4 :]
            m = new.size
            excess = (float(new.sum()) - m) / math.sqrt(max(m, 1))
            stages.append({"harmonics": int(k_use), "pixels": p, "excess_sigma": excess})
            if excess < SIGMA:
                break  # the longer comb is noise: keep the last significant estimate
        f_new = float(grid[j])
        if 0 < j < grid.size - 1:  # parabolic vertex
            y0, y1, y2 = power[j - 1], power[j], power[j + 1]
            den = y0 - 2 * y1 + y2
            if den < 0:
                f_new += 0.5 * (y0 - y2) / den * (grid[1] - grid[0])
        f, used = f_new, int(k_use)
        if stages:
            stages[-1]["frequency_hz"] = f
        if k_use >= k_max or k_use < k:
            break
        k *= 4
        half = 2.0 / (w * k)
    return f, {"harmonics": used, "stages": stages}


def refine_set(
    fset: FrequencySet,
    streams,
    pixels,
    *,
    k_select: int = 32,
    k_max: int = 1024,
    engine: str = "lattice",
) -> FrequencySet:
    """The set with each fundamental refined jointly over the pixels that see its comb.

    For every fundamental, the candidate pixels whose comb at its first ``k_select``
    harmonics is ``SIGMA`` σ above the noise (:func:`comb_significance`) are refined
    together (:func:`refine_fundamental_joint`, span ±2/(W·k_select)); with none, the
    fundamental is kept.  The lattice orders stay; lattice frequencies become
    ``orders @ fundamentals`` (re-sorted), off-lattice ones are kept.

    Parameters
    ----------
    fset : FrequencySet
    streams : list of Stream
        Candidate pixels (e.g. the brightest of the scan), sharing tick and dwell.
    pixels : list of int
        Their scan indices (recorded).

    Returns
    -------
    FrequencySet
        Its provenance gains ``"joint_refinement"``: per fundamental the value before and
        after (Hz), the pixels used and their comb excess (σ), the harmonics used.
    """
    if len(streams) != len(pixels):
        raise InputError(f"{len(streams)} streams for {len(pixels)} pixels")
    fund = np.asarray(fset.fundamentals, np.float64)
    if fund.size == 0 or not streams:
        return fset
    _, _, w, _ = _common(streams)
    new = fund.copy()
    record = []
    for i, f0 in enumerate(fund.tolist()):
        sig = comb_significance(streams, f0, k_select, engine=engine)
        use = [j for j in range(len(streams)) if sig[j] >= SIGMA]
        entry = {
            "before_hz": f0,
            "after_hz": f0,
            "pixels": [int(pixels[j]) for j in use],
            "excess_sigma": [float(sig[j]) for j in use],
            "harmonics": 0,
        }
        if use:
            f, info = refine_fundamental_joint(
                [streams[j] for j in use], f0, 2.0 / (w * k_select), k_max=k_max, engine=engine
            )
            new[i] = f
            entry.update(after_hz=f, harmonics=info["harmonics"], stages=info["stages"])
        record.append(entry)
    on = fset.on_lattice
    freqs = fset.frequencies.copy()
    freqs[on] = fset.orders[on].astype(np.float64) @ new
    keep = freqs > 0
    orders, freqs = fset.orders[keep], freqs[keep]
    srt = np.argsort(freqs, kind="stable")
    prov = dict(fset.provenance)
    prov["joint_refinement"] = record
    prov["fundamentals_refined_hz"] = new.tolist()
    return FrequencySet(new, orders[srt], freqs[srt], prov)
