"""The command-line contract of ``fluxprobe simulate`` and ``fluxprobe probe``.

Real subprocesses, real files. Every error: non-zero exit, one line on stderr, no traceback.
"""

import contextlib
import io
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

SCENES = Path(__file__).resolve().parents[2] / "probing" / "scenes"


def run(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "fluxprobe.cli", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=300,
    )


def run_main(*args):
    """``fluxprobe ARGS`` in this process (``cli.main.main``, stdout and stderr captured):
    the same exit code and lines as :func:`run` without a new interpreter's ~0.5 s of
    imports; each error test keeps one real subprocess (:func:`run`) for its
    end-to-end path."""
    from fluxprobe.cli.main import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main([str(a) for a in args])
        except SystemExit as exc:  # argparse's usage errors
            code = exc.code if isinstance(exc.code, int) else 1
    return subprocess.CompletedProcess(args, code, out.getvalue(), err.getvalue())


def assert_one_line_error(proc, match):
    assert proc.returncode != 0
    assert "Traceback" not in proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, proc.stderr
    assert match in lines[0], lines[0]


@pytest.fixture(scope="module")
def tones(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    out = d / "tones.npy"
    p = run("simulate", SCENES / "tones.json", "--output", out)
    assert p.returncode == 0, p.stderr
    return out


def test_simulate_then_probe_finds_the_scene_tones(tones, tmp_path):
    res = tmp_path / "r.json"
    p = run("probe", tones, "--resolution", "4e-12", "--band", "0:1e5", "--output", res, "-q")
    assert p.returncode == 0, p.stderr
    r = json.loads(res.read_text())
    for key in (
        "exposure",
        "resolution",
        "n_timestamps",
        "dc",
        "components",
        "bands",
        "runtime_seconds",
    ):
        assert key in r
    for b in r["bands"]:
        for key in ("fmin", "fmax", "step", "window", "n_frequencies", "n_detected", "threshold"):
            assert key in b
    scene = json.loads((SCENES / "tones.json").read_text())
    w = r["exposure"]
    for tone in scene["sources"][0]["tones"]:
        f = tone["frequency_hz"]
        near = [c for c in r["components"] if abs(c["frequency"] - f) < 0.5 / w]
        assert len(near) == 1
        assert near[0]["amplitude"] == pytest.approx(tone["amplitude_cps"], rel=0.15)
    # the flux it describes: dc + Σ a cos(2πft+φ) ≈ the scene's flux
    t = np.linspace(0, w, 2001)
    phi = r["dc"] + sum(
        c["amplitude"] * np.cos(2 * np.pi * c["frequency"] * t + c["phase"])
        for c in r["components"]
    )
    src = scene["sources"][0]
    truth = src["dc_cps"] + sum(
        x["amplitude_cps"] * np.cos(2 * np.pi * x["frequency_hz"] * t + x["phase_rad"])
        for x in src["tones"]
    )
    assert np.sqrt(np.mean((phi - truth) ** 2)) < 0.05 * src["dc_cps"]


def test_resolution_comes_from_the_sidecar_and_exposure_default(tones, tmp_path):
    res = tmp_path / "r.json"
    p = run("probe", tones, "--band", "1e3:2e3", "--output", res, "-q")
    assert p.returncode == 0, p.stderr
    assert json.loads(res.read_text())["resolution"] == 4e-12


def test_frequencies_file_gives_every_frequency_in_order(tones, tmp_path):
    ff = tmp_path / "f.txt"
    freqs = [50003.3, 1234.5, 0.0, 777.0, 1234.5]
    ff.write_text("# known lines\n" + "\n".join(map(str, freqs)) + "\n")
    res = tmp_path / "r.json"
    p = run("probe", tones, "--resolution", "4e-12", "--frequencies", ff, "--output", res, "-q")
    assert p.returncode == 0, p.stderr
    r = json.loads(res.read_text())
    # 0 Hz is the dc term: reported as dc, not a second component (counted once)
    assert [c["frequency"] for c in r["components"]] == [f for f in freqs if f != 0]
    ticks = np.load(tones)
    w = r["exposure"]
    t = ticks * 4e-12
    assert r["dc"] == pytest.approx(ticks.size / w, rel=1e-12)
    for c in r["components"]:
        pf = np.sum(np.exp(-2j * np.pi * c["frequency"] * t)) / w  # small f·τ: float is fine
        assert c["amplitude"] == pytest.approx(2 * abs(pf), rel=1e-9)


@pytest.mark.parametrize(
    "array, match",
    [
        (np.array([[1, 2], [3, 4]]), "1-D"),
        (np.array([], dtype=np.int64), "empty"),
        (np.array([0.5, 1.5]), "integers"),
        (np.array([0, 7, 3]), "not sorted"),
        (np.array([0, -7, 3]), "negative"),
    ],
)
def test_malformed_streams(tmp_path, array, match):
    f = tmp_path / "bad.npy"
    np.save(f, array)
    runner = run if match == "1-D" else run_main  # one real process, the same path in this
    p = runner("probe", f, "--resolution", "4e-12", "--band", "1:10", "--output", tmp_path / "r")
    assert_one_line_error(p, match)


def test_bad_inputs_each_get_one_line(tones, tmp_path):
    out = tmp_path / "r.json"
    cases = [
        (
            ("probe", tmp_path / "missing.npy", "--resolution", "4e-12", "--band", "1:2"),
            "no such file",
        ),
        (("probe", tones, "--band", "10:1"), "FMAX must exceed FMIN"),
        (("probe", tones, "--band", "1e3-2e3"), "bad band"),
        (("probe", tones, "--band", "1e9:200e9"), "Nyquist"),
        (("probe", tones, "--frequencies", tmp_path / "nope.txt"), "cannot read"),
        (("probe", tones), "give at least one --band"),
        (("probe", tones, "--fmax", "1e5", "--band", "1:2"), "exclusive"),
        (("probe", tones, "--band", "0:1e9", "--max-frequencies", "1e6"), "--max-frequencies"),
    ]
    for i, (args, match) in enumerate(cases):  # the first in a real process, the rest in this
        p = (run if i == 0 else run_main)(*args, "--output", out)
        assert_one_line_error(p, match)
    garbage = tmp_path / "garbage.npy"
    garbage.write_bytes(b"not numpy at all")
    assert_one_line_error(
        run_main("probe", garbage, "--resolution", "1e-12", "--band", "1:2", "--output", out),
        "cannot read",
    )
    bad_freq = tmp_path / "bf.txt"
    bad_freq.write_text("100\nabc\n")
    assert_one_line_error(
        run_main("probe", tones, "--frequencies", bad_freq, "--output", out), "bf.txt:2"
    )
    hi_freq = tmp_path / "hf.txt"
    hi_freq.write_text("1e12\n")
    assert_one_line_error(
        run_main("probe", tones, "--frequencies", hi_freq, "--output", out), "Nyquist"
    )


def test_bad_scene(tmp_path):
    s = tmp_path / "s.json"
    s.write_text(json.dumps({"exposure_s": 1, "sources": [{"type": "dc", "rate_cps": -5}]}))
    assert_one_line_error(run("simulate", s, "--output", tmp_path / "o.npy"), "invalid scene")
    s.write_text("{nope")
    assert_one_line_error(run_main("simulate", s, "--output", tmp_path / "o.npy"), "not valid JSON")
