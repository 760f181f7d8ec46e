"""Photon sources: reproducible, chunking-independent, with the right statistics."""

from __future__ import annotations

import numpy as np
import pytest

from fluxprobe.drivers import ArraySource, PhotonSource, PoissonSource
from fluxprobe.errors import InputError


def test_poisson_is_independent_of_query_chunking() -> None:
    src = PoissonSource(2e6, 4e-12, seed=11)
    whole, _ = src.photons(0, 10**11)
    edges = np.unique(np.r_[0, np.random.default_rng(0).integers(0, 10**11, 40), 10**11])
    parts = [
        PoissonSource(2e6, 4e-12, seed=11).photons(int(a), int(b))[0]
        for a, b in zip(edges[:-1], edges[1:], strict=True)
    ]
    assert np.array_equal(np.concatenate(parts), whole)
    assert np.all(np.diff(whole) >= 0) and whole.dtype == np.int64


def test_poisson_rate_and_seed() -> None:
    rate, dur_s, res = 1e6, 0.5, 4e-12
    ticks, chans = PoissonSource(rate, res, seed=5).photons(0, round(dur_s / res))
    mean = rate * dur_s
    # Poisson count: |N - mean| < 5 sigma fails with probability < 6e-7
    assert abs(ticks.size - mean) < 5 * np.sqrt(mean)
    assert np.all(chans == 1)
    other, _ = PoissonSource(rate, res, seed=6).photons(0, round(dur_s / res))
    assert not np.array_equal(ticks[:100], other[:100])
    # inter-arrival times are exponential: mean gap = 1/rate within 5 standard errors
    gaps_s = np.diff(ticks) * res
    assert abs(gaps_s.mean() - 1 / rate) < 5 * (1 / rate) / np.sqrt(gaps_s.size)


def test_zero_rate_and_empty_intervals() -> None:
    src = PoissonSource(0.0)
    assert src.photons(0, 10**12)[0].size == 0
    assert PoissonSource(1e6).photons(100, 100)[0].size == 0


def test_array_source_replays_slices() -> None:
    src = ArraySource(np.array([1, 5, 5, 9, 20]), np.array([0, 1, 1, 0, 1]), resolution_s=1e-12)
    t, c = src.photons(5, 20)
    assert t.tolist() == [5, 5, 9] and c.tolist() == [1, 1, 0]
    assert isinstance(src, PhotonSource) and src.set_position(1.0, 2.0) is None


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: PoissonSource(-1.0), "rate_cps"),
        (lambda: PoissonSource(1.0, resolution_s=0.0), "resolution_s"),
        (lambda: ArraySource(np.array([3, 1])), "sorted"),
        (lambda: ArraySource(np.array([1.5])), "integer"),
        (lambda: ArraySource(np.array([1, 2]), np.array([1])), "channels for 2 ticks"),
    ],
)
def test_bad_source_arguments(make, match) -> None:
    with pytest.raises(InputError, match=match):
        make()
