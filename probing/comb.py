"""Comb probing: all harmonics ``k·f₀ + b₀ + ε`` of a fundamental in one batch of NUFFTs.

The adaptive plan (:mod:`probing.adaptive`) completes combs — a laser's harmonics up to the
bandwidth, a fan × laser's sums and differences (seed E.3.1) — by probing a narrow band
``|ε| ≤ D`` around each of K harmonics.  Probing them band by band costs K NUFFTs over all
M timestamps (≈ 80 ms each at M ≈ 10⁶: minutes for a laser comb).  Here the whole comb
costs L transforms whatever K is (L = 36 for πDW = 12.6, ≈ (e/2)·πDW when DW is large):

    p(k·f₀ + b₀ + ε) = (1/W) Σ_j e^{−2πi (k·f₀ + b₀) τ_j} · e^{−2πi ε τ_j}

is, for each fixed ε, a type-1 NUFFT over the *harmonic index* k (modes k_lo … k_hi) with
points ``x_j = 2π·frac(f₀ τ_j)`` and weights ``e^{−2πi (k_c f₀ + b₀ + ε) τ_j}``; both are
reduced exactly from integer ticks with 128-bit phase words (:mod:`probing.phase`), as in
the band scanner.  As a function of ε,

    g_k(ε) = e^{iπεW} p(k·f₀ + b₀ + ε) = (1/W) Σ_j (…) e^{−2πi ε (τ_j − W/2)}

is a sum of exponentials ``e^{−i a t}`` with ``t = ε/D ∈ [−1, 1]`` and ``|a| ≤ πDW``, whose
Chebyshev coefficients are ``(−i)^l·ε_l·J_l(a)`` (Jacobi–Anger) and fall faster than
``(a/2)^l / l!``.  So g_k is computed at L Chebyshev nodes ``ε_q = D·cos(π(q+½)/L)`` (one
NUFFT each, batched) and interpolated; L is the smallest count whose tail bound is below
``tol`` (relative to M/W, so ≲ tol·√M of the noise level √M/W: ~10⁻¹⁰ at M = 10⁶, plus
the NUFFT's own error, ~eps·√M).  The interpolant serves
both the scan grid around every harmonic and the exact-estimator re-probing of fitted
lines (:func:`probing.components.extract_components`'s ``reprobe``); frequencies outside
``[k_lo, k_hi] × [−D, D]`` fall back to the exact direct sum.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction

import numpy as np
import numpy.typing as npt

from fluxprobe.errors import InputError

from .direct import probe
from .phase import cycles_word, phase_words, split_word, word_to_radians
from .stream import Stream
from .tolerance import achievable

__all__ = ["CombCoefficients", "comb_coefficients", "chebyshev_terms"]


def chebyshev_terms(a_max: float, tol: float = 1e-13) -> int:
    """Smallest L with ``4·Σ_{l≥L} (a/2)^l / l! < tol``, at least 4: the interpolation error
    at L first-kind nodes is ≤ 2·Σ_{l≥L} |c_l| and the Chebyshev coefficients of
    ``e^{−i a t}`` (``|a| ≤ a_max``) are ``|c_l| = 2|J_l(a)| ≤ 2(a/2)^l / l!``.  The bound is
    loose for large a (L ≈ (e/2)·a there, where ≈ a + O(a^⅓) would do)."""
    h = max(a_max, 1e-300) / 2.0
    log_term = 0.0  # log((h)^l / l!)
    l = 0
    while True:
        l += 1
        log_term += math.log(h) - math.log(l)
        if l >= 4 and l > h:
            ratio = h / (l + 1)
            tail = 4.0 * math.exp(log_term) / (1.0 - ratio)
            if tail < tol:
                return l
        if l > 100_000:
            raise InputError(f"comb band too wide: {a_max:g} rad needs too many terms")


@dataclass
class CombCoefficients:
    """``p(k·f₀ + b₀ + ε)`` for ``k_lo ≤ k ≤ k_hi``, ``|ε| ≤ D``: Chebyshev series in ε.

    Attributes
    ----------
    window : Stream
    f0, b0 : Fraction
        Fundamental and offset (Hz), exact.
    d_hz : float
        Half-width D of the ε range.
    k_lo, k_hi : int
    cheb : complex128[L, K]
        Chebyshev coefficients of ``g_k(ε)`` in ``t = ε/D``, one column per harmonic.
    """

    window: Stream
    f0: Fraction
    b0: Fraction
    d_hz: float
    k_lo: int
    k_hi: int
    cheb: np.ndarray

    @property
    def n_terms(self) -> int:
        return int(self.cheb.shape[0])

    def evaluate(self, k: npt.ArrayLike, eps_hz: npt.ArrayLike) -> np.ndarray:
        """``p(k·f₀ + b₀ + ε)`` (photons/s) for arrays of harmonics k and offsets ε."""
        k = np.asarray(k, dtype=np.int64)
        e = np.asarray(eps_hz, dtype=np.float64)
        k, e = np.broadcast_arrays(k, e)
        if np.any((k < self.k_lo) | (k > self.k_hi)) or np.any(np.abs(e) > self.d_hz * (1 + 1e-12)):
            raise InputError("comb evaluation outside its harmonic or offset range")
        t = np.clip(e / self.d_hz, -1.0, 1.0)
        tl = np.cos(np.arange(self.n_terms)[None, :] * np.arccos(t.ravel())[:, None])
        cols = self.cheb[:, (k - self.k_lo).ravel()]  # (L, n)
        g = np.einsum("nl,ln->n", tl, cols)
        w = float(self.window.exposure_ticks * self.window.resolution)
        return (np.exp(-1j * np.pi * e.ravel() * w) * g).reshape(k.shape)

    def split(self, f_hz: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Harmonic index, offset ε (Hz, exact to float64) and in-range mask of frequencies."""
        f = np.atleast_1d(np.asarray(f_hz, dtype=np.float64))
        ks = np.empty(f.size, dtype=np.int64)
        es = np.empty(f.size)
        for i, fi in enumerate(f.tolist()):
            r = Fraction(fi) - self.b0
            k = round(r / self.f0)
            ks[i] = k
            es[i] = float(r - k * self.f0)
        ok = (ks >= self.k_lo) & (ks <= self.k_hi) & (np.abs(es) <= self.d_hz)
        return ks, es, ok

    def probe(self, f_hz: npt.ArrayLike) -> np.ndarray:
        """``p_f`` at arbitrary frequencies: the interpolant where it applies, else the exact
        direct sum (the DC lobe is *not* removed)."""
        f = np.atleast_1d(np.asarray(f_hz, dtype=np.float64))
        ks, es, ok = self.split(f)
        out = np.empty(f.size, dtype=np.complex128)
        if ok.any():
            out[ok] = self.evaluate(ks[ok], es[ok])
        if (~ok).any():  # the frequencies come from bands already checked for aliasing
            out[~ok] = probe(self.window, f[~ok], allow_aliasing=True)
        return out


