"""From CFAR detections to unbiased flux components — where fluxprobe departs from the seed.

The seed's FLUXREC sums ``A_f cos(2πft + φ_f)`` over *every* grid frequency that passes
CFAR.  With ``Δf = 0.6/W`` each true line ``a·cos(2πgt+φ)`` is hit by several grid points of
its sinc lobe: the coefficient at ``f`` is ``C·K((f−g)W)``, ``K(x) = e^{−iπx} sinc(x)``, so the
sum of the detected terms behaves like ``a·Σ_k K(0.6k + δ)`` — a Riemann sum of ∫K = 1 with
spacing 0.6, i.e. ≈ 1/0.6 ≈ 1.67·a at the window centre, and the strong lobes' sidelobes
(|K| ≈ 0.22, 0.13, 0.09, …) are detections too.  Keeping only the best grid point instead
misplaces the frequency by up to 0.3/W, a phase drift of up to ±0.3 cycles across the window
that grows without bound outside it.

What we do, per band:

1. **Clusters.** Detected grid points are grouped into clusters separated by more than
   ``max_gap`` grid steps; the lobes of lines in different clusters do not interact
   (|K| < 1/(π·gap) between them).
2. **Greedy fit (matching pursuit with continuous frequencies).** In each cluster, the grid
   coefficient with the largest residual power seeds a new line (its frequency from a
   parabolic fit to the residual's magnitude); all lines of the cluster are then fitted
   jointly to the cluster's grid coefficients by Levenberg–Marquardt on the exact lobe model
   ``r_f = Σ_j C_j K((f−g_j)W) + conj(C_j) K((f+g_j)W)`` (the mirror term matters next to
   DC).  The loop stops when no detected grid point's residual passes the band's CFAR
   threshold.  Sidelobes are thereby explained by their main lobe instead of becoming lines,
   and close pairs (≳ 1/W apart) are resolved rather than merged.
3. **Unbiased coefficients.** At the fitted frequencies the stream is probed again, exactly,
   and the leakage between the lines of a cluster (and their mirrors) is removed by solving
   the window Gram system ``p(g_i) = Σ_j C_j K((g_i−g_j)W) + conj(C_j)K((g_i+g_j)W)`` — the
   no-dead-time case of the seed's Eq. 85.  For an isolated line this *is* probing at the
   line's frequency, i.e. what an oracle would measure; ``E[C] = (a/2)e^{iφ}`` is unbiased.
4. **Significance.** The covariance of ``C`` follows from Proposition 4
   (``Cov(p_f, p_g) = (N/W²)K((f−g)W)``, see :mod:`probing.kernel`), so each line's estimate
   has a χ²₂ energy; lines whose compensated energy falls below the CFAR threshold are
   dropped and the system re-solved.  The Gram system's condition number is reported;
   lines closer than ``min_separation``/W are not split.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .cfar import energy_threshold
from .direct import probe_words
from .kernel import window_kernel, window_kernel_d1
from .nufft import BandScan
from .phase import cycles_words

__all__ = ["Component", "BandComponents", "extract_components", "naive_components", "solve_gram"]


@dataclass(frozen=True)
class Component:
    """One flux line ``2|C|·cos(2πft + arg C)``."""

    frequency: float
    coefficient: complex
    energy: float

    @property
    def amplitude(self) -> float:
        return 2.0 * abs(self.coefficient)

    @property
    def phase(self) -> float:
        return math.atan2(self.coefficient.imag, self.coefficient.real)


@dataclass
class BandComponents:
    components: list[Component]
    n_clusters: int
    max_condition: float
    n_dropped: int


# ---------------------------------------------------------------------------- linear algebra
def _real_system(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Real 2n×2n matrix of r = A·C + B·conj(C) acting on [Re C; Im C]."""
    s, d = a + b, a - b
    top = np.hstack([s.real, -d.imag])
    bot = np.hstack([s.imag, d.real])
    return np.vstack([top, bot])


