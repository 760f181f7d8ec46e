"""The low band (a band from DC: blinking, drift) as it is shown (:mod:`probing.display`)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from ..kernel import window_kernel
from .kernels import kernel_weights
from .noise import above_noise, window_grid

__all__ = ["LowGroup", "continuum_extent", "low_band_kde", "show_low_band"]


def continuum_extent(m: npt.ArrayLike, alpha: float) -> int:
    """The continuum's extent K (grid points): the largest kept m whose octave
    ``[m/2, m]`` holds at least ``max(3, 4·(expected false alarms))`` kept coefficients
    (beyond its extent only false alarms pass CFAR, ≈ α per grid point); with no dense
    octave 0 (scattered coefficients, no continuum to complete)."""
    ms = np.sort(np.asarray(m, dtype=np.int64))
    if ms.size == 0:
        return 0
    lo = np.searchsorted(ms, ms / 2.0, side="left")
    count = np.arange(1, ms.size + 1) - lo
    need = np.maximum(3.0, 4.0 * alpha * (ms / 2.0) / 0.6)
    dense = np.flatnonzero(count >= need)
    return int(ms[dense[-1]]) if dense.size else 0


def low_band_kde(
    ticks: npt.ArrayLike, exposure_ticks: int, w: float, degree: int, *, oversample: int = 8
) -> np.ndarray:
    """The photons' Fourier coefficients ``b_m``, m = 1…degree, on the window's grid m/W.

    The photons are binned to L bin centres (L a power of two ≥ oversample·(degree+1)): a
    non-negative measure too, each photon moved by ≤ W/(2L), so the Fejér series of the
    ``b_m`` is ≥ 0 exactly.  Returns complex128[degree] (photons/s, phase at tick 0).
    """
    n_bins = 1 << max(12, math.ceil(math.log2(oversample * (degree + 1))))
    u = np.asarray(ticks, dtype=np.float64) / float(exposure_ticks)
    bins = np.minimum((u * n_bins).astype(np.int64), n_bins - 1)
    h = np.bincount(bins, minlength=n_bins).astype(np.float64)
    m = np.arange(1, degree + 1)
    return np.fft.fft(h)[1 : degree + 1] * np.exp(-1j * np.pi * m / n_bins) / w


@dataclass
class LowGroup:
    """The components of the low bands of one window, and how to complete them.

    ``idx``: component indices; ``w``: the window (s); ``w_exact``: W for f·W (grid
    numbers); ``alpha``: CFAR α; ``kde``: ``degree -> complex128[degree]`` (the photons'
    coefficients, :func:`low_band_kde`) or None (no photons: no completion); ``var``: a
    coefficient's variance on that window; ``fmax_hz``: the band's highest frequency
    (inf: unknown)."""

    idx: np.ndarray
    w: float
    w_exact: float
    alpha: float
    var: float
    kde: Callable[[int], np.ndarray] | None = None
    fmax_hz: float = math.inf

    def holds_whole(self, max_terms: int) -> bool:
        """Whether the band's pure Fejér series can reach its FMAX (photons at hand and
        FMAX·W ≤ max_terms): then it is judged as one band, its own lines never grouped
        into combs (a 0–1 kHz band over 4 s: 4 000 terms; the NLOS 0–5 MHz band over
        12 ms, 60 000, is not)."""
        return self.kde is not None and self.fmax_hz * self.w_exact <= max_terms


def _grid_size(degree: int) -> int:
    """Points of the checks' grid over a window: 16 per W/degree (a power of two)."""
    return 1 << max(10, math.ceil(math.log2(16 * (int(degree) + 1))))


def _remove_lobes(b: np.ndarray, mm: np.ndarray, x: npt.ArrayLike, z: npt.ArrayLike) -> np.ndarray:
    """``b`` less the window lobes ``z·K(m − x) + z̄·K(m + x)`` of lines at grid x."""
    out = b.copy()
    for xi, zi in zip(np.asarray(x).tolist(), np.asarray(z).tolist()):
        out -= zi * window_kernel(mm - xi) + np.conj(zi) * window_kernel(mm + xi)
    return out


