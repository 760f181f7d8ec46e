"""Dead-time compensation (seed C.3, Algorithm 1; issue 4 item 3).

Ground truth is the simulator's incident flux (non-paralyzable dead time applied exactly to
the arrivals) and, for the Gram matrix, brute-force quadrature and exact rational phases.
Statistical tolerances use the compensation's own error bars (Prop. 5 martingale noise) at
5σ, and those error bars are themselves checked against the scatter over seeds.
"""

import json
import math
from fractions import Fraction

import numpy as np
import pytest
from scipy.integrate import quad

from fluxprobe.errors import AliasingError, InputError, NumericalError
from fluxprobe.probing.deadtime import (
    DeadTimeSolver,
    active_gram,
    active_intervals,
    compensate,
    compensate_components,
    dead_lengths,
    renewal_fano_factor,
)
from fluxprobe.probing.direct import probe
from fluxprobe.probing.plan import parse_band
from fluxprobe.probing.reprobe import probe_many
from fluxprobe.probing.scan import fluxrec
from fluxprobe.probing.simulate import scene_from_dict, simulate
from fluxprobe.probing.stream import Stream

D = 250e-9
Q = 4e-12


def _tones(rate, freqs, amp, phases, *, exposure=0.01, seed=1, dead=D):
    return scene_from_dict(
        {
            "exposure_s": exposure,
            "seed": seed,
            "sources": [
                {
                    "type": "sinusoids",
                    "dc_cps": rate,
                    "tones": [
                        {
                            "frequency_hz": float(f),
                            "amplitude_cps": float(amp),
                            "phase_rad": float(p),
                        }
                        for f, p in zip(freqs, phases)
                    ],
                }
            ],
            "detector": {"dead_time_s": dead},
        }
    )


def _g21_tones(rate, n_tones, seed):
    """G.2.1: frequencies drawn without replacement from [5, 100] kHz in 100 Hz steps,
    amplitudes dc/N (slightly less, so the flux stays non-negative in float)."""
    rng = np.random.default_rng(seed)
    f = rng.choice(np.arange(50, 1001), n_tones, replace=False) * 100.0
    ph = rng.uniform(-np.pi, np.pi, n_tones)
    return f, rate / n_tones * (1 - 1e-9), ph


# ----------------------------------------------------------------------------- Gram matrix
def _brute_gram(stream, nu, d):
    a, b = active_intervals(stream, d)
    w = stream.exposure_s
    out = np.zeros((nu.size, nu.size), complex)
    for l in range(nu.size):
        for k in range(nu.size):
            dlt = nu[l] - nu[k]
            re = im = 0.0
            for x, y in zip(a, b):
                if y > x:
                    re += quad(
                        lambda u, v=dlt: math.cos(2 * math.pi * v * u),
                        x,
                        y,
                        epsabs=1e-15,
                        epsrel=1e-13,
                        limit=200,
                    )[0]
                    im += quad(
                        lambda u, v=dlt: -math.sin(2 * math.pi * v * u),
                        x,
                        y,
                        epsabs=1e-15,
                        epsrel=1e-13,
                        limit=200,
                    )[0]
            out[l, k] = (re + 1j * im) / w
    return out


def test_gram_matches_brute_force_integration():
    # first photon at tick 10; a photon 100 ticks (< d) after another ends its dead time;
    # the last photon's dead interval is clipped at W
    ticks = np.array([10, 30_000, 30_100, 90_000, 249_990])
    s = Stream(ticks, Q, 250_000 * Q)  # W = 1 µs
    d = 50e-9
    f = np.array([1.3e6, 7.77e6, 2e7 + 1234.5])
    g = active_gram(s, f, d)
    ref = _brute_gram(s, np.concatenate([[0.0], f, -f]), d)
    assert np.max(np.abs(g - ref)) < 1e-12
    assert np.max(np.abs(g - g.conj().T)) < 1e-15
    dl = dead_lengths(s, d)
    np.testing.assert_allclose(dl, [d, 100 * Q, d, d, 10 * Q], rtol=1e-15)
    assert g[0, 0].real == pytest.approx(1 - dl.sum() / s.exposure_s, rel=1e-14)


