"""Light sources of the simulated lab: analytic flux, exact Fourier lines, exact sampling.

Every source is an inhomogeneous Poisson process with a known flux φ(t) (photons/s).  Each
one offers

* ``flux(t)`` — the analytic flux at times t (s, float64; display and metrics only);
* ``lines(fmax_hz)`` — its Fourier series as ``(dc, [(frequency, amplitude, phase), …])`` in
  the project's convention ``φ(t) = dc + Σ a·cos(2πft + φ)``: the ground truth of tests;
* ``sample(exposure_s, rng)`` — arrival times in [0, exposure) (float64 seconds, unsorted);
* ``shifted(offset)`` — the same source seen from a later origin, ``new(t) = old(t + offset)``
  with ``offset`` an exact :class:`~fractions.Fraction` of seconds: phases are reduced
  exactly (``frac(f·offset)`` in rational arithmetic), so a segment that starts an hour
  into an acquisition samples its pulses at the right picosecond (DESIGN: never float
  phases);
* ``rate_bound_cps`` — an upper bound of the mean flux (sizes generation segments);
* ``jittered(sigma_s)`` — the flux seen through Gaussian timing jitter.

Sampling is exact for each kind: a homogeneous process by its count and uniform positions;
smooth bounded fluxes by Lewis–Shedler thinning from their (tight) bound; pulse trains by
per-period sampling (the flux is periodic, so conditional on the total count the arrivals
are i.i.d. with a density ∝ φ — Çinlar's construction applied period-wise), never by
thinning from a coarse bound: an 8 ps pulse in a 50 ns period has peak/mean ≈ 6000.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike
from scipy.special import erf, ndtr, ndtri

__all__ = [
    "DCSource",
    "SinusoidSource",
    "PeriodicSource",
    "PulseTrainSource",
    "Line",
    "Source",
    "frac_cycles",
    "delayed",
]

Line = tuple[float, float, float]

SPEED_OF_LIGHT_M_S = 299_792_458


class Source(Protocol):
    """What every source offers (the module docstring says what each one means)."""

    def flux(self, t: ArrayLike) -> np.ndarray: ...

    def lines(self, fmax_hz: float) -> tuple[float, list[Line]]: ...

    def sample(self, exposure_s: float, rng: np.random.Generator) -> np.ndarray: ...

    def shifted(self, offset: Fraction) -> Source: ...

    def jittered(self, sigma_s: float) -> Source: ...

    @property
    def rate_bound_cps(self) -> float: ...


def frac_cycles(freq_hz: float, t: Fraction) -> Fraction:
    """``frac(f·t)`` exactly: ``f`` a float (an exact binary rational), ``t`` exact seconds."""
    x = Fraction(freq_hz) * t
    return x - math.floor(x)


def _phase_shift(freq_hz: float, offset: Fraction) -> float:
    """``2π·frac(f·offset)`` in radians, reduced exactly before the float conversion."""
    return 2.0 * math.pi * float(frac_cycles(freq_hz, offset))


def _wrap(ph: float) -> float:
    return math.remainder(ph, 2.0 * math.pi)


def delayed(source: Source, delay: Fraction) -> Source:
    """``source`` delayed by ``delay`` seconds (``new(t) = old(t − delay)``)."""
    return source if delay == 0 else source.shifted(-Fraction(delay))


_FWHM_TO_SIGMA = 1.0 / (2.0 * math.sqrt(2.0 * math.log(2.0)))


def _poisson_uniform(rate: float, exposure: float, rng: np.random.Generator) -> np.ndarray:
    n = rng.poisson(rate * exposure)
    return rng.uniform(0.0, exposure, n)


@dataclass(frozen=True)
class DCSource:
    rate_cps: float

    def flux(self, t: ArrayLike) -> np.ndarray:
        return np.full(np.shape(t), self.rate_cps, dtype=np.float64)

    def lines(self, fmax_hz: float) -> tuple[float, list[Line]]:
        return self.rate_cps, []

    def sample(self, exposure_s: float, rng: np.random.Generator) -> np.ndarray:
        return _poisson_uniform(self.rate_cps, exposure_s, rng)

    def jittered(self, sigma_s: float) -> DCSource:
        return self

    def shifted(self, offset: Fraction) -> DCSource:
        return self

    @property
    def rate_bound_cps(self) -> float:
        return self.rate_cps


@dataclass(frozen=True)
class SinusoidSource:
    """``dc + Σ a_k cos(2π f_k t + φ_k)`` with ``dc ≥ Σ|a_k|`` (non-negative flux)."""

    dc_cps: float
    tones: tuple[Line, ...]  # (frequency_hz, amplitude_cps, phase_rad)

    def flux(self, t: ArrayLike) -> np.ndarray:
        t = np.asarray(t, dtype=np.float64)
        out = np.full(t.shape, self.dc_cps)
        for f, a, ph in self.tones:
            out = out + a * np.cos(2 * np.pi * f * t + ph)
        return out

    def lines(self, fmax_hz: float) -> tuple[float, list[Line]]:
        return self.dc_cps, [(f, a, ph) for f, a, ph in self.tones if f <= fmax_hz]

    def bound(self) -> float:
        return self.dc_cps + sum(abs(a) for _, a, _ in self.tones)

    def jittered(self, sigma_s: float) -> SinusoidSource:
        """The flux seen through Gaussian jitter σ: each line × exp(−2π²σ²f²)."""
        return SinusoidSource(
            self.dc_cps,
            tuple(
                (f, a * math.exp(-2 * math.pi**2 * sigma_s**2 * f**2), ph)
                for f, a, ph in self.tones
            ),
        )

    def shifted(self, offset: Fraction) -> SinusoidSource:
        if offset == 0:
            return self
        return SinusoidSource(
            self.dc_cps,
            tuple((f, a, _wrap(ph + _phase_shift(f, offset))) for f, a, ph in self.tones),
        )

    @property
    def rate_bound_cps(self) -> float:
        return self.dc_cps

    def sample(self, exposure_s: float, rng: np.random.Generator) -> np.ndarray:
        lam = self.bound()
        t = _poisson_uniform(lam, exposure_s, rng)
        keep = rng.random(t.size) * lam < self.flux(t)
        return t[keep]


@dataclass(frozen=True)
class PeriodicSource:
    """A periodic waveform given by harmonics of a fundamental (a projector's frame rate, a
    fan's blade rate): ``dc + Σ_k a_k cos(2π k f_0 t + φ_k)``, sampled by thinning from the
    bound ``dc + Σ|a_k|`` (the waveform must be non-negative)."""

    fundamental_hz: float
    dc_cps: float
    harmonics: tuple[tuple[int, float, float], ...]  # (k, amplitude_cps, phase_rad)

    def as_sinusoids(self) -> SinusoidSource:
        return SinusoidSource(
            self.dc_cps,
            tuple((k * self.fundamental_hz, a, ph) for k, a, ph in self.harmonics),
        )

    def flux(self, t: ArrayLike) -> np.ndarray:
        return self.as_sinusoids().flux(t)

    def lines(self, fmax_hz: float) -> tuple[float, list[Line]]:
        return self.as_sinusoids().lines(fmax_hz)

    def sample(self, exposure_s: float, rng: np.random.Generator) -> np.ndarray:
        return self.as_sinusoids().sample(exposure_s, rng)

    def jittered(self, sigma_s: float) -> SinusoidSource:
        return self.as_sinusoids().jittered(sigma_s)

    def shifted(self, offset: Fraction) -> PeriodicSource:
        if offset == 0:
            return self
        fr = frac_cycles(self.fundamental_hz, offset)
        return PeriodicSource(
            self.fundamental_hz,
            self.dc_cps,
            tuple(
                (k, a, _wrap(ph + 2.0 * math.pi * float((k * fr) % 1)))
                for k, a, ph in self.harmonics
            ),
        )

    @property
    def rate_bound_cps(self) -> float:
        return self.dc_cps


@dataclass(frozen=True)
class PulseTrainSource:
    """Gaussian picosecond pulses (seed G.1.1): FWHM ``fwhm_s``, one per period ``1/rep``,
    centred at ``delay_s + n/rep``, truncated to the period centred on the pulse, mean flux
    ``mean_cps``.

    The Fourier line at ``k·rep`` has amplitude ``2·mean·|ĝ(k·rep)|`` and phase
    ``arg ĝ(k·rep)`` with ``ĝ(f) = e^{−2πif·delay} e^{−2π²σ²f²} · T(f)/Z``; ``T/Z`` is the
    truncation correction, 1 to machine precision when the period exceeds ±8σ (always the
    case here: 83 ps in 25 ns), which is what :meth:`lines` assumes and checks.
    """

    repetition_hz: float
    fwhm_s: float
    mean_cps: float
    delay_s: float = 0.0

    @property
    def sigma_s(self) -> float:
        return self.fwhm_s * _FWHM_TO_SIGMA

    @property
    def period_s(self) -> float:
        return 1.0 / self.repetition_hz

    def jittered(self, sigma_s: float) -> PulseTrainSource:
        """Gaussian jitter σ widens the pulse: σ_eff² = σ² + σ_j²."""
        s = math.hypot(self.sigma_s, sigma_s)
        return PulseTrainSource(self.repetition_hz, s / _FWHM_TO_SIGMA, self.mean_cps, self.delay_s)

    def shifted(self, offset: Fraction) -> PulseTrainSource:
        """Pulse centres move to ``(delay − offset) mod period``, reduced exactly."""
        if offset == 0:
            return self
        c = frac_cycles(self.repetition_hz, Fraction(self.delay_s) - offset)
        return PulseTrainSource(
            self.repetition_hz, self.fwhm_s, self.mean_cps, float(c) / self.repetition_hz
        )

    @property
    def rate_bound_cps(self) -> float:
        return self.mean_cps

    def _z(self) -> float:
        h = 0.5 * self.period_s / (self.sigma_s * math.sqrt(2.0))
        return float(erf(h))

    def flux(self, t: ArrayLike) -> np.ndarray:
        t = np.asarray(t, dtype=np.float64)
        p = self.period_s
        u = np.mod(t - self.delay_s + 0.5 * p, p) - 0.5 * p
        s = self.sigma_s
        g = np.exp(-0.5 * (u / s) ** 2) / (s * math.sqrt(2 * math.pi) * self._z())
        return self.mean_cps * p * g

    def lines(self, fmax_hz: float) -> tuple[float, list[Line]]:
        if self.period_s < 16 * self.sigma_s:
            raise ValueError("pulse train: truncation is not negligible (period < 16σ)")
        kmax = int(math.floor(fmax_hz / self.repetition_hz))
        k = np.arange(1, kmax + 1)
        f = k * self.repetition_hz
        amp = 2.0 * self.mean_cps * np.exp(-2.0 * math.pi**2 * self.sigma_s**2 * f**2)
        # exact phase reduction of f·delay: k·rep·delay = k·(rep·delay)
        frac = np.mod(k * math.fmod(self.repetition_hz * self.delay_s, 1.0), 1.0)
        ph = np.angle(np.exp(-2j * np.pi * frac))
        return 0.0 + self.mean_cps, list(zip(f.tolist(), amp.tolist(), ph.tolist()))

    def sample(self, exposure_s: float, rng: np.random.Generator) -> np.ndarray:
        p = self.period_s
        n_lo = math.floor((0.0 - self.delay_s) / p) - 1
        n_hi = math.ceil((exposure_s - self.delay_s) / p) + 1
        n_periods = n_hi - n_lo + 1
        count = rng.poisson(self.mean_cps * p * n_periods)
        idx = rng.integers(n_lo, n_hi + 1, count).astype(np.longdouble)
        u = _truncated_normal(self.sigma_s, 0.5 * p, count, rng)
        t = (np.longdouble(self.delay_s) + idx * np.longdouble(p) + u).astype(np.float64)
        return t[(t >= 0.0) & (t < exposure_s)]


def _truncated_normal(
    sigma: float, half_width: float, n: int, rng: np.random.Generator
) -> np.ndarray:
    """Normal(0, σ) truncated to [−h, h): inverse-CDF sampling (exact, no rejection loop)."""
    lo, hi = ndtr(-half_width / sigma), ndtr(half_width / sigma)
    u = rng.uniform(lo, hi, n)
    return sigma * ndtri(u)
