"""Batched exact re-probing (probing/reprobe.py) against the exact direct sum.

Ground truth: :func:`probing.direct.probe_words` at the same float64 frequencies (phases
from 128-bit words, tested against Python integers in test_phase.py).  The bound is the
stated one, 10⁻¹⁰ of M/W for every value (the engine's own estimate is ~5·10⁻¹²); the
streams and frequencies are fixed-seed, so the tests are deterministic.
"""

import numpy as np
import pytest

from fluxprobe.probing.components import extract_components
from fluxprobe.probing.direct import probe_words
from fluxprobe.probing.phase import cycles_words
from fluxprobe.probing.plan import BandSpec
from fluxprobe.probing.reprobe import plan_groups, probe_many, taylor_terms
from fluxprobe.probing.scan import fluxrec
from fluxprobe.probing.simulate import scene_from_dict, simulate
from fluxprobe.probing.stream import Stream

Q = 4e-12
W = 0.05
M = 20_000


@pytest.fixture(scope="module")
def stream():
    rng = np.random.default_rng(7)
    ticks = np.sort(rng.integers(0, round(W / Q), M))
    return Stream(ticks, Q, exposure_s=W)


def _exact(st, f):
    hi, lo = cycles_words(f, st.resolution)
    return probe_words(st.ticks, hi, lo, st.exposure_s)


def _kinds(f, w):
    return sorted({g.kind for g in plan_groups(np.unique(f), w)})


def test_taylor_terms_bound_the_tail():
    for a in (1e-6, 0.1, 1.0, np.pi / 2):
        n = taylor_terms(a, 1e-13)
        tail = sum(a**l / np.prod(np.arange(1, l + 1, dtype=float)) for l in range(n, n + 40))
        assert tail < 1e-13
        if n > 1:  # and L − 1 terms would not do
            shorter = sum(
                a**l / np.prod(np.arange(1, l + 1, dtype=float)) for l in range(n - 1, n + 40)
            )
            assert shorter >= 1e-13 * (1 - a / n) * 0.999


def test_random_frequencies_match_the_direct_sum(stream):
    rng = np.random.default_rng(1)
    f = rng.uniform(0.0, 1.0 / (2 * Q), 40)
    p = probe_many(stream, f)
    assert np.max(np.abs(p - _exact(stream, f))) <= 1e-10 * M / W


def test_combs_and_clusters_match_the_direct_sum(stream):
    """A laser comb (fitted offsets up to the 0.5/W limit, one beyond it), a comb of
    sidebands k·f₀ + b₀, a cluster's 1/W grid at 97 GHz, a cluster of close lines, stray
    lines; shuffled, with repeats."""
    rng = np.random.default_rng(2)
    f0 = 10_000_013.0
    comb = f0 * np.arange(1, 400) + rng.uniform(-0.5, 0.5, 399) / W
    comb[17] = 18 * f0 + 0.9 / W  # too far from its harmonic: another group handles it
    side = 40e6 * np.arange(3, 60) + 1234.5 + rng.uniform(-0.2, 0.2, 57) / W
    grid = 97e9 + 0.37 / W + np.arange(-30, 31) / W
    close = 5.5e9 + rng.uniform(0, 40, 7) / W
    stray = rng.uniform(0, 1.2e11, 9)
    f = np.concatenate([comb, side, grid, close, stray, comb[:5]])
    rng.shuffle(f)
    assert _kinds(f, W) == ["cluster", "comb", "direct"]
    p = probe_many(stream, f)
    err = np.abs(p - _exact(stream, f))
    assert np.max(err) <= 1e-10 * M / W
    # repeats get the same value, in the caller's order
    i, j = np.flatnonzero(f == comb[0])[:2]
    assert p[i] == p[j]


def test_no_frequencies(stream):
    assert probe_many(stream, []).shape == (0,)


