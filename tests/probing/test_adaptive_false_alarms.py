"""What an adaptive plan says about itself, checked empirically (issue 25, item 5).

Two statements of :func:`probing.adaptive.adaptive_fluxrec`'s report:

* ``expected_false_lines`` — ``Σ α·#frequencies`` over the stages that report lines (α =
  1/#freqs per stage, ≈ one false line per stage).  Over K fixed-seed streams of a pure
  noise scene and of a tone scene, the false lines counted (components farther than 8/W
  from every tone of the simulator's analytic flux: a strong line's lobe coefficients sit
  within a few 1/W of it) must not exceed the Poisson upper quantile of the summed
  statement at 10⁻³: the false-failure probability of each check is ≤ 10⁻³ (false lines
  are CFAR exceedances of nearly independent grid regions, hence Poisson-like; the
  0.6/W grid's correlations make them rarer, not commoner).
* ``missed_below_amplitude`` — lines of at least this amplitude in the skipped part are
  found with probability ≥ 0.9 (at the worst offset from the coarse grid; more elsewhere).
  A line of exactly that amplitude at a random frequency of the skipped part, in K
  streams: the count found must not fall below the binomial 10⁻³ quantile of p = 0.9.

The refinement bands alone (above the low band) are held to their own share of the stated
rate the same way.  With the two scenes (two checks each) and the amplitude check the file's
false-failure probability is < 5·10⁻³; the seeds are fixed, so a run is reproducible.

Measured (2-core VM, 200 streams of the 0.1 s demo scene ``tones.json`` at ``--fmax 1e6``):
0.86 false lines per stream against 0.98 stated, 0.73 against 0.98 on pure noise; 13 of
200 tone streams had ≥ 3 false lines (the demo stream, seed 7, is such a one: its 3 lines
at 1.05–1.26× the low band's threshold are raw CFAR exceedances of the stream itself,
energies 18–26 against 16.3).  Before the refinement bands' lines were confirmed by the
photons after the coarse window, those bands held 0.06 false lines per stream against
0.021 stated; 0.01 since.
"""

import logging

import numpy as np
import pytest
from scipy import stats

from fluxprobe.probing.adaptive import AdaptivePlan, adaptive_fluxrec
from fluxprobe.probing.nufft import NufftSettings
from fluxprobe.probing.pipeline import ProbeRequest, run_probe
from fluxprobe.probing.simulate import scene_from_dict, simulate

W, DC, FMAX = 0.05, 200_000.0, 5e5
TONES = ((2000.0, 50_000.0, 0.4), (123_456.7, 80_000.0, 1.1), (345_678.9, 65_000.0, -2.0))
K = 150
FAIL = 1e-3


@pytest.fixture(autouse=True)
def _quiet():
    logging.disable(logging.WARNING)  # thousands of streams: no per-stream log lines
    yield
    logging.disable(logging.NOTSET)


def _stream(seed: int, tones):
    return simulate(
        scene_from_dict(
            {
                "exposure_s": W,
                "resolution_s": 4e-12,
                "seed": seed,
                "sources": [
                    {
                        "type": "sinusoids",
                        "dc_cps": DC,
                        "tones": [
                            {"frequency_hz": f, "amplitude_cps": a, "phase_rad": p}
                            for f, a, p in tones
                        ],
                    }
                ],
            }
        )
    )


def _probe(stream, req, first: bool):
    """``run_probe``'s adaptive plan: its report, bands and component frequencies, from
    ``adaptive_fluxrec`` with the request's plan and settings (the RESULT.json view and its
    display are not what is counted: 17 % of a stream's CPU); the first stream of each
    scene is also run through ``run_probe`` and must give the same."""
    res = adaptive_fluxrec(
        stream,
        req.required_fmax_hz(),
        AdaptivePlan(alpha=req.alpha, allow_aliasing=req.allow_aliasing),
        settings=NufftSettings(eps=req.eps, precision=req.precision),
    )
    rep, bands = res.engine["adaptive"], res.band_stats
    freqs = [c.frequency for _, c in res.components]
    if first:
        r = run_probe(stream, req)
        assert [c["frequency"] for c in r["components"]] == freqs
        key = ("fmin", "fmax", "alpha", "n_frequencies", "n_detected")
        assert [[b[x] for x in key] for b in r["bands"]] == [[b[x] for x in key] for b in bands]
        assert r["adaptive"]["mode"] == rep["mode"]
        assert r["adaptive"]["expected_false_lines"] == rep["expected_false_lines"]
    return rep, bands, freqs


@pytest.mark.parametrize("scene", ["noise", "tones"])
def test_false_lines_do_not_exceed_the_stated_rate(scene):
    tones = TONES if scene == "tones" else ()
    truth = np.array([f for f, _, _ in tones])
    req = ProbeRequest.build(fmax_hz=FMAX).validate()
    false_lines, stated = 0, 0.0
    refined, stated_refined = 0, 0.0  # above the low band: the refinement bands alone
    for k in range(K):
        rep, bands, freqs = _probe(
            _stream(50_000 + 1000 * (scene == "tones") + k, tones), req, k == 0
        )
        assert rep["mode"] == "adaptive"
        # α = 1/#freqs per stage: about one false line per line-reporting stage
        assert 0.5 < rep["expected_false_lines"] < 3.5
        stated += rep["expected_false_lines"]
        low = rep["low_band"]
        above = [b for b in bands if b["fmin"] > low]
        stated_refined += sum(b["alpha"] * b["n_frequencies"] for b in above)
        for f in freqs:
            if truth.size == 0 or np.min(np.abs(truth - f)) > 8 / W:
                false_lines += 1
                refined += f > low
    assert false_lines <= stats.poisson.isf(FAIL, stated), (false_lines, stated)
    # the refinement bands sit on coarse detections; their lines are confirmed by the
    # photons after the coarse window (without that, ≈ 3× their α was measured)
    assert refined <= stats.poisson.isf(FAIL, stated_refined), (refined, stated_refined)


def test_lines_above_the_stated_amplitude_are_found():
    """A line at ``missed_below_amplitude`` (the report's own figure, from one noise stream
    of this exposure and rate) in the skipped part: found in ≥ 90% of streams."""
    req = ProbeRequest.build(fmax_hz=FMAX)
    ref = run_probe(_stream(1, ()), req)["adaptive"]
    amp = ref["missed_below_amplitude"]
    assert ref["coarse_threshold_amplitude"] < amp < DC
    rng = np.random.default_rng(25)
    n, found = 60, 0
    for k in range(n):
        f = float(rng.uniform(ref["low_band"] + 5e3, FMAX - 5e3))  # in the skipped part
        r = run_probe(_stream(70_000 + k, ((f, amp, float(rng.uniform(-3, 3))),)), req)
        fs = np.array([c["frequency"] for c in r["components"]])
        found += bool(fs.size and np.min(np.abs(fs - f)) < 2 / W)
    assert found >= stats.binom.ppf(FAIL, n, 0.9), found
