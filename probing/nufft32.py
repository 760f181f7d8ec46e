"""Single-precision detection tier of the banded NUFFT scan, with a proven re-test margin.

The double-precision scan (:mod:`probing.nufft`) computes every sub-band's coefficients
``p64`` and keeps the points with ``|p64|² ≥ thr`` (CFAR, Eq. 56c) and their ``margin``
neighbours.  Here each sub-band is first computed by finufft in float32 (``p32``); every
point with ``|p32| ≥ √thr − δ`` is a *candidate*, and candidates (with their neighbours)
are re-computed in double precision and thresholded exactly as the double scan does.  If
``|p32 − p64| ≤ δ`` at every point, no point that the double scan detects is missed, so
the detections are the double scan's (frequencies, and values to the double engine's own
accuracy); the float32 values are used only for the decision and the plot envelope.

Layout.  float32 carries 24 bits: a point ``x_j ∈ [−π, π)`` is rounded by up to
``2^-23`` rad, and mode ``k`` of a sub-band turns that into a phase error ``|k|·2^-23``
— 0.5 rad at the 2^22 modes of a 2^23 sub-band.  A sub-band of ``B = A·C`` modes is
therefore computed as a 2-D type-1 NUFFT: with ``k = C·a + b`` (a ∈ [−A/2, A/2),
b ∈ [−C/2, C/2)) ``e^{−ikx_j} = e^{−ia·y_j} e^{−ib·x_j}``, ``y_j = C·x_j mod 2π``, and
both coordinates are reduced *exactly* from the integer ticks by the phase words
(:mod:`probing.phase`: ``y`` is the phase of the step ``C·Δf``) and only then rounded to
float32.  The phase error is ``|a||Δy_j| + |b||Δx_j| ≤ (A/2 + C/2)·2^-23`` instead of
``(B/2)·2^-23``; :func:`layout32` takes the smallest power of two ``A`` that keeps the
expected term ≤ 0.25 noise levels (elongated grids transform faster).  Row-major, the
A×C output is the contiguous index run ``k + B/2 + C/2``, so sub-band ``s`` is centred at
grid index ``s·B + B/2 + C/2``.  Small sub-bands (the 1-D bound below already small) use
one dimension (A = 1).

The margin δ (per sub-band, from quantities measured on the actual points and weights):

    |p32 − p64| ≤ |p32 − S32| + |S32 − S| + |S − p64|,

where ``S`` is the exact sum ``(1/W)Σ_j e^{−2πi f_c τ_j} e^{−ik x_j}`` at exact points,
``S32`` the exact sum at the float32 points and weights, ``p32``/``p64`` what finufft
returns in float32/float64.

1. Point and weight rounding (a proof): ``|e^{−iθ'} − e^{−iθ}| ≤ |θ' − θ|`` and the
   triangle inequality give ``|S32 − S| ≤ Σ_j |c32_j − c_j| + (1/W)(a_max Σ_j |Δy_j| +
   b_max Σ_j |Δx_j|)`` with ``a_max = A/2``, ``b_max = C/2`` (1-D: ``a_max = 0``,
   ``b_max = B/2``), i.e. the issue's ``(M/W)·(B/2)·max|Δx|`` with the measured sum in
   place of ``M·max``.  The point sums are formed in float64 against the float64 values,
   whose own distance to the exact ones (``≤ π·2^-53`` per point for the radians of a
   phase word, ``(anchor + 4)·2^-52`` relative for the rotated weights) is added; the
   weights' float32 rounding is bounded without a pass over them: ``≤ 2^-24·|c_j|`` a
   point (round to nearest moves each part by ≤ 2^-24 of itself).
2. finufft's float32 error ``|p32 − S32|``: finufft documents a relative error ≈ ``eps``
   against ``Σ_j |c_j|`` (= M/W here), including its float32 spreading and FFT
   accumulation.  That is a design goal verified by its authors' tests, **not a proof**; we
   take ``SAFETY = 10 × eps32 × Σ|c32_j|`` and check it empirically with a margin
   (``tests/probing/test_nufft32.py`` measures ``max |p32 − p64|`` over whole sub-bands and
   requires it below δ/3 on every stream tested; on a 2^23 sub-band of the E.2.2 scene,
   M = 940k, it was 0.037 noise levels = 0.12 δ, rms 2.7·10⁻⁴ as 2048 × 4096, and is
   0.028 = 0.076 δ, rms 5.0·10⁻⁴ as 1024 × 8192, the sub-band at 8 GHz).
3. The double scan's own error ``|S − p64|`` (the same statement for eps64, × 10, plus
   the points' float64 rounding ``(B/2 + C/2)·π·2^-53·M/W``): ≈ 10⁻⁶ of the noise level.
4. The float32 comparison itself: ``np.abs`` of a complex64 is within 2 ulp (2^-22
   relative) of ``|p32|``, so the cut is lowered by 2^-21 relative and rounded down to
   float32.

``eps32`` is chosen so that term 2 is ≤ 0.1 of the noise level √M/W (``eps32 = 0.01/√M``)
but not below 2·10⁻⁵, where finufft 2.5 in float32 at σ = 1.25 narrows its kernel ("ns
reducing from 9 to 8") and would not deliver the tolerance asked (term 2 is then 0.19
noise levels at M = 940k); with the measured rounding sums δ is 0.32 noise levels for the
E.2.1 band (M = 7.7k, 1-D 2^17) and 0.36 for E.2.2 (M = 940k, 1024 × 8192), while √thr
is 4.5–5 noise levels at the seed's α: the candidates are the detections plus
``e^{−(√thr/σ − δ/σ)²}`` of the other points (≈ 10⁻⁹).  A sub-band whose δ would reach
√thr, and the sub-bands next to DC (whose window lobe the double path removes), are
computed by the double path unchanged.

Re-test.  Candidates ± ``margin`` are grouped into runs of ≤ ``RETEST_MODES`` grid
points and re-computed in double precision from the sub-band's double weights (the exact
anchor at its centre, rotated as in the double path) and the band's float64 points: a run
shorter than ``DIRECT_RUN`` by direct sums, a longer one by a small finufft centred on it.
Where a sub-band has so many runs that this costs more than the sub-band itself, the
whole sub-band is re-computed by the double path with the double scan's own weights (then
its values are the double scan's bit for bit).  A re-tested value differs from the double
scan's by ≤ 2 × term 3 (the offset factor ``e^{−idx_j}``, ``|d| ≤ B/2``, carries the same
``|d|·π·2^-53`` point rounding that term 3 counts), so a detection can differ only for a
point within ~10⁻⁶ noise levels of the threshold, where the double scan's own decision is
decided by its round-off.
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING, Any, ClassVar, Protocol, TypedDict, TypeVar

import numpy as np

from .phase import phase_words, split_word, word_to_radians
from .plan import Band
from .subbands import ChunkScan, SubbandPost, fftw_measure, scratch
from .tolerance import achievable

if TYPE_CHECKING:
    import finufft  # a heavy import, deferred into the functions that plan


class _Settings32(Protocol):
    """What the tier reads of a :class:`probing.nufft.NufftSettings` (a protocol:
    probing.nufft imports this module); a dataclass, for ``dataclasses.replace``."""

    __dataclass_fields__: ClassVar[dict[str, dataclasses.Field[Any]]]

    @property
    def eps(self) -> float: ...
    @property
    def upsampfac(self) -> float: ...
    @property
    def nthreads(self) -> int: ...
    @property
    def anchor(self) -> int: ...
    @property
    def fftw(self) -> str: ...
    @property
    def envelope_points(self) -> int: ...
    @property
    def margin(self) -> int: ...
    def block_size(self, count: int, n_timestamps: int = 0) -> int: ...


_S = TypeVar("_S", bound=_Settings32)
#: the double path of :func:`scan_chunk32` (:func:`probing.nufft.scan_chunk`)
_Path = Callable[[Band, _S, int, int, np.ndarray], ChunkScan]
_Ticks = np.ndarray | None  # a chunk's ticks, None for the band window's own


class _RetestCtx(TypedDict, total=False):
    """A chunk's re-test counters and the cached rotation ``e^{−ix}`` of its points."""

    direct: int
    nufft: int
    e1: np.ndarray


