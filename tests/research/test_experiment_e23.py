"""``fluxprobe experiment e23 --quick`` (seed E.2.3, issue 25 item 7): a pulse train probed
from the first timestamps of a free-running stream, against a synchronised TCSPC histogram,
on the simulated lab.

Ground truth is the simulator's analytic flux: Gaussian pulses of the laser's 83 ps
blurred by the 16 ps jitter, FWHM √(83² + 16²) = 84.5 ps, peaked at the scene's 4.65 ns
after each sync edge, scaled by the dead-time throughput (the simulator's photon count over
its incident expectation).  The run is deterministic (fixed seeds); the bounds are set from
the physics, not from the run: the pulse's timing precision with ~10² photons in it is
σ/√N ≈ 36 ps/√400 ≈ 2 ps (10 ps is 5× that); cutting the spectrum at 11 GHz (2.5 times
the pulse's spectral σ of 4.4 GHz) widens the sharp reconstruction by ≲ 10%.
"""

import json
import math

import pytest
from PIL import Image

from fluxprobe.cli.main import main

FWHM_TRUE = math.hypot(83e-12, 16e-12)
PEAK_TRUE = 4.65e-9


@pytest.fixture(scope="module")
def e23(tmp_path_factory):
    out = tmp_path_factory.mktemp("e23")
    return out


def test_e23_quick_against_the_histogram_and_the_truth(e23, capsys):
    assert main(["experiment", "e23", "--quick", "--output", str(e23)]) == 0
    printed = capsys.readouterr().out
    data = json.loads((e23 / "e23.json").read_text())
    assert data["name"] == "e23" and data["mode"] == "quick"
    rows = {r["method"]: r for r in data["table"]}
    s = data["summary"]
    assert s["probing"]["n_timestamps"] == 400 and s["probing"]["fmax_hz"] == 11e9
    assert s["probing"]["alpha"] == pytest.approx(1 / s["probing"]["n_frequencies"], rel=1e-9)
    assert rows["truth"]["fwhm_s"] == pytest.approx(FWHM_TRUE, rel=1e-3)
    assert rows["truth"]["peak_s"] == pytest.approx(PEAK_TRUE, abs=0.5e-12)
    # the histogram: every photon of the 0.1 s TCSPC stream folded (the sync starts at 0)
    h = rows["histogram"]
    assert h["n_photons"] == s["histogram"]["n_photons"] > 20_000
    assert h["fwhm_s"] == pytest.approx(FWHM_TRUE, rel=0.1)
    assert abs(h["peak_s"] - PEAK_TRUE) < 4e-12  # one 4 ps bin
    # probing, from 66x fewer photons: the same pulse
    p = rows["probing"]
    assert p["n_photons"] == 400 and s["photon_ratio"] > 50
    assert p["fwhm_s"] == pytest.approx(FWHM_TRUE, rel=0.15)
    assert abs(p["peak_s"] - PEAK_TRUE) < 10e-12
    assert abs(s["shift_probing_minus_histogram_s"]) < 10e-12
    # RMSE over the period against the truth's peak height (η from the simulator's count)
    sigma = FWHM_TRUE / (2 * math.sqrt(2 * math.log(2)))
    height = s["throughput"] * 283e3 * 50e-9 / (sigma * math.sqrt(2 * math.pi))
    assert p["rmse_cps"] < 0.01 * height and h["rmse_cps"] < 0.01 * height
    # the numbers printed against the histogram's, with the seed's beside them
    lines = printed.splitlines()
    prow = next(ln for ln in lines if ln.startswith("probing   "))
    hrow = next(ln for ln in lines if ln.startswith("histogram "))
    assert f"{p['fwhm_s'] * 1e12:.1f}" in prow and f"{p['peak_s'] * 1e9:.4f}" in prow
    assert prow.rstrip().endswith("76  4.656") and hrow.rstrip().endswith("72  4.648")
    assert f"{h['fwhm_s'] * 1e12:.1f}" in hrow
    assert "shift probing - histogram" in printed
    im = Image.open(e23 / "e23_pulses.png")
    assert im.size == (1210, 825)  # 11 x 7.5 in at 110 dpi: the three panels
