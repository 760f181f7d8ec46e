"""Dead-time compensation of every pixel at a shared two-fundamental lattice (seed C, E.5).

:func:`probing.deadtime.compensate` solves ``G C = p`` (Eq. 85) with a dense Gram matrix
over the 2K+1 frequencies ``ν ∈ {0, ±f}``: at the fan scene's 4 675-frequency set that is a
9 351² matrix and ~10¹² operations per pixel.  Here the same system is solved matrix-free, by
conjugate gradients, using the lattice.  Every frequency is ``ν = h·F₁ + c·F₂`` (F₁ the
fast fundamental, e.g. the laser; F₂ the slow one, e.g. the blades), and

    G_lk = g(n_l − n_k),   g(n) = K(νW) − (1/W) Σ_i e^{−2πiντ_i} d_i K(νd_i),   ν = n·F,

(:mod:`probing.deadtime`) depends only on the difference of the lattice orders.  The set
splits into the *fast* lines L (``h ≠ 0``, ``|c| ≤ C_L``, e.g. the laser harmonics and
their side lines) and the *slow* ones B (``h = 0``: DC and the blade harmonics):

* L–L and B–B: ``g`` is needed on ``|Δh| ≤ 2H, |Δc| ≤ 2C_L`` and ``|Δc| ≤ 2C_B`` only —
  two small batched type-1 NUFFTs per pixel (the probing sums ``S(n·F)`` on exactly reduced
  points) — and ``G x`` is a handful of FFT convolutions;
* L–B (and B–L, its adjoint): the dead part integrates the slow lines over dead intervals
  of length ``d_i ≤ d`` during which they turn by at most ``f_B,max·d`` cycles (2.3·10⁻²
  for 100 kHz and 231 ns), so ``e^{±2πiν_B u}`` is replaced by its Taylor polynomial of
  degree ``R − 1`` in ``u ∈ [0, d]``; the remainder is below ``(2π f_B,max d)^R / R!``
  relative (R chosen from ``tol``), and the fast lines' factors are the exact moments
  ``∫_0^1 s^r e^{−2πiν_L d s} ds``.  This is R type-1 and R type-2 NUFFTs per product;
  the full-window part ``K((ν_l − ν_k)W) = (1 − v_l v̄_k)/(2πiW(ν_l − ν_k))`` is expanded
  in ``ν_k/ν_l`` (``|ν_B/ν_L| ≤ f_B,max/f_L,min``, ~5·10⁻³ for the fan).

Photons whose dead interval is cut short (``d_i < d``: the window's end, photons closer than
d) are added exactly, one by one.  Phases are exact (128-bit phase words of the fundamentals:
the lattice frequencies ``n·F`` exactly, like :func:`probing.imaging.probe_pixels`), the
set-up sums run at ``achievable(1e-12)``, the coupling's transforms at the loosest tolerance
each refinement step's error budget allows (:func:`_step_terms`), and the solve stops at
relative residual ``tol`` — or, with ``noise``, once its error is below that fraction of
the pixel's shot noise (:func:`_refine`; ``fluxprobe image`` uses 1e-2).

Conditioning follows the cg engine of :func:`probing.deadtime.compensate`: the Lanczos
estimates of CG give ``cond(G)`` and ``λ_min``; a system with ``cond > κ`` or
``λ_min < 1/N̂`` is solved as ``(G + μI) C = p``, ``μ = max(λ_max/κ, 1/N̂)``.  Well-posed
systems (the fan scene at the seed's counts: ``cond ≈ 1.1``) are solved exactly.

:func:`lattice_applicable` says whether a set has this structure; callers keep the
per-pixel solve otherwise.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np
import scipy.fft as sfft

from fluxprobe.errors import InputError, NumericalError

from ..deadtime import _cg, _kernel_w, _tikhonov_mu
from ..kernel import window_kernel
from ..phase import cycles_words, exact_resolution, phase_words, word_to_radians
from ..tolerance import achievable
from .fset import FrequencySet

__all__ = ["PixelDeadTime", "compensate_pixels", "lattice_applicable"]

_MASK128 = (1 << 128) - 1
#: finufft tolerance of the set-up sums (G's entries, p) and of :meth:`_Pixel.__call__`
_NUFFT_EPS = 1e-12
_R_MAX = 16
_RATIO_MAX = 0.25  # f_B,max / f_L,min for the full-window expansion
_SPAN_MAX = 1 << 22  # lattice span 4H+1, 4C_B+1 and 4C_L+1 bounds


@dataclass(frozen=True)
class PixelDeadTime:
    """Compensated flux of P pixels at the set's K frequencies (own time of each pixel).

    Attributes
    ----------
    dc : float64[P]
        Compensated ``C_0`` (photons/s); the measured ``N/W`` where a pixel has < 2 photons.
    coefficients : complex128[P, K]
        ``C_f`` at ``fset.frequencies`` (amplitude ``2|C_f|``), phases from the pixel's start.
    condition : float64[P]
        Lanczos estimate of ``cond(G)`` (NaN: not solved).
    regularization : float64[P]
        μ applied (0: solved exactly).
    iterations : int64[P]
        CG iterations.
    info : dict
        Taylor degree, expansion terms, seconds.
    """

    dc: np.ndarray
    coefficients: np.ndarray
    condition: np.ndarray
    regularization: np.ndarray
    iterations: np.ndarray
    info: dict = field(default_factory=dict)


def _split(fset: FrequencySet) -> tuple[float, float, np.ndarray, np.ndarray] | None:
    """(F₁, F₂, h, c) of the positive set, or None when it is not a ≤2-fundamental lattice."""
    o = np.asarray(fset.orders, np.int64)
    if o.ndim != 2 or o.shape[1] not in (1, 2) or o.shape[0] != fset.size:
        return None
    if not np.all(np.any(o != 0, axis=1)):
        return None  # off-lattice extras
    f1 = float(fset.fundamentals[0])
    f2 = float(fset.fundamentals[1]) if o.shape[1] == 2 else 0.0
    h = o[:, 0]
    c = o[:, 1] if o.shape[1] == 2 else np.zeros_like(h)
    return f1, f2, h, c


def _taylor_degree(x: float, tol: float) -> int | None:
    """Smallest R with x^R/R! ≤ tol (x = 2π f_B,max d), or None beyond :data:`_R_MAX`."""
    term = 1.0
    for r in range(1, _R_MAX + 1):
        term *= x / r
        if term <= tol:
            return r
    return None


def lattice_applicable(fset: FrequencySet, dead_time_s: float, *, tol: float = 1e-9) -> str | None:
    """None when :func:`compensate_pixels` can take this set, else why not (one line)."""
    sp = _split(fset)
    if sp is None:
        return "the set is not a lattice of at most two fundamentals without extra lines"
    f1, f2, h, c = sp
    slow = h == 0
    fb = float(np.max(np.abs(c[slow]))) * f2 if slow.any() else 0.0
    fl = float(np.min(np.abs(h[~slow] * f1 + c[~slow] * f2))) if (~slow).any() else math.inf
    if fb > _RATIO_MAX * fl:
        return f"slow lines up to {fb:.4g} Hz are not well below the fast ones ({fl:.4g} Hz)"
    if _taylor_degree(2 * math.pi * fb * float(dead_time_s), 1e-17) is None:
        return f"slow lines up to {fb:.4g} Hz turn too far within the dead time"
    hmax = int(np.abs(h).max())
    cl = int(np.abs(c[~slow]).max()) if (~slow).any() else 0
    cb = int(np.abs(c[slow]).max()) if slow.any() else 0
    if max(4 * hmax, 4 * cb, 4 * cl) + 1 > _SPAN_MAX or (4 * cl + 1) * (4 * hmax + 1) > _SPAN_MAX:
        return "the lattice spans too many orders"
    return None


def _moments(a: np.ndarray, r_max: int) -> np.ndarray:
    """``m_r(a) = ∫_0^1 s^r e^{−2πias} ds`` for r = 0 … r_max−1: complex128[r_max, len(a)].

    Gauss–Legendre (64 nodes, exact to rounding for |2πa| ≤ 2·r_max + 8) below, the
    integration-by-parts recurrence ``m_r = (e^b − r·m_{r−1})/b`` (b = −2πia, stable for
    |b| > r) above.
    """
    a = np.asarray(a, np.float64)
    b = -2j * np.pi * a
    out = np.empty((r_max, a.size), np.complex128)
    small = np.abs(b) <= 2 * r_max + 8
    if small.any():
        xs, ws = np.polynomial.legendre.leggauss(64)
        s = 0.5 * (xs + 1.0)
        e = np.exp(np.outer(b[small], s)) * (0.5 * ws)  # [n, 64]
        for r in range(r_max):
            out[r, small] = e @ (s**r)
    big = ~small
    if big.any():
        bb = b[big]
        eb = np.exp(bb)
        m = (eb - 1.0) / bb
        out[0, big] = m
        for r in range(1, r_max):
            m = (eb - r * m) / bb
            out[r, big] = m
    return out


class _Plan:
    """What every pixel shares: the lattice layout, kernels and expansion factors."""

    def __init__(self, fset: FrequencySet, q: Fraction, w_ticks: int, d: float, tol: float):
        sp = _split(fset)
        if sp is None:
            raise InputError("lattice dead-time compensation: the set is not a lattice")
        f1, f2, h, c = sp
        self.f1, self.f2 = f1, f2
        self.q, self.w_ticks, self.d = q, int(w_ticks), float(d)
        self.tol = float(tol)
        self.w = float(w_ticks * q)
        nfun = 2 if f2 > 0 else 1
        fund = np.array([f1, f2][:nfun])
        hi, lo = cycles_words(fund, q)
        self.words = [(hi[i], lo[i]) for i in range(nfun)]
        iw = [(int(hi[i]) << 64) | int(lo[i]) for i in range(nfun)]
        # the full vector ν = [0, f…, −f…] (compensate's order), as orders (h, c)
        hh = np.concatenate([[0], h, -h]).astype(np.int64)
        cc = np.concatenate([[0], c, -c]).astype(np.int64)
        self.k = fset.size
        self.fast = np.flatnonzero(hh != 0)
        self.slow = np.flatnonzero(hh == 0)
        self.H = int(np.abs(hh).max())
        self.CL = int(np.abs(cc[self.fast]).max()) if self.fast.size else 0
        self.CB = int(np.abs(cc[self.slow]).max())
        self.hL, self.cL = hh[self.fast], cc[self.fast]
        self.cB = cc[self.slow]
        self.nu = hh * f1 + cc * f2  # float, for the smooth factors only
        self.nuL, self.nuB = self.nu[self.fast], self.nu[self.slow]

        # exact e^{−2πiνW} of an order vector: (h·w1 + c·w2)·n_W mod 2^128, in Python ints
        def v_of(hv: np.ndarray, cv: np.ndarray) -> np.ndarray:
            a1 = (iw[0] * self.w_ticks) & _MASK128
            a2 = (iw[1] * self.w_ticks) & _MASK128 if nfun == 2 else 0
            ph = np.array(
                [((int(x) * a1 + int(y) * a2) & _MASK128) >> 64 for x, y in zip(hv, cv)],
                dtype=np.uint64,
            )
            return np.exp(-1j * word_to_radians(ph))

        # L–L rows of g: Δc ∈ [−2C_L, 2C_L] × Δh ∈ [−2H, 2H]; B–B: Δc ∈ [−2C_B, 2C_B]
        self.dh = np.arange(-2 * self.H, 2 * self.H + 1)
        self.dcl = np.arange(-2 * self.CL, 2 * self.CL + 1)
        self.dcb = np.arange(-2 * self.CB, 2 * self.CB + 1)
        dh2, dc2 = np.meshgrid(self.dh, self.dcl)  # [nΔc, nΔh]
        self.nu_ll = dh2 * f1 + dc2 * f2
        self.nu_bb = self.dcb * f2
        self.kw_ll = _kernel_w(
            self.nu_ll * self.w, v_of(dh2.ravel(), dc2.ravel()).reshape(dh2.shape)
        )
        self.kw_bb = _kernel_w(self.nu_bb * self.w, v_of(np.zeros_like(self.dcb), self.dcb))
        self.kd_ll = d * window_kernel(self.nu_ll * d)
        self.kd_bb = d * window_kernel(self.nu_bb * d)
        # FFT sizes of the Toeplitz embeddings
        self.n_h = sfft.next_fast_len(4 * self.H + 1)
        self.n_c = sfft.next_fast_len(4 * self.CB + 1)
        # L–B: the dead-interval kernel K((ν_l − ν_k)d) = Σ_r m_r(ν_l d)·(2πiν_k d)^r/r!
        # (Taylor in the slow line, degree R − 1, remainder ≤ (2π f_B,max d)^R/R!),
        # compressed by an SVD of its R×R core to U_j(l)·V_j(k), σ_j descending
        fb = float(np.abs(self.nuB).max()) if self.slow.size else 0.0
        xb = 2 * math.pi * fb * d
        self.R = 1 if fb == 0.0 else (_taylor_degree(xb, 1e-17) or _R_MAX)
        self.taylor_rem = 0.0 if fb == 0.0 else xb**self.R / math.factorial(self.R)
        self.mom = _moments(self.nuL * d, self.R)  # [R, |L|]
        fac = np.array([math.factorial(r) for r in range(self.R)], np.float64)
        self.tayB = (2j * np.pi * self.nuB[None, :] * d) ** np.arange(self.R)[:, None] / fac[
            :, None
        ]
        if self.fast.size:
            qa, ra = np.linalg.qr(self.mom.T)
            qb, rb = np.linalg.qr(self.tayB.T)
            uc, sv, vch = np.linalg.svd(ra @ rb.T)
            self.U = ((qa @ uc) * sv[None, :]).T  # [R, |L|]
            self.V = vch @ qb.T  # [R, |B|]
            # spectral-norm error of keeping j terms: σ_{j+1} + the Taylor remainder
            # (|K| entries ≤ 1, ‖·‖₂ ≤ √(|L||B|) times the entrywise remainder)
            tail = np.concatenate([sv, [0.0]])  # [J]: the error of keeping J terms
            self.rank_err = tail + self.taylor_rem * math.sqrt(self.fast.size * self.slow.size)
            self.symmetric = self._make_symmetric()
        else:
            self.symmetric = False
            self.U = np.zeros((self.R, 0), np.complex128)
            self.V = np.zeros((self.R, self.slow.size), np.complex128)
            self.rank_err = np.zeros(self.R + 1)
        # L grid entries with c ≥ 0 (the rows a real flux needs, :meth:`_Pixel._lb`)
        self.pos_c = np.flatnonzero(self.cL >= 0)
        # full-window L–B: 1/(ν_l − ν_k) = Σ_r ν_k^r / ν_l^{r+1}
        fl = float(np.abs(self.nuL).min()) if self.fast.size else math.inf
        rho = fb / fl if fl > 0 else 0.0
        amp = 1.0 / (math.pi * self.w * fl * (1 - rho)) * max(self.slow.size, 1)
        rw = 1
        while rw < 64 and amp * rho**rw / (1 - rho) > tol * 1e-2:
            rw += 1
        self.Rw = rw if rho > 0 else 1
        pw = np.arange(self.Rw)[:, None]
        self.vL = v_of(self.hL, self.cL)
        self.vB = v_of(np.zeros_like(self.cB), self.cB)
        self.invL = 1.0 / self.nuL[None, :] ** (pw + 1)  # [Rw, |L|]
        self.powB = self.nuB[None, :] ** pw  # [Rw, |B|]
        # scatter indices into the (2C_L+1) × (2H+1) and (2C_B+1) grids
        self.iL = (self.cL + self.CL, self.hL + self.H)
        self.iB = self.cB + self.CB
        # Toeplitz gather: ĝ rows for (c − c') of the L grid
        cs = np.arange(-self.CL, self.CL + 1)
        self.gidx = (cs[:, None] - cs[None, :]) + 2 * self.CL  # [2C_L+1, 2C_L+1]

    def _make_symmetric(self) -> bool:
        """Rotate each SVD pair so that ``U_j(−ν) = conj U_j(ν)`` and ``V_j(−ν) = conj V_j(ν)``.

        The kernel obeys ``K(−a, −b) = conj K(a, b)``, so with distinct singular values
        each pair is symmetric up to one phase.  Then for a real flux (a conjugate-symmetric
        x, as every iterate here is) the photon weights of the L–B terms are real and the
        side-line rows c < 0 follow from c > 0.  False (the general path) when a pair does
        not come out symmetric to ``σ_j·asymmetry ≤ 1e-12·σ_0`` (near-equal singular values).
        """
        nl, nb = self.fast.size, self.slow.size
        if nl % 2 or nb % 2 == 0:
            return False
        pl = np.concatenate([np.arange(nl // 2, nl), np.arange(nl // 2)])
        pb = np.concatenate([[0], np.arange(1 + nb // 2, nb), np.arange(1, 1 + nb // 2)])
        same = np.array_equal(self.hL[pl], -self.hL) and np.array_equal(self.cL[pl], -self.cL)
        if not (same and np.array_equal(self.cB[pb], -self.cB)):
            return False
        u, v = self.U.copy(), self.V.copy()
        for j in range(u.shape[0]):
            z = np.sum(np.conj(u[j] * u[j, pl]))
            if abs(z) == 0:
                continue
            alpha = np.sqrt(z / abs(z))
            u[j] *= alpha
            v[j] /= alpha
        scale_u = np.abs(u).max(axis=1, keepdims=True) + 1e-300
        scale_v = np.abs(v).max(axis=1, keepdims=True) + 1e-300
        err_u = np.abs(u[:, pl] - u.conj()) / scale_u
        err_v = np.abs(v[:, pb] - v.conj()) / scale_v
        # a pair's asymmetry times its σ_j is the error the symmetric formulas would make
        sig = self.rank_err[:-1] - self.rank_err[-1]
        bad = sig * np.maximum(err_u.max(axis=1), err_v.max(axis=1)) > 1e-12 * sig[0]
        if np.any(bad):
            return False
        self.U, self.V = u, v
        return True


def _circ(row: np.ndarray, n: int) -> np.ndarray:
    """g(m), m = −M … M (last axis), placed at m mod n."""
    m = (row.shape[-1] - 1) // 2
    out = np.zeros(row.shape[:-1] + (n,), np.complex128)
    out[..., : m + 1] = row[..., m:]
    out[..., n - m :] = row[..., :m]
    return out


_plans = threading.local()


class _Slot:
    """A finufft plan kept by one thread across pixels, and the points last set on it."""

    def __init__(self, plan: object):
        self.plan = plan
        self.owner: object = None


def _slot(role: str, kind: int, n_modes: int, eps: float, n_trans: int = 1) -> _Slot:
    """This thread's plan for (role, type, modes, eps, vectors): made once (finufft's FFT
    planning is most of a small plan's cost), its points set again for each pixel."""
    import finufft  # deferred: heavy (finufft, a native library)

    cache = getattr(_plans, "slots", None)
    if cache is None:
        cache = _plans.slots = {}
    key = (role, kind, n_modes, eps, n_trans)
    got = cache.get(key)
    if got is None:
        got = cache[key] = _Slot(
            finufft.Plan(
                kind,
                (n_modes,),
                n_trans=n_trans,
                eps=achievable(eps, n_modes),
                isign=-1 if kind == 1 else 1,
                modeord=0,
                nthreads=1,
                dtype="complex128",
            )  # fmt: skip
        )
    return got


