"""The E.2.2 report's bookkeeping: strong components and recall, on hand-made results."""

import subprocess
import sys

from fluxprobe.research.bench import recall, strong_components


def test_strong_components_use_each_bands_threshold():
    res = {
        "bands": [{"threshold_energy": 40.0}, {"threshold_energy": 50.0}],
        "components": [
            {"frequency": 1.0, "energy": 60.0, "band": 0},  # 1.5× of 40
            {"frequency": 2.0, "energy": 59.9, "band": 0},
            {"frequency": 3.0, "energy": 74.0, "band": 1},  # < 1.5× of 50
            {"frequency": 4.0, "energy": 75.0, "band": 1},
        ],
    }
    assert [c["frequency"] for c in strong_components(res)] == [1.0, 4.0]


def test_recall_counts_matches_within_tolerance():
    ref = [{"frequency": f} for f in (10.0, 20.0, 30.0, 40.0)]
    hit, total, missed = recall([10.2, 19.9, 31.0, 100.0], ref, 0.5)
    assert (hit, total, missed) == (2, 4, [30.0, 40.0])
    assert recall([], ref, 1.0)[0] == 0


def test_bench_rejects_a_bad_fraction_in_one_line():
    p = subprocess.run(
        [sys.executable, "-m", "fluxprobe.cli", "bench", "--target", "e22", "--fraction", "0"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == 2
    assert p.stderr.strip().count("\n") == 0 and "--fraction" in p.stderr
    assert "Traceback" not in p.stderr