def test_gram_uses_exact_phases_far_from_tick_zero():
    """An hour at 4 ps is ~10^15 ticks; f·τ ~ 10^9 cycles at 1 MHz: the reference reduces
    every phase with exact rationals."""
    base = 900_000_000_000_000  # one hour at 4 ps
    ticks = base + np.array([0, 1_234_567, 98_765_432, 250_000_000], dtype=np.int64)
    n_w = base + 300_000_000
    s = Stream(ticks, Q, n_w * Q)
    d = 231e-9
    f = np.array([1_000_003.25, 13_370_001.5])
    g = active_gram(s, f, d)
    nu = [Fraction(0), Fraction(f[0]), Fraction(f[1]), -Fraction(f[0]), -Fraction(f[1])]
    q = Fraction(4, 10**12)
    w = n_w * q
    dl = dead_lengths(s, d)
    for l in range(5):
        for k in range(5):
            dlt = nu[l] - nu[k]
            x = float(dlt * w)
            if dlt == 0:
                full = 1.0
            else:
                frac = (dlt * w) % 1
                full = (1 - np.exp(-2j * np.pi * float(frac))) / (2j * np.pi * x)
            dead = 0j
            for n, di in zip(ticks.tolist(), dl):
                frac = (dlt * n * q) % 1
                kd = np.exp(-1j * np.pi * float(dlt) * di) * np.sinc(float(dlt) * di)
                dead += np.exp(-2j * np.pi * float(frac)) * di * kd
            ref = full - dead / float(w)
            assert abs(g[l, k] - ref) < 1e-13


def test_without_dead_time_the_gram_is_the_identity_on_the_1_over_w_grid():
    s = simulate(_tones(2e5, [1200.0], 1e5, [0.4], exposure=0.01, dead=0.0))
    f = np.arange(1, 31) * 100.0
    g = active_gram(s, f, 0.0)
    assert np.max(np.abs(g - np.eye(g.shape[0]))) < 1e-12
    r = compensate(s, f, 0.0)
    np.testing.assert_allclose(r.coefficients, probe(s, f), rtol=1e-10, atol=1e-6)
    assert r.dc == pytest.approx(s.n / s.exposure_s, rel=1e-12)
    assert r.condition == pytest.approx(1.0, abs=1e-9)


# ----------------------------------------------------------------------------- engines
@pytest.fixture(scope="module")
def tones_10mpps():
    f, a, ph = _g21_tones(1e7, 5, seed=3)
    return simulate(_tones(1e7, f, a, ph, seed=5)), f, a, ph


def test_toeplitz_direct_and_cg_engines_agree(tones_10mpps):
    s, f, a, ph = tones_10mpps
    grid = np.unique(np.concatenate([f, np.arange(1, 121) * 100.0 * 7]))
    t = compensate(s, grid, D)
    assert t.method == "toeplitz"
    dr = compensate(s, grid, D, solver=DeadTimeSolver(method="direct"))
    cg = compensate(s, grid, D, solver=DeadTimeSolver(method="cg"))
    assert dr.method == "direct" and cg.method == "cg"
    scale = s.n / s.exposure_s
    assert np.max(np.abs(t.coefficients - dr.coefficients)) < 1e-9 * scale
    assert np.max(np.abs(t.coefficients - cg.coefficients)) < 1e-7 * scale
    assert t.dc == pytest.approx(dr.dc, rel=1e-10)
    assert t.condition == pytest.approx(dr.condition, rel=1e-6)
    assert cg.condition == pytest.approx(t.condition, rel=0.05)
    np.testing.assert_allclose(t.amplitude_errors, dr.amplitude_errors, rtol=1e-8)


def test_thousands_of_grid_frequencies_use_cg(tones_10mpps):
    s, f, a, ph = tones_10mpps
    grid = np.arange(1, 2001) * 100.0  # 4001 unknowns
    r = compensate(s, grid, D)
    assert r.method == "cg" and r.info["cg_iterations"] < 400
    assert np.all(np.isfinite(r.coefficients)) and r.amplitude_errors is None
    idx = np.searchsorted(r.frequencies, f)
    # 4000 model frequencies, 5 real: still near the truth (noise grows with the model)
    assert np.all(np.abs(r.amplitudes[idx] / a - 1) < 0.25)


# ----------------------------------------------------------------------------- accuracy
@pytest.mark.parametrize("rate", [1e5, 1e6, 1e7, 1e8])
@pytest.mark.parametrize("n_tones", [1, 5])
def test_compensated_tones_are_unbiased_across_rates(rate, n_tones):
    f, a, ph = _g21_tones(rate, n_tones, seed=int(rate) % 97 + n_tones)
    scene = _tones(rate, f, a, ph, seed=11 + n_tones)
    s = simulate(scene)
    r = compensate(s, f, D)
    assert r.method == "toeplitz"
    idx = np.searchsorted(r.frequencies, f)
    amp, err = r.amplitudes[idx], r.amplitude_errors[idx]
    assert np.all(np.abs(amp - a) < 5 * err)
    dphi = np.angle(np.exp(1j * (r.phases[idx] - ph)))
    assert np.all(np.abs(dphi) < 5 * r.phase_errors[idx])
    assert abs(r.dc - rate) < 5 * r.dc_error
    # the uncompensated dc is the throughput λ/(1+λd) of a non-paralyzable detector (for a
    # modulated flux, the time average of φ/(1+φd) is below that of the flat flux)
    assert r.measured_dc < rate / (1 + rate * D) * 1.05


