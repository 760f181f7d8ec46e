"""Unbiased reconstruction on simulated tones and picosecond pulse trains (issue item 5).

Ground truth: the simulator's analytic lines and flux.  Tolerances are derived from the
noise: the coefficient noise of probing is σ_C = √N/W per complex coefficient (Prop. 3), so
an amplitude 2|C| has σ_a = √(2N)/W and a phase σ_φ = σ_a/a.  Checks use 5σ.
"""

import numpy as np
import pytest

from fluxprobe.probing.components import naive_components
from fluxprobe.probing.direct import probe_oracle
from fluxprobe.probing.flux import FluxFunction
from fluxprobe.probing.plan import parse_band
from fluxprobe.probing.scan import fluxrec
from fluxprobe.probing.simulate import scene_from_dict, simulate


def _tones_scene(tones, dc=4e5, exposure=0.1, seed=1):
    return scene_from_dict(
        {
            "exposure_s": exposure,
            "seed": seed,
            "sources": [
                {
                    "type": "sinusoids",
                    "dc_cps": dc,
                    "tones": [
                        {"frequency_hz": f, "amplitude_cps": a, "phase_rad": p} for f, a, p in tones
                    ],
                }
            ],
        }
    )


def _rmse(flux, truth_fn, t):
    return float(np.sqrt(np.mean((flux.evaluate(t) - truth_fn(t)) ** 2)))


TONES = [(1234.5, 1.2e5, 0.3), (1251.0, 8e4, 2.0), (7777.7, 6e4, -1.0), (50003.3, 4e4, 2.9)]


@pytest.fixture(scope="module")
def tones_run():
    scene = _tones_scene(TONES)
    s = simulate(scene)
    res = fluxrec(s, [parse_band("0:2e5")])
    return scene, s, res


def test_each_tone_is_one_component_with_unbiased_parameters(tones_run):
    scene, s, res = tones_run
    w, n = s.exposure_s, s.n
    sigma_a = np.sqrt(2 * n) / w
    comps = [c for _, c in res.components]
    for f, a, ph in TONES:
        near = [c for c in comps if abs(c.frequency - f) < 0.5 / w]
        assert len(near) == 1, f"tone {f} Hz found {len(near)} times"
        c = near[0]
        assert abs(c.frequency - f) < 0.1 / w
        assert abs(c.amplitude - a) < 5 * sigma_a
        assert abs(np.angle(np.exp(1j * (c.phase - ph)))) < 5 * sigma_a / a
    # anything else is at most a CFAR false alarm (≈1 per band expected at α = 1/#freqs):
    # few of them, and none far above the threshold energy
    others = [c for c in comps if min(abs(c.frequency - f) for f, _, _ in TONES) > 0.5 / w]
    thr = max(b["threshold_energy"] for b in res.band_stats)
    assert len(others) <= 3
    assert all(c.energy < 2 * thr for c in others)


def test_flux_rmse_is_as_good_as_oracle_probing(tones_run):
    """Probing at the true frequencies (oracle) is the reference; the reconstruction from
    detected lobes must come within a few percent of it."""
    scene, s, res = tones_run
    t = np.linspace(0, s.exposure_s, 20_001)
    truth = scene.detected_flux
    mine = _rmse(res.flux_function(sharp=True), truth, t)  # the components' plain sum
    o = probe_oracle(s, [f for f, _, _ in TONES])
    oracle = FluxFunction(o.dc, o.frequencies, o.amplitudes, o.phases)
    ro = _rmse(oracle, truth, t)
    # the 1234.5/1251 Hz pair is 1.65/W apart: raw oracle probing is biased by their mutual
    # leakage, which the joint Gram solve removes — we may beat the raw oracle here
    assert mine <= 1.1 * ro


def test_the_seeds_sum_over_detections_overstates_the_flux(tones_run):
    """FLUXREC as written (every detected grid point a component): the 0.6/W grid samples
    each sinc lobe ~1.7 times, so the sum overshoots; our lobe fit does not."""
    scene, s, res = tones_run
    t = np.linspace(0.3 * s.exposure_s, 0.7 * s.exposure_s, 5001)
    truth = scene.detected_flux
    naive = naive_components(res.scans[-1], dc=s.n / s.exposure_s)
    assert _rmse(naive, truth, t) > 3 * _rmse(res.flux_function(sharp=True), truth, t)


