"""Streams read chunk by chunk (probing/stream.py) give the answers of streams held whole.

Ground truth: exact arithmetic (phases of Python integers and Fractions), the direct sum on
the whole array (its phases from 128-bit words, tested against Python integers in
test_phase.py), and the engines' stated accuracies: direct sums to round-off, NUFFT scans
to their tolerance ``eps`` of M/W, the fit's re-probes to 10⁻¹⁰ of M/W (the bound of
test_reprobe.py).  Chunk sizes are drawn by hypothesis (from the smallest setting, 16
photons, to more than the stream), so that chunk boundaries fall everywhere, next to
detections and irregular dead intervals included; the streams are fixed-seed.
"""

import math
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fluxprobe.errors import StreamError
from fluxprobe.probing.deadtime import (
    DeadTimeSolver,
    _dead_summary,
    compensate,
    dead_lengths,
    renewal_fano_factor,
)
from fluxprobe.probing.direct import probe, probe_words
from fluxprobe.probing.lowband import grid_probe, grid_probe_stream
from fluxprobe.probing.nufft import NufftSettings, scan_band
from fluxprobe.probing.phase import cycles_words
from fluxprobe.probing.plan import BandSpec, resolve_bands
from fluxprobe.probing.reprobe import probe_many
from fluxprobe.probing.scan import fluxrec
from fluxprobe.probing.stream import ArraySource, Stream, TickSource

Q = 4e-12
W = 0.05
M = 6000
CHUNKS = st.integers(min_value=16, max_value=2 * M)


def _tone_ticks(n, w, seed, tones=((1234.5, 0.6), (20_000.0, 0.3))):
    """A flat flux with tones, as ticks: uniform times thinned by the modulation."""
    rng = np.random.default_rng(seed)
    t = np.sort(rng.random(3 * n) * w)
    phi = np.ones(t.size)
    for f, a in tones:
        phi += a * np.cos(2 * np.pi * f * t)
    keep = rng.random(t.size) * (1 + sum(a for _, a in tones)) < phi
    return np.floor(t[keep][:n] / Q).astype(np.int64)


TICKS = _tone_ticks(M, W, 1)


def _streams(chunk, ticks=TICKS, w=W):
    return Stream(ticks, Q, w), Stream(ticks, Q, w, chunk_photons=chunk)


class _ListSource(TickSource):
    """A source that is not an array (as a store's reader is): ranges are copies."""

    def __init__(self, ticks, channels=None):
        self.t, self.c = np.asarray(ticks), channels
        self.n = self.t.size
        self.has_channels = channels is not None
        self.reads = 0

    def read(self, a, b):
        self.reads += 1
        return self.t[a:b].copy()

    def read_channels(self, a, b):
        return None if self.c is None else self.c[a:b].copy()


# ----------------------------------------------------------------------------- the stream
def test_a_chunked_stream_is_validated_across_chunk_boundaries():
    t = np.arange(100, dtype=np.int64) * 10
    t[64] = t[63] - 1  # the first tick of the fifth chunk of 16 goes back
    with pytest.raises(StreamError, match="index 64 follows 630"):
        Stream(_ListSource(t), Q, chunk_photons=16)
    with pytest.raises(StreamError, match="index 64 follows 630"):
        Stream(t, Q, chunk_photons=16)  # an array longer than the chunk: the same pass
    t = np.arange(100, dtype=np.int64)
    t[50] = -1
    with pytest.raises(StreamError, match="negative tick -1 at index 50"):
        Stream(_ListSource(t), Q, chunk_photons=16)
    with pytest.raises(StreamError, match="beyond the exposure"):
        Stream(_ListSource(np.arange(100)), Q, 50 * Q, chunk_photons=16)


@given(chunk=CHUNKS, w=st.floats(min_value=1e-4, max_value=W))
@settings(max_examples=30, deadline=None)
def test_chunks_and_windows_are_the_stream(chunk, w):
    whole, part = _streams(chunk)
    src = Stream(_ListSource(TICKS), Q, W, chunk_photons=chunk)
    for s in (part, src):
        assert s.n == whole.n and s.exposure_ticks == whole.exposure_ticks
        got = list(s.chunks())
        assert all(c.size <= chunk for _, c in got)
        assert np.array_equal(np.concatenate([c for _, c in got]), TICKS)
        assert [a for a, _ in got] == list(range(0, M, chunk))
        try:
            ww = whole.window(w)
        except StreamError:
            with pytest.raises(StreamError):
                s.window(w)
            continue
        sw = s.window(w)
        assert (sw.n, sw.exposure_ticks) == (ww.n, ww.exposure_ticks)
        assert np.array_equal(np.concatenate([c for _, c in sw.chunks()]), ww.ticks)


