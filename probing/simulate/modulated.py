"""Sources multiplied by a periodic modulation in [0, 1]: fan blades, PWM, mains flicker.

A :class:`ModulatedSource` is ``φ(t) = s(t)·m(t)`` where ``s`` is any source and ``m`` a
periodic modulator with values in ``[0, 1]``:

* :class:`Gate` — an on/off gate (a fan blade interrupting light, LED PWM): on for a
  fraction ``duty`` of each period, with linear edges of width ``edge_s`` (the sharp
  indicator convolved with a box of that width; 0 = sharp);
* :class:`RectifiedSine` — ``(1 − m + m·(π/2)|sin(π·F·t + φ)|)/Z``, normalised to peak 1:
  the light of a bulb on rectified mains (F = 2 × mains = 100/120 Hz).

Sampling is exact: sample ``s`` exactly, keep each arrival with probability ``m(t)``
(thinning with the modulator itself, which never exceeds 1).

Fourier lines are the convolution of the source's lines with the modulator's Fourier
series ``m(t) = Σ_k c_k e^{2πikFt}``.  The series of a gate is infinite (|c_k| ∝ 1/k for
sharp edges), so :meth:`ModulatedSource.lines` keeps the modulator harmonics
``|k| ≤ max_harmonic`` (default 256) only: the flux used for sampling is exact, the line
list is truncated, and :meth:`ModulatedSource.truncated_power` says how much power of the
modulator the dropped harmonics carry.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction

import numpy as np
from numpy.typing import ArrayLike

from .sources import Line, Source, frac_cycles

__all__ = ["Gate", "RectifiedSine", "ModulatedSource", "merge_lines", "signed_lines"]


def signed_lines(dc: float, lines: list[Line]) -> tuple[np.ndarray, np.ndarray]:
    """A real line list as complex exponentials: frequencies (signed, Hz) and coefficients."""
    f = np.array([ln[0] for ln in lines], dtype=np.float64)
    a = np.array([ln[1] for ln in lines], dtype=np.float64)
    ph = np.array([ln[2] for ln in lines], dtype=np.float64)
    z = 0.5 * a * np.exp(1j * ph)
    return np.concatenate([[0.0], f, -f]), np.concatenate([[dc + 0j], z, np.conj(z)])


def merge_lines(
    freqs: np.ndarray, coefs: np.ndarray, fmax_hz: float, rel_floor: float = 1e-13
) -> tuple[float, list[Line]]:
    """Collect complex exponentials into ``(dc, [(f, a, φ), …])`` (f > 0, ≤ fmax).

    Frequencies equal within ``1e-12·f`` (float rounding of sums) are merged; only f ≥ 0
    terms are used (the caller passes both signs or positive ones with their conjugates
    implied).  Lines whose amplitude is below ``rel_floor × dc`` (cancelled, e.g. the even
    harmonics of a 50 % gate) are dropped.
    """
    freqs = np.asarray(freqs, dtype=np.float64)
    coefs = np.asarray(coefs, dtype=np.complex128)
    tol0 = 1e-9
    dc_mask = np.abs(freqs) <= tol0
    dc = float(np.sum(coefs[dc_mask]).real)
    pos = (freqs > tol0) & (freqs <= fmax_hz * (1 + 1e-12))
    f, z = freqs[pos], coefs[pos]
    if f.size == 0:
        return dc, []
    order = np.argsort(f, kind="stable")
    f, z = f[order], z[order]
    new = np.ones(f.size, dtype=bool)
    new[1:] = np.diff(f) > 1e-12 * f[1:]
    group = np.cumsum(new) - 1
    zs = np.zeros(group[-1] + 1, np.complex128)
    np.add.at(zs, group, z)
    fs = f[new]
    amp = 2.0 * np.abs(zs)
    keep = amp > rel_floor * max(abs(dc), float(amp.max(initial=0.0)) * 1e-3, 1e-300)
    return dc, list(zip(fs[keep].tolist(), amp[keep].tolist(), np.angle(zs[keep]).tolist()))


@dataclass(frozen=True)
class Gate:
    """Periodic on/off gate with values in [0, 1].

    With ``u = frac(f·t + phase_rad/2π)`` (cycles), the sharp gate is on for
    ``0 ≤ u < duty``; with ``edge_s > 0`` it is that indicator convolved with a box of
    ``edge_s`` seconds: linear ramps of width ``edge_s`` centred on each edge, the mean
    still ``duty``.  Fourier coefficients ``c_k = (1 − e^{−2πikD})/(2πik) · sinc(k·f·e)
    · e^{ik·phase}``.
    """

    frequency_hz: float
    duty: float
    phase_rad: float = 0.0
    edge_s: float = 0.0

    def __post_init__(self) -> None:
        w = self.edge_s * self.frequency_hz
        if not (0.0 < self.duty <= 1.0):
            raise ValueError(f"gate duty must be in (0, 1], got {self.duty}")
        if w < 0 or (self.duty < 1.0 and w > min(self.duty, 1.0 - self.duty) + 1e-12):
            raise ValueError("gate edge_s must not exceed the on or off time")

    @property
    def fundamental_hz(self) -> float:
        return self.frequency_hz

    @property
    def mean(self) -> float:
        return self.duty

    def _cycles(self, t: ArrayLike) -> np.ndarray:
        return np.asarray(t, dtype=np.float64) * self.frequency_hz + self.phase_rad / (2 * math.pi)

    def value(self, t: ArrayLike) -> np.ndarray:
        u = self._cycles(t)
        d = self.duty
        if d >= 1.0:
            return np.ones(np.shape(u))
        w = self.edge_s * self.frequency_hz
        if w <= 0:
            return (u - np.floor(u) < d).astype(np.float64)

        # ∫_{-∞..x} of the sharp gate, per cycle: floor(x)·D + min(frac x, D)
        def big_l(x: np.ndarray) -> np.ndarray:
            fl = np.floor(x)
            return fl * d + np.minimum(x - fl, d)

        return np.clip((big_l(u + 0.5 * w) - big_l(u - 0.5 * w)) / w, 0.0, 1.0)

    def coefficients(self, kmax: int) -> tuple[np.ndarray, np.ndarray]:
        k = np.arange(-kmax, kmax + 1)
        c = np.empty(k.size, np.complex128)
        nz = k != 0
        kk = k[nz].astype(np.float64)
        c[nz] = (1.0 - np.exp(-2j * np.pi * kk * self.duty)) / (2j * np.pi * kk)
        c[~nz] = self.duty
        w = self.edge_s * self.frequency_hz
        if w > 0:
            c = c * np.sinc(k * w)
        return k, c * np.exp(1j * k * self.phase_rad)

    def power(self) -> float:
        """Mean square of the modulator, ``Σ|c_k|²`` (Parseval)."""
        w = self.edge_s * self.frequency_hz
        d = self.duty
        # sharp: D; each linear ramp of width w replaces w of a 0/1 step by a ramp of
        # mean square 1/3 instead of 1/2: loses w/6 per edge, two edges per period
        return d if d >= 1.0 else d - w / 3.0

    def shifted(self, offset: Fraction) -> Gate:
        if offset == 0:
            return self
        ph = self.phase_rad + 2 * math.pi * float(frac_cycles(self.frequency_hz, offset))
        return Gate(self.frequency_hz, self.duty, math.remainder(ph, 2 * math.pi), self.edge_s)

    def complement(self) -> Gate:
        """``1 − gate``: on while this gate is off (duty 1 − D, starting where it ends)."""
        return Gate(
            self.frequency_hz,
            1.0 - self.duty,
            math.remainder(self.phase_rad - 2 * math.pi * self.duty, 2 * math.pi),
            self.edge_s,
        )


@dataclass(frozen=True)
class RectifiedSine:
    """Rectified-mains flicker with peak 1: ``(1 − m + m·(π/2)|sin(π·F·t + φ)|)/Z``.

    ``F = flicker_hz`` (twice the mains frequency), ``m = depth`` in [0, 1] and
    ``Z = 1 − m + m·π/2``; mean ``1/Z``.  From ``|sin x| = 2/π − (4/π) Σ_n cos 2nx/(4n²−1)``:
    ``c_0 = 1/Z`` and ``c_{±n} = −m·e^{±2inφ}/((4n² − 1)·Z)``.
    """

    flicker_hz: float
    depth: float
    phase_rad: float = 0.0

    @property
    def fundamental_hz(self) -> float:
        return self.flicker_hz

    @property
    def norm(self) -> float:
        return 1.0 - self.depth + self.depth * math.pi / 2

    @property
    def mean(self) -> float:
        return 1.0 / self.norm

    def value(self, t: ArrayLike) -> np.ndarray:
        t = np.asarray(t, dtype=np.float64)
        x = np.pi * self.flicker_hz * t + self.phase_rad
        m = self.depth
        return (1.0 - m + m * (np.pi / 2) * np.abs(np.sin(x))) / self.norm

    def coefficients(self, kmax: int) -> tuple[np.ndarray, np.ndarray]:
        k = np.arange(-kmax, kmax + 1)
        kk = k.astype(np.float64)
        c = -self.depth / ((4 * kk**2 - 1) * self.norm) * np.exp(2j * kk * self.phase_rad)
        c[k == 0] = 1.0 / self.norm
        return k, c

    def power(self) -> float:
        m, z = self.depth, self.norm
        # E[(a + b|sin|)²] with a = 1 − m, b = mπ/2: a² + 2ab·(2/π) + b²/2
        a, b = 1.0 - m, m * math.pi / 2
        return (a * a + 4 * a * b / math.pi + b * b / 2) / (z * z)

    def shifted(self, offset: Fraction) -> RectifiedSine:
        if offset == 0:
            return self
        # x = π F (t + o) + φ: φ' = φ + π·frac(F·o)  (|sin| has period π in x)
        ph = self.phase_rad + math.pi * float(frac_cycles(self.flicker_hz, offset))
        return RectifiedSine(self.flicker_hz, self.depth, math.remainder(ph, math.pi))


@dataclass(frozen=True)
class ModulatedSource:
    """``source(t) × modulator(t)``: exact flux and sampling, truncated lines.

    Parameters
    ----------
    source
        Any source (``flux``, ``lines``, ``sample``, ``shifted``, ``jittered``).
    modulator : Gate or RectifiedSine
        Periodic, values in [0, 1].
    max_harmonic : int
        Modulator harmonics ``|k| ≤ max_harmonic`` enter :meth:`lines`.
    """

    source: Source
    modulator: Gate | RectifiedSine
    max_harmonic: int = 256

    def flux(self, t: ArrayLike) -> np.ndarray:
        return self.source.flux(t) * self.modulator.value(t)

    def sample(self, exposure_s: float, rng: np.random.Generator) -> np.ndarray:
        t = self.source.sample(exposure_s, rng)
        if t.size == 0:
            return t
        return t[rng.random(t.size) < self.modulator.value(t)]

    def lines(self, fmax_hz: float) -> tuple[float, list[Line]]:
        fm = self.modulator.fundamental_hz
        kmax = int(self.max_harmonic)
        dc, ls = self.source.lines(fmax_hz + kmax * fm)
        nu, s = signed_lines(dc, ls)
        k, c = self.modulator.coefficients(kmax)
        freqs = (nu[:, None] + k[None, :] * fm).ravel()
        coefs = (s[:, None] * c[None, :]).ravel()
        return merge_lines(freqs, coefs, fmax_hz)

    def truncated_power(self) -> float:
        """Fraction of the modulator's mean-square power outside ``|k| ≤ max_harmonic``."""
        _, c = self.modulator.coefficients(int(self.max_harmonic))
        total = self.modulator.power()
        return max(0.0, 1.0 - float(np.sum(np.abs(c) ** 2)) / total) if total > 0 else 0.0

    def shifted(self, offset: Fraction) -> ModulatedSource:
        if offset == 0:
            return self
        return ModulatedSource(
            self.source.shifted(offset), self.modulator.shifted(offset), self.max_harmonic
        )

    def jittered(self, sigma_s: float) -> ModulatedSource:
        """Jitter applied to the source only: exact except within a few σ of a gate edge
        (a fraction ~σ·F of the time; 10⁻⁸ for a 30 ps jitter on a 100 Hz gate)."""
        return ModulatedSource(self.source.jittered(sigma_s), self.modulator, self.max_harmonic)

    @property
    def rate_bound_cps(self) -> float:
        return self.source.rate_bound_cps
