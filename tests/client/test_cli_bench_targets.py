"""`fluxprobe bench --target all`'s table: built from real same-run measurements.

The rows come from :func:`probing.bench.tiers_against_plain` on a small band (the plain
finufft scan, the float64 option and the float32 default timed side by side), the machine
from the bench's own probe; the table must carry each scan's time, the plain peer's time
of the same run, their ratio, the goal and the peak RSS.
"""

import math

import numpy as np
import pytest

from fluxprobe.cli.commands import _bench_targets as bt
from fluxprobe.cli.commands.bench import _machine
from fluxprobe.probing.plan import parse_band, resolve_bands
from fluxprobe.probing.stream import Stream
from fluxprobe.research.bench import tiers_against_plain


@pytest.fixture(scope="module")
def report():
    rng = np.random.default_rng(2)
    n_w = round(0.01 / 4e-12)
    s = Stream(np.sort(rng.integers(0, n_w, 3000)), 4e-12, 0.01)
    band = resolve_bands(s, [parse_band("1e6:3e7")])[0]
    rows = tiers_against_plain(band, repeats=2, case="small")
    return {"rows": rows, "peak_rss_mb": 321.0}


def test_machine_names_cpu_load_finufft_and_commit():
    import finufft

    m = _machine()
    assert m["cpu"] and m["cores"] >= 1 and len(m["load_average"]) == 3
    assert m["finufft"] == finufft.__version__ and m["commit"]


def test_table_has_time_peer_ratio_goal_and_rss(report):
    rows = bt._tier_rows(report, "small band", 0.3, "small")
    assert [r["key"] for r in rows] == ["small", "small-float64"]
    plain = next(r for r in report["rows"] if r["engine"] == "nufft-plain")
    f32 = next(r for r in report["rows"] if r["precision"] == "float32")
    top = rows[0]
    assert top["peer_seconds"] == plain["seconds"] and top["seconds"] == f32["seconds"]
    assert math.isclose(top["ratio"], f32["seconds"] / plain["seconds"])
    assert top["met"] == (top["ratio"] <= 0.3) and rows[1]["met"] is None
    assert top["same_detections"] is True  # the default finds what the plain scan finds
    m = {**_machine(), "load_average_end": [1.0, 1.0, 1.0]}
    text = bt.table(rows, m)
    line = next(x for x in text.splitlines() if x.startswith("| small band, default"))
    assert f"{top['ratio']:.3f}×" in line and "≤ 0.3×" in line and "321 MB" in line
    assert f"finufft {m['finufft']}" in text and "load average" in text
    assert m["cpu"] in text and f"commit {m['commit']}" in text
