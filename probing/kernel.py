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

import math

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["window_kernel", "window_kernel_d1", "window_kernel_d2"]

_SMALL = 0.25
_TERMS = 24


def _series_coefficients(order: int) -> tuple[float, ...]:
    # d^order/da^order of Σ_n a^n/(n+1)! = Σ_m c_m a^m, c_m = (m+order)!/m! / (m+order+1)!
    return tuple(
        math.prod(range(m + 1, m + order + 1)) / math.factorial(m + order + 1)
        for m in range(_TERMS)
    )


_COEFFICIENTS = {1: _series_coefficients(1), 2: _series_coefficients(2)}


def _series(a: np.ndarray, order: int) -> np.ndarray:
    # Horner on the precomputed coefficients (|a| < 0.25: 24 terms are far past 2^-53)
    c = _COEFFICIENTS[order]
    out = np.full_like(a, c[-1])
    for cm in c[-2::-1]:
        out *= a
        out += cm
    return out


def window_kernel(x: ArrayLike) -> np.ndarray:
    """``K(x) = e^{−iπx} sinc(x)`` for x = νW (complex128, same shape as x)."""
    x = np.asarray(x, dtype=np.float64)
    # e^{−iπx} = cos πx − i sin πx and sinc x = sin πx / πx (1 at 0), from one sin and
    # one cos: the same values as np.exp(−1j·π·x)·np.sinc(x), a third less work (the
    # component fit evaluates it thousands of times per band)
    th = np.pi * x
    s = np.sin(th)
    zero = th == 0
    sinc = np.where(zero, 1.0, s / np.where(zero, 1.0, th))
    out = np.empty(x.shape, dtype=np.complex128)
    out.real = np.cos(th) * sinc
    out.imag = -s * sinc
    return out


def _closed_or_series(x: ArrayLike, order: int) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    a = -2j * np.pi * x
    small = np.abs(a) < _SMALL
    if not small.any():  # the usual case: no masked copies
        return _closed(a, order)
    out = np.empty(x.shape, dtype=np.complex128)
    out[small] = _series(a[small], order)
    big = ~small
    if big.any():
        out[big] = _closed(a[big], order)
    return out


def _closed(a: np.ndarray, order: int) -> np.ndarray:
    e = np.exp(a)
    if order == 1:
        return (a * e - e + 1.0) / a**2
    return (e * (a * a - 2.0 * a + 2.0) - 2.0) / a**3


def window_kernel_d1(x: ArrayLike) -> np.ndarray:
    """dK/dx (complex128)."""
    return (-2j * np.pi) * _closed_or_series(x, 1)


def window_kernel_d2(x: ArrayLike) -> np.ndarray:
    """d²K/dx² (complex128)."""
    return (-4.0 * np.pi**2) * _closed_or_series(x, 2)
