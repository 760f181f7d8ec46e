"""Dead-time compensation: flux probing over the SPAD's active time (seed C, Algorithm 1).

Conventions
-----------
The flux is modelled on a symmetric frequency set ``ν ∈ F = {0} ∪ {±f_j}`` (Eq. 82)::

    φ(t) = Σ_k C_k e^{2πiν_k t},   C_0 = dc,  C_{−f} = conj(C_f),

so that ``φ = dc + Σ_j 2|C_j| cos(2πf_j t + arg C_j)`` (the project's form, DESIGN.md).  The
probing functions are ``p_l(t) = e^{−2πiν_l t}/W`` and the measurements
``p_l(T) = (1/W) Σ_τ e^{−2πiν_lτ}`` — exactly :func:`probing.probe.probe`.  Proposition 5
(Eq. 57) says ``E p_l(T) = ⟨p_l, φ⟩_active`` with the inner product over the active set
``A ⊂ [0, W)``; inserting the model gives the linear system of Eq. 85,

    p_l(T) = Σ_k G_lk C_k + e_l,   G_lk = (1/W) ∫_A e^{−2πi(ν_l−ν_k)u} du.

``G`` is the seed's ``⟨p_l, p_k⟩_active`` (Eq. 83) scaled by W, with the second argument
conjugated (``p_k(u)* = e^{2πiν_k u}/W``): with this normalisation ``G = I`` on a 1/W grid
when there is no dead time, and in general ``G`` is the Gram matrix of the exponentials on
``A`` — Hermitian, positive semi-definite.  ``G_00`` is the active fraction of the window.

The active set
--------------
A detection at ``τ_i`` blinds the detector for ``[τ_i, τ_i + d_i)`` with
``d_i = min(d, τ_{i+1} − τ_i, W − τ_i)``: the interval after the last photon (Eq. 83 with
``τ_0 = −d`` and the tail up to W) is active, dead intervals running past W are clipped, and
a photon recorded less than d after the previous one (tick rounding, jitter, a d set too
large) ends the previous dead interval.  Hence, with ``Δ = ν_l − ν_k``,

    G_lk = K(ΔW) − (1/W) Σ_i e^{−2πiΔτ_i} d_i K(Δd_i),   K(x) = e^{−iπx} sinc(x),

because ``∫_τ^{τ+d} e^{−2πiΔu} du = e^{−2πiΔτ}(1 − e^{−2πiΔd})/(2πiΔ) = e^{−2πiΔτ} d K(Δd)``.
The full-window term ``K(ΔW)`` is diagonal on a 1/W grid; the inactive term is, for the
photons with ``d_i = d`` (all but a few), ``d·K(Δd)`` times the probing sum
``S(Δ) = Σ_i e^{−2πiΔτ_i}`` at the *difference* frequency.  Every phase ``Δ·τ_i`` and
``Δ·W`` is reduced exactly from integer ticks (:mod:`probing.phase`); only the smooth
factors ``K(Δd_i)`` and ``1/(2πiΔW)`` meet float64, where they are accurate.

Two engines evaluate the sums:

* **direct** (any frequencies): ``S(ν_l − ν_k) = Σ_τ u_l(τ) conj(u_k(τ))`` with
  ``u_l(τ) = e^{−2πiν_lτ}`` is the matrix product ``U Uᴴ`` — K·N exact phases and one
  complex GEMM per block of photons, instead of K²·N phases;
* **toeplitz** (frequencies on a grid ``m·s``, e.g. Algorithm 1's 1/W grid): ``G`` and the
  noise covariance are Toeplitz, ``G_lk = g(m_l − m_k)``, so only the sums ``S(m·s)``,
  ``0 ≤ m ≤ 2·max m``, are needed — one type-1 NUFFT (finufft, float64) on exactly reduced
  points.  Up to :data:`DENSE_MAX` unknowns the Toeplitz matrix is solved densely; beyond,
  by conjugate gradients with FFT matrix–vector products (**cg**).

Noise and error bars
--------------------
The noise ``e_l`` is a martingale integral (Prop. 5); its covariance is
``Cov(p_l, p_k) = E (1/W²) ∫_A e^{−2πiΔu} φ(u) du``, estimated without bias by the probing
sum ``Σ̂_lk = S(ν_l − ν_k)/W²`` (B.8), which the engines have already computed.  With
``C = R p`` the coefficients' covariance is ``R Σ̂ Rᴴ``; amplitude and phase errors follow by
linearisation (``δa = 2 Re(e^{−iφ}δC)``, ``δφ = Im(e^{−iφ}δC)/|C|``), using
``E[δC_f δC_f] = E[δC_f conj(δC_{−f})]``.  The cg engine reports no error bars.

Conditioning and regularisation
-------------------------------
``cond(G) = λ_max/λ_min`` is always reported (capped at 1/ε_machine).  When it exceeds
``max_condition`` (κ), ``regularization`` decides:

* ``"tikhonov"`` (default of :func:`compensate`): solve ``(G + μI) C = p`` (the Lavrentiev
  form of Tikhonov regularisation, natural for a positive semi-definite G) with
  ``μ = max(λ_max/κ, 1/N̂)``, ``N̂ = N/G_00`` the incident photon count of a flat flux.  It
  is applied when ``cond(G) > κ`` or ``λ_min < 1/N̂``.  The filter factors ``λ/(λ+μ)`` damp
  only the directions with ``λ ≲ μ``, and the noise amplification is bounded by ``1/μ``.
  Why ``1/N̂``: with flat-flux noise ``Σ ≈ (dc/W)·G`` a direction of eigenvalue λ carries
  signal ``λ·vᴴC`` against noise ``√(λ·dc/W)``, so for any flux (``|C_k| ≤ dc``) its
  signal-to-noise ratio is below ``√(λN̂)``: directions with ``λ < 1/N̂`` are not determined
  by the photons, and ``μ = 1/N̂`` is the MAP estimate under the prior ``|C_k| ~ dc``.  In a
  well-posed problem (every ``λ ≥ 1/N̂``, ``cond ≤ κ``) nothing is regularised and the
  estimate is the exact solution of Eq. 85.  κ defaults to 10^4;
* ``"drop"`` (default of :func:`compensate_components`): repeatedly drop the frequency
  (with its mirror) that dominates the eigenvector of ``λ_min`` — of near-equal candidates
  the one with the smallest ``|p_f|`` — until ``cond ≤ κ`` and ``λ_min ≥ 1/N̂``; then
  solve exactly.  DC is never
  dropped.  The cg engine falls back to tikhonov;
* ``"none"``: the pseudo-inverse with a cutoff at ``λ_max·10^-15``.

Nothing returns NaN; a window without any active time raises
:class:`~probing.errors.NumericalError`.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np
from numpy.typing import ArrayLike

from fluxprobe.errors import InputError, NumericalError

from .direct import check_frequencies, probe_words
from .flux import FluxFunction
from .kernel import window_kernel
from .phase import cycles_word, cycles_words, grid_words, phase_words, word_to_radians
from .stream import Stream
from .tolerance import achievable

__all__ = [
    "DENSE_MAX",
    "DeadTimeResult",
    "DeadTimeSolver",
    "active_gram",
    "active_intervals",
    "compensate",
    "compensate_components",
    "dead_lengths",
    "renewal_fano_factor",
]

log = logging.getLogger(__name__)

DENSE_MAX = 513
"""Largest number of unknowns (2J+1) solved densely by the toeplitz engine."""

_BLOCK_ELEMENTS = 1 << 22
_GRID_MAX = 1 << 22
_MASK64 = (1 << 64) - 1
#: Tolerance asked of finufft for the grid sums S(m·s) (raised to its floor for the mode
#: count by :func:`probing.tolerance.achievable`; see :func:`_grid_sums` for what it carries).
GRID_SUM_EPS = 1e-13
_EPS = np.finfo(np.float64).eps
_SMALL_X = 0.25
_REGULARIZATIONS = ("tikhonov", "drop", "none")
_METHODS = ("auto", "direct", "toeplitz", "cg")


# ----------------------------------------------------------------------------- results
@dataclass(frozen=True)
class DeadTimeResult:
    """Dead-time compensated flux ``dc + Σ amplitude·cos(2π·frequency·t + phase)``.

    Attributes
    ----------
    dc : float
        Compensated mean incident flux ``C_0`` (photons/s).
    frequencies : float64[J]
        Kept frequencies (Hz), ascending.
    coefficients : complex128[J]
        Compensated ``C_f`` (photons/s): amplitude ``2|C_f|``, phase ``arg C_f``.
    amplitudes, phases : float64[J]
        photons/s, rad.
    dc_error : float or None
        1σ of ``dc`` (photons/s); None for the cg engine.
    amplitude_errors, phase_errors : float64[J] or None
        1σ of each amplitude (photons/s) and phase (rad, ≤ π); None for the cg engine.
    condition : float
        Condition number of G as posed, before regularisation or dropping (≤ 1/ε); with
        ``"drop"``, ``info["condition_solved"]`` is that of the system finally solved.
    dropped : float64[D]
        Frequencies (Hz) removed as near-dependent (``regularization="drop"``).
    method : str
        ``"direct"``, ``"toeplitz"`` or ``"cg"``.
    regularization : float
        The μ applied (0 when the system was solved exactly).
    active_fraction : float
        ``G_00``: the fraction of the window during which the SPAD was active.
    measured_dc : float
        Uncompensated ``N/W`` (photons/s).
    measured : complex128[J]
        Uncompensated probing coefficients ``p_f`` at the kept frequencies.
    """

    dc: float
    frequencies: np.ndarray
    coefficients: np.ndarray
    amplitudes: np.ndarray
    phases: np.ndarray
    dc_error: float | None
    amplitude_errors: np.ndarray | None
    phase_errors: np.ndarray | None
    condition: float
    dropped: np.ndarray
    method: str
    regularization: float
    active_fraction: float
    measured_dc: float
    measured: np.ndarray
    dead_time_s: float
    window_s: float
    n_timestamps: int
    info: dict = field(default_factory=dict)

    def flux_function(self, *, compensated: bool = True) -> FluxFunction:
        """The incident flux (compensated) or the detected one (``compensated=False``)."""
        if compensated:
            return FluxFunction(self.dc, self.frequencies, self.amplitudes, self.phases)
        return FluxFunction(
            self.measured_dc, self.frequencies, 2.0 * np.abs(self.measured), np.angle(self.measured)
        )


# ----------------------------------------------------------------------------- active set
def dead_lengths(stream: Stream, dead_time_s: float) -> np.ndarray:
    """Length ``d_i = min(d, τ_{i+1} − τ_i, W − τ_i)`` of each photon's dead interval.

    Parameters
    ----------
    stream : Stream
        Timestamps on the window [0, W) (W = ``stream.exposure_s``).
    dead_time_s : float
        Non-paralyzable dead time d (s), ≥ 0.

    Returns
    -------
    float64[N]
        Seconds.  Differences of ticks are exact integers; only their conversion to
        seconds (≤ d) is rounded.
    """
    d = _check_dead_time(dead_time_s)
    q = stream.resolution_s
    t = stream.ticks
    gap = np.empty(t.size, dtype=np.int64)
    gap[:-1] = np.diff(t)
    gap[-1] = stream.exposure_ticks - int(t[-1])
    return np.minimum(gap * q, d)


def active_intervals(stream: Stream, dead_time_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The active set ``A = [0, W) \\ ∪_i [τ_i, τ_i + d_i)`` as intervals (float64 seconds).

    For display, tests and brute-force checks on short windows (float64 seconds).

    Returns
    -------
    starts, stops : float64[N+1]
        ``[0, τ_1), [τ_1 + d_1, τ_2), …, [τ_N + d_N, W)``; empty intervals have
        ``stop == start``.
    """
    dl = dead_lengths(stream, dead_time_s)
    t = stream.seconds()
    starts = np.concatenate([[0.0], t + dl])
    stops = np.concatenate([t, [stream.exposure_s]])
    return starts, np.maximum(stops, starts)


