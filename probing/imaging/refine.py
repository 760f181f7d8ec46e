"""Refine a shared set's fundamentals jointly over several pixels (seed E.3, issue 12).

A fundamental read off one discovery pixel is only as good as that pixel's comb: a fan's
blade comb significant to ~30 harmonics gives the blade rate to ~1/(30·W), and its 926th
harmonic (100 kHz) then lies bins away from the probed frequency.  Summing the comb power
of many pixels that see the same source lengthens the significant comb and narrows the
estimate.

The statistic maximised is the noise-normalised comb power

    S(F) = Σ_p Σ_{n≤k} |p_p(n·F)|² / (N_p / W²),

(``N_p/W²`` is ``E|p|²`` at a line-free frequency of a Poisson stream, so each term is
~Exp(1) without a line; dead time lowers that floor, so significance is judged against the
power measured midway between the lines, :func:`_excess`):
the concentrated likelihood of lines of unknown amplitude and phase in white noise, summed
incoherently over pixels (the pixels need no common time origin).  Every trial is an exact
probing sum (one 1-D lattice NUFFT per pixel, 128-bit phase words).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from fractions import Fraction
from typing import TYPE_CHECKING

import numpy as np

from fluxprobe.errors import InputError

from .engine import PixelEngine, probe_pixels
from .fset import FrequencySet, parabolic_peak

if TYPE_CHECKING:
    from ..stream import Stream
    from .engine import PixelCoefficients

__all__ = ["refine_fundamental_joint", "refine_set", "comb_significance"]

#: σ above the noise a comb (or its newly added harmonics) must reach to count
SIGMA = 4.0
#: σ a pixel's own new harmonics must reach to stay in the next (longer-comb) stage
PRUNE_SIGMA = 2.0


def _comb_power(
    ticks: Sequence[np.ndarray], f: float, k: int, q: Fraction, w: float, engine: str
) -> np.ndarray:
    """float64[P, k]: ``|p_p(n·f)|²·W²/N_p``, n = 1…k."""

    fs = FrequencySet(np.array([f]), np.arange(1, k + 1)[:, None], f * np.arange(1, k + 1))
    c = probe_pixels(
        ticks, fs, resolution_s=q, window_s=w, engine=PixelEngine(engine), window_offset=False
    )
    return _normalised(c, fs, w)


def _normalised(c: PixelCoefficients, fs: FrequencySet, w: float) -> np.ndarray:
    """``|p − leak|²·W²/N`` per pixel and frequency: ``leak = (N/W)·(1 − e^{−2πifW})/(2πifW)``
    is the rectangular window's transform of the mean rate, which would otherwise leak into
    every frequency with f·W not whole (as 1/f²) and differently on and off the comb."""
    n = np.maximum(c.n_timestamps.astype(np.float64), 1.0)
    x = 2j * np.pi * fs.frequencies * w
    leak = (n / w)[:, None] * ((1 - np.exp(-x)) / x)[None, :]
    return np.abs(c.coefficients - leak) ** 2 * (w**2 / n[:, None])


def _off_power(
    ticks: Sequence[np.ndarray], f: float, k: int, q: Fraction, w: float, engine: str
) -> np.ndarray:
    """float64[P, k]: the same normalised power midway between the comb's lines,
    ``(n − ½)·f``, n = 1…k: the noise floor beside each harmonic, measured (a dead-time
    limited detector's floor lies below ``N/W²`` under ~1/dead time)."""

    odd = 2 * np.arange(1, k + 1) - 1
    fs = FrequencySet(np.array([f / 2]), odd[:, None], (f / 2) * odd)
    c = probe_pixels(
        ticks, fs, resolution_s=q, window_s=w, engine=PixelEngine(engine), window_offset=False
    )
    return _normalised(c, fs, w)


def _excess(on: np.ndarray, off: np.ndarray) -> float:
    """Comb power above the floor beside it, in σ: ``(Σ on − Σ off)/(√(2m)·mean off)``
    (both ~Exp without a line; m terms each)."""
    m = on.size
    floor = max(float(off.sum()) / max(m, 1), 1e-300)
    return (float(on.sum()) - float(off.sum())) / (math.sqrt(2 * max(m, 1)) * floor)


def _common(streams: Sequence[Stream]) -> tuple[list[np.ndarray], Fraction, float, float]:
    if not streams:
        raise InputError("refinement needs at least one pixel stream")
    q, w = streams[0].resolution, streams[0].exposure_s
    for s in streams[1:]:
        if s.resolution != q or s.exposure_s != w:
            raise InputError("refinement pixels must share the tick and the dwell")
    return [s.ticks for s in streams], q, float(w), float(streams[0].nyquist_hz)


def comb_significance(
    streams: Sequence[Stream], f0_hz: float, k: int, *, engine: str = "lattice"
) -> np.ndarray:
    """float64[P]: each pixel's comb excess in σ (:func:`_excess`: the power at the first
    ``k`` harmonics of ``f0_hz`` against the floor midway between them)."""
    ticks, q, w, nyq = _common(streams)
    k = max(1, min(int(k), int(nyq / f0_hz)))
    on = _comb_power(ticks, float(f0_hz), k, q, w, engine)
    off = _off_power(ticks, float(f0_hz), k, q, w, engine)
    return np.array([_excess(a, b) for a, b in zip(on, off)])


def refine_fundamental_joint(
    streams: Sequence[Stream],
    f0_hz: float,
    span_hz: float,
    *,
    k_max: int = 1024,
    engine: str = "lattice",
) -> tuple[float, dict]:
    """Maximise the joint comb power ``S(F)`` (module docstring) over ``F ∈ f0 ± span``.

    The comb is lengthened k = 8, 32, 128, … (up to the first stage ≥ ``k_max``) and the
    span narrowed to ±2/(W·k) at each stage (21 trials ≤ a quarter of the peak width
    1/(W·k) apart, then a parabolic vertex), so that the k-th harmonic of the result stays
    within a fraction of a bin.  A stage whose new harmonics (k/4 < n ≤ k) carry no power
    ``SIGMA`` σ above the floor beside them (:func:`_excess`) ends the refinement at the
    last significant estimate.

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
        the comb length, the streams summed (indices), the estimate and the new harmonics'
        excess in σ.  A stage sums only the streams whose own new harmonics of the stage
        before were ``PRUNE_SIGMA`` σ above the noise.
    """
    ticks, q, w, nyq = _common(streams)
    active = list(range(len(ticks)))
    f = float(f0_hz)
    half = min(max(float(span_hz), 1.0 / (w * 8)), f / 4)  # never reach a subharmonic
    k = 8
    stages = []
    used = 0
    while True:
        sub = [ticks[i] for i in active]
        k_use = max(1, min(k, int(nyq / (f + half))))
        n_trial = max(int(min(4001, math.ceil(8 * half * w * k_use))) | 1, 21)
        grid = f + np.linspace(-half, half, n_trial)
        grid = grid[grid > 0]
        power = np.array([_comb_power(sub, g, k_use, q, w, engine).sum() for g in grid])
        j = int(np.argmax(power))
        keep = active
        if k > 8:  # did the new harmonics k/4 < n ≤ k carry power above the noise?
            new = _comb_power(sub, float(grid[j]), k_use, q, w, engine)[:, k // 4 :]
            off = _off_power(sub, float(grid[j]), k_use, q, w, engine)[:, k // 4 :]
            excess = _excess(new, off)
            stages.append(
                {"harmonics": int(k_use), "streams": list(active), "excess_sigma": excess}
            )
            if excess < SIGMA:
                break  # the longer comb is noise: keep the last significant estimate
            # the next stage sums the pixels whose own new harmonics carried power: one
            # whose comb ends early only adds noise there
            each = [_excess(a, b) for a, b in zip(new, off)]
            keep = [i for i, e in zip(active, each) if e >= PRUNE_SIGMA] or active
        f, used, active = parabolic_peak(grid, power, j), int(k_use), keep
        if stages:
            stages[-1]["frequency_hz"] = f
        if k_use >= k_max or k_use < k:
            break
        k *= 4
        half = 2.0 / (w * k)
    return f, {"harmonics": used, "stages": stages}


def refine_set(
    fset: FrequencySet,
    streams: Sequence[Stream],
    pixels: Sequence[int],
    *,
    k_select: int = 32,
    k_max: int = 1024,
    engine: str = "lattice",
    max_pixels: int | None = None,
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
    max_pixels : int, optional
        Refine each fundamental over at most this many of the selected pixels, those with
        the most significant combs (the joint power is dominated by them).

    Returns
    -------
    FrequencySet
        Its provenance gains ``"joint_refinement"``: per fundamental the value before and
        after (Hz), the pixels selected and their comb excess (σ), the harmonics used,
        the pixels of the last significant stage (``final_pixels``) and every stage.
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
        if max_pixels is not None and len(use) > int(max_pixels):
            use = sorted(sorted(use, key=lambda j: -sig[j])[: int(max_pixels)])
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
            for st in info["stages"]:
                st["pixels"] = [int(pixels[use[j]]) for j in st.pop("streams")]
            done = [st for st in info["stages"] if "frequency_hz" in st]
            entry.update(
                after_hz=f,
                harmonics=info["harmonics"],
                final_pixels=done[-1]["pixels"] if done else entry["pixels"],
                stages=info["stages"],
            )
        record.append(entry)
    return _with_fundamentals(fset, new, record)


def _with_fundamentals(fset: FrequencySet, new: np.ndarray, record: list) -> FrequencySet:
    """``fset`` with refined fundamentals ``new``: lattice frequencies ``orders @ new``
    (re-sorted, those ≤ 0 dropped), off-lattice ones kept, ``record`` in its provenance."""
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
