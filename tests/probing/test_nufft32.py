"""The float32 detection tier finds exactly the double-precision scan's detections.

Ground truth here is the double-precision scan (itself tested against exact direct sums in
test_engines.py): the tier must keep the same grid points, the same detected flags and the
same values to the double engine's own accuracy. Streams carry lines whose expected
coefficient sits just above and just below the CFAR threshold, so that points near the
threshold (inside the margin δ) exist and are re-tested; fixed seeds.
"""

import dataclasses
import math

import numpy as np
import pytest

from fluxprobe.probing.nufft import NufftSettings, band_chunks, scan_band
from fluxprobe.probing.nufft32 import float32_subbands, layout32
from fluxprobe.probing.parallel import ThreadExecutor
from fluxprobe.probing.plan import parse_band, resolve_bands
from fluxprobe.probing.stream import Stream

Q = 4e-12


def _stream(m, window_s, lines, seed):
    """Poisson stream of ≈m photons with relative line amplitudes (thinning of a uniform
    stream: rate ∝ 1 + Σ a·cos(2πft + φ)); lines = [(f_hz, a_rel)]."""
    rng = np.random.default_rng(seed)
    n_w = round(window_s / Q)
    top = 1.0 + sum(a for _, a in lines)
    ticks = np.sort(rng.integers(0, n_w, int(m * top)))
    t = ticks * Q
    rate = np.ones(t.size)
    for f, a in lines:
        rate += a * np.cos(2 * np.pi * f * t + rng.uniform(0, 2 * np.pi))
    keep = rng.uniform(0, top, t.size) < rate
    return Stream(ticks[keep], Q, n_w * Q)


def _near_threshold_lines(m, window_s, freqs, alpha):
    """Relative amplitudes with expected |p_f| of (0.95, 1.1, 1.25)·√thr in turn (on grid)."""
    thr_amp = math.sqrt(-math.log(alpha) * m) / window_s  # √thr
    dc = m / window_s
    return [(f, 2 * thr_amp * (0.95, 1.1, 1.25)[i % 3] / dc) for i, f in enumerate(freqs)]


def _compare(band, sub_band, workers=2):
    ex = ThreadExecutor(workers)
    ref = scan_band(band, NufftSettings(sub_band=sub_band, precision="float64"), executor=ex)
    got = scan_band(band, NufftSettings(sub_band=sub_band, precision="float32"), executor=ex)
    noise = math.sqrt(band.window.n) / band.window.exposure_s
    assert np.array_equal(got.index, ref.index)
    assert np.array_equal(got.detected, ref.detected)
    assert np.max(np.abs(got.coeff - ref.coeff), initial=0.0) < 1e-6 * noise
    # the plot envelope comes from float32 values: within the margin of the double one
    assert np.array_equal(got.env_freq, ref.env_freq)
    assert np.max(np.abs(got.env_amp - ref.env_amp)) < 2 * got.stats["delta_noise"] * noise
    return ref, got


@pytest.mark.parametrize(
    "m, spec, sub_band, seed, layout_2d",
    [
        (3000, "1e6:4e8", 1 << 11, 0, False),  # 1-D float32 sub-bands (floor: ≤ 2^11)
        (12000, "2e8:4e8", 1 << 16, 1, True),  # 2-D: finufft 2.6 refuses float32 1-D there
        (60000, "5e8:6e8", 1 << 20, 2, True),  # 2-D layout (1-D rounding would be 10 σ)
    ],
)
def test_float32_tier_detects_what_the_double_scan_detects(m, spec, sub_band, seed, layout_2d):
    window_s = 0.01
    lo, hi = (float(v) for v in spec.split(":"))
    probe = resolve_bands(Stream(np.arange(m), Q, window_s), [parse_band(spec)])[0]
    freqs = np.linspace(lo, hi, 11)[1:-1] + 0.37 / window_s
    lines = _near_threshold_lines(m, window_s, freqs, 1.0 / probe.count)
    s = _stream(m, window_s, lines, seed)
    band = resolve_bands(s, [parse_band(spec)])[0]
    assert (layout32(NufftSettings(sub_band=sub_band).block_size(band.count, s.n), s.n)[0] > 1) == (
        layout_2d
    )
    ref, got = _compare(band, sub_band)
    noise = math.sqrt(s.n) / s.exposure_s
    sqrt_thr = math.sqrt(band.threshold_power)
    amp = np.abs(ref.coeff)
    # the test has teeth: detections exist, some below the threshold within 2σ are kept as
    # neighbours, and there were candidates inside the margin that the re-test rejected
    assert ref.n_detected >= 2
    assert np.any((amp < sqrt_thr) & (amp > sqrt_thr - 2 * noise))
    assert got.stats["candidates"] > got.n_detected or got.stats["retest_full"] > 0
    assert got.stats["delta_noise"] < 0.5  # a margin that keeps the re-test rare


