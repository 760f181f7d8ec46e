"""The CLI's default work cap and header sanity (issue 14, finding 6).

Expected frequency counts are exact arithmetic on the plan (``floor(FMAX·W/0.6) + 1`` for a
band at the default 0.6/W step), never read from the code under test.  Every refusal
happens before anything is probed, so these tests take a second each.
"""

from __future__ import annotations

import json
import math
import re
import struct
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]


def run_here(capsys, *args):
    from fluxprobe.cli.main import main

    capsys.readouterr()
    code = main([str(a) for a in args])
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def _one_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip() and "merging detector" not in ln]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def _number_before(text: str, word: str) -> float:
    m = re.search(r"([0-9.]+e[+-]?[0-9]+|[0-9.]+) " + word, text)
    assert m, text
    return float(m.group(1))


def test_two_photons_with_a_2_62_tick_are_refused_with_the_estimate(tmp_path, capsys):
    """The issue's case: two photons, the second at tick 2^62 (4 ps), band 0:100 kHz."""
    np.save(tmp_path / "two.npy", np.array([0, 2**62], dtype=np.int64))
    code, _, err = run_here(
        capsys, "probe", tmp_path / "two.npy", "--resolution", "4e-12", "--band", "0:1e5",
        "-o", tmp_path / "r.json", "-q",
    )  # fmt: skip
    line = _one_line(err)
    w = (2**62 + 1) * Fraction(4, 10**12)  # exposure: last tick + 1
    want = math.floor(Fraction(10**5) * w / Fraction(3, 5)) + 1
    assert code == 2 and "--max-frequencies" in line and "limit of 1e+10" in line, line
    assert _number_before(line, "frequencies") == pytest.approx(want, rel=5e-3)
    assert not (tmp_path / "r.json").exists()
    # nlos plans 0..40 MHz at 1/W on the same stream: 7.4e14 frequencies
    code, _, err = run_here(capsys, "nlos", tmp_path / "two.npy", "--resolution", "4e-12",
                            "-o", tmp_path / "v.npy", "-q")  # fmt: skip
    line = _one_line(err)
    assert code == 2 and "--max-frequencies" in line
    assert _number_before(line, "frequencies") == pytest.approx(float(40e6 * w), rel=5e-3)


def test_max_frequencies_raises_and_lowers_the_cap(tmp_path, capsys):
    rng = np.random.default_rng(5)
    ticks = np.sort(rng.integers(0, 10**9, 500))  # 4 ms at 4 ps
    np.save(tmp_path / "s.npy", ticks)
    w = (int(ticks[-1]) + 1) * Fraction(4, 10**12)
    n = math.floor(Fraction(10**6) * w / Fraction(3, 5)) + 1  # band 0:1 MHz
    args = ["probe", tmp_path / "s.npy", "--resolution", "4e-12", "--band", "0:1e6", "-q"]
    code, _, err = run_here(capsys, *args, "-o", tmp_path / "a.json",
                            "--max-frequencies", n - 1)  # fmt: skip
    line = _one_line(err)
    assert code == 2 and f"raise it with --max-frequencies {n:.3g}" in line, line
    code, _, err = run_here(capsys, *args, "-o", tmp_path / "b.json", "--max-frequencies", n)
    assert code == 0, err
    r = json.loads((tmp_path / "b.json").read_text())
    assert sum(b["n_frequencies"] for b in r["bands"]) <= n


def _set_tag(raw: bytearray, name: str, value: int) -> None:
    pos = raw.index(name.encode() + b"\x00")
    raw[pos + 40 : pos + 48] = struct.pack("<q", value)


def test_corrupted_acquisition_time_is_checked_against_the_records(tmp_path, capsys):
    """A PTU whose header times say 5.8·10¹¹ s (the issue's damaged MeasDesc_AcquisitionTime)
    while its records end at 4 ms: the exposure comes from the records, a warning says so,
    and the plan is the records' size."""
    from fluxprobe.storage.ptu import write_ptu

    rng = np.random.default_rng(6)
    ticks = np.sort(rng.integers(0, 10**9, 400))
    path = write_ptu(tmp_path / "f.ptu", ticks, "4e-12", channels=np.ones(400, int))
    raw = bytearray(path.read_bytes())
    for tag in ("MeasDesc_AcquisitionTime", "TTResult_StopAfter"):
        _set_tag(raw, tag, 2**59 // 1000)
    path.write_bytes(raw)
    code, _, err = run_here(capsys, "probe", path, "--band", "0:1e5", "-o", tmp_path / "r.json")
    assert code == 0, err
    warn = [ln for ln in err.splitlines() if "WARNING" in ln]
    assert len(warn) == 1 and "disagrees with the records" in warn[0], err
    assert "from last record" in warn[0]
    r = json.loads((tmp_path / "r.json").read_text())
    # the record end: the last photon's tick + 1, in seconds
    assert r["exposure"] == pytest.approx((int(ticks[-1]) + 1) * 4e-12, rel=1e-12)
    assert r["exposure_source"] == "last record"


def test_the_documented_exhaustive_room_scan_names_its_cap():
    """E.2.2's exhaustive plan (docs/performance.md) is over the default cap: its documented
    command carries --max-frequencies enough for it; every other documented probe command
    (README and the docs pages) is under the default."""
    from fluxprobe.probing.pipeline import ProbeRequest
    from fluxprobe.storage.pipeline import DEFAULT_MAX_FREQUENCIES

    room = json.loads((REPO / "probing" / "scenes" / "room.json").read_text())
    req = ProbeRequest.build(names="cli", bands=["0:100:0.5", "100:17e9"])
    n = req.check(room["resolution_s"], room["exposure_s"])
    # exact arithmetic: 201 frequencies at 0.5 Hz, then (17e9 - 100)/(0.6/2 s) + 1
    assert n == 201 + math.floor((17e9 - 100) / 0.3) + 1
    assert n > DEFAULT_MAX_FREQUENCIES
    perf = (REPO / "docs" / "performance.md").read_text()
    row = next(ln for ln in perf.splitlines() if "E.2.2 room scale, exhaustive" in ln)
    cap = float(re.search(r"--max-frequencies ([0-9.e]+)", row).group(1))
    assert cap >= n
    pages = [REPO / "README.md", *sorted((REPO / "docs").rglob("*.md"))]
    documented = "\n".join(p.read_text() for p in pages).splitlines()
    assert any(ln.startswith("fluxprobe probe") and "--band" in ln for ln in documented)
    for line in documented:
        if line.startswith("fluxprobe probe") and "--band" in line:
            bands = re.findall(r"--band (\S+)", line)
            # on a 2 s stream at 4 ps (the longest simulated scene)
            assert ProbeRequest.build(names="cli", bands=bands).check(4e-12, 2.0) <= 1e10


def test_demo_names_the_cap(tmp_path, capsys):
    """The demo (its own bands, 1.7e9 frequencies in full) is refused in one line under a
    lowered --max-frequencies, before any probing."""
    code, _, err = run_here(capsys, "demo", "--quick", "-q", "-o", tmp_path / "d",
                            "--max-frequencies", "1000")  # fmt: skip
    line = _one_line(err)
    assert code == 2 and "more than --max-frequencies 1,000" in line, line
    assert not (tmp_path / "d" / "spectrum.png").exists()
