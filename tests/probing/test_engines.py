"""Engines agree with the exact reference; chunking and executors do not change results;
memory does not grow with the number of frequencies."""

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from fluxprobe.probing.nufft import NufftSettings, scan_band
from fluxprobe.probing.parallel import DaskExecutor, ThreadExecutor
from fluxprobe.probing.plan import parse_band, resolve_bands
from fluxprobe.probing.stream import Stream


def _stream(m, n_exp, seed=0, q=4e-12):
    rng = np.random.default_rng(seed)
    return Stream(np.sort(rng.integers(0, n_exp, m)), q, n_exp * q)


def _everything(band_spec, s):
    # α close to 1 puts the threshold near 0: every grid point is "detected" and kept
    return resolve_bands(s, [parse_band(band_spec)], alpha=0.999)[0]


@pytest.mark.parametrize(
    "q, n_exp, spec, m",
    [
        # 0.1 s at 4 ps: 33 334 frequencies (the sub-bands and chunks as at 3000); 1500
        # photons (the exact direct sum costs M·K: 3.7 s of CPU at 3000)
        (4e-12, 25_000_000_000, "3e6:3.2e6", 1500),
        # an hour at 1 ps probed near 100 GHz (f·τ ≈ 3.6e14 cycles)
        (1e-12, 3_600_000_000_000_000, "100e9:100.0000000005e9:1.1e-4", 3000),
    ],
)
def test_nufft_and_opencl_agree_with_the_exact_direct_sum(q, n_exp, spec, m):
    s = _stream(m, n_exp, q=q)
    band = _everything(spec, s)
    assert 1000 < band.count < 300_000
    ref = scan_band(band, NufftSettings(engine="direct"))
    noise = np.sqrt(s.n) / s.exposure_s
    assert ref.index.size == band.count
    got = scan_band(band, NufftSettings(engine="nufft", sub_band=1 << 12, anchor=4))
    assert np.array_equal(got.index, ref.index)
    assert np.max(np.abs(got.coeff - ref.coeff)) < 1e-6 * noise
    # batched transforms (n_trans = 3 per call: groups of 3 + 1 in a chunk of 4)
    bat = scan_band(band, NufftSettings(engine="nufft", sub_band=1 << 12, anchor=4, n_trans=3))
    assert np.array_equal(bat.index, ref.index)
    assert np.max(np.abs(bat.coeff - ref.coeff)) < 1e-6 * noise
    from fluxprobe.probing.opencl import available

    if available():
        cl = scan_band(band, NufftSettings(engine="opencl"))
        assert np.max(np.abs(cl.coeff - ref.coeff)) < 1e-9 * noise


def test_chunking_and_threads_give_identical_results():
    s = _stream(2000, 2_500_000_000)
    band = resolve_bands(s, [parse_band("1e4:5e8")])[0]
    st = NufftSettings(sub_band=1 << 14, anchor=8)
    a = scan_band(band, st)
    b = scan_band(band, st, executor=ThreadExecutor(2))
    for x, y in ((a.index, b.index), (a.coeff, b.coeff), (a.env_amp, b.env_amp)):
        assert np.array_equal(x, y)


def test_local_dask_cluster_gives_identical_results():
    s = _stream(2000, 2_500_000_000, seed=3)
    band = resolve_bands(s, [parse_band("1e4:2e8")])[0]
    st = NufftSettings(sub_band=1 << 14, anchor=8)
    ref = scan_band(band, st)
    ex = DaskExecutor("local", workers=2)
    try:
        got = scan_band(band, st, executor=ex)
    finally:
        ex.close()
    assert np.array_equal(ref.index, got.index) and np.array_equal(ref.coeff, got.coeff)


def test_memory_does_not_grow_with_the_number_of_frequencies(tmp_path):
    """Peak RSS of scans of 10⁶ and 4·10⁷ frequencies (same stream): bounded, flat."""
    code = textwrap.dedent(
        """
        import json, resource, sys
        import numpy as np
        from fluxprobe.probing.stream import Stream
        from fluxprobe.probing.plan import parse_band, resolve_bands
        from fluxprobe.probing.nufft import scan_band
        rng = np.random.default_rng(0)
        s = Stream(np.sort(rng.integers(0, 25_000_000_000, 7700)), 4e-12, 0.1)
        band = resolve_bands(s, [parse_band(sys.argv[1])])[0]
        scan_band(band)
        print(json.dumps({"rss_kb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
                          "count": band.count}))
        """
    )
    out = {}
    for spec in ("3e6:9e6@0.1", "3e6:2.43e8@0.1"):
        p = subprocess.run(
            [sys.executable, "-c", code, spec], capture_output=True, text=True, timeout=300
        )
        assert p.returncode == 0, p.stderr
        out[spec] = json.loads(p.stdout.strip().splitlines()[-1])
    small, big = out["3e6:9e6@0.1"], out["3e6:2.43e8@0.1"]
    assert big["count"] > 30 * small["count"]
    assert big["rss_kb"] < 2_000_000
    assert big["rss_kb"] < 1.25 * small["rss_kb"] + 40_000