def test_short_and_long_retest_runs_match_the_double_scan():
    """A line 40× the threshold keeps a run of candidates wider than ``DIRECT_RUN`` (its
    main lobe and side lobes: re-tested by the small finufft) beside lines near the
    threshold (short runs: direct sums); both give the double scan's values."""
    from fluxprobe.probing.nufft32 import DIRECT_RUN

    m, window_s, spec = 20000, 0.01, "2e8:4e8"
    probe = resolve_bands(Stream(np.arange(m), Q, window_s), [parse_band(spec)])[0]
    freqs = np.linspace(2e8, 4e8, 8)[1:-1] + 0.37 / window_s
    lines = _near_threshold_lines(m, window_s, freqs, 1.0 / probe.count)
    lines[0] = (lines[0][0], 40 * lines[0][1])
    band = resolve_bands(_stream(m, window_s, lines, 8), [parse_band(spec)])[0]
    ref, got = _compare(band, 1 << 17)  # M ≤ B/4 (tier_pays)
    runs, direct = got.stats["retest_runs"], got.stats["retest_direct"]
    assert 0 < direct < runs, got.stats  # both kinds of re-test ran
    wide = np.flatnonzero(np.diff(ref.index) == 1)
    assert wide.size > DIRECT_RUN  # the strong line's run is longer than a direct one


def test_threshold_exactly_at_a_coefficient_is_decided_like_the_double_scan():
    """α set so that √thr lies between two of the double scan's largest values, 10⁻⁵ σ
    from one of them: far inside δ, so only the double re-test decides."""
    s = _stream(5000, 0.01, [(3.3e8 + 17.3, 0.02)], 4)
    base = resolve_bands(s, [parse_band("3e8:3.6e8")], alpha=1e-3)[0]
    ref = scan_band(base, NufftSettings(sub_band=1 << 15, precision="float64"))
    noise = math.sqrt(s.n) / s.exposure_s
    top = np.sort(np.abs(ref.coeff[ref.detected]))[-1]
    for target in (top * (1 - 1e-5 * noise / top), top * (1 + 1e-5 * noise / top)):
        # threshold_power = −ln α · N/W²  ⇒  α for a given √thr
        alpha = math.exp(-(target**2) * s.exposure_s**2 / s.n)
        band = resolve_bands(s, [parse_band("3e8:3.6e8")], alpha=alpha)[0]
        r, g = _compare(band, 1 << 15, workers=1)
        assert r.n_detected == (1 if target < top else 0) == g.n_detected


@pytest.mark.parametrize("m, sub_band", [(3000, 1 << 14), (60000, 1 << 20)])
def test_float32_error_is_well_inside_the_margin(m, sub_band):
    """finufft's float32 tolerance is not a proof: measure max|p32 − p64| over whole
    sub-bands (every grid point) and require it below δ/3."""
    s = _stream(m, 0.01, [(4.1e8, 0.05)], 7)
    band = resolve_bands(s, [parse_band("4e8:4.2e8")], alpha=0.999999)[0]
    st = NufftSettings(sub_band=sub_band, precision="float64")
    ref = scan_band(band, st)  # α ≈ 1: every grid point is kept
    assert ref.index.size == band.count
    s0, s1 = band_chunks(band, st)[0]
    worst = 0.0
    for sb, p32, delta in float32_subbands(band, st, s0, min(s1, s0 + 3)):
        k0 = sb * st.block_size(band.count, s.n)
        err = np.abs(p32.astype(np.complex128) - ref.coeff[k0 : k0 + p32.size]).max()
        worst = max(worst, err / delta)
    assert worst < 1 / 3, worst


