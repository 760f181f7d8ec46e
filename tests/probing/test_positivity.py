"""The low band's flux stays non-negative: the thresholded continuum blended toward the
photons' Fejér KDE (:func:`probing.lowband.positive_blend`).

Ground truth is the simulator's analytic flux (the telegraph source's exact window
coefficients).  Every scene has a fixed seed, so each test is deterministic; the bound
itself does not depend on the seed (the KDE is non-negative by construction and λ is
chosen in closed form), so a different seed fails only through the grid sampling of the
minimum (sixteen points per resolution W/K: far below the 0.1·dc margin).
"""

from __future__ import annotations

import numpy as np
import pytest

from fluxprobe.probing.components import extract_components
from fluxprobe.probing.flux import FluxFunction
from fluxprobe.probing.lowband import positive_blend
from fluxprobe.probing.metrics import band_rmse
from fluxprobe.probing.plan import BandSpec
from fluxprobe.probing.scan import fluxrec
from fluxprobe.probing.simulate import scene_from_dict, simulate
from fluxprobe.probing.simulate.fluctuating import window_transform

SHARP_TELEGRAPH = {
    "exposure_s": 10.0,
    "seed": 1,
    "sources": [
        {
            "type": "telegraph",
            "on_cps": 9000,
            "off_cps": 100,
            "mean_on_s": 0.3,
            "mean_off_s": 0.2,
            "seed": 3,
        }
    ],
}


def test_sharp_telegraph_low_band_stays_above_zero_and_is_not_worse():
    """A blinking emitter that drops to 1 % of its on-rate, probed in 0–200 Hz: the
    thresholded continuum rang to −0.29·dc (measured); blended, the minimum is ≥ −0.1·dc
    and the RMSE against the truth's window coefficients is not worse than the
    thresholded sum's by more than 5 % (measured: 1095 → 863 photons/s, better)."""
    scene = scene_from_dict(SHARP_TELEGRAPH)
    st = simulate(scene)
    w, fmax = st.exposure_s, 200.0
    dc = st.n / w
    f = np.arange(1, int(fmax * w) + 300) / w
    truth = window_transform(scene.built_sources()[0], f, w) * (f <= fmax)
    res = fluxrec(st, [BandSpec(0.0, fmax)])
    before = [c for s in res.scans for c in extract_components(s).components]
    thr = FluxFunction.from_lines(dc, [(c.frequency, c.amplitude, c.phase) for c in before])
    ours = res.flux_function()
    t = np.linspace(0.0, w, 40_001)
    y = ours.evaluate(t)
    assert thr.evaluate(t).min() < -0.2 * dc  # the case this guards: ringing before
    assert y.min() >= -0.1 * dc, f"low band swings to {y.min() / dc:.3f}·dc"
    assert np.mean(y[:-1]) == pytest.approx(dc, rel=1e-3)
    e_thr, e_ours = band_rmse(thr, truth, f, w), band_rmse(ours, truth, f, w)
    assert e_ours <= 1.05 * e_thr, f"RMSE {e_ours:.1f} vs thresholded {e_thr:.1f}"
    pos = res.engine["positivity"][0]
    assert 0.0 < pos["lam"] <= 1.0 and pos["min_after"] >= -1e-9


def _ticks(rng, n, period_ticks, exposure_ticks):
    """Photons of a flux that is zero half of each period (ticks, sorted)."""
    u = rng.random(n)
    k = rng.integers(0, exposure_ticks // period_ticks, n)
    return np.sort((k * period_ticks + u * period_ticks / 2).astype(np.int64))


def test_blend_of_ringing_coefficients_is_non_negative_with_mean_dc():
    """Exact arithmetic: a square-wave flux (off half the time) whose thresholded
    continuum keeps only its odd harmonics 1 and 3 at twice their size (a sum that dips
    to about −1·dc): the blend is ≥ 0 at every grid point and its mean is N/W."""
    rng = np.random.default_rng(7)
    exposure, period = 1_000_000, 50_000  # 20 periods in the window
    ticks = _ticks(rng, 20_000, period, exposure)
    w = 1.0
    dc = ticks.size / w
    m = np.array([20, 60])
    c = np.array([2.0 * dc / np.pi * -1j, 2.0 * dc / (3 * np.pi) * -1j]) * 2.0
    b = positive_blend(ticks, exposure, w, m, c, np.zeros(0), np.zeros(0, complex))
    assert b.min_before < -0.5
    assert b.min_after >= -1e-12
    assert 0.0 < b.lam <= 1.0
    u = np.arange(4096) / 4096
    y = dc + 2.0 * np.real(np.exp(2j * np.pi * np.outer(u, b.m)) @ b.coefficient)
    assert y.min() >= -1e-9 * dc
    assert np.mean(y) == pytest.approx(dc, rel=1e-12)


def test_blend_leaves_a_non_negative_sum_alone():
    rng = np.random.default_rng(8)
    ticks = _ticks(rng, 20_000, 50_000, 1_000_000)
    dc = float(ticks.size)
    m = np.array([20])
    c = np.array([0.3 * dc + 0j])
    b = positive_blend(ticks, 1_000_000, 1.0, m, c, np.zeros(0), np.zeros(0, complex))
    assert b.lam == 0.0
    assert np.array_equal(b.m, m) and np.array_equal(b.coefficient, c)
