"""Figures of merit of the seed's comparisons (G.1.3, G.3.3).

* :func:`flux_rmse` — root-mean-square error between an estimated and the true flux,
  sampled at given times (the seed samples every method at the centres of the 4 ps
  histogram bins, :func:`bin_centres`);
* :func:`psnr` — peak signal-to-noise ratio of video frames after both videos are rescaled
  to [0, 255] (G.3.3);
* :func:`peak_position`, :func:`pulse_fwhm` — a pulse's peak time and full width at half
  maximum with sub-sample interpolation (parabolic vertex; linear half-maximum crossings).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from fractions import Fraction
from typing import TYPE_CHECKING, Protocol, Union, cast

import numpy as np
import numpy.typing as npt

from fluxprobe.errors import InputError
from fluxprobe.probing.kernel import window_kernel

if TYPE_CHECKING:
    from fluxprobe.probing.flux import FluxFunction

__all__ = [
    "band_rmse",
    "bin_centres",
    "flux_at",
    "flux_rmse",
    "peak_position",
    "psnr",
    "pulse_fwhm",
    "rescale",
    "rmse",
    "window_coefficients",
]

PSNR_CAP_DB = 200.0
"""PSNR reported for identical images (instead of +∞, which JSON cannot hold)."""


class Evaluates(Protocol):
    """A flux with ``evaluate(t)``: photons/s at times t (s), e.g. a
    :class:`~probing.flux.FluxFunction` or a :class:`~research.baselines.HistogramFlux`."""

    def evaluate(self, t: np.ndarray) -> np.ndarray: ...


#: what :func:`flux_rmse` compares: a flux with ``evaluate``, a callable(t) or the values
Flux = Union[Evaluates, Callable[[np.ndarray], npt.ArrayLike], npt.ArrayLike]


def rmse(estimate: npt.ArrayLike, truth: npt.ArrayLike) -> float:
    """``sqrt(mean((estimate − truth)²))`` of two arrays of the same shape."""
    a = np.asarray(estimate, dtype=np.float64)
    b = np.asarray(truth, dtype=np.float64)
    if a.shape != b.shape:
        raise InputError(f"rmse: shapes differ, {a.shape} vs {b.shape}")
    if a.size == 0:
        raise InputError("rmse: empty arrays")
    return float(np.sqrt(np.mean((a - b) ** 2)))


def bin_centres(period_s: float, bin_s: float) -> np.ndarray:
    """Centres (s) of the bins ``[k·bin, (k+1)·bin)`` covering one period; the last bin may
    be shorter (float64: display-size spans only)."""
    p, b = float(period_s), float(bin_s)
    if not (p > 0 and b > 0 and math.isfinite(p) and math.isfinite(b)):
        raise InputError("bin_centres: period and bin width must be positive")
    n = math.ceil(p / b - 1e-9)
    starts = np.arange(n) * b
    stops = np.minimum(starts + b, p)
    return 0.5 * (starts + stops)


def _uniform(t: np.ndarray) -> float | None:
    """The step of ``t`` if it is a uniform grid to float rounding, else None."""
    n = t.size
    step = float(t[-1] - t[0]) / (n - 1)
    if not step > 0:
        return None
    tol = 64.0 * np.finfo(np.float64).eps * float(np.max(np.abs(t)))
    return step if np.max(np.abs(t[0] + step * np.arange(n) - t)) <= tol else None


def flux_at(
    f: FluxFunction, t: npt.ArrayLike, *, origin: float | Fraction | str | None = None
) -> np.ndarray:
    """A :class:`~fluxprobe.probing.flux.FluxFunction` at ``origin + t`` (photons/s).

    Where ``t`` is a uniform grid (to float rounding; a last sample off the grid, as
    :func:`bin_centres` gives, is evaluated on its own) through ``grid_values``, the NUFFT
    of the grid: O(K + n log n) instead of ``evaluate``'s O(K·n), equal to it within ~10⁻¹²
    of ``Σ|a|`` (a 20 001-point grid of 600 components: 0.01 s against 0.1 s).  Elsewhere,
    and for small problems, ``evaluate``.

    Parameters
    ----------
    f : FluxFunction
    t : float64[n]
        Offsets (s) from ``origin``.
    origin : float, Fraction, str or None
        Exact start time (s), as ``FluxFunction.evaluate`` takes it (default 0).
    """
    t = np.asarray(t, dtype=np.float64)
    n = t.size
    if t.ndim != 1 or n < 256 or f.frequencies.size * n < 1_000_000:
        return np.asarray(f.evaluate(t, origin=origin), dtype=np.float64)
    for m in (n, n - 1):  # the whole grid, or all but a shorter last bin's centre
        step = _uniform(t[:m])
        if step is not None:
            o = (
                Fraction(0)
                if origin is None
                else Fraction(
                    origin if isinstance(origin, (str, Fraction)) else repr(float(origin))
                )
            )
            y = f.grid_values(o + Fraction(float(t[0])), Fraction(step), m)
            if m == n:
                return y
            return np.concatenate([y, f.evaluate(t[m:], origin=origin)])
    return np.asarray(f.evaluate(t, origin=origin), dtype=np.float64)


def _values(f: Flux, t: np.ndarray) -> np.ndarray:
    if hasattr(f, "grid_values"):  # a FluxFunction: its uniform grids by the NUFFT
        return flux_at(cast("FluxFunction", f), t)
    if hasattr(f, "evaluate"):
        return np.asarray(f.evaluate(t), dtype=np.float64)
    if callable(f):
        return np.asarray(f(t), dtype=np.float64)
    return np.asarray(f, dtype=np.float64)


def flux_rmse(estimate: Flux, truth: Flux, times_s: npt.ArrayLike) -> float:
    """RMSE (photons/s) between two fluxes sampled at ``times_s``.

    Parameters
    ----------
    estimate, truth : FluxFunction, HistogramFlux, callable(t) or float64[T]
        Anything with ``evaluate(t)``, a callable, or values already at ``times_s``.
    times_s : float64[T]
        Sample times (s).
    """
    t = np.asarray(times_s, dtype=np.float64)
    return rmse(_values(estimate, t), _values(truth, t))


def rescale(x: npt.ArrayLike, peak: float = 255.0) -> np.ndarray:
    """Min–max rescale to [0, peak] (a constant array becomes zeros)."""
    a = np.asarray(x, dtype=np.float64)
    lo, hi = float(a.min()), float(a.max())
    if not hi > lo:
        return np.zeros_like(a)
    return (a - lo) * (peak / (hi - lo))


def psnr(
    frames: npt.ArrayLike, truth: npt.ArrayLike, *, peak: float = 255.0, rescale_inputs: bool = True
) -> float:
    """Peak signal-to-noise ratio (dB) of a video against the true one (seed G.3.3).

    Parameters
    ----------
    frames, truth : float64[...]
        Videos of the same shape (any units).
    peak : float
        Peak value (255 for 8-bit frames).
    rescale_inputs : bool
        Rescale both to [0, peak] first, as the seed does.

    Returns
    -------
    float
        ``10·log10(peak²/MSE)``; :data:`PSNR_CAP_DB` for identical videos.
    """
    a = np.asarray(frames, dtype=np.float64)
    b = np.asarray(truth, dtype=np.float64)
    if a.shape != b.shape:
        raise InputError(f"psnr: shapes differ, {a.shape} vs {b.shape}")
    if rescale_inputs:
        a, b = rescale(a, peak), rescale(b, peak)
    mse = float(np.mean((a - b) ** 2))
    if mse <= peak**2 * 10 ** (-PSNR_CAP_DB / 10):
        return PSNR_CAP_DB
    return float(10.0 * math.log10(peak**2 / mse))


def peak_position(t: npt.ArrayLike, y: npt.ArrayLike) -> float:
    """Time (units of t) of the maximum of y, refined by a parabola through the maximum
    sample and its neighbours (uniform sampling assumed; the sample itself at an edge)."""
    t = np.asarray(t, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if t.shape != y.shape or t.ndim != 1 or t.size == 0:
        raise InputError("peak_position: t and y must be 1-D arrays of the same length")
    i = int(np.argmax(y))
    if 0 < i < y.size - 1:
        den = y[i - 1] - 2.0 * y[i] + y[i + 1]
        if den < 0:
            off = 0.5 * (y[i - 1] - y[i + 1]) / den
            return float(t[i] + np.clip(off, -0.5, 0.5) * (t[i + 1] - t[i - 1]) * 0.5)
    return float(t[i])


def pulse_fwhm(t: npt.ArrayLike, y: npt.ArrayLike, *, baseline: float | None = 0.0) -> float:
    """Full width at half maximum (units of t) of the pulse around the maximum of y.

    The half level is ``baseline + (max − baseline)/2`` (``baseline=None``: the minimum of
    y); its crossings on either side of the maximum are located by linear interpolation.

    Raises
    ------
    InputError
        If y does not fall below the half level on both sides of its maximum.
    """
    t = np.asarray(t, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if t.shape != y.shape or t.ndim != 1 or t.size < 3:
        raise InputError("pulse_fwhm: t and y must be 1-D arrays of the same length (≥ 3)")
    i = int(np.argmax(y))
    base = float(np.min(y)) if baseline is None else float(baseline)
    half = base + 0.5 * (y[i] - base)
    if not y[i] > base:
        raise InputError("pulse_fwhm: no pulse above the baseline")
    left = np.flatnonzero(y[:i] < half)
    right = np.flatnonzero(y[i + 1 :] < half)
    if left.size == 0 or right.size == 0:
        raise InputError("pulse_fwhm: the pulse does not fall to half maximum on both sides")
    a = int(left[-1])  # y[a] < half ≤ y[a+1]
    b = i + 1 + int(right[0])  # y[b-1] ≥ half > y[b]
    tl = t[a] + (half - y[a]) / (y[a + 1] - y[a]) * (t[a + 1] - t[a])
    tr = t[b - 1] + (y[b - 1] - half) / (y[b - 1] - y[b]) * (t[b] - t[b - 1])
    return float(tr - tl)


def window_coefficients(flux: FluxFunction, freqs_hz: npt.ArrayLike, window_s: float) -> np.ndarray:
    """Window Fourier coefficients ``(1/W)∫_0^W φ(t)e^{−2πift} dt`` of a flux function
    (:class:`~probing.flux.FluxFunction`), exactly: each term ``C e^{2πigt} + c.c.``
    contributes ``C·K((f−g)W) + conj(C)·K((f+g)W)`` (``C = (a/2)e^{iφ}``)."""
    f = np.atleast_1d(np.asarray(freqs_hz, dtype=np.float64))
    out = np.where(f == 0, flux.dc, 0.0).astype(np.complex128)
    z = 0.5 * flux.amplitudes * np.exp(1j * flux.phases)
    for i in range(0, flux.frequencies.size, 512):
        g = flux.frequencies[i : i + 512]
        zz = z[i : i + 512]
        out += window_kernel((f[:, None] - g[None, :]) * window_s) @ zz
        out += window_kernel((f[:, None] + g[None, :]) * window_s) @ np.conj(zz)
    return out


def band_rmse(
    flux: FluxFunction, truth_coeffs: npt.ArrayLike, freqs_hz: npt.ArrayLike, window_s: float
) -> float:
    """RMSE over the window ``[0, W)`` (photons/s) between a flux function and the truth,
    both restricted to the frequencies ``freqs_hz`` — a 1/W grid ``f₀ + k/W`` (positive
    frequencies, DC excluded) covering the probed band with a margin.

    By Parseval on the orthogonal grid, ``(1/W)∫|φ̂ − φ|² = 2 Σ_k |ĉ_k − c_k|²`` for real
    fluxes whose terms lie on the positive side; ``truth_coeffs`` are the truth's exact
    window coefficients ``c_k`` at those frequencies, ``ĉ_k`` come from
    :func:`window_coefficients`.  Exact, with no time sampling.
    """
    est = window_coefficients(flux, freqs_hz, window_s)
    err = est - np.asarray(truth_coeffs, dtype=np.complex128)
    return float(np.sqrt(2.0 * np.sum(np.abs(err) ** 2)))
