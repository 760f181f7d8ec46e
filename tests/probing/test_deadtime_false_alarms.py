"""False alarms after dead-time compensation at 96 % loss stay within the CFAR's α (issue 23).

A spurious line at 130.9 kHz (0.027·dc) was once seen on ``probe --band 0:2e5 --dead-time
250e-9`` of a 1e8 cps dc + 5e7 cps tone at 12,345 Hz over 10 ms.  Over many seeds such lines
appear in about one run in five, each at the band's CFAR threshold carried through the
compensation's gain (≈ 2·√(ln K·N)/W of the detected stream × 1/(1 − loss) ≈ 0.028·dc): they
are the false alarms that α = 1/K allows (one expected per band of K frequencies on a
Poisson stream; the dead-time-regularised detected stream has fewer).

Test: 60 seeds; the number of spurious lines is ≤ 60·K·α = 60 expected at most, and the
test fails only above 90 (Poisson(60) exceeds 90 with probability 1.2·10⁻⁴: the stated
false-failure rate), and every spurious line is below 1.5× the compensated threshold
amplitude; the true line is found in every run with its amplitude within 10 %.
Measured (these seeds): 18 spurious lines in 13 of 60 runs, at 0.88–1.17× that amplitude.
"""

from __future__ import annotations

import math

import pytest

from fluxprobe.probing.plan import parse_band
from fluxprobe.probing.scan import fluxrec
from fluxprobe.probing.simulate import scene_from_dict, simulate

DEAD = 250e-9
F_TONE, DC, AMP = 12345.0, 1e8, 5e7


def _scene(seed: int) -> dict:
    return {
        "name": "dead-time false alarms",
        "exposure_s": 0.01,
        "resolution_s": 4e-12,
        "seed": seed,
        "sources": [
            {
                "type": "sinusoids",
                "dc_cps": DC,
                "tones": [{"frequency_hz": F_TONE, "amplitude_cps": AMP, "phase_rad": 0.4}],
            }
        ],
        "detector": {"dead_time_s": DEAD},
    }


@pytest.mark.slow
def test_spurious_lines_at_96_percent_loss_are_the_cfar_false_alarms():
    n_seeds, spurious, worst = 60, 0, 0.0
    for seed in range(n_seeds):
        stream = simulate(scene_from_dict(_scene(1000 + seed)))
        res = fluxrec(stream, [parse_band("0:2e5")], dead_time_s=DEAD).to_dict()
        bands = res["bands"]
        alpha = bands[0]["alpha"]
        assert sum(b["n_frequencies"] for b in bands) * alpha == pytest.approx(1.0, rel=0.01)
        loss = 1.0 - stream.n / (DC * stream.exposure_s)
        assert loss > 0.95
        thr = 2 * math.sqrt(-math.log(alpha) * stream.n) / stream.exposure_s / (1 - loss)
        true = [c for c in res["components"] if abs(c["frequency"] - F_TONE) < 200]
        assert len(true) == 1 and true[0]["amplitude"] == pytest.approx(AMP, rel=0.1), seed
        for c in res["components"]:
            if abs(c["frequency"] - F_TONE) >= 200:
                spurious += 1
                worst = max(worst, c["amplitude"] / thr)
    assert spurious <= 90, spurious
    assert worst < 1.5, worst
