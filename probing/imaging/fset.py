"""The shared frequency set of an image: a lattice ``f = Σ_i n_i·F_i`` of a few fundamentals.

:class:`FrequencySet` keeps each frequency's lattice orders (``orders[k] = (n_1, …, n_F)``)
so that the batched engine (:mod:`probing.imaging.engine`) can probe a whole block of the
lattice with one multi-dimensional NUFFT per pixel; frequencies that no fundamental explains
(``orders[k] = 0``) are probed by the exact direct sum.  The data type and its expansion
live here, below the engine and the discovery that use them
(:mod:`probing.imaging.frequencies`, :mod:`probing.imaging.discover`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from fluxprobe.errors import InputError, PlanError

__all__ = ["FrequencySet", "MAX_SET", "expand_lattice", "parabolic_peak"]


#: largest shared set accepted (frequencies); bigger sets are refused with an estimate
MAX_SET = 2_000_000


@dataclass(frozen=True)
class FrequencySet:
    """Frequencies probed at every pixel.

    Attributes
    ----------
    fundamentals : float64[F]
        Hz.
    orders : int64[K, F]
        Lattice orders of each frequency (``Σ orders[k]·fundamentals``); an all-zero row is
        a frequency off the lattice.
    frequencies : float64[K]
        Hz, positive, ascending.
    provenance : dict
        What was discovered where and how the set was expanded (JSON).
    """

    fundamentals: np.ndarray
    orders: np.ndarray
    frequencies: np.ndarray
    provenance: dict = field(default_factory=dict)

    @property
    def size(self) -> int:
        return int(self.frequencies.size)

    @property
    def on_lattice(self) -> np.ndarray:
        """bool[K]: frequencies with lattice orders."""
        return np.any(self.orders != 0, axis=1)

    @classmethod
    def from_frequencies(cls, freqs_hz, provenance: dict | None = None) -> FrequencySet:
        """A set of given frequencies without lattice structure (all probed directly)."""
        f = np.unique(np.asarray(freqs_hz, dtype=np.float64).ravel())
        f = f[f > 0]
        if f.size == 0:
            raise InputError("the frequency set is empty (no positive frequency)")
        if not np.all(np.isfinite(f)):
            raise InputError("frequencies must be finite")
        return cls(np.zeros(0), np.zeros((f.size, 0), np.int64), f, dict(provenance or {}))


def _check_fundamentals(fundamentals_hz) -> np.ndarray:
    f = np.asarray(fundamentals_hz, dtype=np.float64).ravel()
    if f.size == 0:
        raise InputError("no fundamental frequency given")
    if not np.all(np.isfinite(f)) or np.any(f <= 0):
        raise InputError(f"fundamentals must be positive finite Hz, got {f.tolist()}")
    if f.size > 3:
        raise InputError(f"at most 3 fundamentals are supported, got {f.size}")
    return f


def _lattice_orders(counts: list[int], cross_orders: int) -> np.ndarray:
    """Integer orders (rows ``[n_1, m_2, …]``): every fundamental's harmonics ``1…counts[i]``,
    then the fastest one's harmonics with ``±1…±cross_orders`` of each slower one."""
    nf = len(counts)
    rows = []
    for i, n in enumerate(counts):
        r = np.zeros((n, nf), np.int64)
        r[:, i] = np.arange(1, n + 1)
        rows.append(r)
    if nf > 1 and cross_orders > 0 and counts[0] > 0:
        m = np.concatenate([np.arange(-cross_orders, 0), np.arange(1, cross_orders + 1)])
        n1 = np.arange(1, counts[0] + 1)
        for i in range(1, nf):
            r = np.zeros((n1.size * m.size, nf), np.int64)
            r[:, 0] = np.repeat(n1, m.size)
            r[:, i] = np.tile(m, n1.size)
            rows.append(r)
    return np.concatenate(rows) if rows else np.zeros((0, nf), np.int64)


def _off_lattice(extra_hz, freqs: np.ndarray, fmax_hz: float | None) -> np.ndarray:
    """The extra frequencies that are positive, finite, ≤ ``fmax_hz`` and not a lattice
    line (an extra line within 1e-9 relative of one is that line)."""
    extra = np.asarray(extra_hz, dtype=np.float64).ravel()
    extra = extra[(extra > 0) & np.isfinite(extra)]
    if fmax_hz is not None:
        extra = extra[extra <= float(fmax_hz)]
    if extra.size and freqs.size:
        s = np.sort(freqs)
        idx = np.clip(np.searchsorted(s, extra), 1, freqs.size) - 1
        near = np.minimum(
            np.abs(extra - s[idx]), np.abs(extra - s[np.minimum(idx + 1, s.size - 1)])
        )
        extra = extra[near > 1e-9 * extra]
    return extra


