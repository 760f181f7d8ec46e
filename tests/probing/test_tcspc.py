"""TCSPC folding (probing.tcspc) against exact Fraction arithmetic and a simulated pulse.

Ground truth: ``⌊((τ − s_prev)·Q mod P)·B/P⌋`` evaluated with Python Fractions, one photon
at a time; and for the pulse, the analytic pulse position ``delay mod P``.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fluxprobe.errors import InputError
from fluxprobe.probing.tcspc import tcspc_histogram

Q = Fraction(4, 10**12)


def _reference(ticks, sync, q, p, n_bins):
    counts = [0] * n_bins
    for t in ticks:
        prev = [s for s in sync if s <= t]
        if not prev:
            continue
        u = ((t - prev[-1]) * q) % p
        counts[int(u * n_bins / p)] += 1
    return counts


@settings(max_examples=60, deadline=None)
@given(
    ticks=st.lists(st.integers(0, 10**9), min_size=0, max_size=60),
    sync=st.lists(st.integers(0, 10**9), min_size=1, max_size=8),
    period_ps=st.sampled_from(["50000", "12345.6", "1000", "7"]),
    n_bins=st.integers(1, 300),
)
def test_matches_exact_fractions(ticks, sync, period_ps, n_bins):
    ticks, sync = sorted(ticks), sorted(sync)
    p = Fraction(period_ps) * Fraction(1, 10**12)
    h = tcspc_histogram(ticks, sync, Q, p, n_bins)
    assert h.counts.tolist() == _reference(ticks, sync, Q, p, n_bins)
    assert h.n_photons + h.n_before_sync == len(ticks)


def test_bin_edges_are_exact():
    # 50 ns = 12500 ticks, 250 bins of 50 ticks: a photon 50 ticks after the edge is bin 1
    sync = np.array([1000, 1000 + 2000 * 12500])
    t = np.array([1000 + 49, 1000 + 50, 1000 + 12500 * 7 + 50, 1000 + 2000 * 12500 + 12499])
    h = tcspc_histogram(t, sync, 4e-12, 5e-8, 250)
    assert h.counts[0] == 1 and h.counts[1] == 2 and h.counts[249] == 1
    assert h.periods_per_sync == 2000.0 and h.bin_s == pytest.approx(2e-10)


def test_divided_sync_finds_the_pulse():
    """Photons of a 20 MHz pulse train delayed by 7.3 ns, 0.1 ns rms, sync divided by 2000."""
    rng = np.random.default_rng(7)
    period_ticks = 12500
    origin = 3_217_001  # the sync is not at tick 0
    pulses = rng.integers(0, 200_000, 20_000)
    jitter = rng.normal(0, 25, pulses.size)  # 25 ticks = 100 ps
    t = np.sort(origin + pulses * period_ticks + np.round(1825 + jitter).astype(np.int64))
    sync = origin + np.arange(0, 200_000, 2000) * period_ticks
    h = tcspc_histogram(t, sync, 4e-12, 5e-8, 500)  # 100 ps bins
    peak_s = (np.argmax(h.counts) + 0.5) * h.bin_s
    assert abs(peak_s - 7.3e-9) <= 1.5 * h.bin_s
    assert h.n_photons == t.size and h.periods_per_sync == 2000.0


def test_bad_input_names_the_problem():
    with pytest.raises(InputError, match="no sync edges"):
        tcspc_histogram([1, 2], [], 4e-12, 5e-8, 10)
    with pytest.raises(InputError, match="bins"):
        tcspc_histogram([1, 2], [0], 4e-12, 5e-8, 0)
    with pytest.raises(InputError, match="laser period"):
        tcspc_histogram([1, 2], [0], 4e-12, -1.0, 10)
