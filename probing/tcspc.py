"""TCSPC histogram against a laser sync: photon arrival time modulo the laser period.

Time-correlated single-photon counting folds every photon onto one laser period, taking
the time from the sync edge before it: ``u = (τ − s_prev) mod P``, with ``s_prev`` the last
sync edge at or before the photon ``τ`` and ``P`` the laser period.  The sync may be
*divided* (the simulated lab passes one laser sync in 2000 to a marker line): an edge then
stands for every 2000th pulse, and the fold modulo ``P`` still puts each photon at its
phase within the period, because the edges lie on whole periods.  Folding against the
*preceding* edge (rather than the first one) keeps a slow drift between the laser and the
TDC clock from smearing a long histogram.

Exact tick arithmetic (:func:`~probing.phase.mod_ratio` and :func:`~probing.phase.floor_ratio`
do the work): with the tick ``Q`` and
the period ``P`` exact rationals, ``P/Q = a/b`` ticks, the phase of ``n = τ − s_prev`` ticks
is ``(n·b mod a)/a`` of a period and its bin is ``⌊(n·b mod a)·B/a⌋`` — integers only, so
a photon on a bin edge is never misplaced by float rounding.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction

import numpy as np
import numpy.typing as npt

from fluxprobe.errors import InputError

from .phase import exact_resolution, floor_ratio, mod_ratio

__all__ = ["TcspcHistogram", "tcspc_histogram", "MAX_BINS"]

#: the most bins a histogram may have
MAX_BINS = 65536


@dataclass(frozen=True)
class TcspcHistogram:
    """Photon counts over one laser period, referenced to the sync.

    Attributes
    ----------
    counts : int64[B]
        Photons per bin; bin ``k`` holds phases ``[k·P/B, (k+1)·P/B)`` after the sync.
    period_s : float
        Laser period P (s).
    bin_s : float
        Bin width P/B (s).
    n_photons : int
        Photons folded (those at or after the first sync edge).
    n_before_sync : int
        Photons before the first sync edge (not folded: no reference).
    n_sync : int
        Sync edges used.
    periods_per_sync : float or None
        Median sync-edge spacing in laser periods (2000 for the simulated lab's divided
        sync, 1 for an undivided one; None with fewer than two edges).  A value far from a
        whole number means the period does not match the sync.
    """

    counts: np.ndarray
    period_s: float
    bin_s: float
    n_photons: int
    n_before_sync: int
    n_sync: int
    periods_per_sync: float | None

    @property
    def n_bins(self) -> int:
        return int(self.counts.size)

    def centres_s(self) -> np.ndarray:
        """float64[B]: bin centres (s after the sync edge, modulo the period)."""
        return (np.arange(self.n_bins) + 0.5) * self.bin_s


def tcspc_histogram(
    ticks: npt.ArrayLike,
    sync_ticks: npt.ArrayLike,
    resolution_s: float | Fraction | str,
    period_s: float | Fraction | str,
    n_bins: int,
) -> TcspcHistogram:
    """Fold photons onto the laser period, each against the sync edge before it.

    Parameters
    ----------
    ticks : int64[M]
        Photon times (ticks), non-decreasing.
    sync_ticks : int64[S]
        Sync edge times (ticks, same clock), non-decreasing; at least one.
    resolution_s : float, Fraction or str
        Tick length Q (s; a float is read as its shortest decimal).
    period_s : float, Fraction or str
        Laser period P (s; a float is read as its shortest decimal, so ``5e-8`` is exactly
        50 ns).
    n_bins : int
        Number of bins B over one period (1 … :data:`MAX_BINS`).

    Returns
    -------
    TcspcHistogram
    """
    q = exact_resolution(resolution_s)
    p = exact_resolution(period_s, name="laser period")
    n_bins = int(n_bins)
    if not 1 <= n_bins <= MAX_BINS:
        raise InputError(f"bins must be between 1 and {MAX_BINS}, got {n_bins}")
    t = np.asarray(ticks, dtype=np.int64).ravel()
    s = np.asarray(sync_ticks, dtype=np.int64).ravel()
    if s.size == 0:
        raise InputError("no sync edges: a TCSPC histogram needs the laser sync")
    if (t.size > 1 and np.any(np.diff(t) < 0)) or (s.size > 1 and np.any(np.diff(s) < 0)):
        raise InputError("photon and sync ticks must be non-decreasing")
    period_ticks = p / q  # exact, a/b ticks
    if period_ticks < 1:
        raise InputError(
            f"laser period {float(p):.3g} s is shorter than one tick ({float(q):.3g} s)"
        )
    k = np.searchsorted(s, t, side="right") - 1  # index of the last edge ≤ τ
    folded = k >= 0
    n = t[folded] - s[k[folded]]  # ≥ 0 ticks since the preceding edge
    a, b = period_ticks.numerator, period_ticks.denominator
    rem = mod_ratio(n, b, a)  # (n·b) mod a: the phase in units of P/a
    bins = floor_ratio(rem, n_bins, a)  # ⌊rem·B/a⌋ ∈ [0, B)
    counts = np.bincount(bins, minlength=n_bins).astype(np.int64)
    spacing = None
    if s.size >= 2:
        spacing = float(Fraction(int(np.median(np.diff(s)))) / period_ticks)
    return TcspcHistogram(
        counts=counts,
        period_s=float(p),
        bin_s=float(p / n_bins),
        n_photons=int(n.size),
        n_before_sync=int(t.size - n.size),
        n_sync=int(s.size),
        periods_per_sync=spacing,
    )
