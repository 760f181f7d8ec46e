"""The scoring of ``bench --reconstruction`` against exact answers.

Ground truth: the simulator's analytic lines and flux (:meth:`Scene.detected_lines`,
:meth:`Scene.detected_flux`); the reconstructions scored here are built from those lines,
so every expected error is exact (0, or a count we constructed).
"""

import math

import numpy as np
import pytest

from fluxprobe.probing.flux import FluxFunction
from fluxprobe.research import bench_reconstruction as br
from fluxprobe.research.bench import pareto


@pytest.fixture(scope="module")
def tones():
    case = next(c for c in br.cases(quick=True) if c.name == "tones")
    return br.prepare(case)


def _truth_flux(prep):
    dc = prep.scene.detected_lines(prep.case.fmax_hz)[0]
    return FluxFunction.from_lines(dc, prep.truth_lines)


def test_the_truth_scores_zero(tones):
    r = br.score(_truth_flux(tones), tones)
    assert r["rmse"] < 1e-6 * np.std(tones.truth_values)
    assert r["missed"] == 0 and r["spurious"] == 0
    assert r["amp_err_rel"] < 1e-12 and r["phase_err_rad"] < 1e-12
    assert all(v < 1e-6 for v in r["rmse_bands"].values())
    # A_ref = 2·sqrt(ln(1/α)·N)/W ≈ 1.29e4 photons/s: all 7 tones (the weakest 1.3e4) count
    assert 1.25e4 < tones.a_ref < 1.3e4
    assert r["expected"] == 7


def test_missed_spurious_and_amplitude_errors_are_counted(tones):
    lines = sorted(tones.truth_lines)
    dc = tones.scene.detected_lines(2e5)[0]
    w = tones.stream.exposure_s
    strong = [ln for ln in lines if ln[1] >= tones.a_ref]
    dropped = strong[0]
    kept = [ln for ln in lines if ln != dropped]
    f, a, p = kept[-1]
    doctored = kept[:-1] + [
        (f + 0.4 / w, 1.1 * a, p + 0.2),  # within 1/W: matched, 10 % and 0.2 rad off
        (f + 0.45 / w, a, p),  # a second report of the same line: spurious
        (77_777.0, 2e4, 0.0),  # no true line within 1/W: spurious
    ]
    r = br.score(FluxFunction.from_lines(dc, doctored), tones)
    assert r["missed"] == 1
    assert r["spurious"] == 2
    errs = sorted([0.0] * 4 + [0.1])  # 5 matched expected lines
    assert r["amp_err_rel"] == pytest.approx(float(np.median(errs)), abs=1e-12)
    # the RMSE of the band holding the dropped line is that line's RMS, ≈ a/√2
    band = [k for k in r["rmse_bands"] if float(k.split("-")[0]) <= dropped[0]][-1]
    assert r["rmse_bands"][band] == pytest.approx(dropped[1] / math.sqrt(2), rel=0.05)


def test_binning_baseline_of_a_flat_truth_is_exact():
    """A step function equal to the truth's mean has RMSE = std of the truth (rmse_rel 1)."""
    case = next(c for c in br.cases(quick=True) if c.name == "tones")
    prep = br.prepare(case)
    mean = float(np.mean(prep.truth_values))
    r = br.score(lambda t: np.full(np.shape(t), mean), prep)
    assert r["rmse_rel"] == pytest.approx(1.0, rel=1e-12)


def test_pareto_takes_its_keys():
    rows = [
        {"seconds": 1.0, "rmse_rel": 0.5},
        {"seconds": 2.0, "rmse_rel": 0.6},  # dominated
        {"seconds": 3.0, "rmse_rel": 0.1},
        {"seconds": 0.5, "rmse_rel": None},  # not scored: ignored
    ]
    assert [r["seconds"] for r in pareto(rows, y="rmse_rel")] == [1.0, 3.0]


def test_grid_starts_with_the_default_and_has_no_duplicates(tones):
    for quick in (True, False):
        g = br.settings_grid(tones, quick)
        assert g[0] == br.default_setting(tones) == br.Setting()
        assert len(set(g)) == len(g)
    labels = [s.label() for s in br.settings_grid(tones, False)]
    assert "exhaustive window=0.1" in labels and "adaptive coarse=0.03333" in labels
