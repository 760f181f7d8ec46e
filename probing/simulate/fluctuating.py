"""Sources that are not line spectra: blinking, drift, a laser whose power wanders.

Real single-emitter and bead data (``../shared/data/real``) are dominated by slow,
non-periodic fluctuation: a continuum in the spectrum, not lines.  These sources give such
fluxes with the truth known exactly:

* :func:`telegraph_source` — a random-telegraph (on/off blinking) emitter: exponential on
  and off dwell times drawn once from the source's own seed, so the flux is a fixed
  piecewise-constant function of time (a one-shot :class:`~.piecewise.PiecewiseSource`
  over the exposure);
* :func:`drift_source` — 1/f^β drift: a Gaussian process with power spectral density
  ∝ f^{−β} between ``fmin`` and ``fmax`` (spectral synthesis on ``knots`` equally spaced
  knots, scaled to a relative rms ``depth``, clipped at 0), joined by straight lines;
* :class:`WanderingSource` — any source times such a drift envelope of mean 1 (a pulsed
  laser whose power wanders): ``φ(t) = e(t)·φ_inner(t)``.

Sampling is exact: the piecewise fluxes by Çinlar's inverse-cumulative method; the
wandering source as the superposition of ``m = ⌈max e⌉`` independent copies of the inner
source (intensity ``m·φ_inner``), each photon kept with probability ``e(t)/m ≤ 1``.

Their window Fourier coefficients ``c(f) = (1/W)∫_0^W φ(t)e^{−2πift} dt`` — the exact
expectation of a probing coefficient (Proposition 3) — come from :func:`window_transform`
(closed form on each constant or linear piece) and
:meth:`WanderingSource.window_coefficients` (the inner source's lines convolved with the
envelope's transform).  None of them has a line list (``lines`` raises SceneError).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction

import numpy as np
from numpy.typing import ArrayLike

from fluxprobe.errors import SceneError

from .piecewise import PiecewiseSource
from .sources import Line, Source

__all__ = ["telegraph_source", "drift_source", "WanderingSource", "window_transform"]


def telegraph_source(
    exposure_s: float,
    on_cps: float,
    off_cps: float,
    mean_on_s: float,
    mean_off_s: float,
    seed: int,
) -> PiecewiseSource:
    """Random-telegraph flux on ``[0, exposure)``: ``on_cps`` during on periods (mean
    ``mean_on_s``), ``off_cps`` during off periods (mean ``mean_off_s``), starting in the
    stationary state."""
    rng = np.random.default_rng([seed, 0x7E1E])
    p_on = mean_on_s / (mean_on_s + mean_off_s)
    state = bool(rng.random() < p_on)
    knots, vals, t = [0.0], [], 0.0
    while t < exposure_s:
        t += rng.exponential(mean_on_s if state else mean_off_s)
        vals.append(on_cps if state else off_cps)
        knots.append(min(t, exposure_s))
        state = not state
    return PiecewiseSource(np.array(knots), np.array(vals), linear=False, periodic=False)


def _drift_values(
    n: int, span_s: float, exponent: float, fmin: float, fmax: float, rng: np.random.Generator
) -> np.ndarray:
    """Zero-mean, unit-rms samples of a 1/f^β Gaussian process at n equally spaced times."""
    m = 4 * n  # synthesise on a longer circle so the samples are not periodic
    dt = span_s / max(n - 1, 1)
    f = np.fft.rfftfreq(m, dt)
    band = (f >= fmin) & (f <= fmax) & (f > 0)
    amp = np.zeros(f.size)
    amp[band] = f[band] ** (-exponent / 2.0)
    spec = amp * (rng.standard_normal(f.size) + 1j * rng.standard_normal(f.size))
    x = np.fft.irfft(spec, m)[:n]
    x = x - x.mean()
    rms = float(np.sqrt(np.mean(x * x)))
    return x / rms if rms > 0 else x


def drift_source(
    exposure_s: float,
    mean_cps: float,
    depth: float,
    exponent: float,
    fmin_hz: float,
    fmax_hz: float,
    knots: int,
    seed: int,
) -> PiecewiseSource:
    """1/f^β drift on ``[0, exposure]``: ``mean·(1 + depth·x(t))`` clipped at 0, ``x`` a
    unit-rms process with PSD ∝ f^{−β} on ``[fmin, fmax]``, linear between knots."""
    rng = np.random.default_rng([seed, 0xD81F])
    x = _drift_values(knots, exposure_s, exponent, fmin_hz, fmax_hz, rng)
    v = np.maximum(mean_cps * (1.0 + depth * x), 0.0)
    t = np.linspace(0.0, exposure_s, knots)
    return PiecewiseSource(t, v, linear=True, periodic=False)


def window_transform(src: PiecewiseSource, freqs_hz: ArrayLike, window_s: float) -> np.ndarray:
    """``(1/W)∫_0^W φ(t) e^{−2πift} dt`` of a one-shot piecewise flux (offset 0), exactly.

    Parameters
    ----------
    src : PiecewiseSource
        ``periodic=False`` and ``offset_s == 0``; the flux is 0 past its last knot.
    freqs_hz : float64[K]
    window_s : float
        W (s); pieces are cut at W.

    Returns
    -------
    complex128[K]
    """
    if src.periodic or src.offset_s != 0.0:
        raise SceneError("window_transform needs a one-shot piecewise flux at offset 0")
    f = np.atleast_1d(np.asarray(freqs_hz, dtype=np.float64))
    t = np.minimum(src.knots, window_s)
    a, b = t[:-1], t[1:]
    ok = b > a
    a, b = a[ok], b[ok]
    out = np.empty(f.size, dtype=np.complex128)
    if src.linear:
        v0, v1 = src.values[:-1][ok], src.values[1:][ok]
        h = src.knots[1:][ok] - src.knots[:-1][ok]
        s = (v1 - v0) / h
        v1 = v0 + s * (b - a)  # value at the (possibly cut) end
    else:
        v0 = src.values[ok]
    for i in range(0, f.size, 256):
        w = 2.0 * np.pi * f[i : i + 256, None]
        ea, eb = np.exp(-1j * w * a), np.exp(-1j * w * b)
        small = np.abs(w) < 1e-300
        wz = np.where(small, 1.0, w)
        if src.linear:
            # ∫ (v0 + s(t−a)) e^{−iwt} = [−(v(t))e^{−iwt}/(iw) + s e^{−iwt}/w²]_a^b
            val = (v0 * ea - v1 * eb) / (1j * wz) + s * (eb - ea) / wz**2
            val = np.where(small, 0.5 * (v0 + v1) * (b - a), val)
        else:
            val = np.where(small, v0 * (b - a), v0 * (ea - eb) / (1j * wz))
        out[i : i + 256] = val.sum(axis=1) / window_s
    return out


@dataclass(frozen=True, eq=False)
class WanderingSource:
    """``e(t)·φ_inner(t)``: an inner source whose power follows a drift envelope.

    Parameters
    ----------
    inner : source
        Any source of :mod:`.sources` with ``sample``, ``flux`` and ``lines``.
    envelope : PiecewiseSource
        One-shot, non-negative, mean ≈ 1 over the exposure (from :func:`drift_source`).
    """

    inner: Source
    envelope: PiecewiseSource

    @property
    def _copies(self) -> int:
        return max(1, math.ceil(float(np.max(self.envelope.values))))

    def flux(self, t: ArrayLike) -> np.ndarray:
        return self.envelope.flux(t) * self.inner.flux(t)

    def lines(self, fmax_hz: float) -> tuple[float, list[Line]]:
        raise SceneError("a wandering source is not periodic: it has no line spectrum")

    def sample(self, exposure_s: float, rng: np.random.Generator) -> np.ndarray:
        m = self._copies
        t = np.concatenate([self.inner.sample(exposure_s, rng) for _ in range(m)])
        keep = rng.random(t.size) * m < self.envelope.flux(t)
        return t[keep]

    def shifted(self, offset: Fraction) -> WanderingSource:
        if offset == 0:
            return self
        return WanderingSource(self.inner.shifted(offset), self.envelope.shifted(offset))

    def jittered(self, sigma_s: float) -> WanderingSource:
        # the envelope is slow (≪ 1/σ): jitter acts on the inner source only
        return WanderingSource(self.inner.jittered(sigma_s), self.envelope)

    @property
    def rate_bound_cps(self) -> float:
        return self._copies * self.inner.rate_bound_cps

    def window_coefficients(
        self, freqs_hz: ArrayLike, window_s: float, fmax_hz: float
    ) -> np.ndarray:
        """Exact ``(1/W)∫_0^W e(t)φ_inner(t)e^{−2πift} dt`` at the given frequencies:
        ``Σ_m z_m·Ê(f − ν_m)`` over the inner lines ``z_m e^{2πiν_m t}`` (both signs, and
        DC) with ``ν_m ≤ fmax_hz``."""
        dc, lines = self.inner.lines(fmax_hz)
        f = np.atleast_1d(np.asarray(freqs_hz, dtype=np.float64))
        out = dc * window_transform(self.envelope, f, window_s)
        for nu, a, ph in lines:
            z = 0.5 * a * np.exp(1j * ph)
            out = out + z * window_transform(self.envelope, f - nu, window_s)
            out = out + np.conj(z) * window_transform(self.envelope, f + nu, window_s)
        return out
