"""Comb prober: all harmonics k·f0 + b0 + ε at once, against the exact direct sum."""

import numpy as np
import pytest

from fluxprobe.errors import InputError
from fluxprobe.probing.comb import chebyshev_terms, comb_coefficients
from fluxprobe.probing.direct import probe_words
from fluxprobe.probing.phase import cycles_words
from fluxprobe.probing.stream import Stream


def _exact(s, f):
    hi, lo = cycles_words(np.asarray(f, float), s.resolution)
    return probe_words(s.ticks, hi, lo, s.exposure_s)


def test_chebyshev_terms_bound_the_bessel_tail():
    from scipy.special import jv

    for a in (0.5, 6.0, 15.7, 60.0):
        big_l = chebyshev_terms(a, 1e-13)
        tail = 2 * sum(abs(jv(l, a)) for l in range(big_l, big_l + 80))
        assert tail < 1e-13
        assert big_l < 2 * a + 30  # the bound is loose (~2× at large a), never short


@pytest.mark.parametrize("b0", [0.0, -2 * 85_100.3, 58.7])
def test_comb_matches_direct_sum_at_random_harmonics_and_offsets(b0):
    rng = np.random.default_rng(7)
    q, w = 4e-12, 2.0
    s = Stream(np.sort(rng.integers(0, int(w / q), 20_000)), q, w)
    f0 = 10_000_013.0
    cc = comb_coefficients(s, f0, k_lo=3, k_hi=1700, d_hz=2.5, b0_hz=b0)
    k = rng.integers(3, 1701, 64)
    e = rng.uniform(-2.5, 2.5, 64)
    f = k * f0 + b0 + e
    noise = np.sqrt(s.n) / w
    err = np.abs(cc.probe(f) - _exact(s, f)) / noise
    assert err.max() < 1e-9
    # outside the comb's range the exact sum is used
    far = np.array([f0 * 2000.5, 123.0])
    assert np.allclose(cc.probe(far), _exact(s, far), rtol=0, atol=1e-12 * noise)
    with pytest.raises(InputError):
        cc.evaluate(np.array([1]), np.array([0.0]))


def test_comb_hour_at_1ps_near_100ghz():
    # extreme ticks: an hour at 1 ps, harmonics of 1 GHz near 100 GHz
    rng = np.random.default_rng(3)
    q, w = 1e-12, 3600.0
    n_w = 3_600_000_000_000_000
    s = Stream(np.sort(rng.integers(0, n_w, 3000)), q, w)
    f0 = 1_000_000_007.25
    cc = comb_coefficients(s, f0, k_lo=95, k_hi=105, d_hz=2e-3)
    k = rng.integers(95, 106, 16)
    e = rng.uniform(-2e-3, 2e-3, 16)
    f = k * f0 + e
    noise = np.sqrt(s.n) / w
    assert (np.abs(cc.probe(f) - _exact(s, f)) / noise).max() < 1e-9
