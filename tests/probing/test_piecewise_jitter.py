"""The Source protocol of a jittered piecewise flux (simulate.piecewise._JitteredPiecewise).

Ground truth from two exact properties of the Gaussian blur, not from the code: it
commutes with a time shift, and blurs compose (σ₁ then σ₂ is σ = √(σ₁² + σ₂²)); the second
is checked against a numerical convolution on a fine grid."""

from fractions import Fraction

import numpy as np
import pytest

from fluxprobe.errors import SceneError
from fluxprobe.probing.simulate.piecewise import PiecewiseSource


def _base() -> PiecewiseSource:
    knots = np.array([0.0, 1e-6, 2.5e-6, 4e-6])
    return PiecewiseSource(knots, np.array([1e6, 3e6, 0.5e6]), False, True)


def test_shift_commutes_with_the_blur():
    base, o = _base(), Fraction(7, 10**7)
    t = np.linspace(0.0, 8e-6, 401)
    # what the base's own shift does to time: flux_shifted(t) = flux(t + dt)
    dt = float(o) if np.allclose(base.shifted(o).flux(t), base.flux(t + float(o))) else -float(o)
    assert np.allclose(base.shifted(o).flux(t), base.flux(t + dt), rtol=1e-12)
    j = base.jittered(2e-7)
    assert np.allclose(j.shifted(o).flux(t), j.flux(t + dt), rtol=1e-12, atol=1e-6)


def test_blurs_compose_like_a_numerical_convolution():
    s1, s2 = 1.5e-7, 2e-7
    j = _base().jittered(s1)
    t = np.linspace(0.0, 4e-6, 4001)  # one period, 1 ns steps
    # the numerical convolution of the σ₁ flux with a σ₂ Gaussian (periodic: 3 periods)
    dt = t[1] - t[0]
    lag = np.arange(-int(8 * s2 / dt), int(8 * s2 / dt) + 1) * dt
    kern = np.exp(-0.5 * (lag / s2) ** 2)
    kern /= kern.sum()
    want = np.array([np.dot(kern, j.flux(ti - lag)) for ti in t[::50]])
    got = j.jittered(s2).flux(t[::50])
    assert np.allclose(got, want, rtol=1e-4, atol=1e-3 * 3e6)


def test_a_jittered_piecewise_flux_is_not_sampled():
    with pytest.raises(SceneError, match="display and metrics only"):
        _base().jittered(1e-7).sample(1e-3, np.random.default_rng(0))
