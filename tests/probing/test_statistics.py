"""The seed's distributions, checked empirically (Propositions 2–4, Corollaries 1–2, Eq. 56).

Ground truth comes from the simulator's analytic flux (quadrature of φ), never from the
code under test.  Each z-type check uses a 4.5σ bound (two-sided false-failure probability
6.8e-6); KS tests use p > 1e-4.  With the ~25 checks below the suite's false-failure
probability is < 2e-3 per fresh seed; the seeds are fixed, so a run is reproducible.
"""

import numpy as np
import pytest
from scipy import stats

from fluxprobe.errors import AliasingError
from fluxprobe.probing.cfar import energy, energy_threshold
from fluxprobe.probing.direct import probe
from fluxprobe.probing.nufft import scan_band
from fluxprobe.probing.plan import parse_band, resolve_bands
from fluxprobe.probing.simulate.sources import DCSource, SinusoidSource
from fluxprobe.probing.stream import Stream

Q = 4e-12
W = 1e-3  # window of each realisation
DC, A, G, PSI = 2e5, 1.2e5, 20e3, 0.7  # φ(t) = DC + A cos(2πGt + ψ); 20 periods per window
T = 4000  # realisations
Z = 4.5


def _realisations(source, n_real, seed):
    """Independent streams of one flux on [0, W): consecutive windows of one long stream
    (the flux is W-periodic, and Poisson increments are independent)."""
    rng = np.random.default_rng(seed)
    t = np.sort(source.sample(n_real * W, rng))
    ticks = np.floor(t / Q + 0.5).astype(np.int64)
    n_w = round(W / Q)
    which = ticks // n_w
    bounds = np.searchsorted(which, np.arange(n_real + 1))
    out = []
    for i in range(n_real):
        seg = ticks[bounds[i] : bounds[i + 1]] - i * n_w
        if seg.size:
            out.append(Stream(seg, Q, W))
    return out


def _quad(fun):
    """(1/W²)∫_0^W fun(t) φ(t) dt by dense midpoint quadrature of the analytic flux."""
    n = 2_000_000
    t = (np.arange(n) + 0.5) * (W / n)
    phi = DC + A * np.cos(2 * np.pi * G * t + PSI)
    return float(np.sum(fun(t) * phi) * (W / n)) / W**2


@pytest.fixture(scope="module")
def measurements():
    src = SinusoidSource(DC, ((G, A, PSI),))
    streams = _realisations(src, T, seed=101)
    freqs = np.array([G, 33_333.0, 51_000.0])
    p = np.array([probe(s, freqs) for s in streams])
    n = np.array([s.n for s in streams])
    return freqs, p, n


def test_probing_mean_is_the_inner_product(measurements):
    """Proposition 3 / Eq. 44: E[p_f(T)] = ⟨p_f, φ⟩ (real and imaginary parts)."""
    freqs, p, _ = measurements
    for j, f in enumerate(freqs):
        mu_re = _quad(lambda t, f=f: np.cos(2 * np.pi * f * t)) * W
        mu_im = _quad(lambda t, f=f: -np.sin(2 * np.pi * f * t)) * W
        for x, mu in ((p[:, j].real, mu_re), (p[:, j].imag, mu_im)):
            z = (x.mean() - mu) / (x.std(ddof=1) / np.sqrt(x.size))
            assert abs(z) < Z, (f, mu, x.mean())


def test_probing_variance_and_covariance(measurements):
    """Proposition 3 (var = ⟨p², φ⟩), Corollary 1 (Re/Im covariance ½⟨sin 4πft, φ⟩) and
    Proposition 4 (covariance across frequencies = ∫p₁p₂φ)."""
    freqs, p, _ = measurements
    t_se = np.sqrt(2.0 / T)  # relative standard error of a sample variance (near-normal)
    for j, f in enumerate(freqs):
        v_re = _quad(lambda t, f=f: np.cos(2 * np.pi * f * t) ** 2)
        v_im = _quad(lambda t, f=f: np.sin(2 * np.pi * f * t) ** 2)
        assert abs(p[:, j].real.var(ddof=1) / v_re - 1) < Z * t_se * 1.2
        assert abs(p[:, j].imag.var(ddof=1) / v_im - 1) < Z * t_se * 1.2
        c_ri = _quad(lambda t, f=f: -np.cos(2 * np.pi * f * t) * np.sin(2 * np.pi * f * t))
        emp = np.cov(p[:, j].real, p[:, j].imag)[0, 1]
        se = np.sqrt(v_re * v_im / T)
        assert abs(emp - c_ri) < Z * se
    # across frequencies: Re p_{f0} vs Re p_{f1}, Re p_{f0} vs Im p_{f2}
    f0, f1, f2 = freqs
    for a, b, fa, fb in (
        (
            p[:, 0].real,
            p[:, 1].real,
            lambda t: np.cos(2 * np.pi * f0 * t),
            lambda t: np.cos(2 * np.pi * f1 * t),
        ),
        (
            p[:, 0].real,
            p[:, 2].imag,
            lambda t: np.cos(2 * np.pi * f0 * t),
            lambda t: -np.sin(2 * np.pi * f2 * t),
        ),
    ):
        cov = _quad(lambda t, fa=fa, fb=fb: fa(t) * fb(t))
        se = np.sqrt(a.var() * b.var() / T)
        assert abs(np.cov(a, b)[0, 1] - cov) < Z * se


