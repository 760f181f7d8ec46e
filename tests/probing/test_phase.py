"""Exact phase arithmetic against Python integers and fractions."""

from fractions import Fraction

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from fluxprobe.probing.direct import probe
from fluxprobe.probing.phase import (
    TWO64,
    TWO128,
    cycles_word,
    cycles_words,
    exact_resolution,
    grid_words,
    mulhi64,
    phase_words,
)
from fluxprobe.probing.stream import Stream

u64 = st.integers(min_value=0, max_value=TWO64 - 1)


@given(st.lists(st.tuples(u64, u64), min_size=1, max_size=50))
def test_mulhi64_matches_python_integers(pairs):
    a = np.array([p[0] for p in pairs], dtype=np.uint64)
    b = np.array([p[1] for p in pairs], dtype=np.uint64)
    got = mulhi64(a, b)
    assert [int(x) for x in got] == [(x * y) >> 64 for x, y in pairs]


@given(
    st.integers(min_value=0, max_value=TWO128 - 1),
    st.integers(min_value=0, max_value=TWO128 - 1),
    st.integers(min_value=1, max_value=300),
)
def test_grid_words_are_exact(start, step, count):
    hi, lo = grid_words(start, step, count)
    for k in range(0, count, max(1, count // 17)):
        w = (start + k * step) % TWO128
        assert int(hi[k]) == w >> 64 and int(lo[k]) == w & (TWO64 - 1)


@settings(max_examples=60)
@given(
    st.lists(st.integers(min_value=0, max_value=(1 << 63) - 1), min_size=1, max_size=20),
    st.floats(min_value=0.0, max_value=4.9e11, allow_nan=False),
)
def test_phase_word_is_top_of_exact_product(ticks, f):
    q = exact_resolution(1e-12)
    hi, lo = cycles_words(np.array([f]), q)
    w = phase_words(np.array(ticks, dtype=np.int64), hi[0], lo[0])
    c = cycles_word(Fraction(f) * q)
    for n, got in zip(ticks, w):
        assert int(got) == ((n * c) % TWO128) >> 64


def _reference_probe(ticks, f, q, window):
    """p_f from exact rational phases (Python Fractions), cos/sin of the reduced phase."""
    acc = 0j
    fq = Fraction(f) * q
    for n in ticks:
        ph = float((fq * n) % 1)
        acc += complex(np.cos(2 * np.pi * ph), -np.sin(2 * np.pi * ph))
    return acc / window


def test_hour_long_stream_at_1ps_near_nyquist_loses_nothing():
    """An hour at 1 ps ticks (3.6e15 ticks) probed just below 1/(2Q) = 500 GHz and near
    100 GHz: agreement with exact rational arithmetic to 1e-12 of the noise level."""
    rng = np.random.default_rng(1)
    q = 1e-12
    n_exp = 3600 * 10**12
    ticks = np.sort(rng.integers(0, n_exp, 400)).astype(np.int64)
    s = Stream(ticks, q, 3600.0)
    freqs = np.array([499_999_999_999.873, 100e9 + 0.123456, 123_456_789.987654321])
    got = probe(s, freqs)
    qe = exact_resolution(q)
    noise = np.sqrt(s.n) / s.exposure_s
    for f, g in zip(freqs, got):
        ref = _reference_probe(ticks.tolist(), f, qe, float(n_exp * qe))
        assert abs(g - ref) < 1e-12 * noise


def test_float64_seconds_would_fail_where_words_succeed():
    """Sanity check that the test above is sensitive: the naive float64 phase is wrong."""
    q = 1e-12
    f = 499_999_999_999.873
    rng = np.random.default_rng(5)
    worst = 0.0
    for n in rng.integers(3 * 10**15, 36 * 10**14, 50).tolist():
        exact = float((Fraction(f) * exact_resolution(q) * n) % 1)
        naive = (f * (n * q)) % 1.0
        d = abs(exact - naive)
        worst = max(worst, min(d, 1 - d))
    assert worst > 0.05


def test_resolution_is_read_as_its_decimal():
    assert exact_resolution(4e-12) == Fraction(4, 10**12)
    assert exact_resolution("1e-12") == Fraction(1, 10**12)