PULSES = {
    "exposure_s": 0.005,
    "seed": 4,
    "sources": [
        {"type": "pulse_train", "repetition_hz": 20_000_017.0, "fwhm_s": 1e-10, "mean_cps": 4e6},
        {
            "type": "sinusoids",
            "dc_cps": 5e4,
            "tones": [{"frequency_hz": 3.3e8, "amplitude_cps": 5e4, "phase_rad": 0.3}],
        },
    ],
}
LASER = {
    "exposure_s": 2.0,
    "seed": 1,
    "sources": [
        {
            "type": "wandering",
            "depth": 0.3,
            "fmax_hz": 10,
            "knots": 400,
            "seed": 5,
            "source": {
                "type": "pulse_train",
                "repetition_hz": 1e6,
                "fwhm_s": 1e-10,
                "mean_cps": 20000,
                "delay_s": 3.3e-7,
            },
        }
    ],
}


@pytest.mark.parametrize(
    ("scene", "specs"),
    [
        (PULSES, [BandSpec(4e4, 1.5e9)]),  # ~75 laser lines: the comb path
        (LASER, [BandSpec(1e6 - 50, 1e6 + 50)]),  # a wandering laser: cluster grids
    ],
)
def test_components_are_unchanged_by_the_batched_reprobe(scene, specs):
    """The fit with the batched engine (default) against the fit whose re-probes are exact
    direct sums: the same components, of the same kinds, at the same frequencies (the line
    frequencies come from the fit, not from the re-probe), coefficients to round-off
    (≤ 10⁻⁹·dc)."""
    st = simulate(scene_from_dict(scene))
    res = fluxrec(st, specs)
    n_lines = n_cont = 0
    for sc in res.scans:
        win = sc.band.window
        fast = extract_components(sc).components
        calls = []

        def exact(f, win=win, calls=calls):
            calls.append(np.size(f))
            return _exact(win, f)

        slow = extract_components(sc, reprobe=exact).components
        # batched: one call for every 1/W grid of the band, one for all its lines
        assert len(calls) <= 2
        assert [(c.kind, c.frequency) for c in fast] == [(c.kind, c.frequency) for c in slow]
        dc = win.n / win.exposure_s
        for a, b in zip(fast, slow):
            assert abs(a.coefficient - b.coefficient) <= 1e-9 * dc
        lines = [c.frequency for c in fast if c.kind == "line"]
        n_lines += len(lines)
        if scene is PULSES:
            assert "comb" in _kinds(np.array(lines), win.exposure_s)
        n_cont += sum(c.kind == "continuum" for c in fast)
    # the cases exercise what they are for
    assert n_lines >= (50 if scene is PULSES else 1)
    assert scene is PULSES or n_cont >= 10


def test_a_comb_wider_than_one_transform_is_cut_into_runs(stream):
    """Harmonics of 40/W spread over 2·10⁶ harmonic indices: runs of ≤ 2^18 modes."""
    rng = np.random.default_rng(3)
    f0 = 40.0 / W
    k = np.concatenate([np.arange(10, 40), np.arange(1_000_000, 1_000_030), [600_000]])
    f = k * f0 + rng.uniform(-0.3, 0.3, k.size) / W
    groups = plan_groups(np.sort(f), W)
    combs = [g for g in groups if g.kind == "comb"]
    assert len(combs) == 2 and all(np.ptp(g.harmonics) < 1 << 18 for g in combs)
    assert np.max(np.abs(probe_many(stream, f) - _exact(stream, f))) <= 1e-10 * M / W


def test_a_dense_grid_is_one_cluster_not_a_comb(stream):
    """600 points 0.999/W apart and 30 lines spread over 4000/W: two type-3 clusters (a
    dense grid has a point near every harmonic of any spacing; it must not seed a comb)."""
    rng = np.random.default_rng(4)
    f = np.concatenate([6e10 + rng.uniform(0, 4000, 30) / W, 1e9 + np.arange(600) * 0.999 / W])
    assert [(g.kind, g.members.size) for g in plan_groups(np.sort(f), W)] == [
        ("cluster", 600),
        ("cluster", 30),
    ]
    assert np.max(np.abs(probe_many(stream, f) - _exact(stream, f))) <= 1e-10 * M / W
