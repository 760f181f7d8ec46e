"""Baselines (histogramming, timestamp binning, oracle probing) and metrics (issue 4 item 4),
against exact rational arithmetic on hand-made streams."""

import math
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fluxprobe.errors import InputError
from fluxprobe.probing.direct import probe_oracle
from fluxprobe.probing.flux import FluxFunction
from fluxprobe.probing.phase import floor_ratio, mod_ratio
from fluxprobe.probing.stream import Stream
from fluxprobe.research.baselines import (
    bin_timestamps,
    histogram_flux,
    oracle_flux,
)
from fluxprobe.research.metrics import (
    PSNR_CAP_DB,
    bin_centres,
    flux_rmse,
    peak_position,
    psnr,
    pulse_fwhm,
    rescale,
    rmse,
)

Q = 4e-12
QF = Fraction(4, 10**12)


# ----------------------------------------------------------------------------- exact helpers
@settings(max_examples=200, deadline=None)
@given(
    n=st.lists(st.integers(0, 2**62), min_size=1, max_size=20),
    num=st.integers(1, 10**12),
    den=st.integers(1, 10**12),
)
def test_floor_and_mod_ratio_are_exact(n, num, den):
    arr = np.array(n, dtype=np.int64)
    ref = [(v * num) // den for v in n]
    if max(ref) >= 2**63:
        with pytest.raises(InputError):
            floor_ratio(arr, num, den)
    else:
        assert floor_ratio(arr, num, den).tolist() == ref
    assert mod_ratio(arr, num, den).tolist() == [(v * num) % den for v in n]


# ----------------------------------------------------------------------------- histogram
def test_histogram_with_whole_tick_period_and_bins():
    # 20 MHz sync on 4 ps ticks: 12500 ticks per period, 4 ps bins = one tick each
    p = 12_500
    ticks = np.array([0, 1, p, p + 1, 2 * p + 12_499, 7 * p + 3, 7 * p + 3 + 1])
    n_w = 10 * p
    s = Stream(ticks, Q, n_w * Q)
    h = histogram_flux(s, 20e6, bin_s=4e-12)
    assert h.n_bins == 12_500 and h.n_periods == pytest.approx(10.0, rel=1e-15)
    expect = np.zeros(12_500, int)
    for t in ticks:
        expect[t % p] += 1
    np.testing.assert_array_equal(h.counts, expect)
    # (bin × f_sync × t_exp)^-1 per photon
    scale = 1.0 / (4e-12 * 20e6 * s.exposure_s)
    np.testing.assert_allclose(h.rates, expect * scale, rtol=1e-14)
    assert h.rates[0] == pytest.approx(2 * scale)
    np.testing.assert_allclose(h.centres()[:3], [2e-12, 6e-12, 10e-12], rtol=1e-12)


def test_histogram_bins_on_exact_edges_and_partial_last_bin():
    # 3 MHz sync: the period is 83333.33… ticks, not a whole number; 1 ns bins: the period
    # holds 333 whole bins and a third
    rng = np.random.default_rng(4)
    ticks = np.sort(
        np.concatenate(
            [
                rng.integers(0, 10**15, 500),
                # ticks whose relative time is exactly on a bin edge: k ns after a sync edge that
                # falls on a tick (every 3rd period starts on a whole tick: 3·83333.33 = 250000)
                np.array([250_000 * 7 + 250 * 17, 250_000 * 9 + 250 * 333, 250_000 * 4]),
            ]
        )
    ).astype(np.int64)
    s = Stream(ticks, Q, (10**15 + 1) * Q)
    h = histogram_flux(s, 3e6, bin_s=1e-9)
    assert h.n_bins == 334
    assert h.widths_s[-1] == pytest.approx(1e-9 / 3, rel=1e-12)
    f = Fraction(3_000_000)
    b = Fraction(1, 10**9)
    expect = np.zeros(334, int)
    for t in ticks.tolist():
        rel = (t * QF * f) % 1 / f  # seconds after the last sync edge, exact
        expect[int(rel // b)] += 1
    np.testing.assert_array_equal(h.counts, expect)
    assert h.counts[17] >= 1 and h.counts[333] >= 1 and h.counts[0] >= 1


def test_histogram_exact_with_huge_rational_parameters():
    """Numerators beyond int64 products take the Python-integer path."""
    res = Fraction(1, 3 * 10**12)  # a 1/3 ps tick
    ticks = np.array([5, 10**14 + 7, 10**14 + 12_345, 3 * 10**15 + 11], dtype=np.int64)
    s = Stream(ticks, res, float((4 * 10**15) * res))
    h = histogram_flux(s, 12_345_678.9, bin_s=3.3e-12)
    f = Fraction("12345678.9")
    b = Fraction("3.3e-12")
    idx = [int((t * res * f) % 1 / f // b) for t in ticks.tolist()]
    assert len(set(idx)) > 2
    np.testing.assert_array_equal(h.counts, np.bincount(idx, minlength=h.n_bins))


def test_histogram_input_errors():
    s = Stream(np.array([1, 2]), Q, 1e-6)
    with pytest.raises(InputError):
        histogram_flux(s, -1.0)
    with pytest.raises(InputError):
        histogram_flux(s, 20e6, bin_s=1e-6)
    with pytest.raises(InputError):
        histogram_flux(s, 20e6, sync_offset_ticks=5)


# ----------------------------------------------------------------------------- binning
def test_timestamp_binning_with_non_integer_slots():
    # 36.17 ns slots on 4 ps ticks: 9042.5 ticks per slot
    ticks = np.array([0, 9042, 9043, 18_084, 18_085, 18_086, 90_425 * 3 - 1])
    s = Stream(ticks, Q, 300_000 * Q)
    b = bin_timestamps(s, 36.17e-9)
    slot = Fraction("36.17e-9")
    expect_idx = [int(t * QF // slot) for t in ticks.tolist()]
    assert expect_idx == [0, 0, 1, 1, 2, 2, 29]
    expect = np.bincount(expect_idx, minlength=b.counts.size)
    np.testing.assert_array_equal(b.counts, expect)
    assert b.counts.size == math.ceil(300_000 * QF / slot)
    np.testing.assert_array_equal(b.indicator, (expect > 0).astype(np.uint8))
    np.testing.assert_allclose(b.rates, expect / 36.17e-9)
    b2 = bin_timestamps(s, 36.17e-9, n_slots=2, start_tick=9043)
    # relative ticks 0, 9041, 9042 | 9043 (a slot is 9042.5 ticks)
    np.testing.assert_array_equal(b2.counts, [3, 1])
    with pytest.raises(InputError):
        bin_timestamps(s, 0.0)


# ----------------------------------------------------------------------------- oracle
def test_oracle_flux_is_probing_at_the_given_frequencies():
    rng = np.random.default_rng(1)
    ticks = np.sort(rng.integers(0, 10**9, 300))
    s = Stream(ticks, Q, 10**9 * Q)
    f = np.array([0.0, 1e6, 2.5e6, 7.77e7])
    o = oracle_flux(s, f)
    ref = probe_oracle(s, f[1:])
    assert o.dc == s.n / s.exposure_s
    np.testing.assert_array_equal(o.frequencies, f[1:])
    np.testing.assert_allclose(o.amplitudes, ref.amplitudes, rtol=1e-15)
    np.testing.assert_allclose(o.phases, ref.phases, rtol=1e-15)
    assert oracle_flux(s, [0.0]).n_components == 0


# ----------------------------------------------------------------------------- metrics
def test_rmse_and_flux_rmse():
    assert rmse([1.0, 2.0, 3.0], [1.0, 2.0, 5.0]) == pytest.approx(math.sqrt(4 / 3))
    ff = FluxFunction(10.0, [1.0], [2.0], [0.0])
    t = np.linspace(0, 1, 1001)[:-1]
    # estimate dc only: RMSE is the RMS of the cosine, 2/√2
    assert flux_rmse(FluxFunction(10.0, [], [], []), ff, t) == pytest.approx(math.sqrt(2))
    assert flux_rmse(ff.evaluate(t), ff.evaluate, t) == 0.0
    with pytest.raises(InputError):
        rmse([1.0], [1.0, 2.0])


def test_bin_centres():
    c = bin_centres(50e-9, 4e-12)
    assert c.size == 12_500
    assert c[0] == pytest.approx(2e-12) and c[-1] == pytest.approx(50e-9 - 2e-12)
    c = bin_centres(10.0, 3.0)
    np.testing.assert_allclose(c, [1.5, 4.5, 7.5, 9.5])


def test_psnr_known_values():
    truth = np.zeros((2, 4, 4))
    truth[0, 0, 0] = 255.0
    est = truth.copy()
    assert psnr(est, truth) == PSNR_CAP_DB
    est[1, 2, 3] = 25.5  # one pixel off by 25.5 of 32
    mse = 25.5**2 / 32
    assert psnr(est, truth) == pytest.approx(10 * math.log10(255**2 / mse))
    # rescaling: a video scaled and offset has the same PSNR
    assert psnr(3 * est + 7, truth) == pytest.approx(psnr(est, truth))
    np.testing.assert_array_equal(rescale(np.full(3, 2.0)), np.zeros(3))


def test_peak_and_fwhm_sub_sample():
    t = np.arange(0, 100.0, 1.0)
    # a sampled parabola: the vertex is recovered exactly between samples
    y = 10 - (t - 41.3) ** 2
    assert peak_position(t, y) == pytest.approx(41.3, abs=1e-12)
    # a triangle is piecewise linear: interpolated crossings are exact
    # (peak on a sample, half-maximum crossings at 50 ± 3.65, between samples)
    tri = np.maximum(0.0, 1 - np.abs(t - 50.0) / 7.3)
    assert pulse_fwhm(t, tri) == pytest.approx(7.3, abs=1e-12)
    # a finely sampled Gaussian: FWHM = 2√(2 ln 2)·σ
    tt = np.linspace(-1e-9, 1e-9, 20_001)
    sig = 34e-12
    g = np.exp(-0.5 * ((tt - 1.7e-12) / sig) ** 2)
    assert pulse_fwhm(tt, g) == pytest.approx(2 * math.sqrt(2 * math.log(2)) * sig, rel=1e-6)
    assert peak_position(tt, g) == pytest.approx(1.7e-12, abs=1e-15)
    # with a baseline offset
    assert pulse_fwhm(t, tri + 3.0, baseline=None) == pytest.approx(7.3, abs=1e-12)
    with pytest.raises(InputError):
        pulse_fwhm(t, np.ones_like(t))
    with pytest.raises(InputError):
        pulse_fwhm(t, t)  # monotone: no crossing right of the maximum
