"""``fluxprobe probe`` inputs through the CLI: measured exposure, exact times, 0 Hz,
channels, the component table and plots.  Real subprocesses, real files.

Ground truth: photon counts and durations from ``../shared/data/real/README.md`` (read by
ptufile and tttrlib), and exact Fraction arithmetic for phases.
"""

from __future__ import annotations

import json
import math
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

from .test_cli_probe import assert_one_line_error, run, run_main

REAL = Path(__file__).resolve().parents[3] / "shared" / "data" / "real"

# name: ({channel: photons}, duration s) from the README
REAL_FILES = {
    "hydraharp_v10_t3.ptu": ({0: 48_001, 1: 46_559}, 30.0),
    "hydraharp_v20_t3.ptu": ({0: 45_012, 1: 32_871}, 10.0),
    "microtime200_hh400_beads_t3_image.ptu": ({0: 52_833, 1: 20_954}, 10.556),
    "picoharp300_single_emitter_trace1.pt3": ({0: 1_803, 1: 106_015}, 120.0),  # ch1, ch2
}

TWO_M40 = "0.0000000000009094947017729282379150390625"  # 2^-40 s, exactly


@pytest.fixture
def real_dir() -> Path:
    if not REAL.is_dir():
        pytest.skip(f"real data folder {REAL} not present")
    return REAL


def _freqs(tmp_path, *freqs) -> Path:
    f = tmp_path / "f.txt"
    f.write_text("\n".join(map(repr, freqs)) + "\n")
    return f


def _exact_p(ticks, f_hz: float, q: Fraction, w: Fraction) -> complex:
    """p_f = (1/W) Σ exp(−2πi f·n·Q), with f·n·Q reduced mod 1 exactly."""
    f = Fraction(f_hz)  # the float's exact binary value
    s = 0j
    for n in ticks:
        c = (f * int(n) * q) % 1
        s += complex(math.cos(2 * math.pi * float(c)), -math.sin(2 * math.pi * float(c)))
    return s / float(w)


