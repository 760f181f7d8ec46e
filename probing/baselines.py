"""The methods flux probing is compared against (seed G.1.3, G.3.3).

* :func:`histogram_flux` — *active* histogramming with a sync signal (G.1.3): each
  timestamp's time relative to the sync period, ``τ mod 1/f_sync``, is binned (4 ps bins in
  the seed) and the counts are converted to photons/s by ``(bin × f_sync × t_exp)^{-1}``
  (the number of periods times the bin width).
* :func:`bin_timestamps` — timestamp binning (G.3.3): each timestamp goes to the slot it
  falls in (a projector pixel's 36.17 ns in the NLOS simulation); with dead time longer than
  a slot a slot holds at most one photon, so the frames are binary.
* :func:`oracle_flux` — probing at the true frequencies (no detection), as a
  :class:`~probing.flux.FluxFunction`.

Exact tick arithmetic.  A timestamp is ``n·Q`` with ``Q`` an exact rational
(:func:`probing.phase.exact_resolution`); the sync frequency, bin width and slot length are
read as their shortest decimals.  Slot and bin indices are floors of exact rationals,
``⌊n·X/Y⌋ = (n div Y)·X + ⌊(n mod Y)·X/Y⌋``, evaluated in int64 when ``X·Y < 2^62`` and in
Python integers otherwise — never through float64 seconds, which would misplace a
timestamp that lies on a bin edge (the common case: 4 ps ticks, 4 ps bins).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from fluxprobe.errors import InputError

from .direct import probe_oracle
from .flux import FluxFunction
from .phase import exact_resolution
from .stream import Stream

__all__ = [
    "HistogramFlux",
    "TimestampBins",
    "bin_timestamps",
    "floor_ratio",
    "histogram_flux",
    "mod_ratio",
    "oracle_flux",
]

_SAFE = 1 << 62


def floor_ratio(n: np.ndarray, num: int, den: int) -> np.ndarray:
    """Exact ``⌊n·num/den⌋`` for non-negative int64 ``n`` (the result must fit in int64).

    Parameters
    ----------
    n : int64[M]
        Non-negative integers (ticks).
    num, den : int
        Positive integers.
    """
    n = np.asarray(n, dtype=np.int64)
    num, den = int(num), int(den)
    if n.size and (int(n.max()) * num) // den >= 1 << 63:
        raise InputError("floor_ratio: the result exceeds the int64 range")
    if num * den < _SAFE:
        q, r = np.divmod(n, np.int64(den))
        return q * np.int64(num) + (r * np.int64(num)) // np.int64(den)
    out = [(int(v) * num) // den for v in n.tolist()]
    return np.array(out, dtype=np.int64)


def mod_ratio(n: np.ndarray, num: int, den: int) -> np.ndarray:
    """Exact ``(n·num) mod den`` for non-negative int64 ``n`` (int64 result, in [0, den))."""
    n = np.asarray(n, dtype=np.int64)
    num, den = int(num), int(den)
    if num * den < _SAFE and den < _SAFE:
        return ((n % np.int64(den)) * np.int64(num % den)) % np.int64(den)
    return np.array([(int(v) * num) % den for v in n.tolist()], dtype=np.int64)


# ----------------------------------------------------------------------------- histogram
@dataclass(frozen=True)
class HistogramFlux:
    """A synchronised histogram of one sync period, in photons/s.

    Attributes
    ----------
    sync_hz : float
        Sync frequency f_sync (Hz).
    period_s : float
        1/f_sync (s).
    bin_s : float
        Bin width (s); the last bin is shorter when the period is not a whole number of bins.
    counts : int64[B]
        Timestamps per bin.
    widths_s : float64[B]
        Bin widths (s).
    rates : float64[B]
        ``counts / (widths × f_sync × t_exp)`` (photons/s).
    n_periods : float
        ``f_sync × t_exp``.
    """

    sync_hz: float
    period_s: float
    bin_s: float
    counts: np.ndarray
    widths_s: np.ndarray
    rates: np.ndarray
    n_periods: float

    @property
    def n_bins(self) -> int:
        return int(self.counts.size)

    def centres(self) -> np.ndarray:
        """Bin centres (s from the start of the period)."""
        starts = np.arange(self.n_bins) * self.bin_s
        return starts + 0.5 * self.widths_s

    def evaluate(self, t: ArrayLike) -> np.ndarray:
        """The histogram as a periodic step function at times t (s; display only)."""
        t = np.asarray(t, dtype=np.float64)
        u = np.mod(t, self.period_s)
        k = np.clip((u / self.bin_s).astype(np.int64), 0, self.n_bins - 1)
        return self.rates[k]


def histogram_flux(
    stream: Stream,
    sync_hz: float,
    *,
    bin_s: float = 4e-12,
    sync_offset_ticks: int = 0,
) -> HistogramFlux:
    """Active histogramming with a sync signal (seed G.1.3).

    Parameters
    ----------
    stream : Stream
        Timestamps; the exposure t_exp is ``stream.exposure_s``.
    sync_hz : float
        Sync (laser repetition) frequency f_sync (Hz, read as its shortest decimal).
    bin_s : float
        Histogram bin width (s; 4 ps in the seed).
    sync_offset_ticks : int
        Tick of a sync edge (the period starts there); 0 by default.

    Returns
    -------
    HistogramFlux
        Bin ``k`` holds the timestamps with ``(τ − τ_sync) mod (1/f_sync) ∈ [k·bin, (k+1)·bin)``,
        computed exactly on integer ticks.
    """
    f = exact_resolution(sync_hz, name="sync frequency")
    b = exact_resolution(bin_s, name="bin width")
    q = stream.resolution
    period = 1 / f
    if b > period:
        raise InputError(
            f"bin width {float(b):.3g} s exceeds the sync period {float(period):.3g} s"
        )
    n = stream.ticks - np.int64(sync_offset_ticks)
    if np.any(n < 0):
        # shift by whole periods' worth of ticks is not exact in general: refuse instead
        raise InputError("sync_offset_ticks must not exceed the first timestamp")
    r = q * f  # periods per tick, exact
    rem = mod_ratio(n, r.numerator, r.denominator)  # (n·r mod 1)·den
    # bin = ⌊frac(n r)·P/b⌋ = ⌊rem · (P/b) / den⌋
    pb = period / b  # bins per period (exact)
    ratio = pb / r.denominator
    k = floor_ratio(rem, ratio.numerator, ratio.denominator)
    n_bins = math.ceil(pb)
    counts = np.bincount(k, minlength=n_bins).astype(np.int64)
    widths = np.full(n_bins, float(b))
    widths[-1] = float(period - (n_bins - 1) * b)
    n_periods = float(f * stream.exposure_ticks * q)
    rates = counts / (widths * n_periods)
    return HistogramFlux(float(f), float(period), float(b), counts, widths, rates, n_periods)


# ----------------------------------------------------------------------------- binning
@dataclass(frozen=True)
class TimestampBins:
    """Timestamps binned into consecutive slots of equal length.

    Attributes
    ----------
    slot_s : float
        Slot length (s).
    counts : int64[S]
        Timestamps per slot.
    """

    slot_s: float
    counts: np.ndarray

    @property
    def indicator(self) -> np.ndarray:
        """uint8[S]: 1 where a slot holds a photon (the binary frames of G.3.3)."""
        return (self.counts > 0).astype(np.uint8)

    @property
    def rates(self) -> np.ndarray:
        """counts / slot (photons/s)."""
        return self.counts / self.slot_s


def bin_timestamps(
    stream: Stream, slot_s: float, n_slots: int | None = None, *, start_tick: int = 0
) -> TimestampBins:
    """Map each timestamp to its slot ``⌊(τ − τ_0)/slot⌋`` exactly (seed G.3.3).

    Parameters
    ----------
    stream : Stream
    slot_s : float
        Slot length (s, read as its shortest decimal).
    n_slots : int, optional
        Number of slots (default: enough to cover the exposure); timestamps beyond are
        ignored.
    start_tick : int
        Tick of the first slot's start; earlier timestamps are ignored.
    """
    s = exact_resolution(slot_s, name="slot length")
    q = stream.resolution
    if n_slots is None:
        n_slots = math.ceil((stream.exposure_ticks - start_tick) * q / s)
    n_slots = int(n_slots)
    if n_slots <= 0:
        raise InputError(f"number of slots must be positive, got {n_slots}")
    n = stream.ticks[stream.ticks >= start_tick] - np.int64(start_tick)
    r = q / s  # slots per tick
    k = floor_ratio(n, r.numerator, r.denominator)
    k = k[k < n_slots]
    return TimestampBins(float(s), np.bincount(k, minlength=n_slots).astype(np.int64))


# ----------------------------------------------------------------------------- oracle
def oracle_flux(
    stream: Stream, freqs_hz: ArrayLike, *, allow_aliasing: bool = False
) -> FluxFunction:
    """Oracle probing (G.1.3, G.3.3) as a flux function.

    ``dc = N/W`` plus ``2|p_f| cos(2πft + arg p_f)`` for each requested frequency ``f > 0``
    (a requested 0 Hz is the DC term and is skipped).
    """
    f = np.asarray(freqs_hz, dtype=np.float64).ravel()
    f = f[f != 0]
    if f.size == 0:
        return FluxFunction(stream.n / stream.exposure_s, np.zeros(0), np.zeros(0), np.zeros(0))
    o = probe_oracle(stream, f, allow_aliasing=allow_aliasing)
    return FluxFunction(o.dc, o.frequencies, o.amplitudes, o.phases)
