"""`fluxprobe bench --quick` writes its report; `fluxprobe probe --dead-time` compensates."""

import json
import subprocess
import sys

import numpy as np
import pytest

from .test_cli_probe import run_main


def run(*args, timeout=300):
    return subprocess.run(
        [sys.executable, "-m", "fluxprobe.cli", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def test_bench_quick_writes_json_markdown_and_plot(tmp_path):
    p = run("bench", "--quick", "--output", tmp_path, timeout=240)
    assert p.returncode == 0, p.stderr
    rep = json.loads((tmp_path / "bench.json").read_text())
    rows = [r for r in rep["rows"] if "skipped" not in r]
    engines = {r["engine"] for r in rows}
    assert {"nufft", "numpy-direct-exact", "numpy-float64-seconds"} <= engines
    nufft = [r for r in rows if r["engine"] == "nufft"]
    # every NUFFT setting is within 10^-5 of the noise level; eps 1e-9 within 10^-7
    assert all(r["err_max"] < 1e-5 for r in nufft)
    assert all(r["err_max"] < 1e-7 for r in nufft if r["eps"] == 1e-9)
    assert (tmp_path / "bench.md").read_text().count("|") > 20
    assert (tmp_path / "bench.png").stat().st_size > 10_000


def test_probe_dead_time_compensates_amplitudes(tmp_path):
    scene = {
        "exposure_s": 0.01,
        "seed": 5,
        "sources": [
            {
                "type": "sinusoids",
                "dc_cps": 1e7,
                "tones": [{"frequency_hz": 20e3, "amplitude_cps": 5e6, "phase_rad": 0.5}],
            }
        ],
        "detector": {"dead_time_s": 250e-9},
    }
    sf = tmp_path / "s.json"
    sf.write_text(json.dumps(scene))
    st = tmp_path / "s.npy"
    assert run_main("simulate", sf, "--output", st).returncode == 0
    out = {}
    # the compensated probe in a real process; the other commands in this one (run_main)
    for tag, extra, runner in (("raw", [], run_main), ("comp", ["--dead-time", "250e-9"], run)):
        r = tmp_path / f"{tag}.json"
        p = runner("probe", st, "--band", "1e3:1e5", "--output", r, "-q", *extra)
        assert p.returncode == 0, p.stderr
        out[tag] = json.loads(r.read_text())
    comp = out["comp"]
    assert comp["dead_time"]["applied"] and comp["dead_time"]["condition"] >= 1.0
    assert out["raw"]["dead_time"]["applied"] is False
    # 71% of photons lost: raw dc ≈ λ/(1+λd) = 2.9e6; compensated ≈ 1e7
    assert comp["dc"] == pytest.approx(1e7, rel=0.03)
    assert out["raw"]["dc"] < 0.35e7
    line = [c for c in comp["components"] if abs(c["frequency"] - 20e3) < 100]
    assert len(line) == 1 and line[0]["amplitude"] == pytest.approx(5e6, rel=0.05)
    raw = [c for c in out["raw"]["components"] if abs(c["frequency"] - 20e3) < 100]
    assert raw[0]["amplitude"] < 0.5 * 5e6
    # --frequencies with --dead-time: every frequency, in order, compensated
    ff = tmp_path / "f.txt"
    ff.write_text("20000\n0\n")
    r = tmp_path / "o.json"
    p = run_main("probe", st, "--frequencies", ff, "--dead-time", "250e-9", "--output", r, "-q")
    assert p.returncode == 0, p.stderr
    o = json.loads(r.read_text())
    # 0 Hz is the dc term (compensated), not a component
    assert [c["frequency"] for c in o["components"]] == [20000.0]
    assert o["components"][0]["amplitude"] == pytest.approx(5e6, rel=0.05)
    assert np.isfinite(o["dead_time"]["condition"])