__all__ = [
    "layout32",
    "eps32",
    "scan_chunk32",
    "float32_subbands",
    "tier_pays",
    "RETEST_MODES",
    "SAFETY",
]

#: Safety factor on finufft's documented tolerance (see the module docstring, term 2).
SAFETY = 10.0
#: Grid points per double-precision re-test transform.
RETEST_MODES = 64
#: Runs of re-tested points shorter than this are summed directly (a 5-point run — one
#: candidate and its margins — costs ~0.05 s at M = 940k, the finufft re-test ~0.1 s).
DIRECT_RUN = 12
#: float32 sub-bands per finufft call (batched: one set of points, FFTW's batched plan) for
#: sub-bands of ≤ ``BATCH_MAX_B`` modes: at E.2.1 (M = 7.7k, 128 × 1024, FFTW-measured) 4
#: a call took 1.05 ms a transform against 1.34 ms one at a time (CPU time, medians of 30,
#: 2-core VM at load ~15, finufft 2.6)
N_TRANS32 = 4
BATCH_MAX_B = 1 << 18

_U53 = 2.0**-53
_CACHE = threading.local()


def eps32(n_timestamps: int) -> float:
    """float32 finufft tolerance: ``SAFETY·eps·√M ≤ 0.1`` noise levels, in [2e-5, 1e-3]
    (below 2e-5 finufft narrows its float32 kernel at σ = 1.25 and misses the request)."""
    return float(min(1e-3, max(2e-5, 0.01 / math.sqrt(max(n_timestamps, 1)))))