def _decade(eps: float) -> float:
    """``eps`` rounded down to a power of ten (a few plans per thread, never less accurate)."""
    return 10.0 ** math.floor(math.log10(eps))


def _type1(x: np.ndarray, weights: np.ndarray, n_modes: int, eps: float) -> np.ndarray:
    if weights.ndim == 1:
        weights = weights[None, :]
    slot = _slot("sum", 1, n_modes, _decade(eps), weights.shape[0])
    slot.plan.setpts(x)  # type: ignore[attr-defined]
    slot.owner = None
    out = slot.plan.execute(np.ascontiguousarray(weights))  # type: ignore[attr-defined]
    return np.asarray(out).reshape(weights.shape[0], n_modes)


class _Nufft:
    """Type-1 (``Σ_j c_j e^{−ikx_j}``) and type-2 (``Σ_k f_k e^{ikx_j}``) transforms of one
    pixel's points on this thread's plans (:func:`_slot`, points set again whenever another
    pixel used them since); one vector per execution."""

    def __init__(self, x: np.ndarray, n_modes: int, eps: float, role: str):
        eps = _decade(eps)
        self.x = np.ascontiguousarray(x, np.float64)
        self.s1 = _slot(role, 1, n_modes, eps)
        self.s2 = _slot(role, 2, n_modes, eps)
        self.n, self.m = x.size, n_modes

    def _plan(self, slot: _Slot) -> object:
        if slot.owner is not self:
            slot.plan.setpts(self.x)  # type: ignore[attr-defined]
            slot.owner = self
        return slot.plan

    def type1(self, weights: np.ndarray) -> np.ndarray:
        plan = self._plan(self.s1)
        out = np.empty((weights.shape[0], self.m), np.complex128)
        for i, v in enumerate(weights):
            out[i] = plan.execute(np.ascontiguousarray(v, dtype=np.complex128))  # type: ignore[attr-defined]
        return out

    def type2(self, coefs: np.ndarray) -> np.ndarray:
        plan = self._plan(self.s2)
        out = np.empty((coefs.shape[0], self.n), np.complex128)
        for i, v in enumerate(coefs):
            out[i] = plan.execute(np.ascontiguousarray(v, dtype=np.complex128))  # type: ignore[attr-defined]
        return out