@dataclass(frozen=True)
class _DeadSummary:
    """What the engines need of the dead intervals, gathered chunk by chunk: their total
    length and the few photons whose interval is cut short (``d_i < d``), with their
    ticks and lengths — so that no per-photon array of the stream is ever held."""

    total_s: float
    irr_ticks: np.ndarray
    irr_lengths: np.ndarray


def _dead_summary(stream: Stream, d: float) -> _DeadSummary:
    """:class:`_DeadSummary` of ``d_i = min(d, τ_{i+1} − τ_i, W − τ_i)`` (as
    :func:`dead_lengths`, whose neighbour across a chunk boundary is the next chunk's
    first tick)."""
    q = stream.resolution_s
    total = 0.0
    irr_t: list[np.ndarray] = []
    irr_l: list[np.ndarray] = []
    prev = None  # the previous chunk, waiting for its successor's first tick
    for _, t in stream.chunks():
        if prev is not None:
            total += _dead_part(prev, int(t[0]), q, d, irr_t, irr_l)
        prev = t
    if prev is not None:  # else no photons, no dead time
        total += _dead_part(prev, stream.exposure_ticks, q, d, irr_t, irr_l)
    cat = np.concatenate
    return _DeadSummary(
        float(total),
        cat(irr_t) if irr_t else np.zeros(0, np.int64),
        cat(irr_l) if irr_l else np.zeros(0),
    )