@pytest.mark.parametrize("name", sorted(REAL_FILES))
def test_real_file_dc_is_photons_over_measured_exposure(real_dir, tmp_path, name):
    counts, duration = REAL_FILES[name]
    out = tmp_path / "r.json"
    runner = run if name == min(REAL_FILES) else run_main  # one real process, three here
    p = runner("probe", real_dir / name, "--frequencies", _freqs(tmp_path, 0.0, 1.0), "-o", out)
    assert p.returncode == 0, p.stderr
    r = json.loads(out.read_text())
    total = sum(counts.values())
    assert r["dc"] == pytest.approx(total / duration, rel=0.01)
    assert r["n_timestamps"] == total and r["exposure"] == pytest.approx(duration, rel=0.01)
    assert r["exposure_source"] == "TTResult_StopAfter" and r["channels"] == [0, 1]
    assert [c["frequency"] for c in r["components"]] == [1.0]  # 0 Hz is the dc
    merged = [ln for ln in p.stderr.splitlines() if "merging detector channels 0, 1" in ln]
    assert len(merged) == 1 and "--channel" in merged[0]
    assert "dc " in p.stdout and "TTResult_StopAfter" in p.stdout  # the report's header
    warned = [ln for ln in p.stderr.splitlines() if "WARNING fluxprobe." in ln]
    if name.startswith("microtime200"):  # set to 21 s, stopped after 10.559 s: one line
        assert len(warned) == 1 and "set to 21 s" in warned[0] and "10.559 s" in warned[0]
    else:
        assert warned == []
    # one channel: its own photons over the same exposure, no merge notice
    p = run(
        "probe", real_dir / name, "--channel", "1", "--frequencies", _freqs(tmp_path, 1.0),
        "-o", out, "-q",
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    r = json.loads(out.read_text())
    assert r["channels"] == [1] and "merging" not in p.stderr
    assert r["dc"] == pytest.approx(counts[1] / duration, rel=0.01)


def test_real_file_band_table_and_plots(real_dir, tmp_path):
    out, png, png2 = tmp_path / "r.json", tmp_path / "s.png", tmp_path / "all.png"
    p = run(
        "probe", real_dir / "hydraharp_v20_t3.ptu", "--band", "100:400@1", "-o", out,
        "--plot", png,
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    r = json.loads(out.read_text())
    # the table: strongest first, as many rows as components (≤ 10)
    rows = [ln.split() for ln in p.stdout.splitlines()]
    rows = [row for row in rows if len(row) == 6 and row[0].isdigit()]
    amps = sorted((c["amplitude"] for c in r["components"]), reverse=True)
    assert len(rows) == min(10, len(amps)) > 0
    assert [float(row[2]) for row in rows] == pytest.approx(amps[: len(rows)], rel=1e-4)
    # the saved spectrum: each band's envelope on its grid, with the band's threshold
    assert len(r["spectrum"]) == len(r["bands"])
    for sp in r["spectrum"]:
        band = r["bands"][sp["band"]]
        assert sp["threshold"] == band["threshold"]
        f = np.array(sp["frequency"])
        assert len(f) <= 1024 and band["fmin"] <= f.min() and f.max() <= band["fmax"]
    p = run("plot", out, "-o", png2)
    assert p.returncode == 0 and p.stderr == "", p.stderr
    import matplotlib.image

    spec, full = matplotlib.image.imread(png), matplotlib.image.imread(png2)
    # one 3.2-inch row per band; plot adds four 2.6-inch timescale rows (110 dpi)
    assert spec.shape[0] == round(110 * 3.2 * len(r["bands"]))
    assert full.shape[0] == round(110 * (3.2 * len(r["bands"]) + 4 * 2.6))
    assert_one_line_error(run("plot", tmp_path / "none.json", "-o", png2), "cannot read")
    (tmp_path / "x.json").write_text('{"a": 1}')
    assert_one_line_error(run("plot", tmp_path / "x.json", "-o", png2), "not a fluxprobe")


def test_exact_resolution_text_keeps_every_digit(tmp_path):
    """2^-40 s as its exact decimal: phases at 2^52 ticks near 549 GHz are exact; the float
    9.094947017729282e-13 would be off by ≈ 0.6 rad here (checked below)."""
    ticks = np.array([2**52, 2**52 + 12_345, 2**52 + 999_999_937], np.int64)
    np.save(tmp_path / "t.npy", ticks)
    f = 549.7e9
    out = tmp_path / "r.json"
    p = run(
        "probe", tmp_path / "t.npy", "--resolution", TWO_M40, "--frequencies",
        _freqs(tmp_path, f), "-o", out, "-q",
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    r = json.loads(out.read_text())
    q = Fraction(1, 2**40)
    assert r["resolution_exact"] == str(q)
    w = (int(ticks[-1]) + 1) * q
    want = _exact_p(ticks, f, q, w)
    (c,) = r["components"]
    assert c["amplitude"] == pytest.approx(2 * abs(want), rel=1e-9, abs=1e-12)
    assert abs(np.angle(np.exp(1j * (c["phase"] - np.angle(want))))) < 1e-6
    rounded = _exact_p(ticks, f, Fraction(repr(float(TWO_M40))), w)
    assert abs(np.angle(want / rounded)) > 0.3  # the test can tell the two apart


@pytest.mark.parametrize("text, q", [("1/256e9", Fraction(1, 256 * 10**9)), ("1/3e12", None)])
def test_fraction_resolution(tmp_path, text, q):
    q = q or Fraction(1, 3 * 10**12)
    ticks = np.array([10**11, 10**11 + 7, 7 * 10**11 + 1], np.int64)  # < 3.001 s
    np.save(tmp_path / "t.npy", ticks)
    f = 123.456789e9
    out = tmp_path / "r.json"
    p = run(
        "probe", tmp_path / "t.npy", "--resolution", text, "--exposure", "3001/1e3",
        "--frequencies", _freqs(tmp_path, 0.0, f), "-o", out, "-q",
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    r = json.loads(out.read_text())
    assert r["resolution_exact"] == str(q) and r["exposure_source"] == "--exposure"
    w = math.ceil(Fraction(3001, 1000) / q) * q
    assert r["exposure"] == float(w) and r["dc"] == pytest.approx(3 / float(w), rel=1e-12)
    (c,) = r["components"]  # 0 Hz: the dc, not a component
    want = _exact_p(ticks, f, q, w)
    assert abs(np.angle(np.exp(1j * (c["phase"] - np.angle(want))))) < 1e-6


def test_zero_hz_is_dc_in_the_flux(tmp_path):
    """The flux a 0 Hz request describes integrates to the photon count (dc once)."""
    from fluxprobe.probing.flux import FluxFunction

    ticks = np.arange(0, 10**9, 10**6, dtype=np.int64)  # 1000 photons in 4 ms
    np.save(tmp_path / "t.npy", ticks)
    out = tmp_path / "r.json"
    p = run(
        "probe", tmp_path / "t.npy", "--resolution", "4e-12", "--frequencies",
        _freqs(tmp_path, 0.0, 0.0, 250.0), "-o", out, "-q",
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    r = json.loads(out.read_text())
    assert [c["frequency"] for c in r["components"]] == [250.0]
    flux = FluxFunction.from_result(r)
    w = r["exposure"]
    # the 250 Hz line has a whole number of cycles over W = 4 ms: the integral is N
    assert flux.integrate(0.0, w) == pytest.approx(ticks.size, rel=1e-9)


def test_bad_time_inputs_each_get_one_line(tmp_path):
    np.save(tmp_path / "t.npy", np.array([1, 5, 10**6], np.int64))
    base = ("probe", tmp_path / "t.npy", "--band", "1:10", "-o", tmp_path / "r.json")
    for value, match in [
        ("1/0", "division by zero"),
        ("abc", "not a number"),
        ("1/abc", "not a number"),
        ("inf", "not a number"),
        ("-4e-12", "must be positive"),
        ("0", "must be positive"),
        ("0/5", "must be positive"),
    ]:  # one real process; the same path in this process for the rest (run_main)
        assert_one_line_error(run_main(*base, f"--resolution={value}"), match)
        assert_one_line_error(
            run_main(*base, "--resolution", "4e-12", f"--exposure={value}"), match
        )
    assert_one_line_error(
        run(*base, "--resolution", "4e-12", "--exposure", "1e-9"), "beyond the exposure"
    )
    assert_one_line_error(run_main(*base, "--resolution", "1e-12", "--dead-time", "1/0"), "zero")


def test_channel_not_in_file_is_one_line(real_dir, tmp_path):
    p = run(
        "probe", real_dir / "hydraharp_v20_t3.ptu", "--channel", "5", "--frequencies",
        _freqs(tmp_path, 1.0), "-o", tmp_path / "r.json",
    )  # fmt: skip
    assert_one_line_error(p, "no photons on channel 5; channels present: [0, 1]")


def test_help_states_the_channel_convention():
    p = run("probe", "--help")
    text = " ".join(p.stdout.split())
    assert "0-based" in text and "sync input" in text and "ptufile" in text