def comb_coefficients(
    window: Stream,
    f0_hz: float | Fraction | str,
    *,
    k_lo: int,
    k_hi: int,
    d_hz: float,
    b0_hz: float | Fraction | str = 0.0,
    tol: float = 1e-13,
    eps: float = 1e-12,
    nthreads: int | None = None,
    batch: int = 8,
) -> CombCoefficients:
    """Probe the comb ``k·f₀ + b₀ + ε`` (``k_lo ≤ k ≤ k_hi``, ``|ε| ≤ d_hz``) of a window.

    Cost: L = :func:`chebyshev_terms` (π·D·W) type-1 NUFFTs of K = k_hi − k_lo + 1 modes
    over the window's M timestamps, run ``batch`` at a time (``n_trans``).
    """
    import finufft  # deferred: heavy (finufft, a native library)

    if k_lo < 0 or k_hi < k_lo:
        raise InputError(f"bad harmonic range {k_lo}…{k_hi}")
    if not d_hz > 0:
        raise InputError("comb half-width must be positive")
    f0 = Fraction(f0_hz)
    b0 = Fraction(b0_hz)
    if f0 <= 0:
        raise InputError("comb fundamental must be positive")
    q = window.resolution
    w = float(window.exposure_ticks * q)
    ticks = window.ticks
    big_l = chebyshev_terms(math.pi * d_hz * w, tol)
    nodes = np.cos(np.pi * (np.arange(big_l) + 0.5) / big_l)
    n_modes = k_hi - k_lo + 1
    b = n_modes + (n_modes & 1)
    kc = k_lo + b // 2
    f_hi, f_lo = split_word(cycles_word(f0 * q))
    x = word_to_radians(phase_words(ticks, f_hi, f_lo))
    # batch × M complex weights: keep them under ~256 MB (an hour of photons is ~10⁸)
    plan_b = max(1, min(batch, big_l, int(256e6 // (16 * max(ticks.size, 1)))))
    plan = finufft.Plan(
        1,
        (b,),
        n_trans=plan_b,
        eps=achievable(eps, b, "double", 2.0),  # never below finufft's floor for b modes
        isign=-1,
        dtype="complex128",
        upsampfac=2.0,
        modeord=0,
        # None: OpenMP's own default (OMP_NUM_THREADS, else every core), as in finufft;
        # a fixed os.cpu_count() overrode OMP_NUM_THREADS=1 and spun idle threads in each
        # process of a parallel test run (pytest-xdist) or a batch of probes
        nthreads=nthreads or 0,
    )
    plan.setpts(x)
    vals = np.empty((big_l, n_modes), dtype=np.complex128)
    centre = Fraction(kc) * f0 + b0
    for g0 in range(0, big_l, plan_b):
        g1 = min(big_l, g0 + plan_b)
        c = np.zeros((plan_b, ticks.size), dtype=np.complex128)
        for r, qi in enumerate(range(g0, g1)):
            e_q = Fraction(float(d_hz * nodes[qi]))
            hi, lo = split_word(cycles_word((centre + e_q) * q))
            c[r] = np.exp(-1j * word_to_radians(phase_words(ticks, hi, lo)))
            # g(ε) = e^{iπεW}·p: the centring factor keeps the series short
            c[r] *= np.exp(1j * np.pi * float(e_q) * w) / w
        out = plan.execute(c if plan_b > 1 else c[0])
        out = out.reshape(plan_b, b)
        vals[g0:g1] = out[: g1 - g0, :n_modes]
    # values at first-kind Chebyshev nodes → coefficients (a DCT-II)
    lq = np.arange(big_l)
    dct = np.cos(np.pi * lq[:, None] * (lq[None, :] + 0.5) / big_l) * (2.0 / big_l)
    dct[0] *= 0.5
    cheb = dct @ vals
    return CombCoefficients(window, f0, b0, float(d_hz), int(k_lo), int(k_hi), cheb)