def test_plain_reference_scan_detects_what_the_double_scan_detects():
    """The bench's plain finufft scan (the 0.3× reference) is a correct scan, not a strawman
    that skips work: same detections as the double scan on a stream with lines."""
    from fluxprobe.research.bench import plain_scan, tiers_against_plain

    m, window_s, spec = 3000, 0.01, "1e6:3e7"
    probe = resolve_bands(Stream(np.arange(m), Q, window_s), [parse_band(spec)])[0]
    lines = _near_threshold_lines(m, window_s, np.linspace(2e6, 2.8e7, 6), 1.0 / probe.count)
    band = resolve_bands(_stream(m, window_s, lines, 5), [parse_band(spec)])[0]
    ref = scan_band(band, NufftSettings(precision="float64"))
    _, det = plain_scan(band)
    assert det.size >= 2 and np.array_equal(det, ref.index[ref.detected])
    rows = tiers_against_plain(band)
    assert [r["precision"] for r in rows] == ["float64", "float64", "float32"]
    assert all(r["same_detections_as_plain"] for r in rows[1:])


def test_fallback_paths_near_dc_and_with_many_candidates_match_the_double_scan():
    """Sub-bands next to DC (window lobe removed by the double path) and sub-bands with so
    many candidates that the whole sub-band is re-computed in double."""
    s = _stream(2000, 0.01, [(5e4 + 33.0, 0.3)], 6)
    near_dc = resolve_bands(s, [parse_band("100:2e7")])[0]
    _, got = _compare(near_dc, 1 << 13)
    assert got.stats["retest_full"] >= 1  # the lobe sub-band(s)
    # twelve lines at 1.2·√thr in one sub-band: more re-test runs than a double sub-band
    lines = [(3e7 + 33.0 + k * 2e4, 0.059) for k in range(12)]
    crowded = resolve_bands(_stream(20000, 0.01, lines, 6), [parse_band("3e7:4e7")])[0]
    ref, got = _compare(crowded, 1 << 17)
    assert got.stats["retest_full"] >= 1 and ref.n_detected >= 12
    # so many candidates expected that the float32 transforms cannot pay (tier_pays): the
    # band runs the double path, with the same detections
    dense = resolve_bands(s, [parse_band("3e7:4e7")], alpha=0.05)[0]
    ref = scan_band(dense, NufftSettings(sub_band=1 << 13, precision="float64"))
    got = scan_band(dense, NufftSettings(sub_band=1 << 13))
    assert got.stats["tier_skipped"] > 0 and ref.n_detected > 1000
    assert np.array_equal(got.index, ref.index) and np.array_equal(got.coeff, ref.coeff)


def test_per_chunk_sets_the_chunks_and_keeps_the_detections():
    """A bench slice passes the full band's chunk size: the chunks have that size (the last
    one shorter), cover the band once, and the detections of both scans do not change."""
    from fluxprobe.research.bench import plain_scan

    m, window_s, spec = 3000, 0.01, "1e6:3e7"
    probe = resolve_bands(Stream(np.arange(m), Q, window_s), [parse_band(spec)])[0]
    lines = _near_threshold_lines(m, window_s, np.linspace(2e6, 2.8e7, 6), 1.0 / probe.count)
    band = resolve_bands(_stream(m, window_s, lines, 5), [parse_band(spec)])[0]
    st = NufftSettings(sub_band=1 << 13)
    n_sub = -(-band.count // (1 << 13))
    chunks = band_chunks(band, st, 5)
    assert [b - a for a, b in chunks] == [5] * (n_sub // 5) + ([n_sub % 5] if n_sub % 5 else [])
    assert chunks[0][0] == 0 and chunks[-1][1] == n_sub
    assert all(chunks[i][1] == chunks[i + 1][0] for i in range(len(chunks) - 1))
    with pytest.raises(ValueError):
        band_chunks(band, st, st.anchor + 1)
    ref = scan_band(band, dataclasses.replace(st, precision="float64"))
    want = ref.index[ref.detected]
    assert want.size >= 2
    for prec in ("float64", "float32"):
        got = scan_band(band, NufftSettings(sub_band=1 << 13, precision=prec), per_chunk=5)
        assert np.array_equal(got.index[got.detected], want), prec
    _, det = plain_scan(band, sub_band=1 << 13, per_chunk=5)
    assert np.array_equal(det, want)
