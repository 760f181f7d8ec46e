"""Fast shared-set discovery from the scan itself (seed E.3, issue 23 item 2).

The seed scans one bright pixel exhaustively (0–10 GHz at 6 Hz steps) and reads the
fundamentals off its lines.  That is slow (≈10⁹ frequencies) and, on short dwells, it can
miss a slow source that the bright pixel barely sees (a fan's blade rate on a laser-lit
pixel).  :func:`discover_set` uses the whole scan instead, in two passes that both run on
uniform frequency grids (one type-1 NUFFT per pixel and pass):

1. **slow band, pooled over pixels** — every pixel's Hann-windowed power spectrum on the
   full dwell ``W`` from DC to ``f_low`` (step ``1/(L·W)``), noise-normalised
   (``|p − E p|²/Σw²``: ~Exp(1) at a line-free frequency of a Poisson stream) and summed
   over the P pixels (incoherent combination: the pixels need no common time origin).  The
   pooled sum is ~Gamma(P, 1) without a line; lines are the local maxima above its
   ``1 − α/K`` quantile.  A blade shadow seen by a few hundred pixels is found even when
   no single pixel shows it.
2. **whole axis, coarse** — the brightest pixels' power spectra from ``f_low`` to
   ``fmax`` on a short leading window ``W_c`` (the longest that keeps the grid at
   ``coarse_bins`` frequencies), pooled the same way.  A pulsed laser's comb stands out at
   every harmonic; each fast fundamental is then refined on the full dwell by the joint
   comb power of those pixels (:func:`probing.imaging.refine.refine_fundamental_joint`).

Fundamentals come from combs (``find_fundamentals``: ≥ ``min_harmonics`` of the first
``2·min_harmonics`` harmonics present) and are accepted lowest first.  **Harmonic rule.**
A candidate ``c`` measured on a window ``W_c`` (frequency resolution ``1/W_c``; the Hann
main lobe is ``±2/W_c``) is a harmonic or a side line of accepted fundamentals, not a new
fundamental, when

    |c − (k·F_a + m·F_b)| ≤ 1/W_c + 4·(k·σ_a + |m|·σ_b),   k ≥ 1, |m| ≤ cross_orders,

``σ`` each fundamental's standard error (the least-squares fit over its comb, or the
refinement's peak width), for every ``k`` whose position is determinate (``4·k·σ_a ≤
F_a/4``: beyond it every frequency is within tolerance of *some* multiple of a slow
fundamental, and a 20 MHz laser is no harmonic of a 108 Hz fan).

Pure: arrays in, arrays out.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from fractions import Fraction
from typing import Any

import numpy as np
import numpy.typing as npt

from fluxprobe.errors import InputError, PlanError

from ..adaptive import find_fundamentals
from ..stream import Stream
from ..tolerance import achievable
from .fset import FrequencySet, expand_lattice
from .refine import SIGMA, _comb_power, _excess, _off_power, refine_fundamental_joint

__all__ = [
    "DiscoveryPlan",
    "discover_set",
    "pooled_spectrum",
    "PooledSpectrum",
    "is_harmonic",
    "gamma_isf",
]

#: frequencies per grid of the coarse whole-axis pass (bounds its time and memory)
COARSE_BINS = 1 << 22
#: oversampling of the grids (bins per 1/W)
OVERSAMPLE = 2


@dataclass(frozen=True)
class PooledSpectrum:
    """Noise-normalised Hann power summed over pixels on ``f_j = j·step``, j = j0 … j0+K−1.

    Attributes
    ----------
    step_hz : float
    j0 : int
    power : float64[K]
        Σ_p |p_p(f) − E p_p(f)|² / Σ_m w_pm² (≈ Gamma(P, 1) without a line).
    per_pixel : float32[P, K] or None
        Each pixel's term (kept when asked, for the comb's pixels).
    n_pixels : int
    window_s : float
    """

    step_hz: float
    j0: int
    power: np.ndarray
    per_pixel: np.ndarray | None
    n_pixels: int
    window_s: float
    oversample: int = OVERSAMPLE

    @property
    def frequencies(self) -> np.ndarray:
        return (self.j0 + np.arange(self.power.size)) * self.step_hz


def _hann_mean(n: float, window_s: float, f: np.ndarray) -> np.ndarray:
    """E Σ w_m e^{−2πi f t_m} of a constant rate n/W, Hann w(t) = sin²(πt/W)."""

    def g(nu: np.ndarray) -> np.ndarray:  # ∫_0^W e^{−2πiνt} dt / W
        x = 2j * np.pi * nu * window_s
        out = np.ones_like(x)
        nz = np.abs(x) > 1e-12
        out[nz] = (1 - np.exp(-x[nz])) / x[nz]
        return out

    return n * (0.5 * g(f) - 0.25 * g(f - 1 / window_s) - 0.25 * g(f + 1 / window_s))


def _weights(
    t: np.ndarray, dwell_ticks: int, oversample: int, shift: int | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per photon: Hann weight ``w``, NUFFT point ``x = 2π·(t mod L·D)/(L·D)`` and the
    weight rotated to mode ``shift`` exactly (integer phase words; None: not rotated)."""
    ld = int(oversample) * int(dwell_ticks)
    tm = t % ld
    w = np.sin(np.pi * (t.astype(np.float64) / dwell_ticks)) ** 2
    if shift is None:
        c = w.astype(np.complex128)
    else:
        r = _mulmod(shift, tm, ld)
        c = w * np.exp(-2j * np.pi * (r.astype(np.float64) / ld))
    return w, (2 * np.pi / ld) * tm.astype(np.float64), c


