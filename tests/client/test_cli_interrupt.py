"""Ctrl-C stops a long scan cleanly: exit 130, one line, no traceback, no partial result."""

import signal
import subprocess
import sys
import time

import numpy as np


def test_sigint_stops_a_long_scan(tmp_path):
    rng = np.random.default_rng(0)
    st = tmp_path / "s.npy"
    np.save(st, np.sort(rng.integers(0, 25_000_000_000, 5000)).astype(np.int64))
    out = tmp_path / "r.json"
    p = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "fluxprobe.cli",
            "probe",
            st,
            "--resolution",
            "4e-12",
            "--band",
            "3e6:1e11",
            "--max-frequencies",  # 1.67e10: over the default cap, on purpose (a long scan)
            "2e10",
            "--output",
            out,
            "-q",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    time.sleep(4.0)
    assert p.poll() is None, p.stderr.read()
    t0 = time.monotonic()
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130
    assert time.monotonic() - t0 < 30
    assert "Traceback" not in err
    assert [ln for ln in err.splitlines() if ln.strip()] == ["fluxprobe: interrupted"]
    assert not out.exists()
