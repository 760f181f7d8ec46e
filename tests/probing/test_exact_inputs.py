"""Exact inputs in the probing core: Fraction exposures, 0 Hz in flux functions."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fluxprobe.errors import StreamError
from fluxprobe.probing.flux import FluxFunction
from fluxprobe.probing.stream import Stream


@settings(max_examples=100, deadline=None)
@given(
    dc=st.floats(0, 1e6),
    a0=st.floats(0, 1e6),
    ph0=st.floats(-math.pi, math.pi),
    t0=st.floats(0, 10),
    h=st.floats(1e-9, 10),
)
def test_zero_hz_component_integrates_exactly(dc, a0, ph0, t0, h):
    """A 0 Hz line is the constant a·cos φ: integral (dc + a cos φ)·h, finite, no NaN."""
    ff = FluxFunction.from_lines(dc, [(0.0, a0, ph0)])
    got = ff.integrate(t0, t0 + h)
    assert np.isfinite(got)
    assert got == pytest.approx((dc + a0 * math.cos(ph0)) * h, rel=1e-12, abs=1e-9)
    means = ff.frame_means([t0], [t0 + h])
    assert means[0] == pytest.approx(dc + a0 * math.cos(ph0), rel=1e-12, abs=1e-9)


def test_integrate_with_zero_and_nonzero_lines_matches_the_antiderivative():
    ff = FluxFunction.from_lines(10.0, [(0.0, 3.0, 0.4), (7.0, 2.0, -1.1), (1e9, 1.0, 0.3)])
    a, b = 0.125, 0.625
    w = 2 * math.pi * 7.0
    w9 = 2 * math.pi * 1e9
    want = (
        (10.0 + 3.0 * math.cos(0.4)) * (b - a)
        + 2.0 * (math.sin(w * b - 1.1) - math.sin(w * a - 1.1)) / w
        + (math.sin(w9 * b + 0.3) - math.sin(w9 * a + 0.3)) / w9
    )
    assert ff.integrate(a, b) == pytest.approx(want, rel=1e-12)


def test_fraction_exposure_is_exact():
    q = Fraction(1, 3 * 10**12)  # not a finite decimal
    w = Fraction(1, 3)  # exactly 10^12 ticks
    s = Stream(np.array([0, 10**12 - 1]), q, w, exposure_source="test")
    assert s.exposure_ticks == 10**12 and s.exposure == w and s.exposure_source == "test"
    assert Stream(np.array([0, 5]), q, "1/3").exposure_ticks == 10**12
    with pytest.raises(StreamError, match="beyond the exposure"):
        Stream(np.array([0, 10**12]), q, w)
    with pytest.raises(StreamError, match="positive"):
        Stream(np.array([0]), q, Fraction(0))
    assert Stream(np.array([0, 4]), q).exposure_source == "last record"


def test_derived_streams_keep_exact_exposure_and_source():
    q = Fraction(1, 3 * 10**12)
    s = Stream(np.arange(0, 10**12, 10**9), q, Fraction(1, 3), [0, 1] * 500, exposure_source="x")
    one = s.select_channel(1)
    assert one.exposure == Fraction(1, 3) and one.exposure_source == "x"
    assert one.channels_present() == [1] and s.channels_present() == [0, 1]
    assert s.thin(0.5, seed=1).exposure == Fraction(1, 3)
    assert s.window(0.1).exposure_source == "window"


@settings(max_examples=200, deadline=None)
@given(
    a=st.integers(1, 10**30),
    e=st.integers(-60, 20),
    b=st.integers(1, 10**20),
    digits=st.integers(0, 40),
)
def test_parse_exact_keeps_every_digit(a, e, b, digits):
    from fluxprobe.probing.phase import exact_resolution, parse_exact

    want = Fraction(a) * Fraction(10) ** e / b
    assert parse_exact(f"{a}e{e}/{b}") == want
    assert exact_resolution(f" {a}e{e} / {b} ") == want
    dec = f"0.{'0' * digits}{a}"  # a long decimal, exact
    assert parse_exact(dec) == Fraction(a, 10 ** (digits + len(str(a))))


def test_parse_exact_errors_are_one_line():
    from fluxprobe.errors import InputError
    from fluxprobe.probing.phase import parse_exact

    for text, match in [("1/0", "division by zero"), ("abc", "not a number"), ("1/", "not a")]:
        with pytest.raises(InputError, match=match) as exc:
            parse_exact(text, name="resolution")
        assert "\n" not in str(exc.value) and str(exc.value).startswith("resolution")