def test_probing_energy_is_chi2_two_dof(measurements):
    """Corollary 2: off-signal energy 2W²|p|²/N ~ χ²₂; on-signal its mean is 2 + λ."""
    freqs, p, n = measurements
    e_off = energy(p[:, 1], n, W)
    assert stats.kstest(e_off, stats.chi2(2).cdf).pvalue > 1e-4
    # on signal: non-central χ²₂ with λ = μ₁²/Σ₁₁ + μ₂²/Σ₂₂ (Eq. 37), Σ from Eq. 54
    mu = p[:, 0].mean()
    n_mean = n.mean()
    lam = 2 * W**2 * abs(mu) ** 2 / n_mean
    e_on = energy(p[:, 0], n, W)
    z = (e_on.mean() - (2 + lam)) / (e_on.std(ddof=1) / np.sqrt(T))
    assert abs(z) < Z


def test_cfar_false_alarm_rate_on_a_dc_stream():
    """Eq. 52–56: on a 1/W grid (independent coefficients) of a DC stream, the fraction of
    detections is α.  300 streams × 1000 frequencies at α = 0.01: 3000 expected, binomial."""
    streams = _realisations(DCSource(DC), 300, seed=7)
    alpha = 0.01
    hits = trials = 0
    for s in streams:
        band = resolve_bands(s, [parse_band(f"{2 / W}:{1001 / W}:{1 / W}")], alpha=alpha)[0]
        sc = scan_band(band)
        hits += sc.n_detected
        trials += band.count
    expect = alpha * trials
    sd = np.sqrt(trials * alpha * (1 - alpha))
    assert abs(hits - expect) < Z * sd, (hits, expect)


def test_dc_sidelobes_do_not_become_detections():
    """A bright DC stream scanned next to DC on a 0.6/W grid: without removing the DC lobe,
    its sidelobes would pass CFAR out to ~√(2N/(π²·thr)) bins; with it, (almost) none."""
    rng = np.random.default_rng(3)
    w = 0.01
    t = np.sort(rng.uniform(0, w, 200_000))
    s = Stream(np.floor(t / Q + 0.5).astype(np.int64), Q, w)
    band = resolve_bands(s, [parse_band(f"{0.6 / w}:{300 / w}:{0.6 / w}")])[0]
    sc = scan_band(band)
    # 1/#freqs: one false alarm expected on average; P(≥ 4) < 2%·…; 6 is far out (p < 6e-4)
    assert sc.n_detected <= 6
    # and the raw DC sidelobes really are there (the test is sensitive)
    f = band.frequency(np.arange(1, 20))
    raw = probe(s, f)
    assert np.any(np.abs(raw) ** 2 > band.threshold_power)


def test_aliasing_proposition_2():
    """Quantized timestamps: f + 1/Q is indistinguishable from f, and 1/Q − f gives the
    conjugate; probing above 1/(2Q) is refused unless asked for."""
    rng = np.random.default_rng(9)
    ticks = np.sort(rng.integers(0, 10**9, 500))
    s = Stream(ticks, Q, 10**9 * Q)
    f = 37.123456e9
    fq = 1 / Q
    a, b, c = probe(s, [f, f + fq, fq - f], allow_aliasing=True)
    assert abs(a - b) < 1e-9 * abs(a) + 1e-6
    assert abs(a - np.conj(c)) < 1e-9 * abs(a) + 1e-6
    with pytest.raises(AliasingError, match="Nyquist"):
        probe(s, [0.5 / Q * 1.0001])
    with pytest.raises(AliasingError, match="Nyquist"):
        resolve_bands(s, [parse_band("1e9:200e9")])
    assert energy_threshold(0.01) == pytest.approx(-2 * np.log(0.01))
