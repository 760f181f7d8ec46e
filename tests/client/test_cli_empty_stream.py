"""A measurement without photons of a known exposure (issue 25, item 6): dc = 0, no
components, one warning.

Ground truth is exact: no photon means ``N = 0`` and ``dc = N/W = 0``, whatever the plan.
``fluxprobe probe`` runs in a real subprocess; every request kind goes through
:func:`fluxprobe.probing.pipeline.run_probe`, the function the daemon's jobs call too
(tests/server/test_server_empty_stream.py).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from fluxprobe.errors import StreamError
from fluxprobe.probing.plan import BandSpec
from fluxprobe.probing.stream import Stream

from .test_cli_probe import assert_one_line_error, run

PLANS = {
    "adaptive": ("--fmax", "1e6"),
    "exhaustive": ("--fmax", "1e5", "--exhaustive"),
    "bands": ("--band", "0:1e5"),
    "frequencies": ("--frequencies", "0,1e3,2e3"),
    "dead time": ("--band", "0:1e5", "--dead-time", "231e-9"),
}


def _empty_npy(tmp_path, dtype=np.int64):
    f = tmp_path / "dark.npy"
    np.save(f, np.zeros(0, dtype))
    return f


def _warning_line(stderr: str) -> str:
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, stderr
    assert "Traceback" not in stderr
    return lines[0]


@pytest.mark.parametrize("plan", sorted(PLANS))
def test_empty_npy_with_exposure_is_dc_zero_with_one_warning(tmp_path, plan):
    out = tmp_path / "r.json"
    p = run("probe", _empty_npy(tmp_path), "--resolution", "4e-12", "--exposure", "0.01",
            *PLANS[plan], "-o", out, "-q")  # fmt: skip
    assert p.returncode == 0, p.stderr
    line = _warning_line(p.stderr)
    assert line.startswith("fluxprobe: warning: no photons in the 0.01 s exposure"), line
    r = json.loads(out.read_text())
    assert r["dc"] == 0.0 and r["components"] == [] and r["bands"] == []
    assert r["n_timestamps"] == 0 and r["exposure"] == 0.01
    assert r["exposure_source"] == "--exposure"
    assert r["warnings"] == [line.removeprefix("fluxprobe: warning: ")]
    assert r["dead_time"] == {"applied": False}


def test_an_empty_float_array_is_no_photons_too(tmp_path):
    """``np.save(f, np.array([]))`` is float64: it holds no value that could be a bad tick."""
    out = tmp_path / "r.json"
    p = run("probe", _empty_npy(tmp_path, np.float64), "--resolution", "4e-12",
            "--exposure", "1/1000", "--band", "0:1e4", "-o", out, "-q")  # fmt: skip
    assert p.returncode == 0, p.stderr
    assert json.loads(out.read_text())["dc"] == 0.0


def test_empty_stream_without_an_exposure_is_refused_in_one_line(tmp_path):
    p = run("probe", _empty_npy(tmp_path), "--resolution", "4e-12", "--band", "0:1e4",
            "-o", tmp_path / "r.json")  # fmt: skip
    assert_one_line_error(p, "give its exposure")
    assert not (tmp_path / "r.json").exists()


def test_empty_ptu_keeps_the_time_it_ran(tmp_path):
    """A PTU file of no records whose header says it ran 20 ms (TTResult_StopAfter, written
    by the project's encoder): a dark measurement of 20 ms."""
    from fluxprobe.storage.ptu import read_ptu, write_ptu

    f = write_ptu(tmp_path / "dark.ptu", np.zeros(0, np.int64), "4e-12", exposure_s=0.02)
    assert read_ptu(f).ticks.size == 0
    out = tmp_path / "r.json"
    p = run("probe", f, "--fmax", "1e6", "-o", out, "-q")
    assert p.returncode == 0, p.stderr
    assert "no photons in the 0.02 s exposure" in _warning_line(p.stderr)
    r = json.loads(out.read_text())
    assert r["dc"] == 0.0 and r["components"] == [] and r["exposure"] == 0.02
    assert r["exposure_source"] == "TTResult_StopAfter"


def test_the_engines_refuse_an_empty_stream():
    """Only the pipeline answers a stream without photons: a scan's CFAR threshold is
    ∝ √N = 0, so an engine would 'detect' every frequency."""
    from fluxprobe.probing.adaptive import adaptive_fluxrec
    from fluxprobe.probing.scan import fluxrec

    s = Stream(np.zeros(0, np.int64), 4e-12, "0.01")
    assert s.n == 0 and s.exposure_s == 0.01 and s.mean_rate == 0.0
    with pytest.raises(StreamError, match="needs photons"):
        fluxrec(s, [BandSpec(0.0, 1e4)])
    with pytest.raises(StreamError, match="needs photons"):
        adaptive_fluxrec(s, 1e6)