def _within_lines_noise(y: npt.ArrayLike, w: np.ndarray, v: npt.ArrayLike) -> bool:
    """Whether a series with lines added stays above −(the added lines' own white sd):
    the series is ≥ 0 where it is the photons' (by construction), so a dip beyond the
    lines' noise is their model (a constant amplitude where the flux is ~0), not noise."""
    return bool(np.all(np.asarray(y) >= -math.sqrt(float(np.sum(2.0 * w * w * v)))))


def show_low_band(
    g: LowGroup,
    *,
    dc: float,
    freqs: np.ndarray,
    coeffs: np.ndarray,
    variances: np.ndarray,
    lines: np.ndarray,
    weights: np.ndarray,
    tapered: np.ndarray,
    comp_role: np.ndarray,
    dc_variance: float,
    max_terms: int,
    modulated: bool,
) -> tuple[dict[str, Any] | None, list[tuple[np.ndarray, ...]]]:
    """How one low band is shown: the sharpest of these that is physically possible, the
    lone lines of the whole result (fitted lines no comb kernel shows) included in every
    check:

    1. **as fitted** (a sparse scene keeps its coefficients), where it stays above
       −(its pointwise noise sd) (:func:`above_noise`, floored :func:`pointwise_sd`); in
       a band held whole (:meth:`LowGroup.holds_whole`, its own lines never in combs)
       whose continuum is scattered (extent 0), a dip goes straight to 3, built to the
       own lines' extent;
    2. **series + lines**: the continuum replaced by the Fejér series of every coefficient
       ``m/W``, ``1 ≤ m ≤ K`` (:func:`low_band_kde`, K :func:`continuum_extent`), the lone
       lines' lobes removed from it and the lines added as fitted, where it stays above
       −(the added lines' own white sd) (:func:`_within_lines_noise`);
    3. **lines in the kernel**: the pure Fejér series of the photons' coefficients — a
       kernel estimate of a non-negative measure, ≥ 0 by construction — of degree
       ``D = min(max_terms, 2K, 2·(the highest lone line within 2K))`` (at least K), so
       the lines it holds keep half their amplitude or more; the lone lines it cannot
       hold (beyond ``D + 256`` grid points) added as fitted where that stays above
       −(their white sd), else
    4. **lines times the envelope**: those lines shown as ``E(t)·(1 + L(t)/dc)``, E the
       series (≥ 0) and L their sum, scaled so that ``Σ|a| ≤ dc`` (``1 + L/dc ≥ 0``): ≥ 0
       by construction, the lines' amplitudes kept on average, the mean E's (the lines lie
       beyond the series, so E·L has no term near 0);
    5. **lines times the combs**: a scattered continuum (extent 0) in a band not held
       whole, whose lone lines and continuum as fitted dip below their noise (no series
       reaches them: the NLOS band, 0–5 MHz over 12 ms): ``rec["lines"]`` says so and
       :func:`probing.display.build._lines_times_combs` shows them as
       ``E(t)·(1 + s·L(t)/dc)``, E = dc + the combs as shown.

    Mutates ``weights`` (and ``comp_role`` for a band that is the envelope of modulated
    combs: its lines, or in step 3 the far lines, are the envelope's terms too, multiplied
    by the combs' pulse shape; step 4 is not taken there).  Returns ``(record, extras)``,
    extras a list of ``(freqs, weighted coeffs, weighted variances, roles)``; record None
    when the band has no continuum and, held whole, its own lines as fitted are physically
    possible (nothing to show otherwise than as fitted).
    """
    f = np.asarray(freqs, np.float64)
    c = np.asarray(coeffs, np.complex128)
    var = np.asarray(variances, np.float64)
    gi = np.asarray(g.idx, np.int64)
    cont = gi[~lines[gi]]
    wx = g.w_exact
    # the band's own components that the series could hold (no comb's kernel shows them),
    # where it can hold the whole band
    own = gi[(weights[gi] > 0) & ~tapered[gi] & (f[gi] * wx <= max_terms)]
    if not g.holds_whole(max_terms):
        own = own[:0]
    if cont.size == 0 and (own.size == 0 or g.kde is None or modulated):
        return None, []
    k_ext = continuum_extent(np.rint(f[cont] * wx).astype(np.int64), g.alpha)
    rec = {
        "kind": "low_band",
        "window": g.w,
        "n_continuum": int(cont.size),
        "extent_hz": k_ext / wx,
    }
    if k_ext > max_terms:  # the series' resolution W/K is bounded by the term budget
        rec["reduced_from_degree"] = int(k_ext)
        k_ext = max_terms
    lone = np.flatnonzero(lines & (weights > 0) & ~tapered)
    role = np.int8(1 if modulated else 0)

    def white_of(idx: np.ndarray, wk: np.ndarray | None = None) -> float:
        v = dc_variance + float(np.sum(2.0 * weights[idx] ** 2 * var[idx]))
        return v if wk is None else v + float(np.sum(2.0 * wk * wk * g.var))

    def ratio(y: float) -> float:
        return float(y) / dc if dc > 0 else 0.0

    # the components' extent: where the continuum is scattered (false alarms, k_ext = 0)
    # they can still sum below zero (a gated tone's sidebands), and the pure series
    # (step 3) of that extent holds them
    from_lines = False  # no continuum to complete: straight to the pure series (3)
    k_lines = int(math.ceil(float((f[own] * wx).max()))) if own.size else 0
    # a scattered continuum (k_ext = 0) in a band not held whole: its lone lines are still
    # checked as fitted, to their own extent (the NLOS band: 155 lines to 5 MHz)
    k_lone = 0
    if k_ext < 1 and k_lines < 1 and cont.size and lone.size:
        k_lone = int(math.ceil(float((f[lone] * wx).max())))
    dipped = False  # as fitted, below its noise
    if not modulated and max(k_ext, k_lines, k_lone) >= 1:
        # 1. as fitted: the band's components and the lone lines, as they are
        mine = np.union1d(gi[weights[gi] > 0], lone)
        n_fit = _grid_size(max(k_ext, k_lines, k_lone))
        y = window_grid(dc, (), f[mine] * wx, weights[mine] * c[mine], n=n_fit)
        rec["min_fitted_over_dc"] = ratio(y.min())
        if above_noise(y, dc, white_of(mine)):
            if cont.size == 0:
                return None, []
            k_ext = 0
            rec["min_over_dc"] = rec["min_fitted_over_dc"]
        else:
            dipped = True
        if dipped and k_ext < 1 and k_lines >= 1 and g.kde is not None:
            k_ext = min(k_lines, max_terms)
            rec["extent_from_lines_hz"] = k_ext / wx
            from_lines = True
    if cont.size == 0 and not from_lines:
        return None, []
    if g.kde is None or k_ext < 1:
        rec.update(kernel="as fitted (Fejér to the band's FMAX)", completed=0)
        if k_lone and dipped:
            # no series can hold the lone lines (5.): they are shown times the combs
            # (:func:`probing.display.build._lines_times_combs`)
            rec["lines"] = "times the combs"
        return rec, []

    # 2. the series, the lone lines' lobes removed from it and the lines added
    extras: list[tuple[np.ndarray, ...]] = []
    if not from_lines:
        mm = np.arange(1, k_ext + 1)
        b_all = np.asarray(g.kde(k_ext), np.complex128)
        near = np.flatnonzero(lines & (f * wx <= k_ext + 256))
        b = _remove_lobes(b_all, mm, f[near] * wx, c[near])
        wk = kernel_weights(mm, k_ext, "fejer")
        y = window_grid(dc, wk * b, f[lone] * wx, weights[lone] * c[lone], n=_grid_size(k_ext))
        if _within_lines_noise(y, weights[lone], var[lone]):
            weights[cont] = 0.0
            ok = wk > 0
            extras.append((mm[ok] / wx, (wk * b)[ok], wk[ok] ** 2 * g.var, np.full(ok.sum(), role)))
            if modulated:  # the envelope of the modulated combs: dc + this series + its lines
                comp_role[gi[(weights[gi] > 0) & lines[gi]]] = 1
            rec.update(
                kernel="fejer",
                degree=int(k_ext),
                completed=int(k_ext),
                lines="added",
                lines_in_kernel=0,
                min_over_dc=ratio(y.min()),
                noise_sd=math.sqrt(white_of(np.zeros(0, np.int64), wk)),
            )
            return rec, extras

    # 3. the lone lines within reach in the kernel: the pure series of the photons
    m_lone = f[lone] * wx
    inband = lone[m_lone <= 2 * k_ext]
    deg = k_ext
    if inband.size:
        top = float((f[inband] * wx).max())
        deg = int(min(max_terms, max(k_ext, min(2 * k_ext, math.ceil(2.0 * top)))))
    # the band's own lines are held too, however far beyond 2K (a gated tone: its
    # sidebands added to, or multiplied by, a series that holds the gate distort it)
    own_lines = own[lines[own]]
    if own_lines.size:
        deg = int(min(max_terms, max(deg, math.ceil(2.0 * float((f[own_lines] * wx).max())))))
    mm = np.arange(1, deg + 1)
    if deg != k_ext or from_lines:
        b_all = np.asarray(g.kde(deg), np.complex128)
    reach = lines & (f * wx <= deg + 256)
    held = np.flatnonzero(reach & np.isin(np.arange(f.size), lone))
    other = np.flatnonzero(reach & ~np.isin(np.arange(f.size), lone))  # shown by a comb
    b = _remove_lobes(b_all, mm, f[other] * wx, c[other])
    weights[cont] = 0.0
    weights[held] = 0.0
    far = np.setdiff1d(lone, held)
    wk = kernel_weights(mm, deg, "fejer")
    n_grid = _grid_size(deg)
    env = window_grid(dc, wk * b, n=n_grid)
    lsum = window_grid(0.0, (), f[far] * wx, weights[far] * c[far], n=n_grid)
    y = env + lsum
    ok = wk > 0
    series = (mm[ok] / wx, (wk * b)[ok], wk[ok] ** 2 * g.var)
    rec.update(
        kernel="fejer",
        degree=int(deg),
        completed=int(deg),
        lines_in_kernel=int(held.size),
        noise_sd=math.sqrt(white_of(np.zeros(0, np.int64), wk)),
    )
    if modulated or far.size == 0 or _within_lines_noise(y, weights[far], var[far]):
        extras.append((*series, np.full(ok.sum(), role)))
        if modulated:  # the far lines are the envelope's too: the pulse shape multiplies them
            comp_role[far] = 1
        rec.update(lines="in the kernel", min_over_dc=ratio(y.min()))
        return rec, extras
    # 4. the far lines times the envelope
    amp = float(np.sum(2.0 * np.abs(weights[far] * c[far])))
    scale = min(1.0, dc / amp) if amp > 0 else 1.0
    wf = weights[far] * scale
    extras.append((*series, np.ones(ok.sum(), np.int8)))
    extras.append((f[far], wf * c[far], wf**2 * var[far], np.full(far.size, 2, np.int8)))
    weights[far] = 0.0
    lsum *= scale
    rec.update(
        lines="in the kernel; beyond it times the envelope",
        lines_times_envelope=int(far.size),
        line_scale=scale,
        min_over_dc=ratio((env * (1.0 + lsum / dc)).min()) if dc > 0 else 0.0,
    )
    return rec, extras