def _dead_part(t: np.ndarray, nxt: int, q: float, d: float, irr_t: list, irr_l: list) -> float:
    gap = np.empty(t.size, dtype=np.int64)
    gap[:-1] = np.diff(t)
    gap[-1] = nxt - int(t[-1])
    dl = np.minimum(gap * q, d)
    short = np.flatnonzero(dl < d)
    if short.size:
        irr_t.append(t[short].copy())
        irr_l.append(dl[short])
    return float(np.sum(dl))


def _check_dead_time(dead_time_s: float) -> float:
    d = float(dead_time_s)
    if not math.isfinite(d) or d < 0:
        raise InputError(f"dead time must be a non-negative number of seconds, got {d!r}")
    return d


# ----------------------------------------------------------------------------- words
def _neg(hi: np.ndarray, lo: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two's-complement negation of 128-bit words (exact)."""
    nlo = ~lo + np.uint64(1)
    nhi = ~hi + (lo == 0).astype(np.uint64)
    return nhi, nlo


def _phases(ticks: np.ndarray, hi: np.ndarray, lo: np.ndarray) -> np.ndarray:
    """``e^{−2πiντ}`` for words (K) × ticks (M): complex128[K, M]."""
    ang = word_to_radians(phase_words(ticks[None, :], hi[:, None], lo[:, None]))
    return np.exp(-1j * ang)


def _kernel_w(x: np.ndarray, e: np.ndarray) -> np.ndarray:
    """``K(x)`` from ``x`` (float) and the exactly reduced ``e = e^{−2πix}``.

    For |x| ≥ 1/4 ``K = (1 − e)/(2πix)``; below, the float x is itself exact enough and
    :func:`probing.kernel.window_kernel` avoids the cancellation.
    """
    out = np.empty(np.broadcast(x, e).shape, dtype=np.complex128)
    x = np.broadcast_to(x, out.shape)
    e = np.broadcast_to(e, out.shape)
    small = np.abs(x) < _SMALL_X
    out[small] = window_kernel(x[small])
    big = ~small
    out[big] = (1.0 - e[big]) / (2j * np.pi * x[big])
    return out


# ----------------------------------------------------------------------------- engines
def _direct_gram(
    stream: Stream, f: np.ndarray, d: float, dead: _DeadSummary
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Dense G, S (= U Uᴴ) and p over ν = [0, f…, −f…] with the GEMM engine."""
    j = f.size
    k = 2 * j + 1
    nu = np.concatenate([[0.0], f, -f])
    hi, lo = cycles_words(f, stream.resolution)
    s = np.zeros((k, k), dtype=np.complex128)
    pos = np.zeros(k, dtype=np.complex128)  # Σ_τ u_l(τ)  (= row of S against ν = 0)
    block = max(256, _BLOCK_ELEMENTS // k)
    for _, ticks in stream.chunks():
        for m0 in range(0, ticks.size, block):
            u = _phases(ticks[m0 : m0 + block], hi, lo)
            full = np.vstack([np.ones((1, u.shape[1])), u, u.conj()])
            s += full @ full.conj().T
            pos += full.sum(axis=1)
    delta = nu[:, None] - nu[None, :]
    # full-window term: e^{−2πiΔW} exactly from the phase words at tick n_W
    v = _phases(np.array([stream.exposure_ticks], dtype=np.int64), hi, lo)[:, 0]
    vf = np.concatenate([[1.0 + 0j], v, v.conj()])
    w = stream.exposure_s
    dfull = _kernel_w(delta * w, vf[:, None] * vf[None, :].conj())
    g = dfull - (d / w) * window_kernel(delta * d) * s
    irr = np.arange(dead.irr_ticks.size)
    if irr.size:
        if irr.size > 1000:
            log.warning(
                "%d photons lie closer than the dead time %.3g s to the next one; "
                "is the dead time right?",
                irr.size,
                d,
            )
        chunk = max(1, _BLOCK_ELEMENTS // (k * k))
        for i0 in range(0, irr.size, chunk):
            ii = irr[i0 : i0 + chunk]
            u = _phases(dead.irr_ticks[ii], hi, lo)
            full = np.vstack([np.ones((1, ii.size)), u, u.conj()])  # K × n
            di = dead.irr_lengths[ii]
            wgt = di[None, None, :] * window_kernel(delta[:, :, None] * di[None, None, :])
            wgt -= d * window_kernel(delta * d)[:, :, None]
            g -= (1.0 / w) * np.einsum("li,ki,lki->lk", full, full.conj(), wgt)
    p = pos / w
    return g, s, p


def _grid_sums(ticks: np.ndarray, step_word: int, count: int) -> np.ndarray:
    """``S(m·s) = Σ_τ e^{−2πi m s τ}`` for m = 0 … count−1 (exact points).

    Small problems are exact direct sums; larger ones one type-1 NUFFT of ``2·count − 1``
    modes at ``achievable(GRID_SUM_EPS, modes)``: 1e-13 where finufft reaches it, else its
    floor (finufft 2.6: ``1.25 × 0.35·ε·modes``, 2.5e-11 at count = 2^17).  Accuracy,
    measured against exact sums (tests/probing/test_tolerance.py asserts ≤ eps_used·M):
    max |error|/M = 4.0e-14 at count 2^12 (eps_used 8.0e-13), 3.1e-13 at 2^15 (6.4e-12),
    5.0e-13 at 2^17 (2.5e-11), 5.4e-12 at 2^19 (1.0e-10); M = 2–5·10⁴, finufft 2.6.0.
    """
    shi, slo = np.uint64(step_word >> 64), np.uint64(step_word & _MASK64)
    if count * ticks.size <= 1 << 22:
        hi, lo = grid_words(0, step_word, count)
        return probe_words(ticks, hi, lo, 1.0)
    import finufft  # deferred: heavy (finufft, a native library)

    x = word_to_radians(phase_words(ticks, shi, slo))
    n_modes = 2 * count - 1  # modes −(count−1) … count−1
    eps = achievable(GRID_SUM_EPS, n_modes)  # never below finufft's floor for n_modes
    out = finufft.nufft1d1(
        x, np.ones(ticks.size, dtype=np.complex128), n_modes, eps=eps, isign=-1, modeord=0
    )
    return out[count - 1 :]


def _toeplitz_column(
    stream: Stream, step: Fraction, mmax2: int, d: float, dead: _DeadSummary
) -> tuple[np.ndarray, np.ndarray]:
    """``g(m)`` and ``S(m s)`` for m = 0 … mmax2 (G_lk = g(m_l − m_k), g(−m) = conj g(m))."""
    q = stream.resolution
    step_word = cycles_word(step * q)
    count = mmax2 + 1
    ssum = np.zeros(count, dtype=np.complex128)
    for _, ticks in stream.chunks():  # S is linear in the photons
        ssum += _grid_sums(ticks, step_word, count)
    w = stream.exposure_s
    m = np.arange(count, dtype=np.float64)
    nu = m * float(step)
    hi, lo = grid_words(0, step_word, count)
    e_w = np.exp(-1j * word_to_radians(phase_words(np.int64(stream.exposure_ticks), hi, lo)))
    x_w = float(step * stream.exposure_ticks * q) * m
    g = _kernel_w(x_w, e_w) - (d / w) * window_kernel(nu * d) * ssum
    irr = np.arange(dead.irr_ticks.size)
    chunk = max(1, _BLOCK_ELEMENTS // count)
    for i0 in range(0, irr.size, chunk):
        ii = irr[i0 : i0 + chunk]
        u = _phases(dead.irr_ticks[ii], hi, lo)  # count × n
        di = dead.irr_lengths[ii]
        wgt = di[None, :] * window_kernel(nu[:, None] * di[None, :])
        wgt -= d * window_kernel(nu * d)[:, None]
        g -= (1.0 / w) * (u * wgt).sum(axis=1)
    return g, ssum


def _toeplitz_dense(col: np.ndarray, idx: np.ndarray) -> np.ndarray:
    diff = idx[:, None] - idx[None, :]
    out = col[np.abs(diff)]
    neg = diff < 0
    out[neg] = out[neg].conj()
    return out


class _ToeplitzOp:
    """``x ↦ G x`` for ``G_lk = g(m_l − m_k)`` by FFT on the full index range."""

    def __init__(self, col: np.ndarray, idx: np.ndarray) -> None:
        self.idx = idx - idx.min()
        p = int(self.idx.max()) + 1
        n = 1 << int(math.ceil(math.log2(max(2 * p, 2))))
        c = np.zeros(n, dtype=np.complex128)
        c[:p] = col[:p]
        c[n - p + 1 :] = col[1:p][::-1].conj()
        self.fc = np.fft.fft(c)
        self.n, self.p = n, p

    def __call__(self, x: np.ndarray) -> np.ndarray:
        z = np.zeros(self.n, dtype=np.complex128)
        np.add.at(z, self.idx, x)
        y = np.fft.ifft(self.fc * np.fft.fft(z))
        return y[self.idx]


# ----------------------------------------------------------------------------- solvers
def _condition(lam: np.ndarray) -> float:
    lmax = float(lam.max())
    if lmax <= 0:
        return 1.0 / _EPS
    return float(min(lmax / max(float(lam.min()), lmax * _EPS), 1.0 / _EPS))


def _tikhonov_mu(lmax: float, lmin: float, cond: float, kappa: float, floor: float) -> float:
    """μ of the tikhonov mode: 0 for a well-posed system, else ``max(λ_max/κ, 1/N̂)``."""
    if cond > kappa or lmin < floor:
        return max(lmax / kappa, floor)
    return 0.0


def _dense_inverse(
    g: np.ndarray, kappa: float, mode: str, floor: float
) -> tuple[np.ndarray, float, float]:
    """Regularised inverse R of Hermitian PSD G: (R, cond, μ)."""
    g = 0.5 * (g + g.conj().T)
    lam, vec = np.linalg.eigh(g)
    lam = np.maximum(lam, 0.0)
    lmax = float(lam.max())
    cond = _condition(lam)
    mu = _tikhonov_mu(lmax, float(lam.min()), cond, kappa, floor) if mode == "tikhonov" else 0.0
    if mu > 0:
        filt = 1.0 / (lam + mu)
    else:
        cut = lmax * 1e-15
        filt = np.where(lam > cut, 1.0 / np.where(lam > cut, lam, 1.0), 0.0)
    return (vec * filt[None, :]) @ vec.conj().T, cond, mu


def _drop_loop(g: np.ndarray, p: np.ndarray, j: int, kappa: float, floor: float) -> list[int]:
    """Indices (into 0..J−1) of kept positive frequencies after dropping near-dependent ones."""
    keep = list(range(j))
    while keep:
        rows = np.array([0] + [1 + i for i in keep] + [1 + j + i for i in keep])
        sub = g[np.ix_(rows, rows)]
        sub = 0.5 * (sub + sub.conj().T)
        lam, vec = np.linalg.eigh(sub)
        lam = np.maximum(lam, 0.0)
        if _condition(lam) <= kappa and lam.min() >= floor:
            break
        v = vec[:, 0]
        jk = len(keep)
        wt = np.abs(v[1 : 1 + jk]) ** 2 + np.abs(v[1 + jk :]) ** 2
        cand = np.flatnonzero(wt >= 0.5 * wt.max())
        mags = np.abs(p[1 + np.array(keep)[cand]])
        keep.pop(int(cand[np.argmin(mags)]))
    return keep


def _cg(
    op: Callable[[np.ndarray], np.ndarray], b: np.ndarray, mu: float, tol: float, maxiter: int
) -> tuple[np.ndarray, int, tuple[float, float]]:
    """Conjugate gradients on (G + μI)x = b; also returns Lanczos extreme eigenvalues of G."""
    x = np.zeros_like(b)
    r = b.copy()
    z = r.copy()
    rr = float(np.vdot(r, r).real)
    bnorm = math.sqrt(rr)
    alphas, betas = [], []
    it = 0
    if bnorm == 0:
        return x, 0, (1.0, 1.0)
    while it < maxiter:
        az = op(z) + mu * z
        den = float(np.vdot(z, az).real)
        if den <= 0:
            break
        a = rr / den
        x += a * z
        r -= a * az
        rr_new = float(np.vdot(r, r).real)
        beta = rr_new / rr
        alphas.append(a)
        betas.append(beta)
        it += 1
        rr = rr_new
        if math.sqrt(rr) <= tol * bnorm:
            break
        z = r + beta * z
    # Lanczos tridiagonal from the CG coefficients
    n = len(alphas)
    if n == 0:
        return x, it, (1.0, 1.0)
    diag = np.empty(n)
    off = np.empty(max(n - 1, 0))
    for i in range(n):
        diag[i] = 1.0 / alphas[i] + (betas[i - 1] / alphas[i - 1] if i else 0.0)
        if i < n - 1:
            off[i] = math.sqrt(max(betas[i], 0.0)) / alphas[i]
    t = np.diag(diag) + np.diag(off, 1) + np.diag(off, -1)
    ev = np.linalg.eigvalsh(t) - mu
    return x, it, (float(ev.max()), float(ev.min()))


# ----------------------------------------------------------------------------- front door
#: the grid ``(step, m)`` the frequencies lie on (multiples ``m·step`` Hz), or None
_OnGrid = tuple[Fraction, np.ndarray] | None


def _on_grid(f: np.ndarray, stream: Stream, grid_step_hz: float | None) -> _OnGrid:
    if grid_step_hz is None:
        step = 1 / (stream.exposure_ticks * stream.resolution)
    else:
        gs = float(grid_step_hz)
        if not math.isfinite(gs) or gs <= 0:
            raise InputError(f"grid step must be a positive number of Hz, got {gs!r}")
        step = Fraction(repr(gs))
    x = f / float(step)
    m = np.rint(x)
    if np.all(np.abs(x - m) <= 1e-9 * np.maximum(1.0, x)) and np.all(m >= 1):
        return step, m.astype(np.int64)
    if grid_step_hz is not None:
        raise InputError(f"frequencies are not multiples of the grid step {grid_step_hz!r} Hz")
    return None


@dataclass(frozen=True)
class DeadTimeSolver:
    """How :func:`compensate` solves Eq. 85 (the module docstring has the engines).

    Attributes
    ----------
    regularization : {"tikhonov", "drop", "none"}
        What to do when ``cond(G) > max_condition`` (module docstring).
    max_condition : float
        κ, the largest condition number solved without regularisation.
    grid_step_hz : float, optional
        Declare the frequencies to be multiples ``m·s`` of this step (Hz, read as its
        shortest decimal) and use the Toeplitz engine; by default the exact 1/W grid is
        detected automatically.
    method : {"auto", "direct", "toeplitz", "cg"}
        Engine; ``auto`` picks toeplitz/cg on a grid (cg above :data:`DENSE_MAX` unknowns)
        when the grid spans at most 2^22 steps (``2·max m + 1``), direct otherwise.
    cg_tol, cg_maxiter : float, int
        Relative residual and iteration limit of the cg engine.
    """

    regularization: str = "tikhonov"
    max_condition: float = 1e4
    grid_step_hz: float | None = None
    method: str = "auto"
    cg_tol: float = 1e-10
    cg_maxiter: int | None = None

    def check(self) -> float:
        """Refuse a bad method, regularisation or κ; returns κ."""
        if self.regularization not in _REGULARIZATIONS:
            raise InputError(
                f"regularization must be one of {_REGULARIZATIONS}, got {self.regularization!r}"
            )
        if self.method not in _METHODS:
            raise InputError(f"method must be one of {_METHODS}, got {self.method!r}")
        kappa = float(self.max_condition)
        if not kappa > 1:
            raise InputError(f"max_condition must exceed 1, got {self.max_condition!r}")
        return kappa


def _choose_engine(f: np.ndarray, s: Stream, solver: DeadTimeSolver) -> tuple[str, _OnGrid]:
    """``(engine, grid)``: the grid ``(step, m)`` the frequencies lie on (or None) and the
    engine ("direct", "toeplitz" or "cg") that solves on it."""
    j, method = f.size, solver.method
    grid = _on_grid(f, s, solver.grid_step_hz) if (j and method != "direct") else None
    if method in ("toeplitz", "cg") and grid is None and j:
        raise InputError(
            f"method {method!r} needs frequencies on a grid (multiples of 1/W or of grid_step_hz)"
        )
    if grid is not None and 2 * int(grid[1].max()) + 1 > _GRID_MAX:
        if method in ("toeplitz", "cg"):
            raise InputError(
                f"method {method!r}: the grid spans {2 * int(grid[1].max()) + 1:,} steps, more "
                f"than {_GRID_MAX:,}; use method 'direct'"
            )
        grid = None
    if grid is None:
        return "direct", None
    cg = method == "cg" or (method == "auto" and 2 * j + 1 > DENSE_MAX)
    return ("cg" if cg else "toeplitz"), grid


@dataclass
class _Solution:
    """What an engine solved: the coefficients ``c`` over ``[0, f_keep…, −f_keep…]``, the
    kept frequencies' indices, the measured vector, its covariance (dense engines)."""

    c: np.ndarray
    keep: np.ndarray
    p: np.ndarray
    cond: float
    mu: float
    errors: np.ndarray | None = None
    dropped: np.ndarray = field(default_factory=lambda: np.zeros(0))
    info: dict = field(default_factory=dict)


def _solve_cg(
    s: Stream,
    grid: _OnGrid,
    d: float,
    dl: _DeadSummary,
    solver: DeadTimeSolver,
    kappa: float,
    floor: float,
) -> _Solution:
    """The cg engine on the Toeplitz operator (no covariance)."""
    assert grid is not None  # the engines other than direct need the grid
    w, j = s.exposure_s, grid[1].size
    step, m = grid
    col, ssum = _toeplitz_column(s, step, int(2 * m.max()), d, dl)
    idx = np.concatenate([[0], m, -m])
    op = _ToeplitzOp(col, idx)
    p = np.concatenate([[ssum[0]], ssum[m], ssum[m].conj()]) / w
    maxit = solver.cg_maxiter or max(100, 4 * idx.size)
    c, it, (lmax, lmin) = _cg(op, p, 0.0, solver.cg_tol, maxit)
    cond = float(min(lmax / max(lmin, lmax * _EPS), 1.0 / _EPS))
    mu = 0.0
    if solver.regularization != "none":
        mu = _tikhonov_mu(lmax, lmin, cond, kappa, floor)
    if mu > 0:
        if solver.regularization == "drop":
            log.info("dead-time cg engine: 'drop' not available, using tikhonov")
        c, it2, _ = _cg(op, p, mu, solver.cg_tol, maxit)
        it += it2
    return _Solution(c, np.arange(j), p, cond, mu, info={"cg_iterations": it})


def _solve_dense(
    s: Stream,
    f: np.ndarray,
    grid: _OnGrid,
    d: float,
    dl: _DeadSummary,
    solver: DeadTimeSolver,
    kappa: float,
    floor: float,
) -> _Solution:
    """The direct or Toeplitz Gram matrix, solved densely (with ``drop``: over the
    frequencies kept), and the coefficients' covariance."""
    w, j, regularization = s.exposure_s, f.size, solver.regularization
    if grid is not None:
        step, m = grid
        col, ssum = _toeplitz_column(s, step, int(2 * m.max()), d, dl)
        idx = np.concatenate([[0], m, -m])
        g = _toeplitz_dense(col, idx)
        sig = _toeplitz_dense(ssum, idx) / w**2
        p = np.concatenate([[ssum[0]], ssum[m], ssum[m].conj()]) / w
    else:
        g, ssum_mat, p = _direct_gram(s, f, d, dl)
        sig = ssum_mat / w**2
    keep = np.arange(j)
    dropped = np.zeros(0)
    info: dict = {}
    if regularization == "drop" and j:
        kk = _drop_loop(g, p, j, kappa, floor)
        keep = np.array(kk, dtype=np.int64)
        dropped = np.setdiff1d(f, f[keep])
    rows = np.concatenate([[0], 1 + keep, 1 + j + keep]).astype(np.int64)
    g_sub = g[np.ix_(rows, rows)]
    r, cond, mu = _dense_inverse(g_sub, kappa, regularization, floor)
    if regularization == "drop":
        info["condition_solved"] = cond
        if dropped.size:
            cond = _condition(np.maximum(np.linalg.eigvalsh(0.5 * (g + g.conj().T)), 0))
    c = r @ p[rows]
    cov = r @ sig[np.ix_(rows, rows)] @ r.conj().T
    return _Solution(c, keep, p[rows], cond, mu, cov, dropped, info)


def _error_bars(
    cov: np.ndarray | None, cf: np.ndarray, phases: np.ndarray
) -> tuple[float | None, np.ndarray | None, np.ndarray | None]:
    """``(dc error, amplitude errors, phase errors)`` from the covariance (None: none)."""
    if cov is None:
        return None, None, None
    jk = cf.size
    dc_err = float(math.sqrt(max(cov[0, 0].real, 0.0)))
    a_idx = 1 + np.arange(jk)
    b_idx = 1 + jk + np.arange(jk)
    gam = cov[a_idx, a_idx].real
    pse = cov[a_idx, b_idx]
    rot = (np.exp(-2j * phases) * pse).real
    amp_err = np.sqrt(np.maximum(2.0 * (gam + rot), 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        ph_var = np.maximum(gam - rot, 0.0) / (2.0 * np.maximum(np.abs(cf) ** 2, 1e-300))
    return dc_err, amp_err, np.minimum(np.sqrt(ph_var), math.pi)


def _result(
    s: Stream,
    f: np.ndarray,
    d: float,
    engine: str,
    sol: _Solution,
    active: float,
    kappa: float,
    reg: str,
) -> DeadTimeResult:
    """The :class:`DeadTimeResult` of a solution, with its error bars."""
    w = s.exposure_s
    jk = sol.keep.size
    c0 = float(sol.c[0].real)
    cf = sol.c[1 : 1 + jk]
    phases = np.angle(cf)
    dc_err, amp_err, ph_err = _error_bars(sol.errors, cf, phases)
    if sol.cond > kappa:
        log.info(
            "dead-time Gram matrix: condition %.3g > %.3g (%s)",
            sol.cond,
            kappa,
            reg,
        )
    if not (np.all(np.isfinite(cf)) and math.isfinite(c0)):  # pragma: no cover - guarded above
        raise NumericalError("dead-time compensation produced non-finite coefficients")
    return DeadTimeResult(
        dc=c0,
        frequencies=f[sol.keep] if f.size else f,
        coefficients=cf,
        amplitudes=2.0 * np.abs(cf),
        phases=phases,
        dc_error=dc_err,
        amplitude_errors=amp_err,
        phase_errors=ph_err,
        condition=float(sol.cond),
        dropped=sol.dropped,
        method=engine,
        regularization=float(sol.mu),
        active_fraction=active,
        measured_dc=s.n / w,
        measured=sol.p[1 : 1 + jk].copy(),
        dead_time_s=d,
        window_s=w,
        n_timestamps=s.n,
        info=sol.info,
    )


def compensate(
    stream: Stream,
    freqs_hz: ArrayLike,
    dead_time_s: float,
    *,
    window_s: float | None = None,
    allow_aliasing: bool = False,
    solver: DeadTimeSolver | None = None,
) -> DeadTimeResult:
    """Dead-time compensated Fourier coefficients at given frequencies (Eq. 85).

    Parameters
    ----------
    stream : Stream
        Detected timestamps (ticks).
    freqs_hz : float64[J]
        Positive frequencies (Hz) of the flux model; 0 (DC) is always part of it and is
        ignored here, duplicates are merged.  Every line of the incident flux must be in
        the model (lines not in it leak into the others through the active set).
    dead_time_s : float
        Non-paralyzable dead time d (s).
    window_s : float, optional
        Use the leading window [0, W) (default: the exposure).
    allow_aliasing : bool
        Permit frequencies above 1/(2Q) (Proposition 2).
    solver : DeadTimeSolver, optional
        Regularisation, κ, grid, engine and cg limits (default ``DeadTimeSolver()``), e.g.
        ``compensate(s, f, 231e-9, solver=DeadTimeSolver(method="cg"))``.

    Returns
    -------
    DeadTimeResult

    Raises
    ------
    InputError, AliasingError
        Bad frequencies, dead time, method or regularisation.
    NumericalError
        If the SPAD was never active in the window.
    """
    solver = solver or DeadTimeSolver()
    kappa = solver.check()
    d = _check_dead_time(dead_time_s)
    s = stream if window_s is None else stream.window(window_s)
    f_in = np.asarray(freqs_hz, dtype=np.float64).ravel()
    f = np.unique(f_in[f_in != 0]) if f_in.size else f_in
    if f.size:
        f = check_frequencies(f, s, allow_aliasing=allow_aliasing)
    w = s.exposure_s
    dl = _dead_summary(s, d)
    active = 1.0 - dl.total_s / w
    if active <= 1e-12:
        raise NumericalError(
            f"the SPAD was never active in the {w:.6g} s window (dead time {d:.3g} s, "
            f"{s.n} photons): nothing to compensate"
        )
    # 1/N̂ with N̂ = N/active the incident photon count of a flat flux: the ridge weight
    # of the MAP estimate under the prior |C_k| ≲ dc (module docstring)
    floor = active / s.n
    engine, grid = _choose_engine(f, s, solver)
    if engine == "cg":
        sol = _solve_cg(s, grid, d, dl, solver, kappa, floor)
    else:
        sol = _solve_dense(s, f, grid, d, dl, solver, kappa, floor)
    return _result(s, f, d, engine, sol, active, kappa, solver.regularization)


def active_gram(stream: Stream, freqs_hz: ArrayLike, dead_time_s: float) -> np.ndarray:
    """The active-interval Gram matrix ``G`` over ``ν = [0, f_1…f_J, −f_1…−f_J]``.

    ``G_lk = (1/W) ∫_A e^{−2πi(ν_l − ν_k)u} du`` (module docstring), computed by the direct
    engine.  complex128[2J+1, 2J+1], dimensionless.
    """
    d = _check_dead_time(dead_time_s)
    f = check_frequencies(freqs_hz, stream, allow_aliasing=True)
    g, _, _ = _direct_gram(stream, f, d, _dead_summary(stream, d))
    return g


def renewal_fano_factor(stream: Stream) -> float:
    """Null-variance factor of probing under dead time: ``min(1, CV²)`` of the intervals.

    Behind a non-paralyzable dead time a flat Poisson flux gives a renewal process whose
    detections are more regular than Poisson: at frequencies ``f ≪ 1/(d + 1/λ)`` the
    variance of ``p_f`` is ``(N/W²)·CV²`` (the low-frequency limit of the renewal spectrum,
    i.e. the Fano factor), CV the coefficient of variation of the inter-detection intervals
    — ``1/(1+λd)`` for a flat flux, 1/676 at 100 Mpps and 250 ns.  The CFAR test of Eq. 7
    assumes CV = 1 and is then that much too conservative; multiplying its threshold by
    this factor restores the intended false-alarm rate.  Clipped to ≤ 1: a modulated flux
    inflates CV, and without dead time the null variance is N/W² whatever the flux.

    Parameters
    ----------
    stream : Stream
        At least 3 timestamps.

    Returns
    -------
    float
        In (0, 1].
    """
    if stream.n < 3:
        return 1.0
    # two passes' arithmetic in one: the mean interval is exact from the end ticks, the
    # squared deviations are summed chunk by chunk (with the interval across each boundary)
    m = (stream.last_tick - stream.first_tick) / (stream.n - 1)
    ss = 0.0
    prev = None
    for _, t in stream.chunks():
        if prev is not None:
            ss += (float(int(t[0]) - prev) - m) ** 2
        ss += float(np.sum((np.diff(t).astype(np.float64) - m) ** 2))
        prev = int(t[-1])
    cv2 = ss / (stream.n - 1) / (m * m) if m > 0 else 1.0
    return float(min(1.0, max(cv2, 1e-12)))


def compensate_components(
    stream: Stream,
    frequencies_hz: ArrayLike,
    dead_time_s: float,
    window_s: float | None = None,
    *,
    regularization: str = "drop",
    max_condition: float = 1e4,
) -> tuple[tuple[float, list[tuple[float, complex]]], dict]:
    """Recompute detected components' coefficients for the incident flux.

    For wiring ``fluxprobe probe --dead-time``: give the frequencies of a
    :class:`~probing.scan.ScanResult`'s components.

    Parameters
    ----------
    stream : Stream
    frequencies_hz : float64[J]
        Detected frequencies (Hz, > 0).
    dead_time_s : float
        Dead time d (s).
    window_s : float, optional
        Window (s) used for the compensation (default: the exposure).

    Returns
    -------
    (dc, [(f, C), …]), info
        Compensated dc (photons/s) and coefficients ``C_f`` (amplitude ``2|C|``, phase
        ``arg C``), in ascending frequency, without dropped ones; ``info`` holds
        ``{"dead_time_s", "condition", "n_dropped", "method", "active_fraction",
        "regularization", "dropped"}``.
    """
    res = compensate(
        stream,
        np.asarray(frequencies_hz, dtype=np.float64),
        dead_time_s,
        window_s=window_s,
        solver=DeadTimeSolver(regularization=regularization, max_condition=max_condition),
    )
    comps = [(float(fr), complex(c)) for fr, c in zip(res.frequencies, res.coefficients)]
    info = {
        "dead_time_s": res.dead_time_s,
        "condition": res.condition,
        "n_dropped": int(res.dropped.size),
        "method": res.method,
        "active_fraction": res.active_fraction,
        "regularization": res.regularization,
        "dropped": [float(x) for x in res.dropped],
        "condition_solved": float(res.info.get("condition_solved", res.condition)),
    }
    return (res.dc, comps), info
