"""``fluxprobe probe --fmax`` says on stderr, in one line, what its adaptive plan left out:
the line is RESULT.json's ``adaptive.summary``, and its numbers are the report's (the
fraction skipped, the amplitude below which lines may be missed, the false lines its α
states); an exhaustive or banded run prints nothing of the kind."""

import json

from .test_cli_probe import run, tones  # noqa: F401  (the module's simulated tones.npy)


def test_adaptive_plan_prints_one_line_of_what_it_skipped(tones, tmp_path):  # noqa: F811
    out = tmp_path / "r.json"
    p = run("probe", tones, "--fmax", "1e6", "-o", out, "-q")
    assert p.returncode == 0, p.stderr
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, p.stderr
    rep = json.loads(out.read_text())["adaptive"]
    assert lines[0] == f"fluxprobe: adaptive plan: {rep['summary']}"
    assert f"skipped {100 * rep['fraction_skipped']:.1f}% of 0–1 MHz" in lines[0]
    assert f"lines below {rep['missed_below_amplitude']:.3g} photons/s" in lines[0]
    assert f"{rep['expected_false_lines']:.2g} false lines expected" in lines[0]
    assert rep["fraction_skipped"] > 0.9
    assert rep["missed_below_amplitude"] > rep["coarse_threshold_amplitude"]
    p = run("probe", tones, "--fmax", "1e5", "--exhaustive", "-o", out, "-q")
    assert p.returncode == 0 and p.stderr == "", p.stderr