def solve_gram(
    freqs_w: np.ndarray, r: np.ndarray, offset_w: float, noise_var: float
) -> tuple[np.ndarray, np.ndarray, float]:
    """Solve the window Gram system for the coefficients of lines at given frequencies.

    Parameters
    ----------
    freqs_w : float64[n]
        Line frequencies in bins relative to a reference, ``(g − f_ref)·W``.
    r : complex128[n]
        Exact probing coefficients at those frequencies (DC lobe removed).
    offset_w : float
        ``2·f_ref·W``, so that ``(g_i + g_j)W = offset_w + freqs_w[i] + freqs_w[j]``.
    noise_var : float
        ``N/W²``, the variance of a probing coefficient under a flat flux.

    Returns
    -------
    C : complex128[n]
    energy : float64[n]
        χ²₂ significance ``θ_jᵀ Cov_j⁻¹ θ_j`` of each line.
    cond : float
        Condition number of the system.
    """
    fw = np.asarray(freqs_w, dtype=np.float64)
    a = window_kernel(fw[:, None] - fw[None, :])
    b = window_kernel(offset_w + fw[:, None] + fw[None, :])
    m = _real_system(a, b)
    cond = float(np.linalg.cond(m))
    rhs = np.concatenate([r.real, r.imag])
    theta, *_ = np.linalg.lstsq(m, rhs, rcond=1e-12)
    n = fw.size
    c = theta[:n] + 1j * theta[n:]
    # covariance of [x; y] = [Re r; Im r] (Proposition 4, flat-flux approximation)
    gam, cp = noise_var * a, noise_var * b
    sxx = 0.5 * (gam + cp).real
    syy = 0.5 * (gam - cp).real
    syx = 0.5 * (gam + cp).imag
    sxy = 0.5 * (cp - gam).imag
    sig = np.block([[sxx, sxy], [syx, syy]])
    minv = np.linalg.pinv(m, rcond=1e-12)
    cov = minv @ sig @ minv.T
    energy = np.empty(n)
    for j in range(n):
        cj = cov[np.ix_([j, j + n], [j, j + n])]
        tj = np.array([theta[j], theta[j + n]])
        try:
            energy[j] = float(tj @ np.linalg.solve(cj, tj))
        except np.linalg.LinAlgError:
            energy[j] = 0.0
    return c, energy, cond


def _model(d, s, delta, c):
    a = window_kernel(d[:, None] - delta[None, :])
    b = window_kernel(s + d[:, None] + delta[None, :])
    return a, b, a @ c + b @ np.conj(c)


def _linear_coeffs(d, s, delta, r):
    a = window_kernel(d[:, None] - delta[None, :])
    b = window_kernel(s + d[:, None] + delta[None, :])
    m = _real_system(a, b)
    theta, *_ = np.linalg.lstsq(m, np.concatenate([r.real, r.imag]), rcond=1e-10)
    n = delta.size
    return theta[:n] + 1j * theta[n:]


def _lm_fit(d, s, r, delta, iters=40):
    """Levenberg–Marquardt fit of line positions (bins) and coefficients to grid samples."""
    n = delta.size
    c = _linear_coeffs(d, s, delta, r)
    lo, hi = d.min() - 1.0, d.max() + 1.0

    def cost(dl, cc):
        return float(np.sum(np.abs(r - _model(d, s, dl, cc)[2]) ** 2))

    cur = cost(delta, c)
    lam = 1e-3
    for _ in range(iters):
        a, b, m = _model(d, s, delta, c)
        res = r - m
        ka = window_kernel_d1(d[:, None] - delta[None, :])
        kb = window_kernel_d1(s + d[:, None] + delta[None, :])
        jd = -ka * c[None, :] + kb * np.conj(c)[None, :]
        ju = a + b
        jv = 1j * (a - b)
        jc = np.hstack([jd, ju, jv])
        jr = np.vstack([jc.real, jc.imag])
        rr = np.concatenate([res.real, res.imag])
        jtj = jr.T @ jr
        g = jr.T @ rr
        improved = False
        for _ in range(8):
            try:
                step = np.linalg.solve(jtj + lam * np.diag(np.diag(jtj) + 1e-30), g)
            except np.linalg.LinAlgError:
                lam *= 10
                continue
            nd = np.clip(delta + step[:n], lo, hi)
            nc = c + step[n : 2 * n] + 1j * step[2 * n :]
            new = cost(nd, nc)
            if new < cur:
                rel = (cur - new) / max(cur, 1e-300)
                delta, c, cur = nd, nc, new
                lam = max(lam / 3, 1e-9)
                improved = True
                break
            lam *= 4
        if not improved or rel < 1e-12:
            break
    return delta, c


