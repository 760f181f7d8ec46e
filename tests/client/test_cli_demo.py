"""``fluxprobe demo --quick``, the README's first command in its quick form, end to end.

The truth is the simulator's: the built-in Figure-1 scene's analytic lines below the quick
plan's 500 MHz (``scene.detected_lines``), read back here independently of the demo's own
comparison.  Deterministic (the scene's fixed seeds): it cannot fail by chance.
"""

from __future__ import annotations

import json

import numpy as np

from fluxprobe.cli.commands.demo import builtin_scene_path
from fluxprobe.cli.main import main
from fluxprobe.probing.simulate import load_scene


def test_demo_quick_finds_the_scenes_lines_and_shows_a_possible_flux(tmp_path):
    out = tmp_path / "demo"
    assert main(["demo", "--quick", "--output", str(out), "-q"]) == 0
    for name in ("result.json", "summary.json", "spectrum.png", "timescales.png", "stream.npy"):
        assert (out / name).stat().st_size > 0, name
    summary = json.loads((out / "summary.json").read_text())
    result = json.loads((out / "result.json").read_text())

    # every line the plan can detect (≥ 1.5× its threshold energy) is found, few others
    assert summary["n_detectable_found"] == summary["n_true_detectable"] > 100
    assert summary["n_spurious"] <= 5
    assert summary["median_rel_amplitude_error"] < 0.05

    # the truth, from the scene itself: each strong true line has a component within 1/W
    scene = load_scene(builtin_scene_path())
    dc_true, lines = scene.detected_lines(500e6)
    w = result["exposure"]
    assert abs(result["dc"] / dc_true - 1) < 0.01  # 77 000 photons/s, Poisson: ±0.4 %
    comps = np.array([c["frequency"] for c in result["components"]])
    strong = [f for f, a, _ in lines if a > 0.1 * dc_true]
    assert strong
    assert all(np.min(np.abs(comps - f)) <= 1.0 / w for f in strong)

    # the four panels show a physically possible flux, labelled
    assert len(summary["timescales"]) == 4
    assert not any(p["below_noise"] for p in summary["timescales"]), summary["timescales"]
    assert summary["shown"].startswith("non-negative kernels")
