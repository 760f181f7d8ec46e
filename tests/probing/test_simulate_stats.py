"""Statistical checks of the simulator against its analytic flux (issue 4).

Every test uses a fixed seed; thresholds are set so that a correct simulator fails each
check with the stated probability (χ² and KS tails, or Gaussian z-scores), ≤ 1e-4 apiece.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from fluxprobe.probing.simulate import scene_from_dict, simulate
from fluxprobe.probing.simulate.detection import DetectorState, detect

P_FAIL = 1e-4  # per check


def _scene(sources, exposure_s=1.0, seed=1, resolution_s=4e-12, **det):
    return scene_from_dict(
        {
            "exposure_s": exposure_s,
            "seed": seed,
            "sources": sources,
            "resolution_s": resolution_s,
            "detector": det,
        }
    )


def _chi2_counts(counts, expected):
    """χ² statistic and its p-value (bins with expectation ≥ 5)."""
    ok = expected >= 5
    x2 = float(np.sum((counts[ok] - expected[ok]) ** 2 / expected[ok]))
    return x2, float(stats.chi2.sf(x2, int(ok.sum())))


def _expected_per_bin(scene, edges_s, sub=400):
    """∫ flux over each bin, by a fine midpoint rule on the analytic flux (ground truth)."""
    a, b = edges_s[:-1], edges_s[1:]
    u = (np.arange(sub) + 0.5) / sub
    t = a[:, None] + (b - a)[:, None] * u[None, :]
    return scene.flux(t.ravel()).reshape(t.shape).mean(axis=1) * (b - a)


def test_8ps_pulses_in_50ns_periods_have_the_truncated_gaussian_phase():
    """Peak/mean ≈ 6000: per-period sampling; the in-period phase is N(25 ns, σ)."""
    fwhm = 8e-12
    sc = _scene(
        [
            {
                "type": "pulse_train",
                "repetition_hz": 20e6,
                "fwhm_s": fwhm,
                "mean_cps": 5e5,
                "delay_s": 25e-9,
            }
        ],
        exposure_s=0.2,
        seed=3,
        resolution_s=1e-15,
    )
    s = simulate(sc)
    sigma = fwhm / (2 * math.sqrt(2 * math.log(2)))
    period_ticks = 50_000_000  # 50 ns at 1 fs
    u = (s.ticks % period_ticks) * 1e-15 - 25e-9
    # KS against N(0, σ) (truncation at ±25 ns is 10^-6 σ-irrelevant); the 1 fs rounding
    # is 1/3400 σ: negligible against the KS resolution of 1e5 samples
    res = stats.kstest(u / sigma, "norm")
    assert res.pvalue > P_FAIL, res
    # count: Poisson(mean·T)
    mean = 5e5 * 0.2
    assert abs(s.n - mean) < 4.5 * math.sqrt(mean)


def test_100_mcps_with_250ns_dead_time_throughput():
    """96 % of the photons are lost; throughput λ/(1+λd) within its statistical error."""
    lam, d, t_exp = 1e8, 250e-9, 0.2
    s = simulate(_scene([{"type": "dc", "rate_cps": lam}], exposure_s=t_exp, seed=5, dead_time_s=d))
    rho = lam / (1 + lam * d)
    assert 1 - rho / lam > 0.96
    # renewal process: var N ≈ T·λ/(1+λd)^3
    sd = math.sqrt(t_exp * lam / (1 + lam * d) ** 3)
    z = (s.n - rho * t_exp) / sd
    assert abs(z) < 3.9, z  # two-sided 1e-4
    gaps = np.diff(s.ticks) * 4e-12
    assert gaps.min() >= d - 4e-12


@pytest.mark.parametrize("lam", [3e5, 3e6])
def test_dead_time_throughput_is_lambda_over_1_plus_lambda_d(lam):
    d, t_exp = 231e-9, 0.5
    s = simulate(_scene([{"type": "dc", "rate_cps": lam}], exposure_s=t_exp, seed=7, dead_time_s=d))
    rho = lam / (1 + lam * d)
    sd = math.sqrt(t_exp * lam / (1 + lam * d) ** 3)
    assert abs(s.n - rho * t_exp) < 3.9 * sd


def test_1e_minus_3_photons_per_period():
    """20 MHz pulses with 2·10^4 cps: one photon per 1000 periods; Poisson counts in
    1 ms bins and the count total."""
    sc = _scene(
        [{"type": "pulse_train", "repetition_hz": 20e6, "fwhm_s": 80e-12, "mean_cps": 2e4}],
        exposure_s=1.0,
        seed=11,
    )
    s = simulate(sc)
    counts = np.bincount((s.ticks * 4e-12 / 1e-3).astype(int), minlength=1000)[:1000]
    x2, p = _chi2_counts(counts, np.full(1000, 20.0))
    assert p > P_FAIL
    # dispersion: Poisson bins have variance = mean
    assert abs(counts.var() / counts.mean() - 1) < 4 * math.sqrt(2 / 1000)


def test_stream_of_two_photons():
    sc = _scene([{"type": "dc", "rate_cps": 2.0}], exposure_s=1.0, seed=0)
    ns = []
    for seed in range(200):
        try:
            ns.append(simulate(sc, seed=seed).n)
        except Exception:  # an empty stream is an error, as documented
            ns.append(0)
    ns = np.array(ns)
    # the count is Poisson(2): χ² over 0..5+
    obs = np.array([np.sum(ns == k) for k in range(5)] + [np.sum(ns >= 5)])
    pk = stats.poisson.pmf(np.arange(5), 2.0)
    exp = 200 * np.append(pk, 1 - pk.sum())
    x2 = float(np.sum((obs - exp) ** 2 / exp))
    assert stats.chi2.sf(x2, 5) > P_FAIL
    s2 = next(simulate(sc, seed=k) for k in range(200) if ns[k] == 2)
    assert s2.n == 2 and s2.ticks[0] <= s2.ticks[1]


def test_minutes_long_exposure_is_segmented_and_exact():
    """A 2-minute exposure at 5·10^4 cps with 231 ns dead time: generated in segments
    (bounded memory); count, segment-boundary gaps and the 1 kHz tone are right."""
    lam, amp, d, t_exp = 5e4, 2.5e4, 231e-9, 120.0
    sc = _scene(
        [
            {
                "type": "sinusoids",
                "dc_cps": lam,
                "tones": [{"frequency_hz": 1000.0, "amplitude_cps": amp}],
            }
        ],
        exposure_s=t_exp,
        seed=13,
        dead_time_s=d,
    )
    s = simulate(sc, segment_photons=1 << 19)  # ≈ 12 segments
    assert np.all(np.diff(s.ticks) >= round(d / 4e-12) - 1)  # dead time across boundaries
    # the tone makes the throughput ⟨λ/(1+λd)⟩: compute it by quadrature
    ph = np.linspace(0, 2 * np.pi, 4001)[:-1]
    lt = lam + amp * np.cos(ph)
    rho = float(np.mean(lt / (1 + lt * d)))
    sd = math.sqrt(t_exp * rho)  # Poisson upper bound on the spread
    assert abs(s.n - rho * t_exp) < 3.9 * sd
    # phase of the tone, probed at the end (an hour-scale phase reduction check)
    tail = s.ticks[s.ticks > round((t_exp - 1.0) / 4e-12)]
    p_f = np.mean(np.exp(-2j * np.pi * ((tail * 4) % 1000_000_000_000) * 1e-12 * 1000.0))
    assert abs(np.angle(p_f)) < 0.1


def test_segmented_generation_keeps_pulse_phases_exact():
    """Pulse phases of a 50 ns pulse train generated in 40 segments: the segment offsets
    must not move the pulses (exact phase reduction).  χ² of the rounded in-period tick
    against the Gaussian integrated over each 4 ps tick."""
    sc = _scene(
        [
            {
                "type": "pulse_train",
                "repetition_hz": 20e6,
                "fwhm_s": 83e-12,
                "mean_cps": 4e6,
                "delay_s": 17e-9,
            }
        ],
        exposure_s=0.5,
        seed=17,
    )
    s = simulate(sc, segment_photons=50_000)
    k = (s.ticks % 12500) - 4250  # 17 ns = 4250 ticks exactly
    sigma = 83e-12 / (2 * math.sqrt(2 * math.log(2))) / 4e-12  # in ticks
    kk = np.arange(-60, 61)
    counts = np.array([np.sum(k == j) for j in kk])
    assert counts.sum() > s.n - 5
    prob = stats.norm.cdf((kk + 0.5) / sigma) - stats.norm.cdf((kk - 0.5) / sigma)
    x2, p = _chi2_counts(counts, s.n * prob)
    assert p > P_FAIL, (x2, p)


@pytest.mark.parametrize(
    "spec",
    [
        {
            "type": "gated",
            "frequency_hz": 108.0,
            "duty": 1 / 3,
            "phase_rad": 0.4,
            "edge_s": 2e-4,
            "source": {"type": "dc", "rate_cps": 2e5},
        },
        {"type": "led_pwm", "mean_cps": 1e5, "pwm_hz": 250.0, "duty": 0.2},
        {"type": "bulb", "mean_cps": 1.5e5, "mains_hz": 60.0, "modulation": 0.8},
        {"type": "sampled", "values_cps": [1e5, 4e5, 0.0, 2e5, 5e4], "period_s": 4e-3},
        {
            "type": "sampled",
            "values_cps": [1e5, 4e5, 0.0, 2e5],
            "interpolation": "linear",
            "period_s": 3e-3,
            "delay_s": 1e-4,
        },
        {"type": "sampled", "values_cps": [0.0, 3e5, 1e5], "interpolation": "linear"},
    ],
    ids=["gated", "led_pwm", "bulb", "sampled-const", "sampled-linear", "sampled-oneshot"],
)
def test_counts_per_bin_match_the_analytic_integral(spec):
    sc = _scene([spec], exposure_s=0.2, seed=19)
    s = simulate(sc)
    edges = np.linspace(0, 0.2, 2001)
    counts = np.histogram(s.ticks * 4e-12, bins=edges)[0]
    expected = _expected_per_bin(sc, edges)
    x2, p = _chi2_counts(counts, expected)
    assert p > P_FAIL, (x2, p)


def test_projector_counts_follow_the_video():
    """A 16×9 moving-disc video: counts per pixel slot (folded over the loop) vs the
    analytic flux integral per slot (χ²)."""
    spec = {
        "type": "projector",
        "mean_cps": 2e6,
        "slot_s": 36.17e-9 * 1000,
        "line_retrace_s": 1e-5,
        "frame_retrace_s": 2e-4,
        "pattern": {"width": 16, "height": 9, "n_frames": 4, "radius_px": 2.5},
    }
    period = _scene([spec]).built_sources()[0].period_s
    n_loops = 60
    sc = _scene([spec], exposure_s=n_loops * period, seed=23)
    src = sc.built_sources()[0]
    s = simulate(sc)
    u = np.mod(s.ticks * 4e-12, period)
    knots = src.knots
    counts = np.histogram(u, bins=knots)[0]
    expected = src.values * np.diff(knots) * n_loops  # piecewise constant: exact
    # ground truth independent of the sampler: flux at slot midpoints
    mid = 0.5 * (knots[:-1] + knots[1:])
    assert np.allclose(sc.flux(mid), src.values)
    x2, p = _chi2_counts(counts, expected)
    assert p > P_FAIL, (x2, p)
    mean = 2e6 * n_loops * period
    assert abs(s.n - mean) < 4.5 * math.sqrt(mean)


def test_afterpulsing_adds_the_expected_fraction():
    """With probability p per detection (cascading), a dead-time-free detector records
    N/(1−p) detections on average; afterpulses trail detections by Exp(τ)."""
    p_ap, tau = 0.1, 50e-9
    lam, t_exp = 1e5, 1.0
    sc = _scene(
        [{"type": "dc", "rate_cps": lam}],
        exposure_s=t_exp,
        seed=29,
        afterpulse_probability=p_ap,
        afterpulse_delay_s=tau,
    )
    s = simulate(sc)
    mean = lam * t_exp / (1 - p_ap)
    # compound (geometric cascade) variance: λT·(1+p)/(1−p)^2
    sd = math.sqrt(lam * t_exp * (1 + p_ap) / (1 - p_ap) ** 2)
    assert abs(s.n - mean) < 3.9 * sd
    gaps = np.diff(s.ticks) * 4e-12
    short = gaps[gaps < 5 * tau]
    # gaps below 5τ: afterpulses (rate p per detection, Exp(τ)) plus Poisson gaps
    excess = short.size - gaps.size * (1 - math.exp(-lam * 5 * tau))
    assert excess > 0.8 * p_ap * gaps.size * (1 - math.exp(-5))


def test_detect_with_afterpulses_respects_dead_time_and_carries_state():
    rng = np.random.default_rng(3)
    t = np.sort(rng.uniform(0, 1e-3, 5000))
    st = DetectorState()
    d = 200e-9
    a = detect(t[t < 5e-4], 5e-4, d, 0.3, 30e-9, rng, st)
    st.advance(5e-4)
    b = detect(t[t >= 5e-4] - 5e-4, 5e-4, d, 0.3, 30e-9, rng, st) + 5e-4
    both = np.concatenate([a, b])
    assert np.all(np.diff(both) >= d * (1 - 1e-9))
    assert both.size > 0
