"""Windowed bands with few photons per window (probing.plan.sparse_window_error).

On a real file (picoharp300_single_emitter_trace1.pt3, 898 photons/s) the band
``1000:1e6@0.01`` reported a line at 4.4·dc: its leading 10 ms held 38 photons, its CFAR
threshold as an amplitude was 1.01·dc of the window, and the energy of the line (20.6)
was just over the threshold (19.4): one false alarm, as α = 1/#freqs allows per band, at an
amplitude no flux of the file's dc can have.  Ground truth here: exact arithmetic (the
χ²₂ tail and the threshold formula) and the simulator's analytic flux.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fluxprobe.errors import PlanError
from fluxprobe.probing.cfar import energy_threshold, min_window_photons
from fluxprobe.probing.pipeline import ProbeRequest, run_probe
from fluxprobe.probing.plan import sparse_window_error
from fluxprobe.probing.simulate import scene_from_dict, simulate
from fluxprobe.probing.stream import Stream

Q = 4e-12


def _energies(rng, mean_photons: float, n_streams: int, n_freqs: int) -> np.ndarray:
    """Normalised energies ``2|Σ e^{-2πi m t/W}|²/N`` of Poisson streams on [0, W) at the
    1/W grid points m = 1..n_freqs (uncorrelated under the null, Proposition 4)."""
    m = np.arange(1, n_freqs + 1)
    out = []
    for _ in range(n_streams):
        n = rng.poisson(mean_photons)
        if n == 0:
            continue
        x = rng.random(n)  # t/W
        s = np.exp(-2j * np.pi * np.outer(m, x)).sum(axis=1)
        out.append(2.0 * np.abs(s) ** 2 / n)
    return np.concatenate(out)


@pytest.mark.parametrize("mean_photons", [10.0, 40.0, 400.0])
def test_false_alarm_rate_with_few_photons_is_at_most_alpha(mean_photons):
    """The χ²₂ threshold of Eq. 56 is not too low for ~10 photons per window: the energy of
    N uniform photons is bounded by 2N and lighter-tailed than χ²₂, so the false-alarm rate
    stays ≤ α; with 400 photons it is α.  α = 0.01, 4000 streams × 50 grid points =
    2·10⁵ trials (mean count 2000): the test fails if the rate exceeds α by 4 binomial σ
    (≈ 3·10⁻⁵, one-sided; the grid points of one stream are uncorrelated, not independent,
    which the 4σ margin covers) or, at 400 photons, falls 4σ below it."""
    alpha = 0.01
    rng = np.random.default_rng(int(mean_photons) + 11)
    e = _energies(rng, mean_photons, 4000, 50)
    rate = float(np.mean(e >= energy_threshold(alpha)))
    sigma = math.sqrt(alpha * (1 - alpha) / e.size)
    assert rate <= alpha + 4 * sigma, f"false-alarm rate {rate:.4g} > α = {alpha}"
    if mean_photons >= 400:
        assert rate >= alpha - 4 * sigma, f"false-alarm rate {rate:.4g} ≪ α = {alpha}"


def test_threshold_is_the_dc_at_minus_four_ln_alpha_photons():
    """Exact arithmetic: 2·√(−ln α·N)/W = N/W at N = −4 ln α."""
    alpha = 1.0 / 16591
    n = min_window_photons(alpha)
    assert n == pytest.approx(-4.0 * math.log(alpha), rel=1e-15)
    w = 0.01
    assert 2.0 * math.sqrt(-math.log(alpha) * n) / w == pytest.approx(n / w, rel=1e-12)
    assert sparse_window_error("b", w, math.ceil(n), alpha, math.ceil(n) / w) is None
    assert sparse_window_error("b", w, math.floor(n), alpha, math.floor(n) / w) is not None
    # a window 4× brighter than the stream: the stream's dc is the bound
    assert "stream's dc" in sparse_window_error("b", w, 4 * math.ceil(n), alpha, n / w)


def _poisson(rate: float, exposure_s: float, seed: int) -> Stream:
    rng = np.random.default_rng(seed)
    n = rng.poisson(rate * exposure_s)
    ticks = np.unique(rng.integers(0, round(exposure_s / Q), n))
    return Stream(ticks, Q, exposure_s)


def test_band_on_a_ten_photon_window_is_refused_before_and_when_probing():
    """900 photons/s (the real trace's rate): a 10 ms window holds ~9 photons, 39 are
    needed; the request is refused from the photon count alone (what the daemon's
    estimate and the CLI check) and by run_probe on the window's photons, with one line
    naming the photons and the window that would do."""
    s = _poisson(900.0, 1.0, 3)
    req = ProbeRequest.build(bands=["0:1000", "1000:1e6@0.01"])
    with pytest.raises(PlanError, match=r"1000:1e\+06@0\.01: its 0\.01 s window holds about"):
        req.check(s.resolution_s, s.exposure_s, s.n)
    req.check(s.resolution_s, s.exposure_s)  # without the count: no opinion
    with pytest.raises(PlanError, match=r"at least 39 photons per window") as ei:
        run_probe(s, req)
    msg = str(ei.value)
    assert "\n" not in msg and "window of at least" in msg
    w_min = float(msg.rsplit("at least ", 1)[1].split(" s")[0])
    assert 0.04 < w_min < 0.1  # −4 ln α(W)/dc ≈ 0.05 s


def test_bright_leading_window_is_refused_against_the_stream_dc():
    """A source that is 5× brighter in its first 60 ms than on average (the real trace
    starts bright): the window's own dc would allow its lines, the result's dc does not;
    the suggested window is the first one that holds few enough photons, found on the
    stream itself."""
    bright = _poisson(5000.0, 0.06, 5)
    dim = _poisson(800.0, 2.0, 6)
    ticks = np.concatenate([bright.ticks, dim.ticks + round(0.06 / Q)])
    s = Stream(ticks, Q, 2.06)
    req = ProbeRequest.build(bands=["1000:1e6@0.06"])
    req.check(s.resolution_s, s.exposure_s, s.n)  # at the mean rate it would do
    with pytest.raises(PlanError, match=r"x the stream's dc") as ei:
        run_probe(s, req)
    w_min = float(str(ei.value).rsplit("at least ", 1)[1].split(" s")[0])
    assert 0.06 < w_min < 2.06


def test_line_with_fifty_photons_per_window_is_found():
    """dc 5000/s, a line at 250 kHz of 0.95·dc, a 20 ms window (~100 photons, 42
    needed): the band is accepted and the line found within 1/W, its amplitude within
    40 % (expected energy 45 against a threshold of 21: missed with probability ≈ 10⁻³;
    the seed is fixed) and ≤ 2·dc of the window."""
    f0, a0, dc = 250e3, 4750.0, 5000.0
    scene = scene_from_dict(
        {
            "exposure_s": 0.2,
            "seed": 21,
            "sources": [
                {
                    "type": "sinusoids",
                    "dc_cps": dc,
                    "tones": [{"frequency_hz": f0, "amplitude_cps": a0, "phase_rad": 0.3}],
                }
            ],
        }
    )
    s = simulate(scene)
    out = run_probe(s, ProbeRequest.build(bands=["1000:1e6@0.02"]))
    band = out["bands"][-1]
    dc_w = band["n_timestamps"] / band["window"]
    lines = [c for c in out["components"] if abs(c["frequency"] - f0) < 1 / 0.02]
    assert lines, out["components"]
    a = max(c["amplitude"] for c in lines)
    assert a == pytest.approx(a0, rel=0.4)
    assert all(c["amplitude"] <= 2 * dc_w for c in out["components"])
