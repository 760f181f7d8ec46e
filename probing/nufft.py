"""Band scanning engines: banded type-1 NUFFT (finufft), direct sums, OpenCL — exact phases.

A band's grid ``f_k = f_0 + k·Δf`` is cut into sub-bands of ``B`` frequencies centred on
``f_c``; for each one

    p_{f_c + mΔf} = (1/W) Σ_j  e^{−2πi f_c τ_j} · e^{−i m x_j},   x_j = 2π·frac(Δf·τ_j),

which is a type-1 NUFFT (isign −1, modes m = −B/2 … B/2−1) with weights
``c_j = e^{−2πi f_c τ_j}``.  Both the weights' phases and the points ``x_j`` are reduced
exactly from integer ticks with 128-bit phase words (:mod:`probing.phase`); nothing is ever
formed as ``f·τ`` in floating point.  The points do not depend on the sub-band, so one
finufft plan serves the whole band, and the weights of consecutive sub-bands differ by the
fixed rotation ``r_j = e^{−2πi BΔf τ_j}``: they are advanced by one complex multiply per
point and re-anchored exactly every ``anchor`` sub-bands (rounding drift ≤ anchor·2^-52).
float64 throughout: finufft's float32 cannot resolve mode indices of 10^7 — except as
the *detection tier* ``precision="float32"`` (:mod:`probing.nufft32`): float32 sub-bands
(2-D layout, proven margin δ) decide which points are re-tested in double, so the
detections are the double scan's.

The ``direct`` engine computes the same sub-bands by exact direct summation (numpy), the
``opencl`` engine with :class:`probing.opencl.OpenCLEngine` grid kernels.

Work units.  Sub-bands are grouped into *chunks* of ``anchor`` consecutive sub-bands,
aligned to the band's start; a chunk is the unit handed to an executor (a thread pool, or
Dask).  Each chunk's coefficients are thresholded (CFAR, Eq. 56c) and max-pooled for the
spectrum plot as soon as they exist and are then dropped, so memory is O(B + detections)
whatever the number of frequencies.  Because chunks and anchors are fixed by the band, the
result is bit-for-bit the same however chunks are distributed.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from fluxprobe.errors import Cancelled, InputError

from .direct import probe_words
from .heap import heap_reuse, release
from .nufft32 import scan_chunk32, tier_pays
from .opencl import OpenCLEngine
from .phase import TWO128, grid_words, phase_words, split_word, word_to_radians
from .plan import Band
from .stream import map_halves
from .subbands import ChunkScan, SubbandPost, fftw_measure, scratch

__all__ = [
    "BandScan",
    "ChunkScan",
    "NufftSettings",
    "band_chunks",
    "scan_chunk",
    "scan_band",
    "merge_chunks",
    "ENGINES",
]
from .tolerance import achievable

if TYPE_CHECKING:
    import finufft  # a heavy import, deferred into the functions that plan

log = logging.getLogger(__name__)

ENGINES = ("nufft", "direct", "opencl")


@dataclass(frozen=True)
class NufftSettings:
    """Settings of the band-scan engines.

    engine : "nufft" (default), "direct" or "opencl".
    eps : requested finufft tolerance (relative); the achieved error against the exact sum
        is measured by ``fluxprobe bench``.
    sub_band : frequencies per NUFFT call (B, even; 0 = auto: 2^17 for up to ~16k
        timestamps, growing with M so that spreading M·w stays below the FFT's cost, at
        most 2^23). Direct/OpenCL use their own block size.
    upsampfac : finufft's σ (0 = auto: 1.25 when the FFT dominates and eps ≥ 1e-9, else 2).
    nthreads : threads inside one finufft call (1: parallelism comes from chunks).
    anchor : sub-bands per chunk / between exact re-anchorings of the weights.
    margin : grid neighbours kept on each side of a detection (for refinement).
    envelope_points : number of max-pooled points kept per band for spectrum plots.
    opencl_precision : "float64" or "fixed" for the OpenCL engine.
    precision : "float32" (default) or "float64": float32 is the single-precision detection
        tier of :mod:`probing.nufft32` (float32 finufft decides, candidates within a proven
        margin δ of the threshold are re-tested in double; same detections as "float64";
        where δ is too wide to pay, :func:`probing.nufft32.tier_pays`, the band runs the
        double path); "float64" runs every sub-band in double.
    n_trans : sub-bands computed per finufft call (batched transforms sharing the points);
        1 by default — measured on the 2-core machine with finufft 2.5, batching 4–16 gains
        nothing (±5 %) at M = 7.7k or 940k, since each transform is spread separately.
    fftw : "estimate", "measure" or "auto" (measure for bands of ≥ 2·10⁸ frequencies in
        sub-bands of ≤ 2^17: FFTW then spends ~5 s once per process and size to find a
        faster plan; larger sizes plan for minutes and gain little, so auto estimates).
    """

    engine: str = "nufft"
    eps: float = 1e-9
    sub_band: int = 0
    upsampfac: float = 0.0
    nthreads: int = 1
    anchor: int = 16
    margin: int = 2
    envelope_points: int = 4096
    opencl_precision: str = "float64"
    direct_block: int = 4096
    fftw: str = "auto"
    n_trans: int = 1
    precision: str = "float32"

    def __post_init__(self) -> None:
        if self.precision not in ("float64", "float32"):
            raise InputError(f"precision must be float64 or float32, got {self.precision!r}")
        if self.engine not in ENGINES:
            raise InputError(f"unknown engine {self.engine!r}; choose one of {', '.join(ENGINES)}")
        if int(self.n_trans) != self.n_trans or int(self.n_trans) < 1:
            raise InputError(f"n_trans must be a whole number ≥ 1, got {self.n_trans!r}")
        object.__setattr__(self, "n_trans", int(self.n_trans))
        if not 1e-15 <= self.eps < 1e-1:
            raise InputError(f"NUFFT tolerance eps must be in [1e-15, 0.1), got {self.eps!r}")

    def block_size(self, count: int, n_timestamps: int = 0) -> int:
        if self.engine == "nufft":
            b = self.sub_band or auto_sub_band(n_timestamps, count)
        else:
            b = self.direct_block
        b = int(min(b, count + (count & 1)))
        return b + (b & 1)

    def describe(self) -> dict[str, Any]:
        d: dict[str, Any] = {"engine": self.engine}
        if self.engine == "nufft":
            d.update(
                eps=self.eps,
                sub_band=self.sub_band or "auto",
                upsampfac=self.upsampfac or "auto",
                nthreads=self.nthreads,
                anchor=self.anchor,
                fftw=self.fftw,
                n_trans=self.n_trans,
                precision=self.precision,
            )
        elif self.engine == "opencl":
            d.update(precision=self.opencl_precision, block=self.direct_block)
        else:
            d.update(block=self.direct_block)
        return d


@dataclass
class BandScan:
    """What a band scan keeps: the detected grid points (with neighbours) and an envelope.

    Attributes
    ----------
    index : int64[D]
        Grid indices kept (detections and ``margin`` neighbours), ascending.
    coeff : complex128[D]
        ``p_f`` at those indices, with the window's DC lobe ``p_0·K(f)`` removed.
    detected : bool[D]
        Whether the point passed the CFAR threshold.
    env_freq, env_amp : float64[E]
        Max-pooled ``2|p_f|`` for plotting (frequency of each pool's start, Hz).
    """

    band: Band
    index: np.ndarray
    coeff: np.ndarray
    detected: np.ndarray
    env_freq: np.ndarray
    env_amp: np.ndarray
    runtime_s: float = 0.0
    settings: dict = field(default_factory=dict)
    stats: dict = field(default_factory=dict)

    @property
    def n_detected(self) -> int:
        return int(self.detected.sum())


def auto_sub_band(n_timestamps: int, count: int | None = None) -> int:
    """Sub-band size B for M timestamps: 2^17 (fastest measured FFT size for small M on
    this class of machine), raised so that B ≥ 8·M (spreading M·w per call stays below the
    FFT's cost), capped at 2^23 (memory: ~16·σ·B bytes per thread) and, for a band of
    ``count`` frequencies, at count/8 (not below 2^17) so that the band still has ≥ 8
    sub-bands to share among workers (bench sweep, M = 10⁶, N = 10⁷: 2^20 takes 0.90 s,
    2^23 1.43 s)."""
    b = 1 << 17
    while b < 8 * n_timestamps and b < (1 << 23):
        b <<= 1
    if count is not None:
        while b > (1 << 17) and count < 8 * b:
            b >>= 1
    return b


#: Largest sub-band of a chunked window (its finufft grid, σ·B complex, and one sub-band's
#: sums are held per worker: 2^20 → 34 MB + 17 MB).
CHUNKED_MAX_SUB_BAND = 1 << 20
#: Bytes of sub-band sums a worker accumulates over the chunks of a chunked window (the
#: sub-bands of one work unit are summed in groups of at most this size, each group one
#: pass over the stream).
CHUNKED_SUM_BYTES = 128 << 20


def band_block(band: Band, settings: NufftSettings) -> int:
    """Sub-band size B of a band: :meth:`NufftSettings.block_size` for the window's
    photons, or for a chunked window (:attr:`probing.stream.Stream.chunked`) for one
    chunk's, at most :data:`CHUNKED_MAX_SUB_BAND`."""
    win = band.window
    if not win.chunked:
        return settings.block_size(band.count, win.n)
    b = settings.block_size(band.count, win.chunk_photons)
    return min(b, CHUNKED_MAX_SUB_BAND)


def band_chunks(
    band: Band, settings: NufftSettings, per_chunk: int | None = None
) -> list[tuple[int, int]]:
    """The band's work units: ``(first sub-band, end sub-band)`` pairs, fixed by the band.

    A chunk holds ``anchor`` sub-bands, fewer when the band has under 8·anchor of them, so
    that a band of a few large sub-bands (M ~ 10⁶: 2^23 each) still spreads over the
    workers; the split depends on the band only, never on the executor.  ``per_chunk``
    (≤ ``anchor``) overrides that rule: a benchmark slice of a large band passes the full
    band's chunk size, so that its per-chunk costs weigh as in the full run."""
    b = band_block(band, settings)
    n_sub = math.ceil(band.count / b)
    if per_chunk is not None:
        if not 1 <= per_chunk <= settings.anchor:
            raise ValueError("per_chunk must be in [1, anchor]")
        a = int(per_chunk)
    else:
        a = max(1, min(settings.anchor, math.ceil(n_sub / 8)))
    return [(s, min(n_sub, s + a)) for s in range(0, n_sub, a)]


_PLANS = threading.local()


def _thread_plan(
    b: int, eps: float, up: float, nthreads: int, measure: bool, n_trans: int = 1
) -> finufft.Plan:
    """This thread's finufft plan for these settings, made once and reused across chunks.

    Making a plan costs 3–10 ms (kernel Fourier series, FFTW planning), as much as a few
    sub-bands; one plan per thread is kept (a plan holds a σ·B grid: 2.6 MB at B = 2^17,
    170 MB at 2^23), so a thread that changes settings replaces it.
    """
    import finufft  # deferred: heavy (finufft, a native library)

    key = (b, eps, up, nthreads, measure, n_trans)
    cached = getattr(_PLANS, "plan", None)
    if cached is not None and cached[0] == key:
        return cached[1]
    _PLANS.plan = None
    plan = finufft.Plan(
        1,
        (b,),
        n_trans=n_trans,
        eps=eps,
        isign=-1,
        dtype="complex128",
        upsampfac=up,
        modeord=0,
        nthreads=nthreads,
        fftw=0 if measure else 64,
    )
    _PLANS.plan = (key, plan)
    return plan


#: the exact phase words ``(hi, lo)`` of each sub-band of a group, or None (not direct)
_Words = list[tuple[np.ndarray, np.ndarray]] | None


class _Executor(Protocol):
    """What :func:`scan_band` asks of an executor (:mod:`probing.parallel`'s, a protocol:
    that module imports this one)."""

    def run_chunks(
        self,
        band: Band,
        settings: NufftSettings,
        chunks: list[tuple[int, int]],
        *,
        should_stop: Callable[[], bool] | None = None,
    ) -> Iterable[ChunkScan]: ...


def _upsampfac(settings: NufftSettings, n: int, b: int) -> float:
    if settings.upsampfac:
        return settings.upsampfac
    # FFT-dominated (few points per mode): the smaller grid wins where finufft reaches the
    # tolerance at σ = 1.25 for this sub-band size (its floor there grows with B: 1.6e-8 at
    # 2^17 on finufft 2.6, probing.tolerance); else σ = 2, whose floor is ~1000× lower
    if n < b // 8 and achievable(settings.eps, b, "double", 1.25) == settings.eps:
        return 1.25
    return 2.0


def scan_chunk(
    band: Band,
    settings: NufftSettings,
    s0: int,
    s1: int,
    ticks: np.ndarray | None = None,
    engine_obj: OpenCLEngine | None = None,
) -> ChunkScan:
    """Compute, threshold and pool sub-bands ``s0 … s1−1`` of a band.

    ``ticks`` may be passed separately (e.g. a Dask future's value) to avoid shipping the
    band's stream twice; it must be the band window's ticks.
    """
    if settings.engine == "nufft" and settings.precision == "float32":
        n = band.window.n if ticks is None else ticks.size
        if not tier_pays(band, settings, n):  # δ too wide to pay: the double path
            part = _scan_chunk64(
                band, replace(settings, precision="float64"), s0, s1, ticks, engine_obj
            )
            part.stats = {"tier_skipped": s1 - s0}
            return part
        if ticks is None and band.window.chunked:
            # a chunked window: the float32 tier's margin is proven for one transform of
            # the whole window; its chunks are summed in double (same detections)
            double = replace(settings, precision="float64")
            return _scan_chunked(band, double, s0, s1, engine_obj)
        with heap_reuse():  # the tier keeps finufft's grids in the heap (probing.heap)
            try:
                return scan_chunk32(band, settings, s0, s1, ticks, double_path=scan_chunk)
            finally:
                release()
    return _scan_chunk64(band, settings, s0, s1, ticks, engine_obj)


def _scan_chunk64(
    band: Band,
    settings: NufftSettings,
    s0: int,
    s1: int,
    ticks: np.ndarray | None,
    engine_obj: OpenCLEngine | None,
) -> ChunkScan:
    if ticks is None and band.window.chunked:
        return _scan_chunked(band, settings, s0, s1, engine_obj)
    t0 = time.perf_counter()
    win = band.window
    ticks = win.ticks if ticks is None else ticks
    b = band_block(band, settings)
    post = SubbandPost(band, settings)
    start_word, step_word = band.start_word, band.step_word
    done = 0
    if settings.engine == "nufft":
        s_hi, s_lo = split_word(step_word)
        x = word_to_radians(phase_words(ticks, s_hi, s_lo))
        up = _upsampfac(settings, ticks.size, b)
        measure = fftw_measure(settings.fftw, band.count, b)
        # batch size fixed per band (one cached plan), weights + outputs ≤ ~512 MB
        nt = max(
            1, min(int(settings.n_trans), settings.anchor, int(512e6 // (16 * (b + ticks.size))))
        )
        eps = achievable(settings.eps, b, "double", up)  # never below what finufft can do
        plan = _thread_plan(b, eps, up, settings.nthreads, measure, nt)
        plan.setpts(x)
        r_hi, r_lo = split_word(b * step_word)
        rot = np.exp(-1j * word_to_radians(phase_words(ticks, r_hi, r_lo)))
        c_hi, c_lo = split_word(start_word + (s0 * b + b // 2) * step_word)
        c = np.exp(-1j * word_to_radians(phase_words(ticks, c_hi, c_lo)))  # exact anchor
        c *= 1.0 / post.w  # 1/W folded into the weights
        weights = scratch("weights", nt * ticks.size, np.complex128).reshape(nt, ticks.size)
        out = scratch("out", nt * b, np.complex128).reshape(nt, b)
        for g in range(s0, s1, nt):
            rows = min(nt, s1 - g)
            for r in range(nt):  # sub-bands g … g+nt−1 (unused rows of a last group: zeros)
                if r < rows:
                    weights[r] = c
                    c *= rot
                else:
                    weights[r] = 0.0
            plan.execute(weights[0] if nt == 1 else weights, out=out[0] if nt == 1 else out)
            for r in range(rows):
                k0 = (g + r) * b
                valid = min(b, band.count - k0)
                post.add(k0, out[r, :valid])
                done += valid
    else:
        for s in range(s0, s1):
            k0 = s * b
            valid = min(b, band.count - k0)
            w0 = (start_word + k0 * step_word) % TWO128
            if settings.engine == "direct":
                hi, lo = grid_words(w0, step_word, valid)
                p = probe_words(ticks, hi, lo, post.w)
            else:
                if engine_obj is None:
                    engine_obj = OpenCLEngine(precision=settings.opencl_precision)
                p = engine_obj.probe_grid(ticks, w0, step_word, valid, post.w)
            post.add(k0, np.asarray(p, dtype=np.complex128))
            done += valid
    return post.result(done, time.perf_counter() - t0)


def _grid_words_of(band: Band, b: int, g0: int, g1: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """The exact phase words of sub-bands ``g0 … g1−1`` (``b`` frequencies each) of a band,
    for the direct engine."""
    out = []
    for s in range(g0, g1):
        k0 = s * b
        w0 = (band.start_word + k0 * band.step_word) % TWO128
        out.append(grid_words(w0, band.step_word, min(b, band.count - k0)))
    return out


def _scan_chunked(
    band: Band, settings: NufftSettings, s0: int, s1: int, engine_obj: OpenCLEngine | None
) -> ChunkScan:
    """Sub-bands ``s0 … s1−1`` of a band on a chunked window: the sums over each chunk of
    photons added up (a type-1 NUFFT, like the direct sum, is linear in its points).

    Sub-bands go in groups of at most :data:`CHUNKED_SUM_BYTES` of sums; for each group and
    chunk the points and the group's anchor weights are reduced exactly from the chunk's
    ticks (phase words), and the weights of the group's later sub-bands are advanced by the
    rotation as in the unchunked scan, so each chunk's sum has the unchunked error bound
    (relative to the chunk's M/W) and the total that of the whole window.

    Long by design: the per-chunk closure shares the plan, the words, the rotations and the
    engine set up by the loop around it; split, the pieces would pass a dozen values.
    """
    t0 = time.perf_counter()
    win = band.window
    b = band_block(band, settings)
    post = SubbandPost(band, settings)
    start_word, step_word = band.start_word, band.step_word
    group = max(1, min(s1 - s0, int(CHUNKED_SUM_BYTES // (16 * b))))
    nufft = settings.engine == "nufft"
    whole = s0 == 0 and s1 == math.ceil(band.count / b) and len(band_chunks(band, settings)) == 1
    if nufft:
        up = _upsampfac(settings, win.chunk_photons, b)
        measure = fftw_measure(settings.fftw, band.count, b)
        s_hi, s_lo = split_word(step_word)
        r_hi, r_lo = split_word(b * step_word)
    elif settings.engine == "opencl" and engine_obj is None:
        engine_obj = OpenCLEngine(precision=settings.opencl_precision)
    done = 0
    for g0 in range(s0, s1, group):
        g1 = min(s1, g0 + group)
        words = _grid_words_of(band, b, g0, g1) if settings.engine == "direct" else None

        def part(a: int, z: int, g0: int = g0, g1: int = g1, words: _Words = words) -> np.ndarray:
            acc = np.zeros((g1 - g0, b), dtype=np.complex128)
            if nufft:  # this thread's plan and scratch
                plan = _thread_plan(b, settings.eps, up, settings.nthreads, measure, 1)
                out = scratch("out", b, np.complex128)
            for _, ticks in win.chunks(a, z):
                if nufft:
                    x = word_to_radians(phase_words(ticks, s_hi, s_lo))
                    plan.setpts(x)
                    rot = None
                    if g1 - g0 > 1:  # a group of one sub-band needs no rotation
                        rot = np.exp(-1j * word_to_radians(phase_words(ticks, r_hi, r_lo)))
                    c_hi, c_lo = split_word(start_word + (g0 * b + b // 2) * step_word)
                    c = np.exp(-1j * word_to_radians(phase_words(ticks, c_hi, c_lo)))  # exact
                    c *= 1.0 / post.w
                    for r in range(g1 - g0):
                        if r:
                            c *= rot
                        plan.execute(c, out=out)
                        acc[r] += out
                    del x, rot, c
                else:
                    for r, s in enumerate(range(g0, g1)):
                        k0 = s * b
                        valid = min(b, band.count - k0)
                        if words is not None:
                            hi, lo = words[r]
                            acc[r, :valid] += probe_words(ticks, hi, lo, post.w)
                        else:
                            assert engine_obj is not None  # the opencl engine: made above
                            w0 = (start_word + k0 * step_word) % TWO128
                            acc[r, :valid] += np.asarray(
                                engine_obj.probe_grid(ticks, w0, step_word, valid, post.w),
                                dtype=np.complex128,
                            )
            return acc

        # the band's only work unit: its photons in two threads (no other unit runs)
        parts = map_halves(win, part, threads=2 if whole and settings.engine != "opencl" else 1)
        acc = parts[0]
        for extra in parts[1:]:
            acc += extra
        del parts
        for r, s in enumerate(range(g0, g1)):
            k0 = s * b
            valid = min(b, band.count - k0)
            post.add(k0, acc[r, :valid])
            done += valid
        del acc
    return post.result(done, time.perf_counter() - t0)


def merge_chunks(
    band: Band, settings: NufftSettings, parts: list[ChunkScan], runtime_s: float
) -> BandScan:
    """Assemble a band's chunks (in any order) into one :class:`BandScan`."""
    order = np.argsort([p.index[0] if p.index.size else -1 for p in parts], kind="stable")
    idx = [parts[i].index for i in order]
    coef = [parts[i].coeff for i in order]
    det = [parts[i].detected for i in order]
    index = np.concatenate(idx) if idx else np.zeros(0, np.int64)
    coeff = np.concatenate(coef) if coef else np.zeros(0, np.complex128)
    detected = np.concatenate(det) if det else np.zeros(0, bool)
    srt = np.argsort(index, kind="stable")
    index, coeff, detected = index[srt], coeff[srt], detected[srt]
    if index.size:  # margins of adjacent sub-bands never overlap, but be safe
        uniq = np.r_[True, np.diff(index) != 0]
        index, coeff, detected = index[uniq], coeff[uniq], detected[uniq]
    pidx = np.concatenate([p.pool_index for p in parts])
    ppow = np.concatenate([p.pool_power for p in parts])
    up, inv = np.unique(pidx, return_inverse=True)
    mx = np.zeros(up.size)
    np.maximum.at(mx, inv, ppow)
    pool = max(1, math.ceil(band.count / settings.envelope_points))
    stats: dict = {}
    for p in parts:
        for k, v in p.stats.items():
            if k in ("delta_noise", "eps32"):
                stats[k] = max(stats.get(k, 0.0), v)
            elif isinstance(v, int | float):
                stats[k] = stats.get(k, 0) + v
            else:
                stats[k] = v
    return BandScan(
        band=band,
        index=index,
        coeff=coeff,
        detected=detected,
        env_freq=band.frequency(up * pool),
        env_amp=2.0 * np.sqrt(mx),
        runtime_s=runtime_s,
        settings=settings.describe(),
        stats=stats,
    )


def scan_band(
    band: Band,
    settings: NufftSettings | None = None,
    *,
    executor: _Executor | None = None,
    progress: Callable[[int], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    per_chunk: int | None = None,
) -> BandScan:
    """Scan one band and threshold it on the fly (Eq. 56c).

    Parameters
    ----------
    band : Band
        Resolved band (exact grid and window).
    settings : NufftSettings
    executor : probing.parallel executor, optional
        Runs the band's chunks (default: in this thread, in order).
    progress : callable(int), optional
        Called with the number of frequencies done after each chunk.
    should_stop : callable() -> bool, optional
        Polled between chunks; a True answer raises :class:`~probing.errors.Cancelled`.
    per_chunk : int, optional
        Sub-bands per chunk (:func:`band_chunks`; default: the band's rule).
    """
    settings = settings or NufftSettings()
    if settings.engine == "nufft" and settings.precision == "float32" and tier_pays(band, settings):
        with heap_reuse():  # the tier's grids stay in the heap between chunks
            return _scan_band(band, settings, executor, progress, should_stop, per_chunk)
    return _scan_band(band, settings, executor, progress, should_stop, per_chunk)


def _scan_band(
    band: Band,
    settings: NufftSettings,
    executor: _Executor | None,
    progress: Callable[[int], None] | None,
    should_stop: Callable[[], bool] | None,
    per_chunk: int | None,
) -> BandScan:
    t0 = time.perf_counter()
    chunks = band_chunks(band, settings, per_chunk)
    parts: list[ChunkScan] = []
    if executor is None:
        engine_obj = None
        if settings.engine == "opencl":
            engine_obj = OpenCLEngine(precision=settings.opencl_precision)
        for s0, s1 in chunks:
            if should_stop is not None and should_stop():
                raise Cancelled("scan cancelled")
            part = scan_chunk(band, settings, s0, s1, engine_obj=engine_obj)
            parts.append(part)
            if progress is not None:
                progress(part.count)
    else:
        for part in executor.run_chunks(band, settings, chunks, should_stop=should_stop):
            parts.append(part)
            if progress is not None:
                progress(part.count)
    return merge_chunks(band, settings, parts, time.perf_counter() - t0)
