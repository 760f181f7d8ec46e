"""The window's lobe model of lines: Gram solves and the Levenberg–Marquardt lobe fit.

Lines ``C_j`` at frequencies ``g_j`` give probing coefficients
``r_f = Σ_j C_j K((f−g_j)W) + conj(C_j) K((f+g_j)W)`` (:mod:`probing.kernel`); this module
solves that system for ``C`` at given frequencies (:func:`solve_gram`, with the χ²₂
significance of each line) and fits frequencies and coefficients to grid samples
(``_lm_fit``).  Used by :mod:`probing.components` (steps 2, 4 and 5 of its docstring).
"""

from __future__ import annotations

import numpy as np

from .kernel import window_kernel, window_kernel_d1

__all__ = ["gram_condition", "solve_gram"]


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


def _model(
    d: np.ndarray, s: float, delta: np.ndarray, c: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    a = window_kernel(d[:, None] - delta[None, :])
    b = window_kernel(s + d[:, None] + delta[None, :])
    return a, b, a @ c + b @ np.conj(c)


def _linear_coeffs(d: np.ndarray, s: float, delta: np.ndarray, r: np.ndarray) -> np.ndarray:
    a = window_kernel(d[:, None] - delta[None, :])
    b = window_kernel(s + d[:, None] + delta[None, :])
    m = _real_system(a, b)
    theta, *_ = np.linalg.lstsq(m, np.concatenate([r.real, r.imag]), rcond=1e-10)
    n = delta.size
    return theta[:n] + 1j * theta[n:]


def _lm_fit(
    d: np.ndarray, s: float, r: np.ndarray, delta: np.ndarray, iters: int = 40
) -> tuple[np.ndarray, np.ndarray]:
    """Levenberg–Marquardt fit of line positions (bins) and coefficients to grid samples."""
    n = delta.size
    c = _linear_coeffs(d, s, delta, r)
    lo, hi = d.min() - 1.0, d.max() + 1.0

    def cost(dl: np.ndarray, cc: np.ndarray) -> tuple[float, tuple[np.ndarray, ...]]:
        mod = _model(d, s, dl, cc)
        return float(np.sum(np.abs(r - mod[2]) ** 2)), mod

    cur, mod = cost(delta, c)
    lam = 1e-3
    for _ in range(iters):
        a, b, m = mod  # the model at the current point (computed with its cost)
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
            new, new_mod = cost(nd, nc)
            if new < cur:
                rel = (cur - new) / max(cur, 1e-300)
                delta, c, cur, mod = nd, nc, new, new_mod
                lam = max(lam / 3, 1e-9)
                improved = True
                break
            lam *= 4
        if not improved or rel < 1e-9:
            break
    return delta, c


def _parabolic(y_m: float, y_0: float, y_p: float) -> float:
    den = y_m - 2 * y_0 + y_p
    if den >= 0:
        return 0.0
    return float(np.clip(0.5 * (y_m - y_p) / den, -0.5, 0.5))


def gram_condition(freqs_w: np.ndarray, offset_w: float) -> float:
    """Condition number of the window Gram system of lines at ``freqs_w`` (bins relative
    to a reference, mirrors at ``offset_w + freqs_w``; see :func:`solve_gram`)."""
    fw = np.asarray(freqs_w, dtype=np.float64)
    a = window_kernel(fw[:, None] - fw[None, :])
    b = window_kernel(offset_w + fw[:, None] + fw[None, :])
    return float(np.linalg.cond(_real_system(a, b)))
