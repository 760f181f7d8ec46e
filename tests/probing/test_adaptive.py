"""Scene-adaptive plans: same strong lines as the exhaustive scan, far fewer frequencies."""

import json

import numpy as np
import pytest

from fluxprobe.probing.adaptive import AdaptivePlan, adaptive_fluxrec, find_fundamentals
from fluxprobe.probing.plan import parse_band
from fluxprobe.probing.scan import fluxrec
from fluxprobe.probing.simulate import load_scene, scene_from_dict, simulate


def test_find_fundamentals_follows_combs_and_ignores_chance_matches():
    f0, f1 = 3_000_137.0, 58.7
    lines = np.r_[f0 * np.arange(1, 40) + 0.01, f1 * np.array([1, 2, 3]), 12_345.6]
    got = find_fundamentals(lines, tol_hz=2.0)
    assert len(got) == 2
    (a, ka), (b, kb) = sorted(got)
    assert abs(a - f1) < 0.01 and ka == 3  # the laser lines are not harmonics of 58.7 Hz
    assert abs(b - f0) < 0.01 and kb == 39
    assert find_fundamentals(np.array([100.0, 233.0, 1234.5]), tol_hz=1.0) == []


@pytest.mark.parametrize("max_harmonics", [5000, 6])
def test_adaptive_plan_finds_the_exhaustive_scans_strong_lines(tmp_path, max_harmonics):
    # max_harmonics=6: combs are completed only to k = 6, so the coarse lines put off to
    # them must come back through the one-by-one refinement of unexplained lines
    data = json.loads(open("probing/scenes/figure1.json").read())
    data["exposure_s"] = 0.2
    s = simulate(scene_from_dict(data))
    fmax = 5e7
    ex = fluxrec(s, [parse_band(f"0:{fmax!r}")])
    ad = adaptive_fluxrec(s, fmax, AdaptivePlan(max_harmonics=max_harmonics))
    rep = ad.engine["adaptive"]
    thr = {i: b["threshold_energy"] for i, b in enumerate(ex.band_stats)}
    strong = [c for b, c in ex.components if c.energy >= 1.5 * thr[b]]
    assert len(strong) >= 10
    af = np.array([c.frequency for _, c in ad.components])
    found = sum(np.min(np.abs(af - c.frequency)) < 1.0 / s.exposure_s for c in strong)
    assert found >= 0.99 * len(strong)
    assert rep["frequencies_probed"] < 0.5 * rep["exhaustive_frequencies"]
    assert rep["fraction_skipped"] > 0.9
    assert rep["coarse_threshold_amplitude"] > rep["exhaustive_threshold_amplitude"]
    assert any(abs(f["frequency"] - 3_000_137.0) < 1.0 for f in rep["fundamentals"])
    assert "photons/s" in rep["given_up"]
    assert (rep["n_deferred_refined"] > 0) == (max_harmonics == 6)


def test_probe_cli_fmax_is_adaptive(tmp_path):
    import subprocess
    import sys

    st = tmp_path / "t.npy"
    assert (
        subprocess.run(
            [
                sys.executable,
                "-m",
                "fluxprobe.cli",
                "simulate",
                "probing/scenes/tones.json",
                "-o",
                st,
            ]
        ).returncode
        == 0
    )
    r = tmp_path / "r.json"
    p = subprocess.run(
        [sys.executable, "-m", "fluxprobe.cli", "probe", st, "--fmax", "1e6", "-o", r, "-q"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert p.returncode == 0, p.stderr
    res = json.loads(r.read_text())
    assert res["adaptive"]["mode"] == "adaptive"
    scene = load_scene("probing/scenes/tones.json")
    for f, _, _ in scene.lines(1e6)[1]:
        assert any(abs(c["frequency"] - f) < 5.0 for c in res["components"])
