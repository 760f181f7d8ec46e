"""`fluxprobe bench --reconstruction --quick`: rows carry errors against the simulator's truth.

The checks compare methods on fixed-seed streams (deterministic; the margins are stated).
The run's wall time is reported in the JSON, not asserted (a loaded machine varies 1.6x+).
"""

import json
import math
import subprocess
import sys

import pytest


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("recon")
    p = subprocess.run(
        [sys.executable, "-m", "fluxprobe.cli", "bench", "--reconstruction", "--quick", "-o", out],
        capture_output=True,
        text=True,
        timeout=400,
    )
    assert p.returncode == 0, p.stderr
    return out, json.loads((out / "reconstruction.json").read_text())


def _rows(rep, scene):
    return [r for r in rep["rows"] if r["scene"] == scene and "skipped" not in r]


def test_every_scene_has_scored_rows_and_a_plot(report):
    out, rep = report
    assert rep["complete"] and rep["quick"]
    scenes = {r["scene"] for r in rep["rows"]}
    assert scenes == {
        "tones",
        "pulse_train",
        "figure1",
        "deadtime",
        "drift",
        "telegraph",
        "drift_1f",
    }
    for scene in scenes:
        rows = _rows(rep, scene)
        methods = {r["method"] for r in rows}
        assert {"fluxrec-exhaustive", "seed-fluxrec-sum", "binning"} <= methods
        for r in rows:
            assert r["seconds"] >= 0 and math.isfinite(r["rmse"]) and r["rmse_rel"] > 0
            if r["method"].startswith("fluxrec"):
                assert r["frequencies"] > 0 and r["missed"] <= r["expected"]
        assert (out / f"reconstruction-{scene}.png").stat().st_size > 10_000
    assert sum(1 for r in rep["rows"] if r.get("default")) == 7
    md = (out / "reconstruction.md").read_text()
    assert md.count("\n| ") >= len(rep["rows"])


def test_tones_default_beats_the_seed_sum_and_the_joint_oracle_is_best(report):
    rows = _rows(report[1], "tones")
    by = {(r["method"], r["setting"]): r for r in rows}
    default = next(r for r in rows if r.get("default"))
    seed = next(r for r in rows if r["method"] == "seed-fluxrec-sum")
    oracle = by[("oracle (joint)", "7 true frequencies, leakage removed")]
    # measured at the commit of this test: default 0.26, seed sum 0.65, oracle 0.064
    assert default["rmse"] < 0.6 * seed["rmse"]
    assert oracle["rmse"] < 0.8 * min(r["rmse"] for r in rows if r is not oracle)
    # the seed's sum reports every lobe point: spurious lines; the lobe fit does not
    assert seed["spurious"] >= 5 > by[("fluxrec-exhaustive", "exhaustive")]["spurious"]


@pytest.mark.parametrize("scene", ["telegraph", "drift_1f"])
def test_non_line_scenes_beat_the_seed_sum_and_binning(report, scene):
    """Blinking and 1/f drift (part 2's continuum): the exhaustive lobe fit's RMSE against
    the truth is below the seed's FLUXREC sum's and well below timestamp binning's
    (measured at the commit of this test: telegraph 2.08·10⁴ against 2.49·10⁴ and
    ≥ 4.08·10⁴; drift_1f 2.20·10⁴ against 2.68·10⁴ and ≥ 4.00·10⁴)."""
    rows = _rows(report[1], scene)
    ours = next(r for r in rows if r["setting"] == "exhaustive")
    seed = next(r for r in rows if r["method"] == "seed-fluxrec-sum")
    binning = min(r["rmse"] for r in rows if r["method"] == "binning")
    assert ours["rmse"] < 0.95 * seed["rmse"]
    assert ours["rmse"] < 0.7 * binning
    assert ours["missed"] == 0 and ours["expected"] == 1  # the 4321 Hz tone


def test_dead_time_compensation_is_what_recovers_the_incident_flux(report):
    rows = _rows(report[1], "deadtime")
    on = next(r for r in rows if r["setting"] == "exhaustive dead_time=True")
    off = next(r for r in rows if r["setting"] == "exhaustive")
    # uncompensated: amplitudes ≈ halved (φd ≈ 0.46), RMSE ≈ the truth's std
    assert on["rmse"] < 0.3 * off["rmse"]
    assert on["amp_err_rel"] < 0.1 < off["amp_err_rel"]


def test_pulse_scores_against_the_true_pulse(report):
    rows = _rows(report[1], "pulse_train")
    hist = next(r for r in rows if r["setting"] == "bin=16ps")
    oracle = next(r for r in rows if r["method"] == "oracle (seed)")
    for r in (hist, oracle):
        p = r["pulse"]
        assert p["fwhm_true_ps"] == pytest.approx(80.0, abs=0.5)  # the scene's 80 ps pulse
        assert abs(p["fwhm_ps"] - 80.0) < 10.0 and abs(p["peak_shift_ps"]) < 10.0
