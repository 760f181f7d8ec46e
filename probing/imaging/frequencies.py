"""Shared frequency sets for imaging (seed E.3): one set of frequencies probed at every pixel.

A scan of a scene lit by a few periodic sources (a 20 MHz laser, a fan whose blades chop
the light 108 times a second) has a flux whose lines lie on a *lattice*
``f = Σ_i n_i·F_i`` of a few fundamentals ``F_i``: the harmonics of each fundamental and
the sums and differences of their harmonics (a blade shadow modulating the laser pulses).
The seed scans the brightest pixel(s) only, reads the fundamentals off the detected lines,
expands them to the lattice and probes every pixel there.

:class:`FrequencySet` keeps each frequency's lattice orders (``orders[k] = (n_1, …, n_F)``)
so that the batched engine (:mod:`probing.imaging.engine`) can probe a whole block of the
lattice with one multi-dimensional NUFFT per pixel; frequencies that no fundamental explains
(``orders[k] = 0``) are probed by the exact direct sum.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from fluxprobe.errors import InputError, PlanError

from ..adaptive import AdaptivePlan, adaptive_fluxrec, find_fundamentals
from ..scan import fluxrec
from .discover import is_harmonic
from .engine import probe_pixels
from .fset import MAX_SET, FrequencySet, expand_lattice, parabolic_peak

if TYPE_CHECKING:
    from ..plan import BandSpec
    from ..stream import Stream

__all__ = ["FrequencySet", "expand_lattice", "discover_frequencies", "MAX_SET", "parabolic_peak"]


def discover_frequencies(
    streams: Sequence[Stream],
    pixels: Sequence[int],
    *,
    fmax_hz: float | None = None,
    bands: Sequence[BandSpec] | None = None,
    harmonic_max_hz: npt.ArrayLike | None = None,
    cross_orders: int = 2,
    min_harmonics: int = 3,
    alpha: float | None = None,
) -> FrequencySet:
    """Scan the discovery pixels, read the fundamentals off their lines, expand (E.3).

    Parameters
    ----------
    streams : list of Stream
        One stream per discovery pixel.
    pixels : list of int
        Their scan indices (recorded in the provenance).
    fmax_hz : float, optional
        Adaptive FLUXREC up to this (:func:`probing.adaptive.adaptive_fluxrec`).
    bands : list of BandSpec, optional
        Or exhaustive scans of these bands (:func:`probing.scan.fluxrec`); ``fmax_hz`` and
        ``bands`` may be given together (both run).
    harmonic_max_hz : float or sequence, optional
        Harmonic limit per fundamental, fastest first (default: the scanned maximum).  When
        the number of fundamentals found differs from the number of limits, fundamentals
        ≥ 1 MHz take the first limit and slower ones the last (E.3.1: 15 GHz for the
        laser, 100 kHz for the fan).
    cross_orders, min_harmonics : int
        See :func:`expand_lattice`, :func:`probing.adaptive.find_fundamentals`.

    Returns
    -------
    FrequencySet
        Its provenance lists, per discovery pixel, the method, lines found and the
        fundamentals they gave.
    """

    if fmax_hz is None and not bands:
        raise InputError("discovery needs fmax_hz or bands")
    found, record, top = _scan_pixels(streams, pixels, fmax_hz, bands, alpha)
    if not found:
        raise PlanError("no line was detected at the discovery pixels: give --frequencies")
    freqs = np.array(sorted(fl for fl, _ in found))
    tol = max(t for _, t in found)
    fund = find_fundamentals(freqs, tol, min_harmonics=min_harmonics)
    if not fund:
        fset = FrequencySet.from_frequencies(freqs, {"discovery": record})
        fset.provenance["fundamentals_found"] = []
        return fset
    f0 = _refined_fundamentals(fund, tol, streams, cross_orders)
    hmax: np.ndarray = np.atleast_1d(
        np.asarray(harmonic_max_hz if harmonic_max_hz is not None else top)
    )
    if hmax.size > 1 and hmax.size != f0.size:
        # fewer (or more) fundamentals than limits: a fast one (≥ 1 MHz, a pulsed source)
        # takes the first limit, a slow one (mechanical, mains) the last
        hmax = np.where(f0 >= 1e6, hmax[0], hmax[-1])
    # lines no fundamental or pair explains stay as extra frequencies
    fset = expand_lattice(
        f0,
        harmonic_max_hz=hmax,
        cross_orders=cross_orders,
        fmax_hz=None,
        extra_hz=_unexplained(freqs, f0, tol, cross_orders),
        provenance={"discovery": record},
    )
    fset.provenance["fundamentals_found"] = [
        {"frequency_hz": float(f), "highest_harmonic": int(k)} for f, k in fund
    ]
    fset.provenance["fundamentals_refined_hz"] = f0.tolist()
    return fset


def _scan_pixels(
    streams: Sequence[Stream],
    pixels: Sequence[int],
    fmax_hz: float | None,
    bands: Sequence[BandSpec] | None,
    alpha: float | None,
) -> tuple[list[tuple[float, float]], list[dict], float]:
    """Lines of every discovery pixel, adaptive to ``fmax_hz`` and/or on ``bands``:
    ``([(frequency, tolerance)], provenance records, highest frequency scanned)``."""
    found: list[tuple[float, float]] = []  # (frequency, tolerance)
    record = []
    top = 0.0
    for stream, pix in zip(streams, pixels):
        step = 1.0 / stream.exposure_s
        results = []
        if fmax_hz is not None:
            results.append(
                ("adaptive", adaptive_fluxrec(stream, float(fmax_hz), AdaptivePlan(alpha=alpha)))
            )
            top = max(top, float(fmax_hz))
        if bands:
            results.append(("bands", fluxrec(stream, list(bands), alpha=alpha)))
            top = max(top, max(float(b.fmax_hz) for b in bands))
        for how, res in results:
            lines = [c.frequency for _, c in res.components]
            found.extend((fl, 2.0 * step) for fl in lines)
            record.append(
                {
                    "pixel": int(pix),
                    "method": how,
                    "n_timestamps": stream.n,
                    "n_lines": len(lines),
                    "runtime_s": float(res.runtime_s),
                }
            )
    return found, record, top


def _refined_fundamentals(
    fund: list[tuple[float, int]], tol: float, streams: Sequence[Stream], cross_orders: int
) -> np.ndarray:
    """The independent fundamentals, refined on the first stream, fastest first; never a
    harmonic (or side line) of a slower accepted one (:func:`discover.is_harmonic`: within
    1/W + 4·k·σ of k·F, σ = tol/10 for a refined fundamental)."""
    f_ind = _independent(fund, tol, cross_orders)
    f0 = np.array([refine_fundamental(st, f, 2 * tol) for f in f_ind for st in streams[:1]])
    kept: list[tuple[float, float]] = []
    for f in np.sort(f0).tolist():
        if not is_harmonic(f, streams[0].exposure_s, kept, cross_orders):
            kept.append((f, tol / 10))
    return np.array([f for f, _ in kept])[::-1]


def _explained(f: float, accepted: list[tuple[float, int]], tol: float, cross: int) -> bool:
    """Whether ``f ≈ n·F_a + m·F_b`` (|m| ≤ cross, 1 ≤ |n| ≤ 2·k_a) for accepted
    fundamentals ``(F_a, k_a)``, ``k_a`` the highest harmonic seen of ``F_a``.

    ``n`` is bounded by the comb seen: any frequency lies within ``F_a/2`` of some multiple
    of a slow ``F_a``, and a 20 MHz laser would be "explained" as the 185 219th harmonic of
    a 108 Hz fan whenever that multiple happens to fall within ``tol`` (≈ 2·tol/F_a of the
    time)."""
    for fa, ka in accepted:
        for fb in [0.0] + [x for x, _ in accepted if x != fa]:
            for m in range(-cross, cross + 1) if fb else [0]:
                r = f - m * fb
                n = round(r / fa)
                if n != 0 and abs(n) <= 2 * max(int(ka), 1) and abs(r - n * fa) < tol:
                    return True
                if n == 0 and m != 0 and abs(r) < tol:
                    return True
    return False


def _independent(fund: list[tuple[float, int]], tol: float, cross: int) -> list[float]:
    """At most 3 fundamentals, the longest combs first, none a combination of the others
    (a side line ``F_laser − F_fan`` is a comb too, but not a new fundamental)."""
    accepted: list[tuple[float, int]] = []
    for f, k in sorted(fund, key=lambda fk: -fk[1]):
        if len(accepted) == 3:
            break
        if not _explained(f, accepted, tol, cross):
            accepted.append((float(f), int(k)))
    return [f for f, _ in accepted]


def refine_fundamental(stream: Stream, f0_hz: float, span_hz: float, *, k_max: int = 1024) -> float:
    """Refine a fundamental by maximising its comb power ``Σ_{n≤k} |p(n·F)|²`` (exact
    probing sums, one 1-D lattice NUFFT per trial) over ``F ∈ f0 ± span``, with the comb
    lengthened k = 8, 32, 128, … ≤ k_max and the span narrowed to 1/(W·k) at each stage,
    so that the k-th harmonic of the result stays within a fraction of a bin."""

    w = stream.exposure_s
    nyq = stream.nyquist_hz
    f = float(f0_hz)
    half = min(max(float(span_hz), 1.0 / (w * 8)), f / 4)  # never reach a subharmonic
    k = 8
    while True:
        k_use = max(1, min(k, int(nyq / (f + half))))
        # trial step ≤ a quarter of the comb-power peak width 1/(W·k)
        n_trial = int(min(4001, math.ceil(8 * half * w * k_use))) | 1
        grid = f + np.linspace(-half, half, max(n_trial, 21))
        grid = grid[grid > 0]
        powers = []
        for g in grid:
            fs = FrequencySet(
                np.array([g]), np.arange(1, k_use + 1)[:, None], g * np.arange(1, k_use + 1)
            )
            c = probe_pixels([stream.ticks], fs, resolution_s=stream.resolution, window_s=w)
            powers.append(float(np.sum(np.abs(c.coefficients[0]) ** 2)))
        power = np.array(powers)
        j = int(np.argmax(power))
        if k > 8:  # did the new harmonics k/4 < n ≤ k carry power above the noise?
            fs = FrequencySet(
                np.array([grid[j]]),
                np.arange(1, k_use + 1)[:, None],
                grid[j] * np.arange(1, k_use + 1),
            )
            c = probe_pixels([stream.ticks], fs, resolution_s=stream.resolution, window_s=w)
            new = np.abs(c.coefficients[0, k // 4 :]) ** 2
            noise = stream.n / w**2  # E|p|² of a line-free frequency
            if new.sum() < new.size * noise + 4 * noise * math.sqrt(new.size):
                return f  # the longer comb is noise: keep the last significant estimate
        f = parabolic_peak(grid, power, j)
        if k_use >= k_max or k_use < k:
            return f
        k *= 4
        half = 2.0 / (w * k)


def _unexplained(freqs: np.ndarray, f0: np.ndarray, tol: float, cross: int) -> np.ndarray:
    """Detected lines farther than ``tol`` from every ``n·F_1 + m·F_i`` (|m| ≤ cross)."""
    out = []
    for fl in freqs.tolist():
        ok = False
        for i, fi in enumerate(f0.tolist()):
            if abs(fl - round(fl / fi) * fi) < tol:
                ok = True
                break
            if i > 0:
                for m in range(-cross, cross + 1):
                    r = fl - m * fi
                    if r > 0 and abs(r - round(r / f0[0]) * f0[0]) < tol:
                        ok = True
                        break
            if ok:
                break
        if not ok:
            out.append(fl)
    return np.array(out)
