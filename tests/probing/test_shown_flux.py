"""The flux a user is shown is physically possible (issue 24), checked against the
simulator's analytic flux with the issue's thresholds (:mod:`shown_flux_checks`).

Fixed seeds; every scene is one realisation, and the thresholds hold with margins of at
least ~2× the measured values (printed in the assertion messages), so a false failure needs
a many-σ excursion of a fixed-seed stream: none can happen without a code change.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from fluxprobe.probing.display import LowGroup, kernel_weights
from fluxprobe.probing.flux import FluxFunction
from fluxprobe.probing.plan import parse_band
from fluxprobe.probing.scan import fluxrec
from fluxprobe.probing.simulate import scene_from_dict, simulate
from fluxprobe.research.baselines import oracle_flux

sys.path.insert(0, str(Path(__file__).parent))
from shown_flux_checks import pulse_report, sampled  # noqa: E402


def _pulses(fwhm_s, cps, rep_hz, *, exposure_s=2e-3, seed=3):
    return scene_from_dict(
        {
            "name": "pulses",
            "exposure_s": exposure_s,
            "resolution_s": 1e-12,
            "seed": seed,
            "sources": [
                {
                    "type": "pulse_train",
                    "repetition_hz": rep_hz,
                    "fwhm_s": fwhm_s,
                    "mean_cps": cps,
                    "delay_s": 3e-9,
                }
            ],
        }
    )


def test_kernels_are_non_negative_and_keep_the_mean():
    x = np.arange(1 << 14) / (1 << 14)
    for kind in ("fejer", "jackson"):
        for deg in (1, 7, 62):
            w = kernel_weights(np.arange(deg + 1), deg, kind)
            assert w[0] == 1.0 and np.all(np.diff(w) <= 1e-15)
            y = 1 + 2 * np.cos(2 * np.pi * np.outer(x, np.arange(1, deg + 1))) @ w[1:]
            assert y.min() > -1e-9, (kind, deg, y.min())


@pytest.mark.parametrize("fwhm_s", [15e-12, 30e-12])
def test_short_pulses_beyond_the_band(fwhm_s):
    # 80 MHz pulses the 5 GHz band cannot resolve: the sharp sum is a sinc that rings
    sc = _pulses(fwhm_s, 5e7, 80e6)
    res = fluxrec(simulate(sc), [parse_band("0:5e9")])
    ff = res.flux_function()
    rep, fails = pulse_report(sc, ff, period_s=1 / 80e6, fmax_hz=5e9, centre_s=1e-3)
    assert not fails, (fails, rep)
    sharp, sharp_fails = pulse_report(
        sc, res.flux_function(sharp=True), period_s=1 / 80e6, fmax_hz=5e9, centre_s=1e-3
    )
    assert sharp["min_over_peak"] < -0.15  # what the kernel repairs
    assert sharp_fails
    # the components (RESULT.json) are the unbiased ones, untouched
    d = res.to_dict()
    assert [c["amplitude"] for c in d["components"]] == [c.amplitude for _, c in res.components]
    assert d["display"]["groups"][0]["kernel"] in ("fejer", "jackson")


def test_comb_fading_into_the_noise():
    # 300 ps pulses at 50 MHz: the harmonics fade below the threshold near 2.5 GHz
    sc = _pulses(300e-12, 1e7, 50e6, seed=5)
    res = fluxrec(simulate(sc), [parse_band("0:5e9")])
    ff = res.flux_function()
    rep, fails = pulse_report(sc, ff, period_s=1 / 50e6, fmax_hz=5e9, centre_s=1e-3)
    assert not fails, (fails, rep)
    g = res.display().groups
    assert g and g[0]["kind"] == "comb" and g[0]["harmonics"] * 50e6 < 4.5e9


def test_blinking_emitter_low_band():
    sc = scene_from_dict(
        {
            "name": "blink",
            "exposure_s": 10.0,
            "resolution_s": 1e-9,
            "seed": 4,
            "sources": [
                {
                    "type": "telegraph",
                    "on_cps": 2e4,
                    "off_cps": 300,
                    "mean_on_s": 0.05,
                    "mean_off_s": 0.08,
                    "seed": 9,
                }
            ],
        }
    )
    s = simulate(sc)
    res = fluxrec(s, [parse_band("0:1e3")])
    ff = res.flux_function()
    t, y = sampled(ff, 10.0, 200_001)
    sd = ff.noise_sd(t, values=y)
    ys = sampled(ff, 10.0, 200_001, sharp=True)[1]
    truth = sc.detected_flux(t)
    peak = float(truth.max())
    assert ys.min() < -0.05 * peak  # the thresholded sum rings at the jumps
    assert np.all(y >= -(0.02 * peak + 4 * sd)), y.min() / peak
    assert abs(y.mean() / truth.mean() - 1) < 0.02
    # the shown flux is no worse a reconstruction than the sharp one
    rmse = float(np.sqrt(np.mean((y - truth) ** 2)))
    rmse_sharp = float(np.sqrt(np.mean((ys - truth) ** 2)))
    assert rmse <= 1.05 * rmse_sharp, (rmse, rmse_sharp)
    low = [g for g in res.display().groups if g["kind"] == "low_band"]
    assert low and low[0]["completed"] > 0


def test_pure_tones_stay_sharp():
    # tones, two of them 1.65/W apart: a kernel meant for combs must not touch them
    sc = scene_from_dict(
        {
            "name": "tones",
            "exposure_s": 0.1,
            "resolution_s": 4e-12,
            "seed": 7,
            "sources": [
                {
                    "type": "sinusoids",
                    "dc_cps": 400000,
                    "tones": [
                        {"frequency_hz": 1000.0, "amplitude_cps": 150000, "phase_rad": 0.3},
                        {"frequency_hz": 2000.0, "amplitude_cps": 90000, "phase_rad": 2.0},
                        {"frequency_hz": 3000.0, "amplitude_cps": 60000, "phase_rad": 1.0},
                        {"frequency_hz": 3016.5, "amplitude_cps": 40000, "phase_rad": -1.0},
                        {"frequency_hz": 50003.3, "amplitude_cps": 40000, "phase_rad": -1.0},
                    ],
                }
            ],
        }
    )
    s = simulate(sc)
    res = fluxrec(s, [parse_band("100:1e5")])
    ff = res.flux_function()
    assert all(g["kernel"] == "sharp" for g in res.display().groups if g["kind"] == "comb")
    t = np.linspace(0, 0.1, 20_001)
    np.testing.assert_allclose(ff.evaluate(t), ff.evaluate(t, sharp=True), rtol=0, atol=1e-6)
    assert np.all(res.display().weights == 1.0) and res.display().extra_f.size == 0
    # the same accuracy against the oracle as the components' plain sum
    o = oracle_flux(s, [1000.0, 2000.0, 3000.0, 3016.5, 50003.3]).evaluate(t)
    rmse = float(np.sqrt(np.mean((ff.evaluate(t) - o) ** 2)))
    rmse_sharp = float(np.sqrt(np.mean((ff.evaluate(t, sharp=True) - o) ** 2)))
    assert rmse == pytest.approx(rmse_sharp, rel=1e-9)


def test_result_json_display_roundtrip_and_timescales():
    sc = _pulses(30e-12, 5e6, 80e6)
    res = fluxrec(simulate(sc), [parse_band("0:5e9")])
    d = res.to_dict()
    disp = d["display"]
    assert len(disp["weights"]) == len(d["components"])
    assert len(disp["timescales"]) == 4
    for ts in disp["timescales"]:
        assert {"min_over_dc", "noise_sd_over_dc", "sharp_min_over_dc"} <= set(ts)
        assert not ts["below_noise"], ts
    assert any(ts["sharp_below_noise"] for ts in disp["timescales"])
    t = np.linspace(0, 5e-8, 5001)
    a = FluxFunction.from_result(d).evaluate(t, origin="0.001")
    b = res.flux_function().evaluate(t, origin="0.001")
    np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6 * np.abs(b).max())
    s = FluxFunction.from_result(d, sharp=True)
    assert s.label == "sharp: may ring below zero"
    np.testing.assert_allclose(s.evaluate(t), res.flux_function(sharp=True).evaluate(t))


def test_pulsed_source_whose_power_wanders_is_shown_as_envelope_times_pulse():
    # 100 ps pulses at 15 MHz whose power drifts by ±50 % below 300 Hz, probed from DC (the
    # low band holds the envelope) to 1 GHz on the whole exposure: the comb's sidebands
    # make the harmonics' sum, added to the low band, dip where the power is low
    sc = scene_from_dict(
        {
            "name": "wander",
            "exposure_s": 0.02,
            "resolution_s": 1e-12,
            "seed": 8,
            "sources": [
                {
                    "type": "wandering",
                    "depth": 0.5,
                    "fmax_hz": 300.0,
                    "knots": 4096,
                    "seed": 3,
                    "source": {
                        "type": "pulse_train",
                        "repetition_hz": 15e6,
                        "fwhm_s": 100e-12,
                        "mean_cps": 1e6,
                        "delay_s": 3e-9,
                    },
                }
            ],
        }
    )
    s = simulate(sc)
    res = fluxrec(s, [parse_band("0:2e3"), parse_band("1e6:1e9")])
    ff = res.flux_function()
    groups = res.display().groups
    for centre in (0.003, 0.01, 0.017):
        t = np.linspace(0.0, 3 / 15e6, 6000, endpoint=False)
        y = ff.evaluate(t, origin=repr(centre))
        sd = ff.noise_sd(t, origin=repr(centre), values=y)
        peak = float(y.max())
        assert np.all(y >= -(0.02 * peak + 4 * sd)), (centre, groups, y.min() / peak)
    assert any(g["kind"] == "comb" and "times the low band" in g["kernel"] for g in groups)
    # the mean over the exposure is the photons' (interval means: the pulses are 100 ps)
    means = ff.grid_means("0", "1e-7", 200_000)
    assert abs(means.mean() / (s.n / s.exposure_s) - 1) < 0.02


def test_pointwise_sd_has_a_floor_of_one_photon_under_the_kernel():
    from fluxprobe.probing.display import pointwise_sd

    dc, white = 1e4, 4e6  # white/dc = 400 photons/s: one photon under the kernel
    sd = pointwise_sd(np.array([-50.0, 0.0, 400.0, 1e4, 4e4]), dc, white)
    np.testing.assert_allclose(sd, [400.0, 400.0, 400.0, 2000.0, 4000.0], rtol=1e-12)
    assert np.all(pointwise_sd(np.ones(3), 0.0, white) == 0.0)


def test_window_grid_is_the_direct_sum():
    from fluxprobe.probing.display import window_grid

    rng = np.random.default_rng(1)
    c = rng.normal(size=20) + 1j * rng.normal(size=20)
    for n, n_lines in ((4096, 3), (1 << 15, 40)):  # the direct path and the NUFFT
        x = rng.uniform(0.0, n / 8, n_lines)
        z = rng.normal(size=n_lines) + 1j * rng.normal(size=n_lines)
        u = np.arange(n) / n
        direct = 5.0 + 2 * np.real(
            np.exp(2j * np.pi * np.outer(u, np.arange(1, 21))) @ c
            + np.exp(2j * np.pi * np.outer(u, x)) @ z
        )
        got = window_grid(5.0, c, x, z, n=n)
        assert np.abs(got - direct).max() < 1e-7 * (np.abs(c).sum() + np.abs(z).sum())
    # a line too fast for the grid counts as its worst case, everywhere
    lo = window_grid(0.0, (), [1000.0], [0.5], n=1024)
    np.testing.assert_allclose(lo, -1.0)


def test_low_band_lines_where_the_flux_is_dark_are_left_in_the_kernel():
    # a 100 Hz tone whose source wanders to zero (a slow envelope clipped at 0): fitted
    # with a constant amplitude and added to the low band's series, the tone rings below
    # zero where the source is dark; the pure Fejér series of the photons cannot
    sc = scene_from_dict(
        {
            "name": "dark",
            "exposure_s": 4.0,
            "resolution_s": 1e-9,
            "seed": 11,
            "sources": [
                {
                    "type": "wandering",
                    "depth": 1.0,
                    "fmax_hz": 20.0,
                    "knots": 4096,
                    "seed": 5,
                    "source": {
                        "type": "sinusoids",
                        "dc_cps": 3e4,
                        "tones": [{"frequency_hz": 100.0, "amplitude_cps": 2.4e4}],
                    },
                },
                {"type": "dc", "rate_cps": 100.0},
            ],
        }
    )
    s = simulate(sc)
    res = fluxrec(s, [parse_band("0:1e3")])
    ff = res.flux_function()
    low = [g for g in res.display().groups if g["kind"] == "low_band"]
    assert low and low[0]["lines"].startswith("in the kernel"), low
    assert low[0]["min_fitted_over_dc"] < -0.1  # the fit as it is rings
    t, y = sampled(ff, 4.0, 400_001)
    truth = sc.detected_flux(t)
    peak = float(truth.max())
    # by construction (measured: +5e-4 of the peak; adding the lines gave −4.7e-3)
    assert y.min() > -1e-9 * peak, y.min() / peak
    assert abs(y.mean() / truth.mean() - 1) < 0.02  # measured 0.25 %
    assert sampled(ff, 4.0, 400_001, sharp=True)[1].min() < -0.03 * peak  # measured −0.06


def _gated_tone(seed):
    # a blinking source: a 100 Hz tone under a 4.7 Hz on/off gate (1 ms edges)
    return scene_from_dict(
        {
            "name": "gated_tone",
            "exposure_s": 4.0,
            "resolution_s": 1e-9,
            "seed": seed,
            "sources": [
                {
                    "type": "gated",
                    "frequency_hz": 4.7,
                    "duty": 0.5,
                    "edge_s": 1e-3,
                    "source": {
                        "type": "sinusoids",
                        "dc_cps": 3e4,
                        "tones": [{"frequency_hz": 100.0, "amplitude_cps": 2.4e4}],
                    },
                },
                {"type": "dc", "rate_cps": 100.0},
            ],
        }
    )


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_gated_tone_sidebands_are_judged_with_the_whole_low_band(seed):
    # the gate's sidebands 100 ± k·4.7 Hz, grouped into combs of spurious fundamentals
    # (19.1, 33.3 Hz, …) each judged sharp beside the dc alone, summed to −0.22·peak (seed
    # 1, measured before the fix; the sharp sum −0.12): the series holds the whole band
    # (FMAX·W = 4 000 terms), so its own lines are its own, judged with the rest of its
    # flux, and held by its pure Fejér series (shown min +0.0005…+0.0019·peak, seeds 1–6)
    sc = _gated_tone(seed)
    res = fluxrec(simulate(sc), [parse_band("0:1e3")])
    ff = res.flux_function()
    t, y = sampled(ff, 4.0, 20_001)
    sd = ff.noise_sd(t, values=y)
    truth = sc.detected_flux(t)  # the simulator's analytic flux
    peak = float(truth.max())
    assert np.all(y >= -(0.02 * peak + 4 * sd)), y.min() / peak
    assert np.all(y >= -sd), float((y / sd).min())  # within its noise
    assert abs(y.mean() / truth.mean() - 1) < 0.02, y.mean() / truth.mean() - 1
    assert sampled(ff, 4.0, 20_001, sharp=True)[1].min() < -0.05 * peak  # what is repaired
    assert not [g for g in res.display().groups if g["kind"] == "comb"]


def _slow_pulses(seed):
    return scene_from_dict(
        {
            "name": "slow_pulses",
            "exposure_s": 4.0,
            "resolution_s": 1e-9,
            "seed": seed,
            "sources": [
                {
                    "type": "pulse_train",
                    "repetition_hz": 20.0,
                    "fwhm_s": 4e-3,
                    "mean_cps": 2e4,
                    "delay_s": 3e-3,
                },
                {"type": "dc", "rate_cps": 500.0},
            ],
        }
    )


@pytest.mark.parametrize("seed", [1, 2])
def test_slow_pulse_train_in_a_low_band_held_whole_keeps_its_pulses(seed):
    # a real comb inside a low band that its series holds whole (0–1 kHz over 4 s: 4 000
    # terms): its lines are the band's, shown by the band's pure Fejér series; the issue's
    # pulse measures hold (measured on seeds 1, 2: minimum +0.0006·peak, off-pulse error
    # 0.013/0.024, FWHM 1.08×/0.99×, mean −0.7 %/−0.3 %; before, as a comb beside the band,
    # −0.16·peak and 1.18× the photons per pulse: the fundamental counted twice, below)
    sc = _slow_pulses(seed)
    res = fluxrec(simulate(sc), [parse_band("0:1e3")])
    rep, fails = pulse_report(sc, res.flux_function(), period_s=0.05, fmax_hz=1e3, centre_s=2.0)
    assert not fails, (fails, rep)
    groups = res.display().groups
    assert [g["kind"] for g in groups] == ["low_band"], groups
    assert groups[0]["kernel"] == "fejer"


def test_a_completed_comb_replaces_the_low_band_coefficient_at_its_harmonic():
    # 0–20 kHz over 4 s (80 000 terms) is not held whole: the 20 Hz comb is a comb. Its
    # fundamental is the low band's continuum, not a member; the comb completes harmonic 1
    # by probing it again, and the band's own coefficient there showed as fitted beside it:
    # counted twice, −0.163·peak and 1.18× the photons per pulse (seed 1). Replaced by the
    # comb's term: +0.0033·peak, off-pulse error 0.006, FWHM 1.11×, mean to 0.01 %
    sc = _slow_pulses(1)
    res = fluxrec(simulate(sc), [parse_band("0:2e4")])
    rep, fails = pulse_report(sc, res.flux_function(), period_s=0.05, fmax_hz=2e4, centre_s=2.0)
    assert not fails, (fails, rep)
    assert [g["kind"] for g in res.display().groups] == ["comb", "low_band"]


def test_a_low_band_is_held_whole_only_where_its_series_reaches_its_fmax():
    none = np.zeros(0, np.int64)
    g = LowGroup(none, 4.0, 4.0, 1e-6, 1.0, kde=lambda d: np.zeros(d), fmax_hz=1e3)
    assert g.holds_whole(40_000) and not g.holds_whole(3_999)
    # the NLOS band (0–5 MHz over 12 ms: 60 000 terms) is not; nor is a band without photons
    assert not LowGroup(none, 0.012, 0.012, 1e-6, 1.0, np.zeros, 5e6).holds_whole(40_000)
    assert not LowGroup(none, 4.0, 4.0, 1e-6, 1.0, None, 1e3).holds_whole(40_000)
    # fmax unknown (inf): not held whole
    assert not LowGroup(none, 4.0, 4.0, 1e-6, 1.0, np.zeros).holds_whole(40_000)