def _mulmod(a: int, b: np.ndarray, m: int) -> np.ndarray:
    """``(a·b) mod m`` exactly for int64 b in [0, m)."""
    a %= m
    if a == 0:
        return np.zeros_like(b)
    if a * m < 2**62:
        return (a * b) % m
    out = np.zeros_like(b)
    base = b.copy()
    while a:  # double-and-add keeps every product below 2m
        if a & 1:
            out = (out + base) % m
        base = (base * 2) % m
        a >>= 1
    return out


def pooled_spectrum(
    pixel_ticks: Sequence[npt.ArrayLike],
    *,
    dwell_ticks: int,
    resolution_s: float | Fraction | str,
    f_lo_hz: float,
    f_hi_hz: float,
    oversample: int = OVERSAMPLE,
    keep_per_pixel: bool = False,
    eps: float = 1e-4,
    workers: int = 1,
) -> PooledSpectrum:
    """Pooled normalised Hann power of the pixels' leading ``dwell_ticks`` (see module doc).

    Parameters
    ----------
    pixel_ticks : sequence of int64[M_p]
        Ticks from each pixel's start; those ≥ ``dwell_ticks`` are ignored.
    dwell_ticks : int
        Window D (ticks); W = D·Q.
    resolution_s : float or Fraction
        Tick Q (s).
    f_lo_hz, f_hi_hz : float
        Band (Hz); the grid step is ``1/(oversample·W)``.
    eps : float
        finufft tolerance relative to Σw ≈ N/2: 1e-4 is ``1e-4·N`` against the noise
        ``√(3N/8)``, below 1 % of it for N ≤ 10⁶ photons.
    workers : int
        Threads sharing the pixels.

    Returns
    -------
    PooledSpectrum
    """
    q = float(Fraction(resolution_s))
    d = int(dwell_ticks)
    if d < 1:
        raise InputError(f"dwell_ticks must be ≥ 1, got {d}")
    w_s = d * q
    step = 1.0 / (oversample * w_s)
    j0 = max(0, int(math.floor(f_lo_hz / step)))
    k = max(2, int(math.ceil(f_hi_hz / step)) - j0 + 1)
    k += k & 1
    f = (j0 + np.arange(k)) * step
    big = k > 1 << 16
    # the Hann mean of the rate falls as 1/(f·W)³: it is subtracted where above 1e-9·N
    near = f * w_s < 1e3
    sel = [np.asarray(t, np.int64) for t in pixel_ticks]
    sel = [t[: int(np.searchsorted(t, d))] for t in sel]
    sel = [t for t in sel if t.size >= 2]

    import finufft  # deferred: heavy (finufft, a native library)

    # small grids: one thread each (threads spin up slower than they work); big ones: all,
    # with the low upsampling factor (an FFT 1.25·K long instead of 2·K)
    opts = {"upsampfac": 1.25} if big else {"nthreads": 1}
    # finufft's modes are centred, k' ∈ [−n/2, n/2): a band from DC takes n = 2K modes and
    # keeps k' ≥ 0 (no per-photon rotation; the FFT is small); any other band rotates each
    # weight by mode j0 + K/2 and takes n = K (k' = j − j0 − K/2)
    doubled = j0 == 0 and not big
    shift = None if doubled else j0 + k // 2
    n_modes = 2 * k if doubled else k
    sizes = np.array([t.size for t in sel], np.int64)
    if sel and not big:  # the per-photon arithmetic of all pixels at once
        w_all, x_all, c_all = _weights(np.concatenate(sel), d, oversample, shift)
        bounds = np.concatenate([[0], np.cumsum(sizes)])
        parts = [slice(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:])]

    def one(i: int) -> np.ndarray:
        if big:
            w, x, c = _weights(sel[i], d, oversample, shift)
        else:
            w, x, c = w_all[parts[i]], x_all[parts[i]], c_all[parts[i]]
        e = achievable(eps, n_modes, "double", opts.get("upsampfac", 0.0))
        p = finufft.nufft1d1(x, c, n_modes, isign=-1, eps=e, **opts)
        if doubled:
            p = p[k:]
        w2 = float(np.dot(w, w))
        p[near] -= _hann_mean(float(sizes[i]), w_s, f[near])
        pw = p.real**2 + p.imag**2
        pw /= w2
        return pw

    total = np.zeros(k)
    per: list[np.ndarray] | None = [] if keep_per_pixel else None
    if workers > 1 and len(sel) > 1 and not big:
        with ThreadPoolExecutor(workers) as ex:
            results = ex.map(one, range(len(sel)))
            for pw in results:
                total += pw
                if per is not None:
                    per.append(pw.astype(np.float32))
    else:
        for i in range(len(sel)):
            pw = one(i)
            total += pw
            if per is not None:
                per.append(pw.astype(np.float32))
    per_arr = np.array(per) if per is not None else None
    return PooledSpectrum(step, j0, total, per_arr, len(sel), w_s, int(oversample))


