"""Flux functions: evaluation, exact origins, analytic integrals, low-pass, clipping."""

from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fluxprobe.errors import InputError
from fluxprobe.probing.flux import FluxFunction

FF = FluxFunction(
    1000.0,
    np.array([3.0, 1e6, 7.5e9]),
    np.array([400.0, 300.0, 200.0]),
    np.array([0.1, -2.0, 1.0]),
)


def _direct(ff, t):
    return ff.dc + sum(
        a * np.cos(2 * np.pi * f * t + p)
        for f, a, p in zip(ff.frequencies, ff.amplitudes, ff.phases)
    )


def test_evaluate_matches_the_formula_and_lowpass_drops_components():
    t = np.linspace(0, 1e-6, 1001)
    assert np.allclose(FF.evaluate(t), _direct(FF, t), rtol=0, atol=1e-9)
    lp = FF.lowpass(2e6)
    assert lp.n_components == 2
    assert np.allclose(lp.evaluate(t), _direct(lp, t), atol=1e-9)


def test_clip_at_zero():
    ff = FluxFunction(10.0, np.array([5.0]), np.array([30.0]), np.array([0.0]))
    y = ff.evaluate(np.linspace(0, 1, 101), clip=True)
    assert y.min() == 0.0 and y.max() == pytest.approx(40.0)


def test_exact_origin_for_huge_times():
    """φ at t0 = 3599.123456789012 s for a 123.456789 GHz component: f·t0 ≈ 4.4e14 cycles.
    The exact origin gives the phase to 1e-9 rad; naive float64 seconds would not."""
    f = 123.456789e9
    ff = FluxFunction(0.0, np.array([f]), np.array([1.0]), np.array([0.3]))
    t0 = "3599.123456789012"
    got = ff.evaluate(np.array([0.0, 1e-12]), origin=t0)
    for dt, g in zip([Fraction(0), Fraction(1, 10**12)], got):
        cyc = (Fraction(f) * (Fraction(t0) + dt)) % 1
        ref = np.cos(2 * np.pi * float(cyc) + 0.3)
        assert abs(g - ref) < 1e-9


@settings(max_examples=40, deadline=None)
@given(
    st.floats(min_value=0.0, max_value=1.0),
    st.floats(min_value=1e-13, max_value=1e-3),
)
def test_integral_matches_quadrature(a, width):
    b = a + width
    got = FF.integrate(a, b)
    # fine midpoint quadrature of the analytic formula
    n = 20001
    t = a + (np.arange(n) + 0.5) * (width / n)
    ref = np.sum(_direct(FF, t)) * (width / n)
    # quadrature error bound for the 7.5 GHz term: (w/n)²/24·w·max|φ''|
    tol = 1e-9 * abs(ref) + (width / n) ** 2 / 24 * width * 200 * (2 * np.pi * 7.5e9) ** 2
    assert abs(got - ref) <= tol + 1e-12


def test_picosecond_frames_do_not_cancel():
    """4 ps frames of a 7.5 GHz line: the integral is ~a·Δt, not rounding noise."""
    starts = 0.25 + np.arange(10) * 4e-12
    means = FF.frame_means(starts, starts + 4e-12, origin=0)
    mid = starts + 2e-12
    assert np.allclose(means, _direct(FF, mid), rtol=0, atol=0.5)


def test_bad_construction():
    with pytest.raises(InputError):
        FluxFunction(1.0, np.array([1.0, 2.0]), np.array([1.0]), np.array([0.0]))
    with pytest.raises(InputError):
        FluxFunction(1.0, np.array([np.nan]), np.array([1.0]), np.array([0.0]))
    with pytest.raises(InputError):
        FF.frame_means([1.0], [0.5])


def test_from_result_roundtrip():
    d = {"dc": FF.dc, "components": FF.to_lines()}
    ff = FluxFunction.from_result(d)
    assert np.array_equal(ff.frequencies, FF.frequencies)