def _parabolic(y_m, y_0, y_p):
    den = y_m - 2 * y_0 + y_p
    if den >= 0:
        return 0.0
    return float(np.clip(0.5 * (y_m - y_p) / den, -0.5, 0.5))


def _fit_cluster(d, s, r, det, thr_power, step_w, max_lines, min_sep):
    """Greedy + joint fit in one cluster. Returns line positions (bins) of the cluster."""
    delta = np.zeros(0)
    c = np.zeros(0, complex)
    res = r.copy()
    for _ in range(max_lines):
        pw = np.abs(res) ** 2
        pw_det = np.where(det, pw, -1.0)
        j = int(np.argmax(pw_det))
        if pw_det[j] < thr_power:
            break
        mag = np.abs(res)
        off = 0.0
        if (
            0 < j < d.size - 1
            and abs(d[j + 1] - d[j] - step_w) < 1e-6 * step_w + 1e-12
            and abs(d[j] - d[j - 1] - step_w) < 1e-6 * step_w + 1e-12
        ):
            off = _parabolic(mag[j - 1], mag[j], mag[j + 1])
        new = d[j] + off * step_w
        if delta.size and np.min(np.abs(delta - new)) < min_sep:
            break
        delta = np.append(delta, new)
        delta, c = _lm_fit(d, s, r, delta)
        res = r - _model(d, s, delta, c)[2]
    return delta