@pytest.mark.parametrize("n_tones", [1, 5])
def test_at_96_percent_loss_compensated_amplitudes_are_within_a_few_percent(n_tones):
    rate = 1e8
    f, a, ph = _g21_tones(rate, n_tones, seed=40 + n_tones)
    s = simulate(_tones(rate, f, a, ph, seed=41))
    r = compensate(s, f, D)
    idx = np.searchsorted(r.frequencies, f)
    if n_tones == 5:
        assert r.active_fraction < 0.05  # ≥ 95% of the time dead (96% of photons lost)
    ratio = r.amplitudes[idx] / a
    assert abs(ratio.mean() - 1) < 0.03
    assert abs(r.dc / rate - 1) < 0.02
    unc = 2 * np.abs(r.measured[idx]) / a
    assert np.all(unc < 0.05)  # ignoring dead time: amplitudes biased low ×20 and more
    assert r.measured_dc / rate < 0.05


def test_fifty_tones_at_100_mpps_flux_error():
    rate = 1e8
    f, a, ph = _g21_tones(rate, 50, seed=7)
    scene = _tones(rate, f, a, ph, seed=8)
    s = simulate(scene)
    r = compensate(s, f, D)
    t = np.linspace(0, s.exposure_s, 4001)
    truth = scene.flux(t)
    comp = r.flux_function().evaluate(t)
    unc = r.flux_function(compensated=False).evaluate(t)
    rms_c = np.sqrt(np.mean((comp - truth) ** 2))
    rms_u = np.sqrt(np.mean((unc - truth) ** 2))
    assert rms_c < 0.08 * rate
    assert rms_u > 0.9 * rate


def test_error_bars_match_the_scatter_over_seeds():
    """z-scores of amplitudes and phases over 30 seeds × 3 tones: std within [0.75, 1.3]
    (the std of 90 standard-normal values falls outside with probability < 10^-3)."""
    f, a, ph = np.array([6100.0, 23400.0, 77700.0]), 2e6, np.array([0.3, -2.0, 1.1])
    za, zp = [], []
    for seed in range(30):
        s = simulate(_tones(1e7, f, a, ph, exposure=0.004, seed=100 + seed))
        r = compensate(s, f, D, solver=DeadTimeSolver(grid_step_hz=100.0))
        za.extend((r.amplitudes - a) / r.amplitude_errors)
        zp.extend(np.angle(np.exp(1j * (r.phases - ph))) / r.phase_errors)
    for z in (np.array(za), np.array(zp)):
        assert 0.75 < z.std() < 1.3
        assert abs(z.mean()) < 0.5


# ----------------------------------------------------------------------------- conditioning
def test_closely_spaced_frequencies_report_condition_and_degrade_gracefully():
    w = 0.01
    f_true = np.array([10_000.0, 10_030.0])  # 0.3/W apart
    s = simulate(_tones(1e7, f_true, 3e6, [0.2, 1.4], exposure=w, seed=3))
    r = compensate(s, f_true, D)
    assert r.method == "direct" and 1 < r.condition < 1e3
    assert np.all(np.abs(r.amplitudes - 3e6) < 5 * r.amplitude_errors)
    # a model frequency 10^-3/W from a true one: near-dependent
    f_bad = np.array([10_000.0, 10_000.1, 10_030.0])
    for reg in ("tikhonov", "drop", "none"):
        rr = compensate(s, f_bad, D, solver=DeadTimeSolver(regularization=reg))
        assert np.all(np.isfinite(rr.coefficients)) and math.isfinite(rr.dc)
        assert np.all(np.isfinite(rr.amplitude_errors))
        assert rr.condition > 1e4
        if reg == "tikhonov":
            assert rr.regularization > 0
            pair = rr.coefficients[0] + rr.coefficients[1]  # the pair shares the line
            assert abs(2 * abs(pair) - 3e6) < 0.05 * 3e6
        if reg == "drop":
            assert rr.dropped.size == 1 and rr.frequencies.size == 2
            assert np.all(np.abs(rr.amplitudes - 3e6) < 5 * rr.amplitude_errors)


