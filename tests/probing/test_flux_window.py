"""window_means: exact frame means of a flux function over a window (the flux viewer).

Ground truth: the antiderivative of ``a·cos(2πft + φ)`` evaluated in 50-digit decimal
arithmetic with the phase ``f·t`` reduced exactly (Python fractions), so a picosecond frame
an hour into an acquisition is checked without float64 anywhere in the reference.
"""

from __future__ import annotations

from decimal import Decimal, localcontext
from fractions import Fraction

import numpy as np
import pytest

from fluxprobe.errors import InputError
from fluxprobe.probing.flux import FluxFunction, window_means

PI = Decimal("3.14159265358979323846264338327950288419716939937510")


def _dec(q: Fraction) -> Decimal:
    return Decimal(q.numerator) / Decimal(q.denominator)


def _sin(x: Decimal) -> Decimal:
    two_pi = 2 * PI
    x = x - two_pi * (x / two_pi).to_integral_value(rounding="ROUND_FLOOR")
    if x > PI:
        x -= two_pi
    term, total, k = x, x, 1
    while abs(term) > Decimal("1e-45"):
        term = -term * x * x / ((2 * k) * (2 * k + 1))
        total += term
        k += 1
    return total


def reference_means(dc, lines, t0: str, t1: str, n: int) -> list[float]:
    """Frame means from the exact antiderivative, 50 digits."""
    a, b = Fraction(t0), Fraction(t1)
    dt = (b - a) / n
    out = []
    with localcontext() as ctx:
        ctx.prec = 50
        for k in range(n):
            s, e = a + k * dt, a + (k + 1) * dt
            total = Decimal(dc)
            for f, amp, ph in lines:
                fq = Fraction(f)
                cyc_e, cyc_s = (fq * e) % 1, (fq * s) % 1
                ph_d = Decimal(ph)
                diff = _sin(2 * PI * _dec(cyc_e) + ph_d) - _sin(2 * PI * _dec(cyc_s) + ph_d)
                total += Decimal(amp) * diff / (2 * PI * _dec(fq * (e - s)))
            out.append(float(total))
    return out


LINES = [(1234.5, 3.0e5, 0.4), (50003.3, 1.0e5, -2.0), (1.234567891e9, 2.0e5, 1.1),
         (123.4567890123e9, 3.5e5, -0.7)]  # fmt: skip
DC = 1.0e6


@pytest.mark.parametrize(
    "t0, t1",
    [
        ("0", "1"),  # the whole exposure: GHz lines average out, the kHz ones do not
        ("0.25", "0.2500001"),  # 100 ns
        ("3600.000000000123", "3600.000000000124"),  # 1 ps, an hour in
        ("1.5", "1.500000000000010"),  # 10 fs frames at 1.5 s
    ],
)
def test_frame_means_match_the_exact_antiderivative(t0, t1):
    flux = FluxFunction.from_lines(DC, LINES)
    n = 16
    dt, got = window_means(flux, t0, t1, n)
    want = np.array(reference_means(DC, LINES, t0, t1, n))
    assert dt == pytest.approx(float((Fraction(t1) - Fraction(t0)) / n), rel=1e-15)
    scale = DC + sum(a for _, a, _ in LINES)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9 * scale)


def test_ps_window_resolves_the_fast_line_and_wide_window_does_not_alias():
    """Frame means follow a 123 GHz line in a 10 ps window and stay within the
    sinc bound a/(π f Δt) of dc when frames are 1 ms long (point samples would not)."""
    f, a = 123.4567890123e9, 3.5e5
    flux = FluxFunction.from_lines(DC, [(f, a, 0.3)])
    _, wide = window_means(flux, "0", "1", 1000)
    assert np.max(np.abs(wide - DC)) <= a / (np.pi * f * 1e-3) * 1.001
    points = flux.evaluate(np.arange(1000) * 1e-3 + 0.5e-3)
    assert np.max(np.abs(points - DC)) > 0.1 * a  # what aliasing would have shown
    _, narrow = window_means(flux, "0.5", "0.50000000001", 1024)
    assert narrow.max() - narrow.min() > 1.9 * a * 0.99  # a full swing in 1.2 periods


def test_2000_components_vectorised_equals_interval_integrals():
    rng = np.random.default_rng(7)
    k = 2000
    flux = FluxFunction(
        DC, rng.uniform(1e3, 1e11, k), rng.uniform(0, 400, k), rng.uniform(-3, 3, k)
    )
    for t0, t1 in (("0", "1"), ("0.731", "0.731000000001")):
        dt, got = window_means(flux, t0, t1, 1024)
        starts = np.arange(1024) * dt
        want = flux.frame_means(starts, starts + dt, origin=t0)
        assert got.shape == (1024,)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-9 * (DC + flux.amplitudes.sum()))


def test_no_components_is_dc_and_bad_windows_are_refused():
    _, m = window_means(FluxFunction.from_lines(5.0, []), "0", "2", 4)
    assert m.tolist() == [5.0] * 4
    flux = FluxFunction.from_lines(DC, LINES)
    for t0, t1, n in (("1", "1", 8), ("2", "1", 8), ("0", "1", 0), ("x", "1", 8)):
        with pytest.raises(InputError):
            window_means(flux, t0, t1, n)