def extract_components(
    scan: BandScan,
    *,
    merge_bins: float = 8.0,
    joint_bins: float = 64.0,
    max_lines_per_cluster: int = 24,
    min_separation: float = 0.35,
    max_condition: float = 1e8,
    reprobe=None,
) -> BandComponents:
    """Turn a band's detections into unbiased components (see the module docstring).

    Parameters
    ----------
    scan : BandScan
    merge_bins : float
        Detections closer than this (in units of 1/W) belong to one cluster and are fitted
        jointly; farther ones are fitted apart.
    joint_bins : float
        Lines closer than this (1/W) share one Gram solve, so that their mutual leakage
        (|K| ≤ 1/(π·distance)) is removed even across clusters.
    max_lines_per_cluster : int
        Bound on the greedy loop in one cluster.
    min_separation : float
        Lines closer than this (in units of 1/W) are not split.
    max_condition : float
        Gram systems worse than this drop their weakest line.
    reprobe : callable(float64[n]) -> complex128[n], optional
        Computes ``p_f`` at the fitted frequencies (DC lobe not removed); default the exact
        direct sum.  The comb prober passes its interpolant (:mod:`probing.comb`), which
        agrees with the direct sum to ≲ 10⁻⁹ of the noise level (tested) at a fraction of
        the cost.
    """
    band = scan.band
    win = band.window
    n, w = win.n, win.exposure_s
    w_exact = win.exposure_ticks * win.resolution
    noise_var = band.noise_scale * n / w**2
    thr_power = band.threshold_power
    thr_e = energy_threshold(band.alpha)
    start_w = float(band.start_hz * w_exact)
    step_w = float(band.step_hz * w_exact)
    idx, coef, det = scan.index, scan.coeff, scan.detected
    if not det.any():
        return BandComponents([], 0, 1.0, 0)
    di = idx[det]
    max_gap = max(1, int(merge_bins / step_w))
    brk = np.flatnonzero(np.diff(di) > max_gap)
    c_lo = di[np.r_[0, brk + 1]]
    c_hi = di[np.r_[brk, di.size - 1]]
    # each cluster's data: the kept points from its first to its last detection ± margin
    # (the scan keeps ``margin`` ≤ max_gap/2 neighbours, so clusters share no data point)
    kept_lo = np.searchsorted(idx, c_lo - max_gap // 2, side="left")
    kept_hi = np.searchsorted(idx, c_hi + max_gap // 2, side="right")
    x_lines = []  # absolute positions of lines in bins (f·W), float64
    for a, b in zip(kept_lo.tolist(), kept_hi.tolist()):
        k = idx[a:b]
        k_ref = int(k[np.argmax(np.abs(coef[a:b]) * det[a:b])])
        d = (k - k_ref) * step_w
        s = 2.0 * (start_w + k_ref * step_w)
        pos = _fit_cluster(
            d, s, coef[a:b], det[a:b], thr_power, step_w, max_lines_per_cluster, min_separation
        )
        x_lines.extend((k_ref, float(p)) for p in pos)
    if not x_lines:
        return BandComponents([], len(c_lo), 1.0, 0)
    x_lines.sort(key=lambda kp: kp[0] * step_w + kp[1])
    k_refs = np.array([kp[0] for kp in x_lines], dtype=np.int64)
    offs = np.array([kp[1] for kp in x_lines])
    f_all = (band.frequency(k_refs) + offs / w).astype(np.float64)
    x_all = start_w + k_refs * step_w + offs  # f·W in bins (float64 is exact enough here)
    # exact re-probing at the fitted frequencies, DC lobe removed
    if reprobe is None:
        hi, lo = cycles_words(f_all, win.resolution)
        p_raw = probe_words(win.ticks, hi, lo, w)
    else:
        p_raw = np.asarray(reprobe(f_all), dtype=np.complex128)
    p_all = p_raw - (n / w) * window_kernel(x_all)
    # joint Gram solves over groups of lines within joint_bins of each other
    gbrk = np.flatnonzero(np.diff(x_all) > joint_bins)
    g_lo = np.r_[0, gbrk + 1]
    g_hi = np.r_[gbrk + 1, x_all.size]
    comps: list[Component] = []
    worst = 1.0
    dropped = 0
    for a, b in zip(g_lo.tolist(), g_hi.tolist()):
        ref = x_all[a]
        pos = x_all[a:b] - ref
        s = 2.0 * ref
        p = p_all[a:b]
        keep = np.ones(b - a, bool)
        while keep.any():
            kidx = np.flatnonzero(keep)
            cc, e, cond = solve_gram(pos[keep], p[keep], s, noise_var)
            if cond > max_condition and kidx.size > 1:
                keep[kidx[np.argmin(e)]] = False
                dropped += 1
                continue
            weak = e < thr_e
            if weak.any():
                keep[kidx[weak]] = False
                dropped += int(weak.sum())
                continue
            worst = max(worst, cond)
            for jj, j in enumerate(kidx):
                comps.append(Component(float(f_all[a + j]), complex(cc[jj]), float(e[jj])))
            break
    comps = [c for c in comps if band.owns(c.frequency)]
    return BandComponents(comps, len(c_lo), worst, dropped)


def naive_components(scan: BandScan, *, dc: float):
    """The seed's FLUXREC as written: one component per detected grid frequency.

    Kept as a baseline (it overstates amplitudes by ≈1/0.6 where 0.6/W oversamples lobes,
    and turns sidelobes into components); see the module docstring.
    """
    from .flux import FluxFunction

    band = scan.band
    k = scan.index[scan.detected]
    p = scan.coeff[scan.detected]
    return FluxFunction(dc, band.frequency(k), 2.0 * np.abs(p), np.angle(p))