def gamma_isf(p: float, shape: int) -> float:
    """x with P(Gamma(shape, 1) > x) = p, for a whole shape ≥ 1 (bisection on the exact
    tail ``e^{−x}·Σ_{i<shape} x^i/i!``, summed in logs)."""
    n = int(shape)
    if n < 1 or not (0 < p < 1):
        raise InputError(f"gamma_isf needs shape ≥ 1 and 0 < p < 1, got {shape}, {p}")
    target = math.log(p)

    def log_tail(x: float) -> float:
        i = np.arange(n)
        terms = i * math.log(x) - x - np.array([math.lgamma(v + 1) for v in i.tolist()])
        m = float(terms.max())
        return m + math.log(float(np.exp(terms - m).sum()))

    lo, hi = 0.0, n + 10.0 * math.sqrt(n) - 2 * target + 10
    while log_tail(hi) > target:
        hi *= 2
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if mid <= 0 or log_tail(mid) > target:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-9 * hi:
            break
    return hi


def _lines(sp: PooledSpectrum, alpha: float, f_min_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """Line frequencies (Hz, parabolic vertex) and pooled powers of the local maxima above
    the Gamma(P, 1) quantile ``1 − α/K`` (K independent bins), none within the Hann
    leakage envelope of a stronger one."""
    y = sp.power
    n_indep = max(y.size / sp.oversample, 1.0)
    thr = gamma_isf(alpha / n_indep, sp.n_pixels)
    f = sp.frequencies
    ok = (y > thr) & (f >= f_min_hz)
    ok[0] = ok[-1] = False
    j = np.flatnonzero(ok[1:-1] & (y[1:-1] >= y[:-2]) & (y[1:-1] >= y[2:])) + 1
    j = j[ok[j]]
    if j.size == 0:
        return np.zeros(0), np.zeros(0)
    # sidelobes: Hann leakage beyond 2/W is < 1e-3 of the line's power; drop maxima within
    # 4/W of a line 300× stronger (their excess is the stronger line's leakage)
    order = j[np.argsort(-y[j], kind="stable")]
    kept: list[int] = []
    reach = 4 * sp.oversample
    for jj in order:
        if any(abs(jj - kk) <= reach and y[kk] > 300 * y[jj] for kk in kept):
            continue
        kept.append(int(jj))
    keep = np.array(sorted(kept))
    y0, y1, y2 = y[keep - 1], y[keep], y[keep + 1]
    den = y0 - 2 * y1 + y2
    delta = np.where(den < 0, 0.5 * (y0 - y2) / np.where(den < 0, den, -1), 0.0)
    return (keep + np.clip(delta, -0.5, 0.5) + sp.j0) * sp.step_hz, y1


def is_harmonic(
    c_hz: float,
    window_s: float,
    accepted: list[tuple[float, float]],
    cross_orders: int = 0,
) -> bool:
    """Whether ``c`` (measured on a window ``window_s``) is a harmonic or side line of the
    accepted ``(F, σ_F)`` (the module docstring's rule and tolerance)."""
    tol0 = 1.0 / window_s
    for fa, sa in accepted:
        for fb, sb in [(0.0, 0.0)] + [(x, s) for x, s in accepted if x != fa]:
            for m in range(-cross_orders, cross_orders + 1) if fb else [0]:
                r = c_hz - m * fb
                k = round(r / fa)
                if k < 1 and not (k == 0 and m != 0):
                    continue
                slack = 4.0 * (k * sa + abs(m) * sb)
                if 4.0 * k * sa > fa / 4:
                    continue  # the k-th harmonic's position is not determinate
                if abs(r - k * fa) <= tol0 + slack:
                    return True
    return False


def _fit_comb(
    lines: np.ndarray, tol: float, min_harmonics: int, f_min: float
) -> list[tuple[float, float, int]]:
    """Fundamentals ``(F, σ_F, k_seen)`` of combs among ``lines`` (least squares over the
    matched harmonics; σ from a line precision of tol/10)."""

    out = []
    for f0, kmax in find_fundamentals(lines, tol, min_harmonics=min_harmonics, min_f0_hz=f_min):
        ks = np.round(lines / f0)
        hit = (ks >= 1) & (ks <= kmax) & (np.abs(lines - ks * f0) < tol)
        s2 = float(np.sum(ks[hit] ** 2)) or 1.0
        out.append((float(f0), (tol / 10) / math.sqrt(s2), int(kmax)))
    return out


@dataclass(frozen=True)
class DiscoveryPlan:
    """How :func:`discover_set` searches a scan (see the module docstring).

    Attributes
    ----------
    fmax_hz : float
        Highest frequency searched (Hz).
    harmonic_max_hz : float or sequence
        Harmonic limit per fundamental: ≥ 1 MHz the first, slower ones the last.
    cross_orders : int
        Orders of the lattice's cross products; also the harmonic rule's.
    min_harmonics : int
        Harmonics a comb needs among its first ``2·min_harmonics``.
    alpha : float
        False-alarm probability of each pass (whole band).
    f_low_hz : float, optional
        Top of the pooled slow band (default ``max(2 kHz, 4/W_c)``, ≤ fmax).
    pool_pixels : int
        At most this many pixels pooled in the slow band (evenly strided, the brightest
        always included).  Each fundamental's ``comb_pixels`` are the (≤ 8) pooled pixels
        whose own comb power is highest (4σ above the noise).
    fast_pixels : int
        Brightest pixels pooled in the coarse pass and in the fast refinement.
    coarse_bins : int
        Grid points of the coarse whole-axis pass (sets its window).
    refine_k_max : int
        Each fast fundamental is refined on the full dwell over the ``fast_pixels``
        (:func:`probing.imaging.refine.refine_fundamental_joint`) up to this comb length;
        0: the coarse estimate (its σ from the least-squares fit).
    workers : int
        Threads sharing the pixels of the slow pass.
    """

    fmax_hz: float
    harmonic_max_hz: float | Sequence[float] = (15e9, 1e5, 1e5)
    cross_orders: int = 2
    min_harmonics: int = 3
    alpha: float = 1e-3
    f_low_hz: float | None = None
    pool_pixels: int = 1024
    fast_pixels: int = 2
    coarse_bins: int = COARSE_BINS
    refine_k_max: int = 1024
    workers: int = 1


class _Discovery:
    """One :func:`discover_set` run: the pixels, the windows of both passes, and what the
    passes accept, reject and record."""

    def __init__(
        self,
        pixel_ticks: Sequence[npt.ArrayLike],
        resolution_s: float | Fraction | str,
        dwell_ticks: int,
        plan: DiscoveryPlan,
        counts: npt.ArrayLike | None,
        pixels: Sequence[int] | None,
    ) -> None:
        self.t_start = time.perf_counter()
        self.plan = plan
        fmax_hz = plan.fmax_hz
        q = self.q = Fraction(resolution_s)
        d = self.d = int(dwell_ticks)
        self.w = float(d * q)
        nyq = float(1 / (2 * q))
        if not (fmax_hz > 0) or not math.isfinite(fmax_hz):
            raise InputError(f"fmax must be positive Hz, got {fmax_hz!r}")
        fmax = self.fmax = min(float(fmax_hz), nyq)
        ticks = self.ticks = [np.asarray(t, np.int64) for t in pixel_ticks]
        n_pix = len(ticks)
        if n_pix == 0:
            raise InputError("discovery needs at least one pixel")
        cnt = np.array([t.size for t in ticks]) if counts is None else np.asarray(counts)
        self.cnt = cnt
        self.ids = list(range(n_pix)) if pixels is None else [int(p) for p in pixels]
        bright = [int(i) for i in np.argsort(-cnt, kind="stable")]
        self.bright = [i for i in bright if cnt[i] >= 2]
        if not self.bright:
            raise PlanError("no pixel holds 2 photons: nothing to discover from")
        # coarse window: the longest keeping the whole-axis grid at coarse_bins
        self.d_c = min(d, max(1, int(plan.coarse_bins / fmax / float(q))))
        self.w_c = float(self.d_c * q)
        # the coarse pass finds combs from 2 of its tolerances 1/W_c up: 4/W_c leaves margin
        f_low_hz = plan.f_low_hz
        self.f_low = min(fmax, f_low_hz if f_low_hz is not None else max(2e3, 4.0 / self.w_c))
        self.seconds: dict[str, float] = {}
        self.record: dict = {"method": "pooled", "window_s": self.w, "alpha": plan.alpha}
        self.accepted: list[tuple[float, float]] = []  # (F, σ)
        self.funds: list[dict] = []
        self.rejected: list[dict] = []

    def slow_pass(self) -> np.ndarray:
        """1. The slow band, pooled over pixels; its combs' fundamentals are accepted.
        Returns the slow lines."""
        plan, ticks, cnt, w, f_low = self.plan, self.ticks, self.cnt, self.w, self.f_low
        t0 = time.perf_counter()
        n_pix = len(ticks)
        if n_pix > plan.pool_pixels:
            stride = np.linspace(0, n_pix - 1, plan.pool_pixels).astype(int)
            pool = sorted(set(stride.tolist()) | set(self.bright[: plan.fast_pixels]))
        else:
            pool = list(range(n_pix))
        pool = [i for i in pool if cnt[i] >= 2]
        slow = pooled_spectrum(
            [ticks[i] for i in pool],
            dwell_ticks=self.d,
            resolution_s=self.q,
            f_lo_hz=0.0,
            f_hi_hz=f_low,
            keep_per_pixel=True,
            workers=plan.workers,
        )
        slow_lines, slow_pow = _lines(slow, plan.alpha, 3.0 / w)
        self.seconds["slow"] = time.perf_counter() - t0
        accepted = self.accepted
        for f0, s0, kseen in sorted(_fit_comb(slow_lines, 1.0 / w, plan.min_harmonics, 3.0 / w)):
            if len(accepted) == 3:
                break
            if is_harmonic(f0, w, accepted, plan.cross_orders):
                self.rejected.append({"frequency_hz": f0, "pass": "slow", "why": "harmonic"})
                continue
            # the pixels that see the comb: per-pixel power at its first harmonics
            kk = np.arange(1, max(2, min(kseen, int(f_low / f0))) + 1)
            jj = np.round(kk * f0 / slow.step_hz).astype(int) - slow.j0
            jj = np.clip(jj, 0, slow.power.size - 1)
            assert slow.per_pixel is not None  # kept: keep_per_pixel=True above
            score = slow.per_pixel[:, jj].sum(axis=1) - jj.size
            top = [pool[i] for i in np.argsort(-score)[:8] if score[i] > 4 * math.sqrt(jj.size)]
            accepted.append((f0, s0))
            self.funds.append(
                {"frequency_hz": f0, "sigma_hz": s0, "harmonics_seen": kseen, "pass": "slow",
                 "comb_pixels": [self.ids[i] for i in top]}
            )  # fmt: skip
        self.record["slow"] = {
            "band_hz": [0.0, f_low],
            "step_hz": slow.step_hz,
            "n_pixels": slow.n_pixels,
            "n_lines": int(slow_lines.size),
            "lines_hz": slow_lines[:64].tolist(),
        }
        return slow_lines

    def coarse_pass(self) -> np.ndarray:
        """2. The whole axis above the slow band, coarse, on the brightest pixels; returns
        its lines."""
        t0 = time.perf_counter()
        fast_ids = self.bright[: self.plan.fast_pixels]
        fmax, f_low = self.fmax, self.f_low
        if fmax > f_low:
            coarse = pooled_spectrum(
                [self.ticks[i] for i in fast_ids],
                dwell_ticks=self.d_c,
                resolution_s=self.q,
                f_lo_hz=f_low,
                f_hi_hz=fmax,
                oversample=1,
            )
            fast_lines, _ = _lines(coarse, self.plan.alpha, f_low)
            self.record["coarse"] = {
                "band_hz": [f_low, fmax],
                "window_s": self.w_c,
                "step_hz": coarse.step_hz,
                "n_bins": int(coarse.power.size),
                "pixels": [self.ids[i] for i in fast_ids],
                "n_lines": int(fast_lines.size),
            }
            del coarse
        else:
            fast_lines = np.zeros(0)
        self.seconds["coarse"] = time.perf_counter() - t0
        return fast_lines

    def fast_fundamentals(self, fast_lines: np.ndarray) -> None:
        """The coarse pass's combs: refined on the full dwell over the brightest pixels,
        and accepted only where the full dwell shows the comb too."""
        plan, q, d, w, w_c = self.plan, self.q, self.d, self.w, self.w_c
        t0 = time.perf_counter()
        fast_ids = self.bright[: plan.fast_pixels]
        accepted, rejected = self.accepted, self.rejected
        streams = None
        fits = _fit_comb(fast_lines, 1.0 / w_c, plan.min_harmonics, self.f_low)
        for f0, s0, kseen in sorted(fits):
            if len(accepted) == 3:
                break
            if is_harmonic(f0, w_c, accepted, plan.cross_orders):
                rejected.append({"frequency_hz": f0, "pass": "coarse", "why": "harmonic"})
                continue
            entry: dict[str, Any] = {"frequency_hz": f0, "sigma_hz": s0, "harmonics_seen": kseen,
                     "pass": "coarse", "comb_pixels": [self.ids[i] for i in fast_ids]}  # fmt: skip
            if streams is None:
                streams = [Stream(self.ticks[i], q, d * q) for i in fast_ids]
            if plan.refine_k_max > 0:
                f1, info = refine_fundamental_joint(
                    streams, f0, max(4 * s0, 0.5 / w), k_max=plan.refine_k_max
                )
                k_used = max(int(info["harmonics"]), 1)
                entry.update(coarse_hz=f0, frequency_hz=f1, refined_harmonics=k_used)
                f0, s0 = f1, 0.25 / (w * k_used)  # a quarter of the comb peak's width
                entry["sigma_hz"] = s0
            # a comb of the coarse window must be one on the full dwell too (where F is
            # known well enough to find it there): its first 8 harmonics SIGMA σ above the
            # floor midway between them, pooled over the fast pixels
            if 8 * s0 <= 0.2501 / w:  # the 8th harmonic within a quarter bin (1σ)
                tk = [s.ticks for s in streams]
                on = _comb_power(tk, f0, 8, q, w, "lattice")
                off = _off_power(tk, f0, 8, q, w, "lattice")
                entry["full_dwell_excess_sigma"] = _excess(on, off)
                if entry["full_dwell_excess_sigma"] < SIGMA:
                    rejected.append({"frequency_hz": f0, "pass": "coarse", "why": "no comb on W"})
                    continue
            accepted.append((f0, s0))
            self.funds.append(entry)
        self.seconds["refine"] = time.perf_counter() - t0

    def frequency_set(self, slow_lines: np.ndarray) -> FrequencySet:
        """The lattice of the accepted fundamentals, the off-lattice slow lines kept as
        extra frequencies (full-resolution estimates)."""
        plan, w, accepted, record = self.plan, self.w, self.accepted, self.record
        extra = [
            float(x) for x in slow_lines
            if not is_harmonic(float(x), w, accepted, plan.cross_orders)
        ] if accepted else slow_lines.tolist()  # fmt: skip
        record.update(fundamentals=self.funds, rejected=self.rejected, seconds=self.seconds)
        record["seconds"]["total"] = time.perf_counter() - self.t_start
        if not accepted:
            if not extra:
                raise PlanError(
                    "discovery found no line in the scan: give --frequencies or --fundamentals"
                )
            return FrequencySet.from_frequencies(extra, {"discovery": record})
        f0 = np.array([f for f, _ in accepted])
        srt = np.argsort(-f0, kind="stable")
        hmax = np.atleast_1d(np.asarray(plan.harmonic_max_hz, np.float64))
        lim = np.where(f0[srt] >= 1e6, hmax[0], hmax[-1]) if hmax.size > 1 else hmax
        return expand_lattice(
            f0[srt],
            harmonic_max_hz=lim,
            cross_orders=plan.cross_orders,
            extra_hz=extra,
            provenance={"discovery": record},
        )


def discover_set(
    pixel_ticks: Sequence[npt.ArrayLike],
    *,
    resolution_s: float | Fraction | str,
    dwell_ticks: int,
    plan: DiscoveryPlan,
    counts: npt.ArrayLike | None = None,
    pixels: Sequence[int] | None = None,
) -> FrequencySet:
    """The shared set found from the scan (module docstring), expanded to the lattice.

    Parameters
    ----------
    pixel_ticks : sequence of int64[M_p]
        Every pixel's ticks from its start, in [0, dwell_ticks).
    resolution_s : float or Fraction
        Tick Q (s).
    dwell_ticks : int
        Dwell D (ticks), the same for every pixel.
    plan : DiscoveryPlan
        ``fmax_hz`` and the knobs of both passes, e.g. ``DiscoveryPlan(fmax_hz=1e9)``.
    counts : int64[P], optional
        Photons per pixel (default: the ticks' sizes); the brightest run the coarse pass.
    pixels : sequence of int, optional
        Scan indices of ``pixel_ticks`` (recorded; default 0 … P−1).

    Returns
    -------
    FrequencySet
        Provenance ``"discovery"``: the method, both passes' grids, windows, pixels, lines,
        thresholds, seconds, the fundamentals with σ and comb pixels, the candidates
        rejected as harmonics.
    """
    run = _Discovery(pixel_ticks, resolution_s, dwell_ticks, plan, counts, pixels)
    slow_lines = run.slow_pass()
    run.fast_fundamentals(run.coarse_pass())
    return run.frequency_set(slow_lines)