def test_a_memory_mapped_npy_is_read_in_chunks_and_its_pages_released(tmp_path):
    path = tmp_path / "t.npy"
    np.save(path, TICKS)
    mm = np.load(path, mmap_mode="r")
    s = Stream(mm, Q, W, chunk_photons=1000)
    assert isinstance(s.source, ArraySource) and s.source.mapped and s.chunked
    assert np.array_equal(np.concatenate([c for _, c in s.chunks()]), TICKS)
    # a mapped stream pickles as its file name, not its ticks
    import pickle

    blob = pickle.dumps(s)
    assert len(blob) < 2000
    again = pickle.loads(blob)
    assert np.array_equal(np.concatenate([c for _, c in again.chunks()]), TICKS)


def test_channel_selection_of_a_chunked_source_keeps_order_and_counts():
    rng = np.random.default_rng(3)
    ch = rng.integers(0, 3, M).astype(np.uint8)
    s = Stream(_ListSource(TICKS, ch), Q, W, chunk_photons=100)
    assert s.channel_counts() == {k: int((ch == k).sum()) for k in range(3)}
    assert s.channels_present() == [0, 1, 2]
    one = s.select_channel(1)
    assert one.n == int((ch == 1).sum())
    assert np.array_equal(np.concatenate([c for _, c in one.chunks()]), TICKS[ch == 1])
    sw = one.window(W / 3)
    assert np.array_equal(
        np.concatenate([c for _, c in sw.chunks()]),
        TICKS[(ch == 1) & (TICKS < math.ceil(Fraction(repr(W / 3)) / Fraction("4e-12")))],
    )
    with pytest.raises(StreamError, match="channels present: \\[0, 1, 2\\]"):
        s.select_channel(7)


# ----------------------------------------------------------------------------- probing
def _exact_probe(ticks, f, q, w):
    """p_f with every phase f·n·Q reduced mod 1 in exact rational arithmetic."""
    out = []
    for fi in f:
        fr = Fraction(fi) * q
        acc = 0j
        for n in ticks.tolist():
            ph = (fr * n) % 1
            acc += complex(math.cos(2 * math.pi * ph), -math.sin(2 * math.pi * ph))
        out.append(acc / w)
    return np.array(out)


def test_chunked_direct_sums_match_exact_arithmetic():
    """Ticks near 2^50 (an hour at ~3 ps) and frequencies near 100 GHz: f·τ is ~10¹⁴
    cycles, so only exact reduction gets the phase; each chunk of 16 is reduced exactly."""
    rng = np.random.default_rng(4)
    q = Fraction("3.0517578125e-12")
    ticks = np.sort(rng.integers(2**50, 2**50 + 10**9, 200)).astype(np.int64)
    s = Stream(ticks, q, chunk_photons=16)
    f = np.array([1.0e11 + 0.123, 3.3e10 + 7.0, 12345.678])
    got = probe(s, f, allow_aliasing=True)
    ref = _exact_probe(ticks, f, q, s.exposure_s)
    assert np.max(np.abs(got - ref)) <= 1e-12 * s.n / s.exposure_s


_WHOLE_SCANS: dict[str, list] = {}  # engine -> the unchunked stream's scans (one stream)


@given(chunk=CHUNKS, engine=st.sampled_from(["nufft", "direct"]))
@settings(max_examples=12, deadline=None)
def test_chunked_band_scans_equal_the_unchunked_scan(chunk, engine):
    """The same grid points kept and detected; coefficients within eps of M/W (nufft: its
    tolerance per chunk, summed; direct: round-off), the envelope likewise.  The unchunked
    scan is the same for every example: computed once per engine."""
    whole, part = _streams(chunk)
    cfg = NufftSettings(engine=engine, eps=1e-9)
    spec = [BandSpec(0.0, 30_000.0)]
    if engine not in _WHOLE_SCANS:
        _WHOLE_SCANS[engine] = [scan_band(bw, cfg) for bw in resolve_bands(whole, spec)]
    for a, bp in zip(_WHOLE_SCANS[engine], resolve_bands(part, spec), strict=True):
        b = scan_band(bp, cfg)
        tol = (4e-9 if engine == "nufft" else 1e-12) * M / W
        assert np.array_equal(a.index, b.index)
        assert np.array_equal(a.detected, b.detected)
        assert np.max(np.abs(a.coeff - b.coeff), initial=0.0) <= tol
        assert np.array_equal(a.env_freq, b.env_freq)
        assert np.max(np.abs(a.env_amp - b.env_amp)) <= 2 * tol
    assert a.n_detected > 0  # the 20 kHz tone


