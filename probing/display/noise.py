"""The shown flux's noise, its values on a window's grid and its timescales
(:mod:`probing.display`)."""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Protocol

import numpy as np
import numpy.typing as npt

__all__ = [
    "above_noise",
    "pointwise_sd",
    "shown_timescales",
    "timescale_windows",
    "window_grid",
]


class _ShownFlux(Protocol):
    """What :func:`shown_timescales` reads of a :class:`probing.flux.FluxFunction` (a
    protocol: probing.flux imports this package)."""

    @property
    def dc(self) -> float: ...
    @property
    def frequencies(self) -> np.ndarray: ...
    def smooth(self, cutoff_hz: float) -> _ShownFlux: ...
    def lowpass(self, cutoff_hz: float) -> _ShownFlux: ...
    def grid_means(self, start: str, step_s: str, n: int, *, sharp: bool = ...) -> np.ndarray: ...
    def noise_sd(
        self, t: npt.ArrayLike, *, sharp: bool = ..., values: np.ndarray | None = ...
    ) -> np.ndarray: ...
    def white_variance(self, *, sharp: bool = ...) -> float | None: ...


def pointwise_sd(shown: npt.ArrayLike, dc: float, white_var: float) -> np.ndarray:
    """``sqrt(white_var · max(shown, floor)/dc)``: the shown flux's noise sd (module
    docstring), with ``floor = white_var/dc`` — the flux at which the kernel holds one
    photon, so the sd never falls below ``white_var/dc`` (one photon under the kernel)
    where the estimated flux is ~0 or below."""
    y = np.asarray(shown, np.float64)
    if dc <= 0 or not white_var:
        return np.zeros_like(y)
    return np.sqrt(white_var * np.maximum(y, white_var / dc) / dc)


def above_noise(y: npt.ArrayLike, dc: float, white_var: float, k: float = 1.0) -> bool:
    """Whether ``y ≥ −k·sd`` everywhere (sd :func:`pointwise_sd` of ``y`` itself)."""
    y = np.asarray(y, np.float64)
    return bool(np.all(y >= -k * pointwise_sd(y, dc, white_var)))


def window_grid(
    dc: float,
    coeff_m: npt.ArrayLike = (),
    line_x: npt.ArrayLike = (),
    line_c: npt.ArrayLike = (),
    *,
    n: int,
) -> np.ndarray:
    """``dc + Σ_m 2Re(c_m e^{2πimu}) + Σ_l 2Re(z_l e^{2πix_l u})`` at ``u = j/n``, j < n
    (u = t/W).  The series by one FFT, the lines by one type-1 NUFFT; a line too fast for
    the grid (``x > n/8``) is counted as its worst case, ``−2|z|`` everywhere, so the result
    is a lower bound wherever such lines are."""
    c = np.asarray(coeff_m, np.complex128)
    y = np.full(n, float(dc))
    if c.size:
        spec = np.zeros(n, np.complex128)
        top = min(c.size, n - 1)
        spec[1 : top + 1] = c[:top]
        y += 2.0 * np.real(np.fft.ifft(spec)) * n
    x = np.asarray(line_x, np.float64)
    z = np.asarray(line_c, np.complex128)
    if x.size:
        fast = x > n / 8.0
        y -= 2.0 * float(np.abs(z[fast]).sum())
        x, z = x[~fast], z[~fast]
    if x.size:
        th = 2.0 * np.pi * np.mod(x / n, 1.0)
        h = n // 2
        if x.size * n <= 1 << 18:
            vals: np.ndarray = np.exp(1j * np.outer(np.arange(n), th)) @ z
        else:
            import finufft  # deferred: heavy (finufft, a native library)

            vals = finufft.nufft1d1(
                th, z * np.exp(1j * h * th), n, eps=1e-9, isign=1, modeord=0, nthreads=1
            )
        y += 2.0 * np.real(vals)
    return y


def timescale_windows(
    exposure_s: float, freqs: Iterable[float], n: int = 4
) -> tuple[list[float], list[float]]:
    """The four timescales a result is shown at: the exposure down to four periods of its
    fastest component, spaced geometrically, each smoothed at 5000/window (about the
    resolution of a 10 000-point plot).  Returns ``(windows, cutoffs_hz)``."""
    w = float(exposure_s)
    fr = [float(f) for f in freqs if f > 0]
    shortest = min(w, 4.0 / max(fr)) if fr else w / 1e3
    if shortest >= w:
        shortest = w / 1e3
    windows = [float(x) for x in np.geomspace(w, shortest, n)]
    return windows, [5000.0 / x for x in windows]


def shown_timescales(flux: _ShownFlux, exposure_s: float, *, n: int = 4000) -> list[dict]:
    """The four timescales of a result's plot (:func:`timescale_windows`, centred at the
    window's middle as ``fluxprobe plot`` draws them, means over ``n`` equal intervals),
    each with the shown flux (smoothed at its cutoff, :meth:`FluxFunction.smooth`) and the
    sharp one (low-passed, as before):
    ``min_over_dc``, ``noise_sd_over_dc`` (the white sd), ``below_noise`` (the shown
    minimum more than 4 pointwise sd below zero), and the same for the sharp sum."""
    windows, cutoffs = timescale_windows(exposure_s, flux.frequencies)
    dc = flux.dc if flux.dc > 0 else 1.0
    out = []
    for w, fc in zip(windows, cutoffs):
        start = 0.0 if w >= exposure_s else exposure_s / 2 - w / 2
        row = {"window": w, "start": start, "cutoff_hz": fc}
        for key, ff, sharp in (
            ("", flux.smooth(fc), False),
            ("sharp_", flux.lowpass(fc), True),
        ):
            # means over n equal intervals, as the plot draws them (one NUFFT)
            y = ff.grid_means(repr(float(start)), repr(w / n), n, sharp=sharp)
            sd = ff.noise_sd((), sharp=sharp, values=y)  # no times: the values are given
            wv = ff.white_variance(sharp=sharp)
            i = int(np.argmin(y))
            row[key + "min_over_dc"] = float(y[i] / dc)
            row[key + "noise_sd_over_dc"] = float(math.sqrt(wv) / dc) if wv else 0.0
            row[key + "below_noise"] = bool(np.any(y < -4.0 * sd))
        out.append(row)
    return out
