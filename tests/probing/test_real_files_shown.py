"""On the real PicoQuant files (``../shared/data/real``), what ``fluxprobe plot`` shows at
its four timescales does not go below zero beyond its noise (issue 24), where the sharp
sum does.

Each file is probed as a user would (``fluxprobe probe FILE --fmax 2e8``: the adaptive
plan, the T3 files' sync combs included) and drawn by ``fluxprobe plot``'s own function;
every panel's shown flux (10 000 points) must stay above −4 pointwise sd
(:meth:`FluxFunction.noise_sd`), and RESULT.json's ``display.timescales`` say the same.
Deterministic (a fixed file, a fixed plan): it cannot fail by chance.  Skipped when the
folder is absent.

The same files with the low band in front (``--band 0:1e3``, the bands' default step and
window, and the adaptive ``--fmax 1e6``) check RESULT.json's ``display.timescales`` only
(no figure: a few seconds each): nothing below zero beyond the noise, and more, no
timescale's minimum below −0.01·dc.  Before the low band's lines were left in its Fejér
series where they ring, the MicroTime bead scan at ``--fmax 1e6`` went to −0.056…−0.065·dc
on all four timescales (between the bead bursts, the 90–119 Hz lines added at constant
amplitude to a flux ~0) and ``hydraharp_v20_t3.ptu`` to −0.054·dc at 0.3 s; measured now:
+0.002…+0.39·dc.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

REAL = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "real"
FILES = [
    "hydraharp_v10_t3.ptu",
    "hydraharp_v20_t3.ptu",
    "picoharp300_single_emitter_trace1.pt3",
    "microtime200_hh400_beads_t3_image.ptu",
]


@pytest.mark.parametrize("name", FILES, ids=["v10", "v20", "pt3", "microtime"])
def test_plot_shows_nothing_below_zero_beyond_the_noise(name, tmp_path, capsys):
    if not (REAL / name).is_file():
        pytest.skip(f"real data file {REAL / name} not present")
    from fluxprobe.cli import plots
    from fluxprobe.cli.main import main

    out = tmp_path / "r.json"
    assert main(["probe", str(REAL / name), "--fmax", "2e8", "-o", str(out), "-q"]) == 0
    result = json.loads(out.read_text())
    shown = plots.plot_result(result, tmp_path / "r.png")
    assert len(shown) == 4
    for panel in shown:
        assert not panel["below_noise"], (name, panel)
    for ts in result["display"]["timescales"]:
        assert not ts["below_noise"], (name, ts)
    # the components are the unbiased ones: the display only weights them
    assert len(result["display"]["weights"]) == len(result["components"])


@pytest.mark.parametrize("plan", [["--band", "0:1e3"], ["--fmax", "1e6"]], ids=["band", "1e6"])
@pytest.mark.parametrize("name", FILES, ids=["v10", "v20", "pt3", "microtime"])
def test_low_band_plans_show_nothing_below_zero(name, plan, tmp_path):
    if not (REAL / name).is_file():
        pytest.skip(f"real data file {REAL / name} not present")
    from fluxprobe.cli.main import main

    out = tmp_path / "r.json"
    assert main(["probe", str(REAL / name), *plan, "-o", str(out), "-q"]) == 0
    result = json.loads(out.read_text())
    timescales = result["display"]["timescales"]
    assert len(timescales) == 4
    for ts in timescales:
        assert not ts["below_noise"], (name, plan, ts)
        assert ts["min_over_dc"] > -0.01, (name, plan, ts)
    for g in result["display"]["groups"]:
        if g["kind"] == "low_band" and "min_over_dc" in g:
            assert g["min_over_dc"] > -0.01 or g.get("lines") == "added", (name, plan, g)
