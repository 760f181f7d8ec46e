"""The window kernel ``K(x) = ∫₀¹ e^{−2πixu} du`` and its first two derivatives against
Gauss–Legendre quadrature of that integral (60 nodes: exact to rounding for |x| ≤ 8), on
both sides of the series/closed-form switch (|2πx| = 0.25) and at 0.  Deterministic."""

import numpy as np
import pytest

from fluxprobe.probing.kernel import window_kernel, window_kernel_d1, window_kernel_d2

U, WU = np.polynomial.legendre.leggauss(60)
U, WU = 0.5 * (U + 1.0), 0.5 * WU  # nodes and weights on [0, 1]


def _quad(x, order):
    ph = np.exp(-2j * np.pi * np.outer(x, U))
    return ph @ (WU * (-2j * np.pi * U) ** order)


X = np.concatenate(
    [
        [0.0, 1e-12, -3e-7, 0.25 / (2 * np.pi) * (1 - 1e-9), 0.25 / (2 * np.pi) * (1 + 1e-9)],
        np.linspace(-8.0, 8.0, 1601),
        np.random.default_rng(2).uniform(-0.05, 0.05, 400),
    ]
)


@pytest.mark.parametrize(
    ("fn", "order", "scale"),
    [
        (window_kernel, 0, 1.0),
        (window_kernel_d1, 1, 2 * np.pi),
        (window_kernel_d2, 2, 4 * np.pi**2),
    ],
)
def test_kernel_and_derivatives_equal_the_integral(fn, order, scale):
    y = fn(X)
    assert y.dtype == np.complex128 and y.shape == X.shape
    # 3e-14 of the derivative's scale (2π)^order: the closed form's cancellation just above
    # the switch (measured 1.8e-14 for K'', the same before the kernel's Horner series)
    assert np.max(np.abs(y - _quad(X, order))) < 3e-14 * scale
    # shapes and scalars pass through; K(0) = 1 exactly
    assert fn(X.reshape(2, -1)).shape == (2, X.size // 2)
    assert complex(fn(0.0)) == pytest.approx(complex(_quad([0.0], order)[0]), abs=1e-15 * scale)
    assert window_kernel(0.0) == 1.0
