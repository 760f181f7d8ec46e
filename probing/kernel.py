"""The window kernel of Fourier probing and its derivatives.

A flux component ``C·e^{2πigt}`` contributes ``C·K((f−g)W)`` to the probing coefficient at
f over the window [0, W), with

    K(x) = ∫_0^1 e^{−2πixu} du = (e^{a} − 1)/a,   a = −2πix,

i.e. ``K(x) = e^{−iπx} sinc(x)``.  The coefficients of a real component
``A cos(2πgt + φ)`` are ``C = (A/2)e^{iφ}`` at +g and ``conj(C)`` at −g.  For a flux that is
roughly constant, the noise of the coefficients is correlated the same way:
``E[δp_f δp_g*] = (N/W²)·K((f−g)W)`` and ``E[δp_f δp_g] = (N/W²)·K((f+g)W)`` (Proposition 4).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["window_kernel", "window_kernel_d1", "window_kernel_d2"]

_SMALL = 0.25
_TERMS = 24


def _series(a: np.ndarray, order: int) -> np.ndarray:
    # d^order/da^order of Σ a^n/(n+1)!
    out = np.zeros_like(a)
    fact = 1.0
    for n in range(_TERMS + order):
        fact *= n + 1  # (n+1)!
        if n >= order:
            coef = 1.0
            for j in range(order):
                coef *= n - j
            out = out + coef * a ** (n - order) / fact
    return out


def window_kernel(x: ArrayLike) -> np.ndarray:
    """``K(x) = e^{−iπx} sinc(x)`` for x = νW (complex128, same shape as x)."""
    x = np.asarray(x, dtype=np.float64)
    return np.exp(-1j * np.pi * x) * np.sinc(x)


def _closed_or_series(x: ArrayLike, order: int) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    a = -2j * np.pi * x
    out = np.empty(x.shape, dtype=np.complex128)
    small = np.abs(a) < _SMALL
    if small.any():
        out[small] = _series(a[small], order)
    big = ~small
    if big.any():
        ab = a[big]
        e = np.exp(ab)
        if order == 1:
            out[big] = (ab * e - e + 1.0) / ab**2
        else:
            out[big] = (e * (ab * ab - 2.0 * ab + 2.0) - 2.0) / ab**3
    return out


def window_kernel_d1(x: ArrayLike) -> np.ndarray:
    """dK/dx (complex128)."""
    return (-2j * np.pi) * _closed_or_series(x, 1)


def window_kernel_d2(x: ArrayLike) -> np.ndarray:
    """d²K/dx² (complex128)."""
    return (-4.0 * np.pi**2) * _closed_or_series(x, 2)
