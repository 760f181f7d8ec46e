"""Fluxes that are not line spectra: blinking, 1/f drift, a pulsed laser whose power wanders.

Ground truth: the simulator's exact window Fourier coefficients ``c_k = (1/W)∫_0^W φ e^{−2πi
f_k t} dt`` on a 1/W grid (:func:`probing.simulate.fluctuating.window_transform`,
:meth:`~probing.simulate.fluctuating.WanderingSource.window_coefficients`, both checked
against the mean of simulated probes below).  The error of a reconstruction is its RMSE over
the window against the truth restricted to the probed band, exact by Parseval
(:func:`research.metrics.band_rmse`).

Baselines: the seed's FLUXREC sum over the detections (:func:`naive_components`) and the
oracle that knows the truth: it probes exactly the grid frequencies where the true
coefficient carries more power than a probe's noise (``|c_k|² > N/W²``, the ideal
keep-or-kill projection).  "Done when" (issue 11): RMSE below the FLUXREC sum's and within
2× the oracle's.  Each scene is one fixed-seed stream (deterministic); the margins measured
on three seeds each before the low band was Fejér-weighted were ours/FLUXREC = 0.81–0.84
(telegraph), 0.90–0.93 (drift), ours/oracle = 1.39–1.48, 1.39–1.40, 1.21–1.22 (laser); with
the weights (:mod:`probing.lowband`), on the seeds used here: ours/FLUXREC 0.92, 0.91, 0.11,
ours/oracle 1.58, 1.36, 1.21.
"""

import numpy as np
import pytest

from fluxprobe.probing.components import naive_components
from fluxprobe.probing.direct import probe
from fluxprobe.probing.flux import FluxFunction
from fluxprobe.probing.plan import BandSpec
from fluxprobe.probing.scan import fluxrec
from fluxprobe.probing.simulate import scene_from_dict, simulate
from fluxprobe.probing.simulate.fluctuating import window_transform
from fluxprobe.research.baselines import oracle_flux
from fluxprobe.research.metrics import band_rmse

