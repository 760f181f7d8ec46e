"""float32 detection is the default, and finds the components float64 finds.

The float32 tier (probing.nufft32) re-tests in double every point with
``|p32| ≥ √thr − δ``, where δ bounds ``|p32 − p64|`` (finufft's float32 tolerance as
``tolerance.achievable`` hands it, × SAFETY, × the ℓ¹ norm M/W, plus the measured point and
weight rounding).  So no line can cross the threshold through float32 error: the detected
grid points are the double scan's, and the fitted components are computed from re-tested
double values.

Ground truth: the float64 option on the same stream (itself tested against exact direct
sums in test_engines.py), on simulator scenes whose lines are placed on the grid with an
expected ``|p_f|`` of exactly √thr (and 3 % either side), so that lines sit inside the margin
on every scene.  Fixed seeds.

False-failure rate.  A correct tier can differ from the float64 scan only where a value
lies within the double scans' own disagreement (≤ 2 × finufft's float64 error term,
≈ 2·10⁻⁶ noise levels, the module docstring's term 3) of the threshold or of a fit's own
decision.  The density of ``|p|`` there is ≤ 1 per noise level per line, so each scene
fails falsely with probability ≤ 8 lines × 4·10⁻⁶ ≈ 3·10⁻⁵, and the 30 scenes below with
< 10⁻³.
"""

import math

import numpy as np
import pytest

from fluxprobe.probing.nufft import NufftSettings
from fluxprobe.probing.plan import parse_band, resolve_bands
from fluxprobe.probing.scan import fluxrec
from fluxprobe.probing.simulate import scene_from_dict, simulate
from fluxprobe.probing.stream import Stream

W = 0.01
Q = 4e-12
SPEC = "1e6:1e8"
N_SCENES = 30
#: expected |p_f| of the placed lines, in units of √thr
AT = (1.0, 1.0, 1.0, 0.97, 1.03, 1.0, 1.5, 0.9)


def _scene(seed: int):
    """A sinusoid scene: dc for M ≈ 5k or 20k photons, lines of AT·√thr on grid points."""
    rng = np.random.default_rng(seed)
    dc = (5e5, 2e6)[seed % 2]
    m = dc * W
    grid = resolve_bands(Stream(np.arange(2), Q, W), [parse_band(SPEC)])[0]
    sqrt_thr = math.sqrt(-math.log(1.0 / grid.count) * m) / W
    ks = rng.choice(np.arange(1000, grid.count - 1000), size=len(AT), replace=False)
    tones = [
        {
            "frequency_hz": float(grid.frequency(np.array([k]))[0]),
            "amplitude_cps": 2.0 * r * sqrt_thr,
            "phase_rad": float(rng.uniform(-math.pi, math.pi)),
        }
        for k, r in zip(ks, AT)
    ]
    scene = scene_from_dict(
        {
            "exposure_s": W,
            "resolution_s": Q,
            "seed": 1000 + seed,
            "sources": [{"type": "sinusoids", "dc_cps": dc, "tones": tones}],
        }
    )
    return simulate(scene), sqrt_thr


def _components(res):
    return [(b, c.frequency, c.coefficient, c.kind) for b, c in res.components]


def test_float32_is_the_default_everywhere():
    import argparse

    from fluxprobe.cli.commands import probe as probe_cmd
    from fluxprobe.contract_jobs import ProbeJob
    from fluxprobe.probing.pipeline import ProbeRequest

    assert NufftSettings().precision == "float32"
    assert ProbeRequest.build(bands=["0:1e3"]).precision == "float32"
    assert ProbeJob.model_fields["precision"].default == "float32"
    sub = argparse.ArgumentParser().add_subparsers()
    probe_cmd.register(sub)
    args = sub.choices["probe"].parse_args(["x.npy", "--band", "0:1e3", "-o", "r.json"])
    assert args.precision == "float32"


@pytest.mark.parametrize("seed", range(N_SCENES))
def test_float32_default_finds_the_components_of_float64(seed):
    s, sqrt_thr = _scene(seed)
    got = fluxrec(s, [parse_band(SPEC)])  # the defaults: float32 detection
    ref = fluxrec(s, [parse_band(SPEC)], settings=NufftSettings(precision="float64"))
    # the default really ran the float32 tier (not a silent double path or another engine)
    st = got.band_stats[0]
    assert st["engine"] == "nufft" and st["precision"] == "float32", st
    assert st["tier"]["subbands"] > 0 and st["tier"].get("retest_full", 0) < st["tier"]["subbands"]
    assert ref.band_stats[0].get("precision") is None  # float64 reports no tier
    # identical detections on the grid
    g, r = got.scans[0], ref.scans[0]
    assert np.array_equal(g.index, r.index) and np.array_equal(g.detected, r.detected)
    noise = math.sqrt(s.n) / s.exposure_s
    assert np.max(np.abs(g.coeff - r.coeff), initial=0.0) < 1e-6 * noise
    # identical component sets: same count, kind and band; frequencies and coefficients to
    # the double engine's accuracy
    a, b = _components(got), _components(ref)
    assert len(a) == len(b) and len(a) >= 1
    for (ba, fa, ca, ka), (bb, fb, cb, kb) in zip(a, b):
        assert (ba, ka) == (bb, kb)
        assert abs(fa - fb) < 1e-6 / s.exposure_s
        assert abs(ca - cb) < 1e-5 * noise
    # the scene has teeth: its lines sit inside the margin δ around the threshold
    delta = st["tier"]["delta_noise"] * noise
    amp = np.abs(r.coeff[r.detected])
    assert np.any(np.abs(amp - sqrt_thr) < 3 * noise)
    assert delta < 0.5 * noise


def test_scenes_put_lines_on_both_sides_of_the_threshold():
    """Across the scenes, lines placed at √thr are found and missed (the decision is the
    re-test's, right at the threshold), and candidates were re-tested and rejected."""
    found = missed = rejected = 0
    for seed in range(0, N_SCENES, 5):
        s, sqrt_thr = _scene(seed)
        got = fluxrec(s, [parse_band(SPEC)])
        sc = got.scans[0]
        det = sc.band.frequency(sc.index[sc.detected])
        tones = [t for src in _scene_tones(seed) for t in src]
        for f, r in tones:
            if r != 1.0:
                continue
            hit = np.any(np.abs(det - f) < 1.5 / s.exposure_s)
            found += hit
            missed += not hit
        tier = got.band_stats[0]["tier"]
        rejected += tier["candidates"] - int(sc.detected.sum())
    assert found >= 3 and missed >= 3, (found, missed)
    assert rejected > 0


def _scene_tones(seed):
    rng = np.random.default_rng(seed)
    grid = resolve_bands(Stream(np.arange(2), Q, W), [parse_band(SPEC)])[0]
    ks = rng.choice(np.arange(1000, grid.count - 1000), size=len(AT), replace=False)
    return [[(float(grid.frequency(np.array([k]))[0]), r) for k, r in zip(ks, AT)]]