@given(chunk=CHUNKS)
@settings(max_examples=12, deadline=None)
def test_chunked_reprobes_and_low_band_grids_match_the_direct_sum(chunk):
    whole, part = _streams(chunk)
    rng = np.random.default_rng(5)
    f0 = 1_000_003.0
    comb = f0 * np.arange(1, 60) + rng.uniform(-0.5, 0.5, 59) / W
    grid = 2.5e9 + 0.37 / W + np.arange(-30, 31) / W
    f = np.concatenate([comb, grid, rng.uniform(0, 1e11, 5)])
    hi, lo = cycles_words(f, whole.resolution)
    ref = probe_words(TICKS, hi, lo, whole.exposure_s)
    assert np.max(np.abs(probe_many(part, f) - ref)) <= 1e-10 * M / W
    grids = [np.arange(1.0, 40.0), np.arange(300.0, 420.0), np.arange(77.0, 78.0)]
    got = grid_probe_stream(part, grids)
    for g, x in zip(got, grids):
        old = grid_probe(TICKS, whole.exposure_ticks, x, whole.exposure_s)
        assert np.max(np.abs(g - old)) <= 1e-10 * M / W


def _dead_ticks(seed, n=4000, w=0.01, d_ticks=2500):
    """Detections behind a dead time with some recorded closer than it (irregular)."""
    rng = np.random.default_rng(seed)
    t = _tone_ticks(n, w, seed, tones=((3000.0, 0.5),))
    keep = np.r_[True, np.diff(t) >= d_ticks]
    t = t[keep]
    close = rng.choice(t.size - 1, 25, replace=False)
    extra = t[close] + rng.integers(1, d_ticks // 2, close.size)
    return np.unique(np.concatenate([t, extra])), w, d_ticks * Q


@given(chunk=st.integers(min_value=16, max_value=5000))
@settings(max_examples=15, deadline=None)
def test_chunked_dead_time_sums_equal_the_whole_stream(chunk):
    ticks, w, d = _dead_ticks(6)
    whole = Stream(ticks, Q, w)
    part = Stream(ticks, Q, w, chunk_photons=chunk)
    dl = dead_lengths(whole, d)
    summ = _dead_summary(part, d)
    assert summ.total_s == pytest.approx(float(np.sum(dl)), rel=1e-13)
    short = np.flatnonzero(dl < d)
    assert short.size >= 20  # irregular photons, some across chunk boundaries
    assert np.array_equal(summ.irr_ticks, ticks[short])
    assert np.array_equal(summ.irr_lengths, dl[short])
    iv = np.diff(ticks).astype(float)
    assert renewal_fano_factor(part) == pytest.approx(min(1.0, iv.var() / iv.mean() ** 2), 1e-12)
    f = np.array([3000.0, 6000.0, 123.0 / w])
    for method in ("direct", "toeplitz"):
        grid = method == "toeplitz"
        ff = np.round(f * w) / w if grid else f
        a = compensate(whole, ff, d, solver=DeadTimeSolver(method=method))
        b = compensate(part, ff, d, solver=DeadTimeSolver(method=method))
        scale = whole.n / w
        assert abs(a.dc - b.dc) <= 1e-10 * scale
        assert np.max(np.abs(a.coefficients - b.coefficients)) <= 1e-10 * scale
        assert a.active_fraction == pytest.approx(b.active_fraction, rel=1e-13)


@pytest.mark.parametrize("dead", [False, True])
def test_a_chunked_probe_finds_the_same_components(dead):
    """fluxrec end to end (scan, fit, low band, dead time) on 60 chunks of 100 photons."""
    if dead:
        ticks, w, d = _dead_ticks(8)
    else:
        ticks, w, d = TICKS, W, None
    whole = Stream(ticks, Q, w)
    part = Stream(ticks, Q, w, chunk_photons=100)
    specs = [BandSpec(0.0, 25_000.0)]
    a = fluxrec(whole, specs, dead_time_s=d).to_dict()
    b = fluxrec(part, specs, dead_time_s=d).to_dict()
    scale = whole.n / w
    assert a["dc"] == pytest.approx(b["dc"], abs=1e-9 * scale)
    assert len(a["components"]) == len(b["components"]) > 0
    for ca, cb in zip(a["components"], b["components"]):
        assert ca["kind"] == cb["kind"]
        assert abs(ca["frequency"] - cb["frequency"]) <= 1e-6 / w
        assert abs(ca["amplitude"] - cb["amplitude"]) <= 1e-7 * scale
    assert [x["n_detected"] for x in a["bands"]] == [x["n_detected"] for x in b["bands"]]