def expand_lattice(
    fundamentals_hz,
    *,
    harmonic_max_hz,
    cross_orders: int = 2,
    fmax_hz: float | None = None,
    extra_hz=(),
    provenance: dict | None = None,
) -> FrequencySet:
    """The lattice set of the seed's fan experiment (E.3.1), bounded.

    Parameters
    ----------
    fundamentals_hz : float64[F]
        Fundamentals (Hz), F ≤ 3; sorted descending here (the fastest first).
    harmonic_max_hz : float or float64[≥F]
        Harmonics ``n·F_i`` up to this (Hz, per fundamental, fastest first; extra entries
        are ignored): e.g. 15 GHz for the laser, 100 kHz for the fan.
    cross_orders : int
        Sums and differences ``n_1·F_1 + Σ_{i>1} m_i·F_i`` with the fastest fundamental's
        harmonics ``1 ≤ n_1 ≤ N_1`` and ``1 ≤ |m_i| ≤ cross_orders`` of each slower one
        (the seed convolves all harmonics; a bounded number of side lines keeps the set
        and the noise it adds small).  0: no combinations.
    fmax_hz : float, optional
        Drop frequencies above this (Hz; e.g. the Nyquist limit).
    extra_hz : float64[E]
        Frequencies off the lattice (Hz), probed directly.

    Returns
    -------
    FrequencySet
    """
    f = _check_fundamentals(fundamentals_hz)
    order = np.argsort(-f, kind="stable")
    f = f[order]
    nf = f.size
    hmax = np.atleast_1d(np.asarray(harmonic_max_hz, dtype=np.float64))
    if hmax.size not in (1, nf) and hmax.size < nf:
        raise InputError(f"{nf} fundamentals need {nf} harmonic limits, got {hmax.size}")
    hmax = np.broadcast_to(hmax, (nf,)) if hmax.size == 1 else hmax[:nf]
    if np.any(~np.isfinite(hmax)) or np.any(hmax <= 0):
        raise InputError("harmonic_max_hz must be positive")
    if cross_orders < 0:
        raise InputError(f"cross_orders must be ≥ 0, got {cross_orders}")
    counts = [int(math.floor(h / fi * (1 + 1e-12))) for h, fi in zip(hmax, f)]
    total = sum(counts) + (counts[0] * 2 * cross_orders * (nf - 1) if nf > 1 else 0)
    if total > MAX_SET:
        raise PlanError(
            f"the frequency set would hold ≈{total:,} frequencies (limit {MAX_SET:,}); "
            f"lower the harmonic limits or cross_orders"
        )
    orders = _lattice_orders(counts, cross_orders)
    freqs = orders.astype(np.float64) @ f
    keep = freqs > 0
    if fmax_hz is not None:
        keep &= freqs <= float(fmax_hz)
    orders, freqs = orders[keep], freqs[keep]
    extra = _off_lattice(extra_hz, freqs, fmax_hz)
    if extra.size:
        orders = np.concatenate([orders, np.zeros((extra.size, nf), np.int64)])
        freqs = np.concatenate([freqs, extra])
    srt = np.argsort(freqs, kind="stable")
    orders, freqs = orders[srt], freqs[srt]
    # identical lattice frequencies (e.g. 2·F_2 = F_1 - …) appear once
    _, first = np.unique(freqs, return_index=True)
    orders, freqs = orders[first], freqs[first]
    if freqs.size == 0:
        raise InputError("the frequency set is empty")
    prov = dict(provenance or {})
    prov["expansion"] = {
        "fundamentals_hz": f.tolist(),
        "harmonic_max_hz": hmax.tolist(),
        "harmonics": counts,
        "cross_orders": int(cross_orders),
        "fmax_hz": None if fmax_hz is None else float(fmax_hz),
        "n_extra": int(extra.size),
        "n_frequencies": int(freqs.size),
    }
    return FrequencySet(f, orders, freqs, prov)


def parabolic_peak(grid: np.ndarray, power: np.ndarray, j: int) -> float:
    """The vertex of the parabola through ``power[j-1:j+2]`` on the uniform ``grid`` (Hz),
    or ``grid[j]`` at an edge or where the three points do not make a maximum."""
    f = float(grid[j])
    if 0 < j < grid.size - 1:
        y0, y1, y2 = power[j - 1], power[j], power[j + 1]
        den = y0 - 2 * y1 + y2
        if den < 0:
            f += 0.5 * (y0 - y2) / den * (grid[1] - grid[0])
    return f