TELEGRAPH = {
    "exposure_s": 10.0,
    "seed": 1,
    "sources": [
        {
            "type": "telegraph",
            "on_cps": 9000,
            "off_cps": 1000,
            "mean_on_s": 0.3,
            "mean_off_s": 0.5,
            "seed": 3,
        }
    ],
}
DRIFT = {
    "exposure_s": 10.0,
    "seed": 1,
    "sources": [
        {
            "type": "drift",
            "mean_cps": 8000,
            "depth": 0.3,
            "exponent": 1.0,
            "fmax_hz": 40,
            "knots": 4000,
            "seed": 3,
        }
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


def _truth(scene, f, w):
    src = scene.built_sources()[0]
    if hasattr(src, "window_coefficients"):
        return src.window_coefficients(f, w, 2e6)
    return window_transform(src, f, w)


def _compare(data, fmin, fmax, f0=0.0):
    scene = scene_from_dict(data)
    st = simulate(scene)
    w = st.exposure_s
    k = np.arange(int((fmin - f0) * w) - 300, int((fmax - f0) * w) + 300)
    f = f0 + k / w
    f = f[f > 0]
    c = _truth(scene, f, w)
    inb = (f >= fmin) & (f <= fmax)
    res = fluxrec(st, [BandSpec(fmin, fmax)])
    ours = res.flux_function()
    parts = [naive_components(s, dc=st.n / w) for s in res.scans]
    naive = FluxFunction(
        st.n / w,
        np.concatenate([p.frequencies for p in parts]),
        np.concatenate([p.amplitudes for p in parts]),
        np.concatenate([p.phases for p in parts]),
    )
    oracle = oracle_flux(st, f[inb & (np.abs(c) ** 2 > st.n / w**2)])
    errs = [band_rmse(x, c * inb, f, w) for x in (ours, naive, oracle)]
    return st, res, errs


@pytest.mark.parametrize(
    ("data", "fmin", "fmax", "f0"),
    [(TELEGRAPH, 0.0, 30.0, 0.0), (DRIFT, 0.0, 50.0, 0.0), (LASER, 1e6 - 50, 1e6 + 50, 1e6)],
    ids=["telegraph", "drift", "wandering-laser"],
)
def test_continuum_beats_fluxrec_sum_and_is_within_twice_the_oracle(data, fmin, fmax, f0):
    st, res, (ours, naive, oracle) = _compare(data, fmin, fmax, f0)
    assert ours < naive, f"RMSE {ours:.1f} not below the FLUXREC sum's {naive:.1f}"
    assert ours < 2.0 * oracle, f"RMSE {ours:.1f} above 2× the oracle's {oracle:.1f}"
    dc = st.n / st.exposure_s
    amps = np.array([c.amplitude for _, c in res.components])
    assert amps.size and amps.max() <= 2.0 * dc
    kinds = {c.kind for _, c in res.components}
    assert "continuum" in kinds
    if data is DRIFT:  # a slowly fluctuating steady source: no deep negative swing
        t = np.linspace(0.0, st.exposure_s, 20_001)
        assert res.flux_function().evaluate(t).min() > -0.25 * dc


def test_exact_window_coefficients_match_simulated_probes():
    """The truth used above: mean of 30 simulated probes within 5 standard errors."""
    for data, f in ((TELEGRAPH, np.arange(1, 4) / 10.0), (LASER, 1e6 + np.arange(-1, 2) / 2.0)):
        scene = scene_from_dict(data)
        w = data["exposure_s"]
        c = _truth(scene, f, w)
        ps = np.array([probe(simulate(scene, seed=s), f) for s in range(30)])
        n = simulate(scene, seed=0).n
        se = np.sqrt(n) / w / np.sqrt(30)
        # each of Re, Im has standard error se/√2; 5σ on |difference| ≤ 5·se
        assert np.all(np.abs(ps.mean(axis=0) - c) < 5 * se)


def test_continuum_components_are_marked_in_the_result():
    scene = scene_from_dict(TELEGRAPH)
    st = simulate(scene)
    out = fluxrec(st, [BandSpec(0.0, 5.0)]).to_dict()
    kinds = [c["kind"] for c in out["components"]]
    assert kinds and set(kinds) <= {"line", "continuum"} and "continuum" in kinds
    assert all(c["amplitude"] <= 2 * out["dc"] for c in out["components"])


def test_low_band_taper_leaves_real_lines_alone():
    """Blinking plus two steady tones in 0–100 Hz (the Fejér-weighted low band of
    :mod:`probing.lowband`): each tone is one line, untapered and unbiased (its amplitude
    within 4σ, σ = √(2N)/W: a false failure < 1e-3 per tone), and the low band stays above
    −0.25·dc.  Measured on seeds 1–3: amplitude errors −1.1σ … 1.5σ, minima −0.12…+0.01·dc."""
    tones = [(37.3, 1500.0, 0.7), (71.13, 800.0, -2.0)]
    blink = dict(TELEGRAPH["sources"][0], seed=4)
    hum = {
        "type": "sinusoids",
        "dc_cps": 2500,
        "tones": [{"frequency_hz": f, "amplitude_cps": a, "phase_rad": p} for f, a, p in tones],
    }
    st = simulate(scene_from_dict({"exposure_s": 10.0, "seed": 1, "sources": [blink, hum]}))
    w = st.exposure_s
    res = fluxrec(st, [BandSpec(0.0, 100.0)])
    sigma = np.sqrt(2 * st.n) / w
    for f, a, _ in tones:
        near = [c for _, c in res.components if abs(c.frequency - f) < 0.5 / w]
        assert [c.kind for c in near] == ["line"], f"{f} Hz: {near}"
        assert abs(near[0].amplitude - a) < 4 * sigma, f"{f} Hz: {near[0].amplitude:.0f} cps"
    t = np.linspace(0.0, w, 20_001)
    assert res.flux_function().evaluate(t).min() > -0.25 * res.dc