def layout32(b: int, n_timestamps: int) -> tuple[int, int]:
    """``(A, C)`` with ``A·C ≥ b`` (C even; ``A·C = b`` for a power of two) for a float32
    sub-band of ``b`` modes (a band's last, shorter sub-band is computed whole).

    1-D (``A = 1``) while the expected point-rounding term ``(b/2)·0.6·2^-24·√M`` is below
    0.25 noise levels (0.6·2^-24: the mean rounding of a uniform point in [−π, π)) and
    finufft accepts :func:`eps32` for ``b`` modes; else the smallest power of two ``A``
    meeting both for its longest side (finufft ≥ 2.6 refuses a float32 tolerance below
    ``≈ 0.35·2^-23·max(A, C)``, :mod:`probing.tolerance`), at most the balanced split
    ``A = 2^⌊log2(b)/2⌋`` (the smallest term and floor; its tolerance is then raised to
    the floor, and δ with it).  Elongated grids are faster: with FFTW_MEASURE, 2^23 modes
    at M = 940k took 0.39 s a transform as 1024 × 8192 against 0.52 s as 2048 × 4096
    (medians of 3, one thread, 2-core VM, finufft 2.5).  Where the FFT dominates
    (``8·M ≤ b``) the grid is made no more elongated than 1:8: E.2.1's 2^17 sub-bands at
    M = 7.7k scanned in 0.146× the plain scan's CPU time as 128 × 1024 against 0.170× as
    64 × 2048 and 0.159× as 256 × 512 (medians of 5 interleaved rounds, load ~25, finufft
    2.6; faster in 4 of the 5 rounds).
    """
    r = 0.6 * 2.0**-24 * math.sqrt(max(n_timestamps, 1))
    want = eps32(n_timestamps)

    def fits(a: int, c: int) -> bool:
        term = (b / 2) * r if a == 1 else (a / 2 + c / 2) * r
        shape = (b,) if a == 1 else (a, c)
        return term <= 0.25 and achievable(want, shape, "float32", 1.25) <= want

    if b < 64 or fits(1, b):
        return 1, b
    a_bal = 1 << ((b.bit_length() - 1) // 2)
    a = 2
    while a < a_bal:
        c = -(-b // a)
        c += c & 1
        if fits(a, c):
            # FFT-bound (8·M ≤ B): a grid no more elongated than 1:8 (still fits: both
            # terms shrink as it gets squarer)
            while 8 * n_timestamps <= b and a < a_bal and c > 8 * a:
                a *= 2
                c = -(-b // a)
                c += c & 1
            return a, c
        a *= 2
    c = -(-b // a_bal)
    return a_bal, c + (c & 1)


def tier_pays(band: Band, settings: _Settings32, n_timestamps: int | None = None) -> bool:
    """Whether the float32 tier can be faster than the double path on this band.

    δ is at least its finufft term ``SAFETY·ε₃₂·M/W`` (ε₃₂ the tolerance finufft accepts for
    the layout, :func:`probing.tolerance.achievable`), known before any transform.  Under
    the noise-only hypothesis ``|p|²`` is exponential with mean ``N/W²`` (times the band's
    ``noise_scale``), so a fraction ``q = exp(−(√thr − δ)²/(noise²))`` of the points are
    candidates.  Each candidate costs a double re-test (a short run of direct sums, ~3·M
    operations in the unit of the whole-sub-band rule of :func:`scan_chunk32`, which
    prices a double sub-band at 2·M + 4·B); the float32 transform saves well under half of
    a double one.  So the tier runs only where ``δ < √thr`` and ``q·B·3·M ≤ 0.2·(2·M +
    4·B)``; elsewhere the band goes to the double path without a wasted float32 transform.
    Same detections either way (the double path is the reference).  On finufft 2.6 this
    keeps E.2.1 (M = 7.7k: δ ≈ 0.1 noise levels) in the tier and sends E.2.2 (M = 940k,
    2^23 sub-bands: the 2-D floor makes δ ≈ 2.4 noise levels, ~6000 candidates a
    sub-band) to the double path.

    A 2-D (or wider) layout also spreads every point over ``w²`` grid cells instead of
    ``w``: it pays only where the FFT dominates, ``M ≤ B/4``.  Measured (CPU time of one
    transform, one thread, 2-core VM at load 10–13, finufft 2.6): M/B = 0.06 (E.2.1,
    2^17 modes) 1.1–1.3 ms against ~4 ms for the plain double scan; M/B = 0.1 (10⁵
    points, 2^20 modes) 65 ms against 91 ms in double; M/B = 0.11 (E.2.2, 2^23) 0.29–0.35 s
    against 0.57 s; but M/B = 7 (940k points, 2^17 modes: the adaptive plan's narrow
    bands) 73 ms against 49 ms.
    """
    m = band.window.n if n_timestamps is None else int(n_timestamps)
    if m == 0:
        return False
    b = settings.block_size(band.count, m)
    a_n, c_n = layout32(b, m)
    if a_n > 1 and 4 * m > b:  # spreading-bound: w² cells a point cost more than double
        return False
    eps = achievable(eps32(m), (b,) if a_n == 1 else (a_n, c_n), "float32", 1.25)
    w = band.window.exposure_s
    noise = math.sqrt(m * band.noise_scale) / w
    cut = math.sqrt(band.threshold_power) - SAFETY * eps * m / w
    if cut <= 0:
        return False
    q = math.exp(-((cut / noise) ** 2))
    return q * b * 3.0 * m <= 0.2 * (2.0 * m + 4.0 * b)


def _plan32(
    shape: tuple[int, ...], eps: float, nthreads: int, measure: bool, n_trans: int = 1
) -> finufft.Plan:
    import finufft  # deferred: heavy (finufft, a native library)

    key = ("f32", shape, eps, nthreads, measure, n_trans)
    cached = getattr(_CACHE, "plan32", None)
    if cached is not None and cached[0] == key:
        return cached[1]
    _CACHE.plan32 = None
    plan = finufft.Plan(
        1,
        shape,
        n_trans=n_trans,
        eps=eps,
        isign=-1,
        dtype="complex64",
        upsampfac=1.25,
        modeord=0,
        nthreads=nthreads,
        fftw=0 if measure else 64,
    )
    _CACHE.plan32 = (key, plan)
    return plan


def _plan_retest(eps: float) -> finufft.Plan:
    import finufft  # deferred: heavy (finufft, a native library)

    cached = getattr(_CACHE, "retest", None)
    if cached is not None and cached[0] == eps:
        return cached[1]
    plan = finufft.Plan(
        1, (RETEST_MODES,), eps=eps, isign=-1, dtype="complex128", modeord=0, nthreads=1
    )
    _CACHE.retest = (eps, plan)
    return plan


def _runs(idx: np.ndarray, width: int) -> list[tuple[int, int]]:
    """Sorted indices → ``(first, last)`` runs spanning ≤ ``width`` indices."""
    out = []
    i = 0
    n = idx.size
    while i < n:
        first = int(idx[i])
        j = int(np.searchsorted(idx, first + width, side="left"))
        out.append((first, int(idx[j - 1])))
        i = j
    return out


class _Tier32:
    """A chunk's float32 transforms: points, plan and the sub-band-independent part of δ,
    then one sub-band after another, weights rotated as in the double path."""

    def __init__(
        self, band: Band, settings: _Settings32, s0: int, ticks: np.ndarray, s1: int | None = None
    ) -> None:

        m = ticks.size
        b = settings.block_size(band.count, band.window.n)
        self.m, self.b = m, b
        self.a_n, self.c_n = a_n, c_n = layout32(b, m)
        # grid index of mode k = 0 within the sub-band (module docstring, Layout)
        self.centre = centre = b // 2 if a_n == 1 else (a_n * c_n) // 2 + c_n // 2
        # tolerances finufft accepts for these shapes (probing.tolerance): the re-test's
        # 64 modes, the float32 layout, and the double scan's sub-band (term 3)
        self.retest_eps = achievable(settings.eps, RETEST_MODES)
        eps64 = max(
            self.retest_eps, achievable(settings.eps, b, "double", settings.upsampfac or 2.0)
        )
        self.eps = achievable(eps32(m), (b,) if a_n == 1 else (a_n, c_n), "float32", 1.25)
        step_word = band.step_word
        self.w = w = band.window.exposure_s
        s_hi, s_lo = split_word(step_word)
        self.x64 = x64 = word_to_radians(phase_words(ticks, s_hi, s_lo))
        self.x32 = x32 = x64.astype(np.float32)
        sum_dx = float(np.abs(x32.astype(np.float64) - x64).sum()) + m * math.pi * _U53
        # FFTW_MEASURE as the double path for sub-bands of ≤ MEASURE_MAX_B modes, in either
        # layout (E.2.1's 128 x 1024: the tier took 11.4 s of CPU with FFTW_ESTIMATE on
        # 3e6:2e9@0.1, 5.0 s measured, the double path 9.1 s measured)
        measure = fftw_measure(settings.fftw, band.count, b, big_2d=a_n > 1)
        shape = (b,) if a_n == 1 else (a_n, c_n)
        self.nt = nt = N_TRANS32 if b <= BATCH_MAX_B else 1
        self.plan = _plan32(shape, self.eps, settings.nthreads, measure, nt)
        if a_n == 1:
            a_max, b_max, sum_dy = 0.0, b / 2.0, 0.0
            self.plan.setpts(x32)
        else:
            y_hi, y_lo = split_word(c_n * step_word)
            y64 = word_to_radians(phase_words(ticks, y_hi, y_lo))
            self.y32 = y32 = y64.astype(np.float32)  # the plan keeps references to its points
            sum_dy = float(np.abs(y32.astype(np.float64) - y64).sum()) + m * math.pi * _U53
            a_max, b_max = a_n / 2.0, c_n / 2.0
            self.plan.setpts(y32, x32)
        # δ terms that do not depend on the sub-band (module docstring, terms 1–3)
        self.l1 = l1 = m / w
        self.fixed = (
            (a_max * sum_dy + b_max * sum_dx) / w
            + SAFETY * eps64 * l1
            + (a_n * c_n / 2.0 + c_n / 2.0) * math.pi * _U53 * l1
            + 2 * (settings.anchor + 4) * 2.0**-52 * l1
        )
        r_hi, r_lo = split_word(b * step_word)
        self.rot = np.exp(-1j * word_to_radians(phase_words(ticks, r_hi, r_lo)))
        c_hi, c_lo = split_word(band.start_word + (s0 * b + centre) * step_word)
        self.c = np.exp(-1j * word_to_radians(phase_words(ticks, c_hi, c_lo)))  # exact anchor
        self.c *= 1.0 / w
        # batches of nt sub-bands: rows s_batch … s_batch + nt − 1 (past s_end: zeros)
        self.s_cur, self.s_end = s0, s0 + (1 << 62) if s1 is None else s1
        self.s_batch: int | None = None
        self.c32 = scratch("w32", nt * m, np.complex64).reshape(nt, m)
        self.out = scratch("out32", nt * a_n * c_n, np.complex64).reshape(nt, a_n * c_n)
        self.out2 = self.out.reshape((nt, *shape))
        if nt == 1:
            self.c32, self.out2 = self.c32[0], self.out2[0]

    def delta(self) -> float:
        """δ of the next sub-band (photons/s); its weights are rounded to float32 when its
        batch is computed (:meth:`execute`).

        Rounding a complex to float32 moves each part by ≤ 2^-24 of itself (subnormals:
        ≤ 2^-150), so ``Σ|c32_j − c_j| ≤ 2^-24·Σ|c_j| + M·2^-149``, ``Σ|c_j| = M/W`` to the
        rotations' drift (≤ anchor·2^-52 relative)."""
        dc = 2.0**-24 * self.l1 * (1.0 + 2.0**-40) + self.m * 2.0**-149
        return self.fixed + dc + SAFETY * self.eps * self.l1 * (1.0 + 2.0**-23)

    def execute(self, valid: int) -> np.ndarray:
        """float32 ``p`` of the current sub-band (a view of a reused buffer); computes the
        batch of ``nt`` sub-bands from it when it is not in the last one.  The batch's
        weights are the current double weights rotated as :meth:`advance` rotates them
        (the same products in the same order, so the same values), then rounded."""
        s, nt = self.s_cur, self.nt
        s_batch = self.s_batch
        if s_batch is None or not s_batch <= s < s_batch + nt:
            if nt == 1:
                self.c32[:] = self.c
            else:
                tmp = self.c.copy()
                for r in range(nt):
                    if s + r < self.s_end:
                        self.c32[r] = tmp
                        if r + 1 < nt and s + r + 1 < self.s_end:
                            tmp *= self.rot
                    else:
                        self.c32[r] = 0.0
            self.plan.execute(self.c32, out=self.out2)
            self.s_batch = s_batch = s
        out: np.ndarray = self.out
        return out[s - s_batch, :valid]

    def advance(self) -> None:
        self.c *= self.rot
        self.s_cur += 1


def warm_plan(band: Band, settings: _Settings32) -> float:
    """Make (and cache in this thread) the float32 plan of a band's tier; FFTW keeps what
    it measured for the process, so the workers' plans are then quick. Returns seconds."""
    t0 = time.perf_counter()
    if tier_pays(band, settings):
        _Tier32(band, settings, 0, band.window.ticks)
    return time.perf_counter() - t0


def float32_subbands(
    band: Band, settings: _Settings32, s0: int, s1: int
) -> Iterator[tuple[int, np.ndarray, float]]:
    """Yield ``(s, p32, δ)`` for sub-bands ``s0 … s1−1``: the float32 coefficients as the
    tier computes them (a complex64 copy) and their margin δ (photons/s).  For tests and
    diagnostics; sub-bands next to DC are not special-cased here."""
    tier = _Tier32(band, settings, s0, band.window.ticks, s1)
    for s in range(s0, s1):
        valid = min(tier.b, band.count - s * tier.b)
        d = tier.delta()
        yield s, tier.execute(valid).copy(), d
        tier.advance()


def _pool_powers(post: SubbandPost, amp: np.ndarray, k0: int, valid: int) -> None:
    """The pooled powers (the maximum of |p|² over each pool of frequencies) of one
    sub-band's float32 amplitudes, starting at frequency ``k0``."""
    pool = post.pool
    g0, g1 = k0 // pool, (k0 + valid - 1) // pool
    groups = np.arange(g0, g1 + 1, dtype=np.int64)
    starts = np.maximum(groups * pool - k0, 0)
    post.pidx.append(groups)
    post.ppow.append(np.maximum.reduceat(amp, starts).astype(np.float64) ** 2)


def scan_chunk32(
    band: Band, settings: _S, s0: int, s1: int, ticks: _Ticks = None, *, double_path: _Path[_S]
) -> ChunkScan:
    """Sub-bands ``s0 … s1−1`` of a band by the float32 tier; same result as
    :func:`probing.nufft.scan_chunk` (see the module docstring for the margin).

    Long by design: one loop over the sub-bands that sends each to the double path, a whole
    recompute or the re-test of its candidates, and counts what it did for the stats."""
    t0 = time.perf_counter()
    ticks = band.window.ticks if ticks is None else ticks
    m = ticks.size
    double = dataclasses.replace(settings, precision="float64")
    if not tier_pays(band, settings, m):  # δ too wide to pay (tier_pays): the double path
        part = double_path(band, double, s0, s1, ticks)
        part.stats = {"subbands": s1 - s0, "tier_skipped": s1 - s0}
        return part
    post = SubbandPost(band, settings)
    tier = _Tier32(band, settings, s0, ticks, s1)
    b = tier.b
    sqrt_thr = math.sqrt(post.thr)
    retest_plan: list[finufft.Plan | None] = [None]
    retest_ctx: _RetestCtx = {}
    done, n_cand, n_runs, n_full = 0, 0, 0, 0
    deltas = []
    mg = post.margin
    for s in range(s0, s1):
        k0 = s * b
        valid = min(b, band.count - k0)
        delta = tier.delta()
        deltas.append(delta)
        cut = sqrt_thr - delta
        # next to DC (the double path removes the window's lobe there), or a margin as
        # wide as the threshold: this sub-band by the double path, unchanged
        if cut <= 0 or post.start_w + k0 * post.step_w < post.lobe_lim:
            _absorb(post, double_path(band, double, s, s + 1, ticks))
            n_full += 1
            tier.advance()
            done += valid
            continue
        # |p32| in float32 (np.abs: within 2 ulp, so the cut is lowered by 2^-21 relative
        # and rounded down); faster than forming re² + im² from the strided parts
        amp = np.abs(tier.execute(valid), out=scratch("amp32", valid, np.float32))
        cut32 = np.nextafter(np.float32(cut * (1.0 - 2.0**-21)), np.float32(0))
        cand = np.flatnonzero(amp >= cut32)
        whole = False
        if cand.size:
            n_cand += cand.size
            near = np.unique(
                np.clip((cand[:, None] + np.arange(-mg, mg + 1)).ravel(), 0, valid - 1)
            )
            runs = _runs(near, RETEST_MODES)
            if len(runs) * 3 * m > 2 * m + 4 * b:  # cheaper to recompute the whole sub-band
                _absorb(post, double_path(band, double, s, s + 1, ticks))
                n_full += 1
                whole = True
            else:
                n_runs += len(runs)
                vals = _retest(retest_plan, tier, k0, near, runs, retest_ctx)
                pw = vals.real * vals.real + vals.imag * vals.imag
                hit = near[pw >= post.thr]
                if hit.size:
                    keep = np.unique(
                        np.clip((hit[:, None] + np.arange(-mg, mg + 1)).ravel(), 0, valid - 1)
                    )
                    pos = np.searchsorted(near, keep)
                    post.idx.append(k0 + keep)
                    post.coef.append(vals[pos])
                    post.det.append(pw[pos] >= post.thr)
        if not whole:
            _pool_powers(post, amp, k0, valid)
        done += valid
        tier.advance()
    part = post.result(done, time.perf_counter() - t0)
    part.stats = {
        "subbands": s1 - s0,
        "candidates": n_cand,
        "retest_runs": n_runs,
        "retest_direct": retest_ctx.get("direct", 0),
        "retest_full": n_full,
        "delta_noise": max(deltas) / (math.sqrt(m) / tier.w) if deltas else 0.0,
        "layout": [tier.a_n, tier.c_n],
        "eps32": tier.eps,
    }
    return part


def _retest(
    plan: list[finufft.Plan | None],
    tier: _Tier32,
    k0: int,
    near: np.ndarray,
    runs: list[tuple[int, int]],
    ctx: _RetestCtx,
) -> np.ndarray:
    """Double-precision values at sub-band indices ``near`` (grid ``k0 + near``).

    From the sub-band's double weights ``c`` (exact anchor at the sub-band's centre, rotated
    as in the double path) and the band's float64 points: a run of up to ``DIRECT_RUN``
    indices by direct sums (``c·e^{−i(first − centre)x}``, then one rotation ``e^{−ix}`` a
    point), a longer one by a ``RETEST_MODES``-mode finufft centred on it.  The factor
    ``e^{−idx}`` (|d| ≤ B/2) carries the points' float64 rounding times d, the term the
    double scan's own transform has (module docstring, term 3)."""
    vals = np.empty(near.size, np.complex128)
    for first, last in runs:
        sel = (near >= first) & (near <= last)
        if last - first < DIRECT_RUN:
            ctx["direct"] = ctx.get("direct", 0) + 1
            if ctx.get("e1") is None:
                ctx["e1"] = np.exp(-1j * tier.x64)
            v = tier.c * np.exp(-1j * float(first - tier.centre) * tier.x64)
            run = np.empty(last - first + 1, np.complex128)
            for i in range(run.size):
                run[i] = v.sum()
                if i + 1 < run.size:
                    v *= ctx["e1"]
            vals[sel] = run[near[sel] - first]
            continue
        ctx["nufft"] = ctx.get("nufft", 0) + 1
        if plan[0] is None:
            plan[0] = new = _plan_retest(tier.retest_eps)
            new.setpts(tier.x64)
        cw = tier.c * np.exp(-1j * float(first + RETEST_MODES // 2 - tier.centre) * tier.x64)
        res = np.empty(RETEST_MODES, np.complex128)
        assert plan[0] is not None  # made just above on the first long run
        plan[0].execute(cw, out=res)
        vals[sel] = res[near[sel] - first]
    return vals


def _absorb(post: SubbandPost, part: ChunkScan) -> None:
    """Append a double-path chunk's kept points and pools to ``post``."""
    post.idx.append(part.index)
    post.coef.append(part.coeff)
    post.det.append(part.detected)
    post.pidx.append(part.pool_index)
    post.ppow.append(part.pool_power)