@pytest.mark.parametrize("sep_bins", [1.5, 2.5])
def test_close_pairs_are_resolved_not_merged(sep_bins):
    w = 0.1
    f0 = 20_000.0
    tones = [(f0, 1.5e5, 0.1), (f0 + sep_bins / w, 1.0e5, 1.9)]
    scene = _tones_scene(tones, seed=int(sep_bins * 10))
    s = simulate(scene)
    res = fluxrec(s, [parse_band("1e4:3e4")])
    comps = [c for _, c in res.components]
    sigma_a = np.sqrt(2 * s.n) / w
    for f, a, _ in tones:
        near = [c for c in comps if abs(c.frequency - f) < 0.4 / w]
        assert len(near) == 1
        assert abs(near[0].amplitude - a) < 6 * sigma_a


def test_picosecond_pulse_train_shape_and_position():
    """80 ps pulses in 50 ns periods (seed G.1): the reconstructed pulse has the right FWHM
    and peak position; at the harmonics it detected it is as good as oracle probing at the
    true harmonics, and overall within 60% of the oracle that knows all 625 harmonics to
    12.5 GHz (the weakest of which no detector at 2000 photons can see)."""
    scene = scene_from_dict(
        {
            "exposure_s": 5e-3,
            "seed": 4,
            "sources": [
                {
                    "type": "pulse_train",
                    "repetition_hz": 20e6,
                    "fwhm_s": 80e-12,
                    "mean_cps": 4e5,
                    "delay_s": 25e-9,
                }
            ],
        }
    )
    s = simulate(scene)
    assert 1800 < s.n < 2200
    res = fluxrec(s, [parse_band("0:12.5e9")])
    flux = res.flux_function(sharp=True)  # the components' plain sum (issue 24: shown apart)
    # one period around the pulse at t = 2.5 ms + 25 ns (pulse centres at 25 ns + k·50 ns)
    centre = 2.5e-3 + 25e-9
    off = np.linspace(-1e-9, 1e-9, 4001)
    y = flux.evaluate(off, origin=repr(centre - 0.0))
    peak = off[np.argmax(y)]
    half = y.max() / 2
    above = off[y >= half]
    fwhm = above.max() - above.min()
    assert abs(peak) < 5e-12
    assert abs(fwhm - 80e-12) < 8e-12
    # RMSE over one period at 4 ps bin centres (G.1.3) against oracle probing at k·20 MHz
    t = centre - 25e-9 + (np.arange(12_500) + 0.5) * 4e-12
    truth = scene.detected_flux(t)

    def rmse(ff):
        return np.sqrt(np.mean((ff.evaluate(t) - truth) ** 2))

    o = probe_oracle(s, 20e6 * np.arange(1, 626))
    r_oracle_all = rmse(FluxFunction(o.dc, o.frequencies, o.amplitudes, o.phases))
    # the comb is reported once per harmonic, every component on a harmonic
    freqs = np.array([c.frequency for _, c in res.components])
    k = np.round(freqs / 20e6).astype(int)
    assert len(np.unique(k)) == len(k)
    # frequency error within 5σ of the Cramér–Rao bound σ_f = √(6/E)/(2πW) of each line
    # (E its χ² energy); all harmonics share the photons, so their errors are correlated
    e = np.array([c.energy for _, c in res.components])
    sigma_f = np.sqrt(6 / e) / (2 * np.pi * s.exposure_s)
    assert np.all(np.abs(freqs - k * 20e6) < 5 * sigma_f)
    o_same = probe_oracle(s, 20e6 * k)
    r_oracle_same = rmse(
        FluxFunction(o_same.dc, o_same.frequencies, o_same.amplitudes, o_same.phases)
    )
    r_probe = rmse(flux)
    assert r_probe < 1.1 * r_oracle_same
    assert r_probe < 1.6 * r_oracle_all