@pytest.mark.parametrize("n_photons", [10, 30])
def test_very_few_photons_stay_finite(n_photons):
    # ~n photons at 1 Gcps incident behind 250 ns dead time: ≥ 99% of the window dead
    scene = scene_from_dict(
        {
            "exposure_s": n_photons * 273e-9,
            "seed": 3,
            "sources": [
                {
                    "type": "sinusoids",
                    "dc_cps": 1e9,
                    "tones": [{"frequency_hz": 3e6, "amplitude_cps": 5e8}],
                }
            ],
            "detector": {"dead_time_s": D},
        }
    )
    s = simulate(scene)
    assert 5 <= s.n <= 2 * n_photons
    f = np.arange(1, 41) / s.exposure_s
    for reg in ("tikhonov", "drop", "none"):
        r = compensate(s, f, D, solver=DeadTimeSolver(regularization=reg))
        assert np.all(np.isfinite(r.coefficients)) and math.isfinite(r.dc)
        assert math.isfinite(r.condition) and r.condition >= 1
        json.dumps({"c": r.condition, "mu": r.regularization, "dc": r.dc}, allow_nan=False)
        if reg != "none":
            # regularised: nothing wildly beyond the photons' scale
            assert np.all(r.amplitudes < 100 * r.measured_dc / r.active_fraction)
    r = compensate(s, f, D)
    assert r.condition > 1e4 and r.regularization > 0


def test_never_active_window_raises():
    s = Stream(np.array([0, 10, 20]), Q, 25 * Q)
    with pytest.raises(NumericalError):
        compensate(s, [1e9], 1e-6)


def test_bad_arguments_are_one_line_errors(tones_10mpps):
    s = tones_10mpps[0]
    with pytest.raises(InputError, match="dead time"):
        compensate(s, [1e3], -1.0)
    with pytest.raises(InputError, match="regularization"):
        compensate(s, [1e3], D, solver=DeadTimeSolver(regularization="magic"))
    with pytest.raises(InputError, match="method"):
        compensate(s, [1e3], D, solver=DeadTimeSolver(method="fast"))
    with pytest.raises(InputError, match="grid"):
        compensate(s, [1234.5], D, solver=DeadTimeSolver(method="toeplitz"))
    with pytest.raises(AliasingError):
        compensate(s, [2e11], D)


# ----------------------------------------------------------------------------- pipeline
def test_compensate_components_after_fluxrec():
    """Algorithm 1 with fluxprobe's detector: fluxrec finds the lines of the *detected*
    flux (dead time adds intermodulation lines); compensation at those frequencies recovers
    the incident amplitudes, and intermodulation lines come out near zero."""
    rate = 3e7
    f = np.array([6100.0, 17_300.0])
    a = 1.2e7
    s = simulate(_tones(rate, f, a, [0.5, -1.0], seed=21))
    res = fluxrec(s, [parse_band("0:60e3")])
    det = np.array([c.frequency for _, c in res.components])
    assert det.size >= 2
    (dc, comps), info = compensate_components(s, det, D, None)
    assert set(info) >= {"dead_time_s", "condition", "n_dropped", "method"}
    assert info["dead_time_s"] == D and info["method"] == "direct"
    json.dumps(info, allow_nan=False)
    assert abs(dc / rate - 1) < 0.02
    for ft in f:
        near = [c for fr, c in comps if abs(fr - ft) < 0.5 / s.exposure_s]
        assert len(near) == 1 and abs(2 * abs(near[0]) / a - 1) < 0.05
    others = [2 * abs(c) for fr, c in comps if np.min(np.abs(f - fr)) > 0.5 / s.exposure_s]
    assert all(x < 0.05 * a for x in others)
    # uncompensated components are biased low
    unc = {round(c.frequency): c.amplitude for _, c in res.components}
    assert all(unc[k] < 0.5 * a for k in unc if np.min(np.abs(f - k)) < 1)


def test_renewal_fano_factor_gives_the_null_variance_under_dead_time():
    """Behind 250 ns dead time a flat 100 Mpps flux is a renewal process whose probing
    noise at f ≪ 1/d is (N/W²)·CV², CV² ≈ 1/(1+λd)² = 1/676, not Eq. 7's N/W²."""
    rate = 1e8
    s = simulate(
        scene_from_dict(
            {
                "exposure_s": 0.01,
                "seed": 5,
                "sources": [{"type": "dc", "rate_cps": rate}],
                "detector": {"dead_time_s": D},
            }
        )
    )
    fano = renewal_fano_factor(s)
    assert fano == pytest.approx(1 / (1 + rate * D) ** 2, rel=0.1)
    # 2000 null frequencies, f·d ≤ 0.05, by the batched re-probe (within 1e-12 of the exact
    # direct sum, tests/probing/test_reprobe.py; 0.03 s against its 3 s)
    p = probe_many(s, np.arange(1, 2001) * 100.0)
    ratio = np.mean(np.abs(p) ** 2) / (fano * s.n / s.exposure_s**2)
    assert ratio == pytest.approx(1.0, abs=0.1)  # mean of 2000 exponentials: σ ≈ 2%
    # without dead time the factor is 1, however modulated the flux
    s0 = simulate(_tones(1e6, [1000.0], 9.9e5, [0.0], dead=0.0))
    assert renewal_fano_factor(s0) == 1.0