class _Pixel:
    """One pixel's operator ``x ↦ G x`` over the plan's vector ν ``[0, f…, −f…]``: for
    conjugate-symmetric x (``x(−f) = conj x(f)``, a real flux; every iterate of the solve)
    when the plan is :attr:`_Plan.symmetric`, for any x otherwise.

    ``eps`` is the finufft tolerance of the set-up sums (G's entries and p) and of the
    coupling's transforms unless :meth:`coupling` is given another (:func:`_refine` gives
    each step the loosest its error budget allows; plans are made on first use).
    """

    def __init__(self, plan: _Plan, ticks: np.ndarray, eps: float | None = None):
        p = plan
        self.p = p
        t = ticks
        n = t.size
        w, d = p.w, p.d
        eps = _NUFFT_EPS if eps is None else float(eps)
        self.eps_coupling = eps
        gap = np.empty(n, np.int64)
        gap[:-1] = np.diff(t)
        gap[-1] = p.w_ticks - int(t[-1])
        dl = np.minimum(gap * float(p.q), d)
        self.active = 1.0 - float(dl.sum()) / w
        if self.active <= 1e-12:
            raise NumericalError("the SPAD was never active in the window: nothing to compensate")
        self.n = n
        self.irr = np.flatnonzero(dl < d)
        self.d_irr = dl[self.irr]
        x1 = word_to_radians(phase_words(t, *p.words[0]))
        x2 = word_to_radians(phase_words(t, *p.words[1])) if len(p.words) > 1 else np.zeros(n)
        self.x1, self.x2 = x1, x2
        e2 = np.exp(-1j * x2)
        # e^{−icx₂}, c = 0 … 2C_L, by products (relative error ≤ c·ε)
        pw = np.empty((2 * p.CL + 1, n), np.complex128)
        pw[0] = 1.0
        for c in range(1, 2 * p.CL + 1):
            np.multiply(pw[c - 1], e2, out=pw[c])
        # probing sums on the L–L rows Δc ≥ 0 (S(−ν) = conj S(ν): the rows Δc < 0 follow)
        s_pos = _type1(x1, pw, p.dh.size, eps)
        s_ll = np.empty((p.dcl.size, p.dh.size), np.complex128)
        s_ll[2 * p.CL :] = s_pos
        s_ll[: 2 * p.CL] = s_pos[:0:-1, ::-1].conj()
        s_bb = _type1(x2, np.ones(n, np.complex128), p.dcb.size, eps)[0]
        s_bb = 0.5 * (s_bb + s_bb[::-1].conj())  # exactly conjugate-symmetric
        g_ll = p.kw_ll - (1.0 / w) * p.kd_ll * s_ll
        g_bb = p.kw_bb - (1.0 / w) * p.kd_bb * s_bb
        for i, di in zip(self.irr, self.d_irr):  # cut-short dead intervals, exactly
            ph_ll = np.exp(-1j * (p.dh[None, :] * x1[i] + p.dcl[:, None] * x2[i]))
            g_ll -= (1.0 / w) * ph_ll * (di * window_kernel(p.nu_ll * di) - p.kd_ll)
            ph_bb = np.exp(-1j * p.dcb * x2[i])
            g_bb -= (1.0 / w) * ph_bb * (di * window_kernel(p.nu_bb * di) - p.kd_bb)
        self.g00 = complex(g_bb[2 * p.CB])
        fg_ll = sfft.fft(_circ(g_ll, p.n_h), axis=-1)  # [4C_L+1, n_h]
        # the block-Toeplitz mixing ĝ(c − c′), gathered once: [rows c, 2C_L+1, n_h]
        self.fg_mix = fg_ll[p.gidx[p.CL :] if p.symmetric else p.gidx]
        self.fg_bb = sfft.fft(_circ(g_bb, p.n_c))
        # measurements p at ν (own time): S(ν)/W
        b = np.empty(p.nu.size, np.complex128)
        b[p.fast] = s_ll[p.cL + 2 * p.CL, p.hL + 2 * p.H] / w
        b[p.slow] = s_bb[p.cB + 2 * p.CB] / w
        self.b = b
        # L–B weights: regular photons only (the cut-short ones are added one by one)
        self.reg = np.ones(n, bool)
        self.reg[self.irr] = False
        self.ec = np.concatenate([pw[p.CL : 0 : -1].conj(), pw[: p.CL + 1]])  # c = −C_L…C_L
        self.ec_reg = self.ec * self.reg[None, :]
        self.e2 = e2
        self.calls = 0
        self._nu: dict[float, tuple[_Nufft, _Nufft]] = {}
        self.eps_now = eps
        self.eps_tiers = (eps, eps)
        self._irr_terms: dict[int, tuple] = {}
        # ‖E_J x − E x‖ ≤ coupling_bound[J]·‖x‖ (Σ_i d_i/W ≤ N·d/W; irr exact)
        self.coupling_bound = (n * d / w) * p.rank_err

    @property
    def nu_l(self) -> _Nufft:
        return self._plans()[0]

    @property
    def nu_b(self) -> _Nufft:
        return self._plans()[1]

    def _plans(self) -> tuple[_Nufft, _Nufft]:
        """The fast and slow lines' transforms at :attr:`eps_now` (made on first use)."""
        eps = _decade(self.eps_now)
        got = self._nu.get(eps)
        if got is None:
            p = self.p
            both = bool(p.fast.size and p.slow.size)  # else there is no L–B coupling
            got = self._nu[eps] = (
                _Nufft(self.x1, 2 * p.H + 1 if both else 1, eps, "fast"),
                _Nufft(self.x2, 2 * p.CB + 1 if both else 1, eps, "slow"),
            )
        return got

    # ---- the parts of G: M = the L–L and B–B Toeplitz blocks, E = the L–B coupling
    def mv_ll(self, xl: np.ndarray) -> np.ndarray:
        p = self.p
        if not p.fast.size:
            return np.zeros(0, np.complex128)
        grid = np.zeros((2 * p.CL + 1, 2 * p.H + 1), np.complex128)
        grid[p.iL] = xl
        if p.symmetric:  # rows c ≥ 0: X̂_{−c}(ω) = conj X̂_c(ω), y(−c, −h) = conj y(c, h)
            fx = sfft.fft(_circ_in(grid[p.CL :], p.n_h), axis=-1)  # [C_L+1, n_h]
            fx = np.concatenate([fx[:0:-1].conj(), fx])
            fy = np.einsum("abn,bn->an", self.fg_mix, fx)
            yp = _circ_out(sfft.ifft(fy, axis=-1), p.H)
            grid[p.CL :] = yp
            grid[: p.CL] = yp[:0:-1, ::-1].conj()
            return grid[p.iL]
        fx = sfft.fft(_circ_in(grid, p.n_h), axis=-1)  # [2C_L+1, n_h]
        fy = np.einsum("abn,bn->an", self.fg_mix, fx)
        return _circ_out(sfft.ifft(fy, axis=-1), p.H)[p.iL]

    def mv_bb(self, xb: np.ndarray) -> np.ndarray:
        p = self.p
        gb = np.zeros(p.n_c, np.complex128)
        at = np.mod(p.cB, p.n_c)
        gb[at] = xb
        return sfft.ifft(self.fg_bb * sfft.fft(gb))[at]

    def coupling(
        self,
        x: np.ndarray,
        rank: int,
        rank_bl: int | None = None,
        eps: tuple[float, float] | None = None,
    ) -> np.ndarray:
        """``E x`` with the dead-interval kernel at ``rank`` SVD terms (all: exact to
        :attr:`_Plan.rank_err`), ``rank_bl`` of them for B ← L (default ``rank``), the
        transforms of terms 0–1 and 2… at finufft tolerances ``eps`` (default both
        :attr:`eps_coupling`); the full-window part and cut-short intervals exactly."""
        p = self.p
        e0 = self.eps_coupling
        self.eps_tiers = (e0, e0) if eps is None else (float(eps[0]), float(eps[1]))
        w = p.w
        y = np.zeros_like(x)
        if not (p.fast.size and p.slow.size):
            return y
        xl, xb = x[p.fast], x[p.slow]
        yl = self._lb(xb, rank)
        yb = self._bl(xl, rank if rank_bl is None else rank_bl)
        # full window, L–B and B–L (the Cauchy expansion)
        sb = p.powB @ xb  # Σ_k x_k ν_k^r
        sbv = p.powB @ (xb * p.vB.conj())
        yl += (1.0 / (2j * np.pi * w)) * ((p.invL * sb[:, None]).sum(0)
                                          - p.vL * (p.invL * sbv[:, None]).sum(0))  # fmt: skip
        sl = p.invL @ xl
        slv = p.invL @ (xl * p.vL.conj())
        yb -= (1.0 / (2j * np.pi * w)) * ((p.powB * sl[:, None]).sum(0)
                                          - p.vB * (p.powB * slv[:, None]).sum(0))  # fmt: skip
        y[p.fast] = yl
        y[p.slow] = yb
        return y

    def mv_m(self, x: np.ndarray) -> np.ndarray:
        p = self.p
        y = np.empty_like(x)
        y[p.fast] = self.mv_ll(x[p.fast])
        y[p.slow] = self.mv_bb(x[p.slow])
        return y

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """``G x`` (every coupling term)."""
        self.calls += 1
        return self.mv_m(x) + self.coupling(x, self.p.R)

    def _irr_term(self, j: int) -> tuple:
        """The cut-short interval j's Taylor rows, fast-line phases and moments (cached)."""
        got = self._irr_terms.get(j)
        if got is None:
            p = self.p
            i, di = self.irr[j], self.d_irr[j]
            fac = np.array([math.factorial(r) for r in range(p.R)])
            tay = (2j * np.pi * p.nuB[None, :] * di) ** np.arange(p.R)[:, None] / fac[:, None]
            ul = np.exp(-1j * (p.hL * self.x1[i] + p.cL * self.x2[i]))
            got = (tay, ul, _moments(p.nuL * di, p.R), np.exp(1j * p.cB * self.x2[i]))
            self._irr_terms[j] = got
        return got

    def _tiers(self, rank: int):  # type: ignore[no-untyped-def]
        """Terms [0, 2) and [2, rank), each at its own finufft tolerance (:attr:`eps_tiers`:
        a term's error scales with its σ_j, so the small ones may be coarse)."""
        for j0, j1, eps in ((0, min(2, rank), self.eps_tiers[0]), (2, rank, self.eps_tiers[1])):
            if j1 > j0:
                self.eps_now = eps
                yield j0, j1

    def _lb(self, xb: np.ndarray, rank: int) -> np.ndarray:
        """−(D x_B) on the fast lines (the kernel's SVD terms over the regular photons)."""
        p = self.p
        w, d = p.w, p.d
        out = np.zeros(p.fast.size, np.complex128)
        for j0, j1 in self._tiers(rank):
            r, U, V = j1 - j0, p.U[j0:j1], p.V[j0:j1]
            coef = np.zeros((r, 2 * p.CB + 1), np.complex128)
            coef[:, p.iB] = V * xb[None, :]
            if p.symmetric:  # real weights: rows c ≥ 0, then s(h, −c) = conj s(−h, c)
                # conjugate-symmetric coefficients: real a_j, two per transform (a + i a′)
                coef = 0.5 * (coef + coef[:, ::-1].conj())
                ab = self.nu_b.type2(_pack(coef))
                a = np.empty((r, self.n))
                a[0::2], a[1::2] = ab.real, ab[: r // 2].imag
                a *= self.reg[None, :]
                s = np.empty((r, 2 * p.CL + 1, 2 * p.H + 1), np.complex128)
                s[:, p.CL] = _unpack(self.nu_l.type1(_pack(a)), r)  # row c = 0
                if p.CL:
                    wts = (a[:, None, :] * self.ec[None, p.CL + 1 :, :]).reshape(-1, self.n)
                    sp = self.nu_l.type1(wts).reshape(r, p.CL, -1)
                    s[:, p.CL + 1 :] = sp
                    s[:, : p.CL] = sp[:, ::-1, ::-1].conj()
            else:
                a = self.nu_b.type2(coef)  # [J, N]
                wts = (a[:, None, :] * self.ec_reg[None, :, :]).reshape(-1, self.n)
                s = self.nu_l.type1(wts).reshape(r, 2 * p.CL + 1, -1)
            out += (U * s[:, p.iL[0], p.iL[1]]).sum(0) * (d / w)
        for j in range(self.irr.size):  # cut-short intervals with their own length
            tay, ul, mom, ub = self._irr_term(j)
            ai = tay @ (xb * ub)
            out += (self.d_irr[j] / w) * ul * (mom * ai[:, None]).sum(0)
        return -out

    def _bl(self, xl: np.ndarray, rank: int) -> np.ndarray:
        """−(D x_L) on the slow lines (the adjoint of :meth:`_lb`)."""
        p = self.p
        w, d = p.w, p.d
        out = np.zeros(p.slow.size, np.complex128)
        for j0, j1 in self._tiers(rank):
            r, U, V = j1 - j0, p.U[j0:j1], p.V[j0:j1]
            if p.symmetric:  # rows c ≥ 0: the row −c transforms to the conjugate of row c
                pc = p.pos_c
                coef = np.zeros((r, p.CL + 1, 2 * p.H + 1), np.complex128)
                coef[:, p.iL[0][pc] - p.CL, p.iL[1][pc]] = U[:, pc].conj() * xl[None, pc]
                # row c = 0 is conjugate-symmetric in h: its transforms are real, two at once
                c0 = 0.5 * (coef[:, 0] + coef[:, 0, ::-1].conj())
                v0 = self.nu_l.type2(_pack(c0))
                bi = np.empty((r, self.n))
                bi[0::2], bi[1::2] = v0.real, v0[: r // 2].imag
                if p.CL:
                    v = self.nu_l.type2(coef[:, 1:].reshape(-1, 2 * p.H + 1))
                    v = v.reshape(r, p.CL, -1)
                    bi += 2 * (v * self.ec[None, p.CL + 1 :].conj()).sum(1).real
                bi *= self.reg[None, :]  # [J, N], real
                s = _unpack(self.nu_b.type1(_pack(bi)), r)[:, p.iB]  # [J, |B|]
            else:
                coef = np.zeros((r, 2 * p.CL + 1, 2 * p.H + 1), np.complex128)
                coef[:, p.iL[0], p.iL[1]] = U.conj() * xl[None, :]
                v = self.nu_l.type2(coef.reshape(-1, 2 * p.H + 1))
                v = v.reshape(r, 2 * p.CL + 1, -1)
                bi = (v * self.ec.conj()[None, :, :]).sum(1) * self.reg[None, :]  # [J, N]
                s = self.nu_b.type1(bi)[:, p.iB]  # [J, |B|]
            out += (V.conj() * s).sum(0) * (d / w)
        for j in range(self.irr.size):
            tay, ul, mom, ub = self._irr_term(j)
            bi_ = (mom.conj() * (xl * ul.conj())[None, :]).sum(1)  # [R]
            out += (self.d_irr[j] / w) * ub.conj() * (tay.conj() * bi_[:, None]).sum(0)
        return -out


def _pack(v: np.ndarray) -> np.ndarray:
    """Rows 2m and 2m+1 as ``v[2m] + i·v[2m+1]`` (a last odd row alone)."""
    out = v[0::2].astype(np.complex128)
    out[: v.shape[0] // 2] += 1j * v[1::2]
    return out


def _unpack(t: np.ndarray, rank: int) -> np.ndarray:
    """Type-1 transforms of real rows from those of :func:`_pack`'s pairs: modes −M…M,
    ``T(u)_k = (P_k + conj P_{−k})/2``, ``T(u′)_k = (P_k − conj P_{−k})/(2i)``."""
    rc = t[:, ::-1].conj()
    out = np.empty((rank, t.shape[1]), np.complex128)
    out[0::2] = 0.5 * (t + rc)
    out[1::2] = (-0.5j * (t - rc))[: rank // 2]
    return out


def _circ_in(grid: np.ndarray, n: int) -> np.ndarray:
    """x(h), h = −H … H (last axis), placed at h mod n."""
    hh = (grid.shape[-1] - 1) // 2
    out = np.zeros(grid.shape[:-1] + (n,), np.complex128)
    out[..., : hh + 1] = grid[..., hh:]
    out[..., n - hh :] = grid[..., :hh]
    return out


def _circ_out(full: np.ndarray, hh: int) -> np.ndarray:
    """Entries h = −H … H of a circular array (last axis)."""
    n = full.shape[-1]
    return np.concatenate([full[..., n - hh :], full[..., : hh + 1]], axis=-1)


def _cg_res(
    mv: Callable[[np.ndarray], np.ndarray],
    b: np.ndarray,
    rtol: float,
    maxiter: int,
    lanczos: bool = True,
) -> tuple[np.ndarray, np.ndarray, int, tuple[float, float]]:
    """CG on ``M x = b`` from 0: x, its (recursive) residual ``b − M x``, the iterations and
    the Lanczos extreme eigenvalues (as :func:`probing.deadtime._cg`)."""
    x = np.zeros_like(b)
    r = b.copy()
    z = r.copy()
    rr = float(np.vdot(r, r).real)
    bnorm = math.sqrt(rr)
    alphas: list[float] = []
    betas: list[float] = []
    if bnorm == 0:
        return x, r, 0, (1.0, 1.0)
    while len(alphas) < maxiter:
        az = mv(z)
        den = float(np.vdot(z, az).real)
        if den <= 0:
            break
        a = rr / den
        x += a * z
        r -= a * az
        rr_new = float(np.vdot(r, r).real)
        alphas.append(a)
        betas.append(rr_new / rr)
        rr = rr_new
        if math.sqrt(rr) <= rtol * bnorm:
            break
        z = r + betas[-1] * z
    n = len(alphas)
    if n == 0 or not lanczos:
        return x, r, n, (1.0, 1.0)
    diag = np.array([1.0 / alphas[i] + (betas[i - 1] / alphas[i - 1] if i else 0.0)
                     for i in range(n)])  # fmt: skip
    off = np.array([math.sqrt(max(betas[i], 0.0)) / alphas[i] for i in range(n - 1)])
    ev = np.linalg.eigvalsh(np.diag(diag) + np.diag(off, 1) + np.diag(off, -1))
    return x, r, n, (float(ev.max()), float(ev.min()))


def _step_terms(
    op: _Pixel, delta: np.ndarray, budget: float
) -> tuple[list[int], tuple[float, float], float]:
    """One refinement step's SVD terms per direction, finufft tolerances and error bound.

    Each direction has ``budget``: L ← B acts on δ_B, B ← L on δ_L (bounded by
    ``bound(J)·‖δ_part‖``).  Terms 0–1 and 2… (operator norms ≤ bound(0), bound(2)) run at
    the loosest tolerance that keeps their error (``eps·bound·‖δ‖``, finufft's relative to
    the largest the terms can be) a twentieth of the budget.
    """
    p = op.p
    bound = op.coupling_bound
    dns = [float(np.linalg.norm(delta[part])) for part in (p.slow, p.fast)]
    b0, b2 = float(bound[0]), float(bound[min(2, p.R)])
    tiers = []
    for b_t in (b0, b2):
        top = max(dns) * b_t
        tiers.append(_decade(min(max(0.05 * budget / top if top > 0 else 1e-3, 1e-12), 1e-3)))
    ranks, err = [], 0.0
    for dn in dns:
        for rank in range(p.R + 1):
            nerr = tiers[0] * b0 * min(rank, 2) + tiers[1] * b2 * max(rank - 2, 0)
            if (float(bound[rank]) + nerr) * dn <= budget or rank == p.R:
                break
        ranks.append(rank)
        err += (float(bound[rank]) + nerr) * dn
    return ranks, (tiers[0], tiers[1]), err


def _refine(
    op: _Pixel,
    tol: float,
    kappa: float,
    floor: float,
    maxit: int,
    noise: float | None = None,
) -> tuple[np.ndarray, int, float, int] | None:
    """Solve ``G C = p`` by iterative refinement on the block-diagonal part.

    ``M = G_LL ⊕ G_BB`` is inverted by CG with FFT products (cheap); the coupling ``E``
    (the expensive NUFFT terms) is applied once per step, to the step's correction only,
    with the fewest SVD terms whose error bound fits a quarter of what is left of the
    budget ``0.75·tol·‖p‖``, in each direction (L ← B bounded by ‖δ_B‖, B ← L by ‖δ_L‖).
    The residual ``p − M x − Σ E δ_k`` is carried from the CG's own residuals and
    recomputed exactly before the loop stops, so the loop stops at a true relative residual
    ≤ tol (up to those bounds and finufft's tolerance, charged as ``eps·bound(0)·‖δ‖``).
    With ``noise`` the pixel's tolerance is raised to ``noise·λ̂/2·σ/‖p‖`` (σ = √(N/2)/W,
    the shot noise of a coefficient's real or imaginary part; λ̂ the Lanczos estimate of
    λ_min(M)): the solution's error ``‖C − C*‖ ≤ ‖res‖/λ_min`` is then below ``noise·σ``.
    Returns None (the caller then runs plain CG on G) when M is ill-posed (cond > κ or
    λ_min < floor) or the steps do not
    contract by 2 (a strong coupling).
    """
    p = op.p
    b = op.b
    bn = float(np.linalg.norm(b))
    if bn == 0:
        return np.zeros_like(b), 0, 1.0, 0
    ext = [np.inf, 0.0]

    def minv(r: np.ndarray, rtol: float, first: bool = False) -> tuple[np.ndarray, np.ndarray, int]:
        x = np.zeros_like(r)
        s = r.copy()
        its = 0
        for idx, mv in ((p.fast, op.mv_ll), (p.slow, op.mv_bb)):
            if idx.size:
                xi, si, it, (lmax, lmin) = _cg_res(mv, r[idx], rtol, maxit, lanczos=first)
                x[idx], s[idx] = xi, si
                its += it
                if first and it > 1:
                    ext[0], ext[1] = min(ext[0], lmin), max(ext[1], lmax)
        return x, s, its

    x, s, its = minv(b, max(1e-2 * tol, 1e-6) if noise is None else 1e-4, first=True)
    lmax, lmin = ext[1], ext[0]
    if not math.isfinite(lmin) or lmax <= 0:
        return None
    cond = float(min(lmax / max(lmin, lmax * np.finfo(float).eps), 1 / np.finfo(float).eps))
    if cond > kappa or lmin < floor:
        return None
    if noise is not None:
        sigma = math.sqrt(op.n / 2) / p.w
        tol = max(tol, float(noise) * 0.5 * lmin * sigma / bn)
    e = np.zeros_like(b)
    delta = x
    r_prev = math.inf
    n_coupling = 0
    err = 0.0  # bound on ‖Σ_k (E − E_J) δ_k‖: the computed residual's distance to the true
    for _ in range(50):
        ranks, tiers, step_err = _step_terms(op, delta, 0.25 * (0.75 * tol * bn - err))
        ed = op.coupling(delta, ranks[0], ranks[1], tiers)
        e += ed
        err += step_err
        n_coupling += max(ranks)  # terms of the step (its larger direction)
        r = s - ed  # = p − M x − e, from the CG's residual
        rn = float(np.linalg.norm(r))
        if rn + err <= tol * bn:
            r = b - op.mv_m(x) - e  # the true residual
            rn = float(np.linalg.norm(r))
            if rn + err <= tol * bn:
                break
        if rn > 0.5 * r_prev:
            return None
        r_prev = rn
        delta, s, it = minv(r, min(1e-3, max(0.1 * tol * bn / rn, 1e-15)))
        its += it
        x = x + delta
    return x, its, cond, n_coupling


def compensate_pixels(
    pixel_ticks: Sequence[np.ndarray],
    fset: FrequencySet,
    dead_time_s: float,
    *,
    resolution_s: float | Fraction | str,
    window_ticks: int,
    max_condition: float = 1e4,
    tol: float = 1e-9,
    workers: int = 1,
    progress: Callable[[int, int], object] | None = None,
    refine: bool = True,
    noise: float | None = None,
) -> PixelDeadTime:
    """Dead-time compensated coefficients of every pixel at a lattice set (module docstring).

    Parameters
    ----------
    pixel_ticks : sequence of int64[M_p]
        Each pixel's sorted ticks from its own start, in ``[0, window_ticks)``.
    fset : FrequencySet
        A lattice of one or two fundamentals (:func:`lattice_applicable` is None).
    dead_time_s : float
        Non-paralyzable dead time d (s).
    resolution_s : float, Fraction or str
        Tick Q (s).
    window_ticks : int
        Dwell W in ticks (the same for every pixel).
    max_condition : float
        κ (as :func:`probing.deadtime.compensate`).
    tol : float
        Relative CG residual; also bounds the Taylor and full-window expansion remainders.
    workers : int
        Threads sharing the pixels.
    noise : float, optional
        Stop each pixel's solve once its error is below this fraction of the pixel's shot
        noise, in ℓ2 over the whole vector (:func:`_refine`; ``fluxprobe image`` uses 1e-2)
        rather than at ``tol`` alone; ``tol`` stays the floor.

    Returns
    -------
    PixelDeadTime
    """
    d = float(dead_time_s)
    if not math.isfinite(d) or d < 0:
        raise InputError(f"dead time must be a non-negative number of seconds, got {d!r}")
    why = lattice_applicable(fset, d, tol=tol)
    if why is not None:
        raise InputError(f"lattice dead-time compensation: {why}")
    if noise is not None and not (math.isfinite(float(noise)) and 0 < float(noise) < 1):
        raise InputError(f"noise must be a fraction of the shot noise in (0, 1), got {noise!r}")
    kappa = float(max_condition)
    t0 = time.perf_counter()
    q = exact_resolution(resolution_s)
    plan = _Plan(fset, q, int(window_ticks), d, tol)
    pix = [np.asarray(t, np.int64) for t in pixel_ticks]
    n_pix = len(pix)
    w = plan.w
    dc = np.array([t.size / w for t in pix])
    coef = np.zeros((n_pix, fset.size), np.complex128)
    cond = np.full(n_pix, np.nan)
    mus = np.zeros(n_pix)
    its = np.zeros(n_pix, np.int64)
    ranks = np.zeros(n_pix, np.int64)  # SVD terms applied (refinement), −1: plain CG
    pos = 1 + np.arange(fset.size)  # +f in the ν vector
    done = [0]
    maxit = max(100, 4 * plan.nu.size)

    def solve(i: int) -> None:
        t = pix[i]
        if t.size >= 2:
            op = _Pixel(plan, t)
            floor = op.active / t.size
            got = _refine(op, tol, kappa, floor, maxit, noise) if refine else None
            if got is not None:
                c, it, k, nc = got
                mu = 0.0
                ranks[i] = nc
            else:  # plain CG on G (the cg engine of probing.deadtime.compensate)
                c, it, (lmax, lmin) = _cg(op, op.b, 0.0, tol, maxit)
                k = float(
                    min(lmax / max(lmin, lmax * np.finfo(float).eps), 1 / np.finfo(float).eps)
                )
                mu = _tikhonov_mu(lmax, lmin, k, kappa, floor)
                if mu > 0:
                    c, it2, _ = _cg(op, op.b, mu, tol, maxit)
                    it += it2
                ranks[i] = -1
            if not np.all(np.isfinite(c)):
                raise NumericalError("dead-time compensation produced non-finite coefficients")
            coef[i] = c[pos]
            dc[i] = float(c[0].real)
            cond[i], mus[i], its[i] = k, mu, it
        done[0] += 1
        if progress is not None:
            progress(done[0], n_pix)

    n_workers = max(1, min(int(workers), n_pix))
    if n_workers == 1:
        for i in range(n_pix):
            solve(i)
    else:
        with ThreadPoolExecutor(n_workers) as ex:
            list(ex.map(solve, range(n_pix)))
    info = {
        "method": "lattice-cg",
        "taylor_degree": plan.R,
        "window_terms": plan.Rw,
        "tol": tol,
        "noise": noise,
        "workers": n_workers,
        "coupling_terms": ranks.tolist(),
        "seconds": time.perf_counter() - t0,
    }
    return PixelDeadTime(dc, coef, cond, mus, its, info)
