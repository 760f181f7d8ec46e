"""The continuum near DC (:mod:`probing.lowband`): the facts its docstring rests on.

Exact statements, checked on streams with real intensity jumps: the Fejér-weighted full
Fourier series of a photon stream is non-negative (the Fejér kernel is), where the plain
partial sum is not; the stepped-phasor grid probe agrees with the exact direct probe.
"""

import numpy as np

from fluxprobe.probing.direct import probe
from fluxprobe.probing.lowband import fejer_weights, grid_probe, local_level
from fluxprobe.probing.plan import BandSpec
from fluxprobe.probing.stream import Stream


def _jumpy_stream(seed=0, w_ticks=10**9, res="1e-8"):
    """Photons at 2000/s that stop for 0.2 s halfway (W = 10 s): a jump to zero flux."""
    rng = np.random.default_rng(seed)
    t = np.sort(rng.integers(0, w_ticks, 20_000))
    gap = (t > 0.4 * w_ticks) & (t < 0.42 * w_ticks)
    return Stream(t[~gap], res, float(w_ticks) * 1e-8)


def test_grid_probe_matches_the_exact_probe():
    s = _jumpy_stream()
    x = np.arange(1, 400).astype(np.float64)
    a = grid_probe(s.ticks, s.exposure_ticks, x, s.exposure_s)
    b = probe(s, x / s.exposure_s)
    noise = np.sqrt(s.n) / s.exposure_s
    assert np.max(np.abs(a - b)) < 1e-9 * noise


def test_fejer_weighted_full_series_is_non_negative_where_the_plain_sum_is_not():
    s = _jumpy_stream()
    w, fmax = s.exposure_s, 40.0
    x = np.arange(1, int(fmax * w) + 1).astype(np.float64)
    p = grid_probe(s.ticks, s.exposure_ticks, x, w)
    f = x / w
    wt = fejer_weights(f, BandSpec(0.0, fmax), w)
    assert wt[0] < 1 and wt[-1] > 0 and np.all(np.diff(wt) < 0)
    t = np.linspace(0.0, w, 40_001)
    basis = np.exp(2j * np.pi * np.outer(t, f))
    dc = s.n / w
    fejer = dc + 2 * np.real(basis @ (wt * p))
    plain = dc + 2 * np.real(basis @ p)
    assert fejer.min() > -1e-9 * dc
    assert plain.min() < -0.05 * dc  # Gibbs ringing at the jump
    # away from DC no weights
    assert np.all(fejer_weights(f, BandSpec(1e3, 2e3), w) == 1.0)


def test_local_level_is_the_mean_power_of_a_flat_continuum():
    rng = np.random.default_rng(1)
    level = 7.0  # continuum power 7× the white-noise variance
    z = (rng.normal(size=4001) + 1j * rng.normal(size=4001)) * np.sqrt(level / 2)
    assert abs(local_level(z, 1.0) - level) < 0.1 * level  # ≈ 4 standard errors
    assert local_level(z[:5], 1.0) == 1.0
