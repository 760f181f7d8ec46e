"""From CFAR detections to components: lines where the data has lines, a continuum elsewhere.

The seed's FLUXREC sums ``A_f cos(2πft + φ_f)`` over *every* grid frequency that passes
CFAR.  With ``Δf = 0.6/W`` each true line ``a·cos(2πgt+φ)`` is hit by several grid points of
its sinc lobe: the coefficient at ``f`` is ``C·K((f−g)W)``, ``K(x) = e^{−iπx} sinc(x)``, so the
sum of the detected terms behaves like ``a·Σ_k K(0.6k + δ)`` — a Riemann sum of ∫K = 1 with
spacing 0.6, i.e. ≈ 1/0.6 ≈ 1.67·a at the window centre, and the strong lobes' sidelobes
(|K| ≈ 0.22, 0.13, 0.09, …) are detections too.  Keeping only the best grid point instead
misplaces the frequency by up to 0.3/W, a phase drift of up to ±0.3 cycles across the window
that grows without bound outside it.

Not every flux is a sum of lines.  Blinking, drift and a laser whose power wanders have a
*continuous* spectrum; forcing lines onto it gives anti-phase pairs far closer than 1/W with
amplitudes far above the physical bound ``|a| ≤ 2·dc`` of a non-negative flux (seen on every
real file).  The model used here has two kinds of component:

* **lines** ``2|C|cos(2πgt + arg C)`` at fitted, continuous frequencies (``kind="line"``);
* **continuum coefficients**: plain probing coefficients ``p_f`` on a 1/W grid
  ``f = f_a + m/W`` (``kind="continuum"``), reported in the same form ``2|p|cos(2πft + arg p)``.

Why plain grid coefficients for the continuum.  On ``[0, W)`` the exponentials at
``f_a + m/W`` are an orthogonal basis, so (Propositions 3–4) ``E p_f`` is exactly the
window Fourier coefficient of the flux *whatever its spectrum*, the noise of different
grid points is uncorrelated (``Cov = (N/W²)K(m − m') = 0``), no Gram system is solved, and
``|p_f| ≤ N/W = dc`` holds for every realisation: a continuum coefficient is physically
possible by construction.  Keeping those whose energy passes the band's CFAR threshold is
hard thresholding at the universal level (risk within a log factor of the ideal oracle that
keeps exactly the coefficients above the noise), the same test that decides a detection.
The line-or-continuum choice is made per cluster (a fixed cutoff would misclassify a
genuine low-frequency line and miss the continuum around a laser harmonic, a pulsed laser
whose power wanders).  Away from DC the grid is anchored at the strongest fitted line of
the cluster, so that the line itself is one coefficient (reported as a line) and its lobe
is zero on the other grid points (its sidebands, reported as continuum).

The continuum near DC (:mod:`probing.lowband`).  In a band whose user band starts near DC
(the low band) the grid is the Fourier series grid ``m/W`` of the window (where the DC lobe
vanishes), for every cluster, and the continuum coefficients are reported with the Fejér
weights ``max(0, 1 − f/(f_c + 1/W))``, ``f_c`` the user band's FMAX: the weighted full sum
is ``(1/W)Σ_j F_M((t − t_j)/W) ≥ 0``, a positive kernel smoothing of the photon measure,
where the plain sum rings at every real intensity jump (Gibbs: −0.5·dc in 0–100 Hz on the
real HydraHarp files).  Its cost is a taper bias at ``f → f_c`` (RMSE/oracle 1.40 → 1.58
on the blinking scene, 1.40 → 1.36 on drift, measured); no new free parameter (``f_c`` is
the band the user asked for).  Lines are reported unweighted — the taper must not halve a
50 Hz line in a 0–100 Hz band — and their lobes are removed from the continuum before the
weights apply; so that the continuum's own χ² peaks do not pass as unweighted lines, a
low-band cluster stays lines only where every line passes the CFAR threshold against the
local continuum level (an ordered-statistic CFAR, :func:`probing.lowband.local_level`).
For the *thresholded* sum (step 3 keeps the coefficients above CFAR) the bound ``≥ 0`` is
not proved: on the real files it holds to ≥ −0.25·dc in 0–100 Hz (measured, tested).
The seed's FLUXREC sum over detections is the baseline: on the 1/W grid next
to DC it coincides with the continuum model; on the 0.6/W grid it counts every lobe 1/0.6
times over and turns sidelobes into terms.

What we do, per band:

1. **Clusters.** Detected grid points are grouped into clusters separated by more than
   ``max_gap`` grid steps; the lobes of lines in different clusters do not interact
   (|K| < 1/(π·gap) between them).
2. **Constrained greedy line fit (matching pursuit with continuous frequencies).** In each
   cluster, the grid coefficient with the largest residual power seeds a new line (its
   frequency from a parabolic fit to the residual's magnitude); all lines of the cluster are
   then fitted jointly to the cluster's grid coefficients by Levenberg–Marquardt on the
   exact lobe model ``r_f = Σ_j C_j K((f−g_j)W) + conj(C_j) K((f+g_j)W)``.  A new line is
   accepted only if the joint fit stays *physical and resolvable*: every amplitude
   ``2|C_j| ≤ 2·(dc + √thr)`` (dc = N/W of the window, thr the CFAR power threshold: the
   bound plus the detection-level noise), no two lines closer than ``min_separation``/W, and
   the condition of the lines' window Gram system (mirrors included) ≤ ``max_condition``.
   The loop stops when no detected point's residual passes the CFAR threshold (the lines
   *explain* the cluster), or at the first rejected line.
3. **Model selection** (lines or continuum, per cluster), by a penalised residual on white
   data — the exact probes on the cluster's 1/W grid (the scan's own coefficients next to
   DC; re-probed elsewhere): ``cost = Σ|r − model|²/σ² + T·(complex parameters)``, with
   ``T = thr/σ²`` the CFAR threshold in noise units (σ² = N/W²); a continuum coefficient
   costs T, a line 1.5·T (amplitude, phase and frequency).  With T = −ln α this is a
   risk-inflation criterion at the detection level: a coefficient is worth keeping exactly
   when it passes CFAR, and a further line is worth it only if the residual it removes —
   the *difference* it makes — exceeds 1.5·T (the greedy loop of step 2 stops at the first
   further line that fails this; the first line of a cluster is its CFAR detection).  A
   cluster that the constrained lines cannot explain is continuum.  Clusters of at most two
   explained lines on the 0.6/W grid away from DC stay lines without the re-probe (the
   clean line-spectrum case costs what it did); in the low band see above.
4. **Unbiased line coefficients.** At the fitted frequencies the stream is probed again,
   exactly (all lines of a band in one batch, :mod:`probing.reprobe`), and the leakage
   between the lines (and their mirrors) is removed by solving the window Gram system
   ``p(g_i) = Σ_j C_j K((g_i−g_j)W) + conj(C_j)K((g_i+g_j)W)`` — the
   no-dead-time case of the seed's Eq. 85.  For an isolated line this *is* probing at the
   line's frequency, i.e. what an oracle would measure; ``E[C] = (a/2)e^{iφ}`` is unbiased.
   The lines' lobes are then subtracted from the continuum coefficients near them.
5. **Significance.** The covariance of ``C`` follows from Proposition 4
   (``Cov(p_f, p_g) = (N/W²)K((f−g)W)``, see :mod:`probing.kernel`), so each line's
   estimate has a χ²₂ energy (the Wald test of that line *given the others*); lines whose
   energy falls below the CFAR threshold are dropped and the system re-solved; a system
   worse than ``max_condition`` drops its weakest line, and a line still above the
   amplitude bound after the exact solve is dropped (``n_unphysical``).  A continuum
   coefficient's energy is ``2|p|²/σ²``; those below the threshold are not reported.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from fractions import Fraction
from typing import TypedDict, Unpack

import numpy as np
import numpy.typing as npt
from threadpoolctl import ThreadpoolController

from .cfar import energy_threshold
from .flux import FluxFunction
from .kernel import window_kernel
from .lobefit import _lm_fit, _model, _parabolic, gram_condition, solve_gram
from .lowband import LOCAL_BINS, fejer_weights, grid_probe_stream, local_level, near_dc
from .nufft import BandScan
from .plan import Band
from .reprobe import probe_many

__all__ = [
    "Component",
    "BandComponents",
    "extract_components",
    "gram_condition",
    "naive_components",
    "solve_gram",
    "unmatched",
]


@dataclass(frozen=True)
class Component:
    """One flux term ``2|C|·cos(2πft + arg C)``: a fitted line (``kind="line"``) or a
    probing coefficient on a 1/W grid (``kind="continuum"``); see the module docstring."""

    frequency: float
    coefficient: complex
    energy: float
    kind: str = "line"

    @property
    def amplitude(self) -> float:
        return 2.0 * abs(self.coefficient)

    @property
    def phase(self) -> float:
        return math.atan2(self.coefficient.imag, self.coefficient.real)


@dataclass
class BandComponents:
    """A band's components and what the fit did (counts of clusters and dropped lines)."""

    components: list[Component]
    n_clusters: int
    max_condition: float
    n_dropped: int
    n_continuum_clusters: int = 0
    n_unphysical: int = 0


#: a cluster decided as continuum: frequencies (Hz), f·W (bins), coefficients, is-line mask
_Continuum = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


class _ExtractOptions(TypedDict, total=False):
    """The keyword arguments of :func:`extract_components` (those of :func:`_extract`)."""

    merge_bins: float
    joint_bins: float
    max_lines_per_cluster: int
    min_separation: float
    max_condition: float
    max_grid_points: int
    reprobe: Callable[[np.ndarray], npt.ArrayLike] | None
    taper: bool


def _plausible(
    delta: np.ndarray, c: np.ndarray, s: float, a_max: float, min_sep: float, max_cond: float
) -> bool:
    """Lines that a non-negative flux can have and the window can separate."""
    if np.any(2.0 * np.abs(c) > a_max):
        return False
    if delta.size > 1 and np.min(np.diff(np.sort(delta))) < min_sep:
        return False
    return gram_condition(delta, s) <= max_cond


def _fit_cluster(
    d: np.ndarray,
    s: float,
    r: np.ndarray,
    det: np.ndarray,
    thr_power: float,
    step_w: float,
    max_lines: int,
    min_sep: float,
    a_max: float,
    max_cond: float,
) -> tuple[np.ndarray, np.ndarray, bool]:
    """Constrained greedy + joint fit in one cluster (module docstring, step 2).

    Returns ``(positions in bins, coefficients, explained)``.  The lines *explain* the
    cluster when the loop ends because no detected residual passes the threshold or because
    the next line would not make a significant difference; they do not when the next line
    would be significant but is impossible (amplitude, separation, condition) or the loop
    runs out of lines."""
    delta = np.zeros(0)
    c = np.zeros(0, complex)
    res = r.copy()
    for _ in range(max_lines):
        pw_det = np.where(det, np.abs(res) ** 2, -1.0)
        j = int(np.argmax(pw_det))
        if pw_det[j] < thr_power:
            return delta, c, True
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
            return delta, c, False
        nd, nc = _lm_fit(d, s, r, np.append(delta, new))
        new_res = r - _model(d, s, nd, nc)[2]
        # a further line must make a significant difference: the residual power it removes,
        # on the 1/W scale (a grid of step Δf·W samples the lobes 1/step_w times over),
        # must pay for its three parameters (the first line is the CFAR detection itself)
        gain = float(np.sum(np.abs(res) ** 2) - np.sum(np.abs(new_res) ** 2))
        if delta.size and gain * min(step_w, 1.0) < 1.5 * thr_power:
            return delta, c, True
        if not _plausible(nd, nc, s, a_max, min_sep, max_cond):
            return delta, c, False
        delta, c, res = nd, nc, new_res
    return delta, c, False


@dataclass
class _Fit:
    """A cluster's data (kept grid points ``k``, coefficients ``r``, detections ``dt``;
    ``d`` bins from ``k_ref``, ``s`` the mirror offset) and its constrained line fit."""

    k: np.ndarray
    r: np.ndarray
    dt: np.ndarray
    k_ref: int
    d: np.ndarray
    s: float
    pos: np.ndarray
    cc: np.ndarray
    explained: bool
    grid: _Grid | None = None


@dataclass
class _Grid:
    """The 1/W grid that decides a cluster: ``x`` = f·W (bins), ``f`` (Hz), ``own`` (the
    cluster's own points; the rest estimate the local level), ``rel`` (bins from the fit's
    reference ``x0``), ``anchor`` (the point that is the strongest line), ``low``, ``p``
    (the probes, DC lobe removed, filled in by the batch)."""

    x: np.ndarray
    f: np.ndarray
    own: np.ndarray
    rel: np.ndarray
    anchor: np.ndarray
    low: bool
    p: np.ndarray | None = None


def _cluster_grid(
    ft: _Fit,
    band: Band,
    start_w: float,
    step_w: float,
    w: float,
    w_exact: Fraction,
    low: bool,
    budget: int,
) -> _Grid | None:
    """The 1/W grid to re-probe for a cluster's model selection, or None (module
    docstring, steps 3 and "The continuum near DC"): the low band's m/W grid with
    :data:`LOCAL_BINS` points each side for a level, else the grid anchored at the
    strongest fitted line; none for clusters of at most two explained lines away from DC,
    nor beyond the band's grid-point budget."""
    d, pos, cc = ft.d, ft.pos, ft.cc
    x0 = start_w + ft.k_ref * step_w
    if low and (d[-1] - d[0] + 1.0 + 2 * LOCAL_BINS) <= budget:
        lo_x, hi_x = math.floor(x0 + d[0]), math.ceil(x0 + d[-1])
        margin = LOCAL_BINS if pos.size and ft.explained else 0  # a level only for lines
        x_g = np.arange(max(1, lo_x - margin), hi_x + margin + 1).astype(np.float64)
        own = (x_g >= lo_x) & (x_g <= hi_x)
        f_g = x_g / float(w_exact)
        return _Grid(x_g, f_g, own, x_g - x0, np.zeros(x_g.size, bool), True)
    if (ft.explained and pos.size <= 2) or (d[-1] - d[0] + 1.0) > budget:
        return None
    anchor = (
        float(pos[np.argmax(np.abs(cc))]) if pos.size else float(d[np.argmax(np.abs(ft.r) * ft.dt)])
    )
    m = np.arange(math.floor(d[0] - anchor), math.ceil(d[-1] - anchor) + 1)
    rel = anchor + m
    x_g = x0 + rel
    f_g = (band.frequency(ft.k_ref) + rel / w).astype(np.float64)
    # the anchor is the cluster's strongest fitted line: it stays a line, its sidebands
    # on the grid are the continuum (a laser whose power wanders)
    return _Grid(x_g, f_g, np.ones(m.size, bool), rel, (m == 0) & (pos.size > 0), False)


def _decide(
    ft: _Fit,
    band: Band,
    start_w: float,
    step_w: float,
    noise_var: float,
    t_noise: float,
    thr_power: float,
    white: bool,
) -> _Continuum | None:
    """Lines or continuum for one fitted cluster (module docstring, step 3).

    Returns None (the fitted lines stand) or the continuum's ``(frequencies Hz, f·W,
    coefficients, is-line mask)``."""
    pos, cc, n_l = ft.pos, ft.cc, ft.pos.size
    g = ft.grid
    if white:
        continuum = not ft.explained or _prefers_continuum(
            ft.r, _model(ft.d, ft.s, pos, cc)[2], n_l, noise_var, t_noise
        )
        if not continuum:
            return None
        kd = ft.k[ft.dt]
        return band.frequency(kd), start_w + kd * step_w, ft.r[ft.dt], np.zeros(kd.size, bool)
    if g is None:
        return None
    own, p = g.own, g.p
    assert p is not None  # filled in by the batch before the decision
    if g.low:
        # lines only where they stand out against the local continuum
        level = local_level(p[~own], noise_var)
        strong = bool(n_l) and bool(np.all(np.abs(cc) ** 2 >= thr_power * level))
        continuum = not (ft.explained and strong) or (
            n_l > 2
            and _prefers_continuum(
                p[own], _model(g.rel[own], ft.s, pos, cc)[2], n_l, noise_var, t_noise
            )
        )
    else:
        continuum = not ft.explained or _prefers_continuum(
            p, _model(g.rel, ft.s, pos, cc)[2], n_l, noise_var, t_noise
        )
    if not continuum:
        return None
    return g.f[own], g.x[own], p[own], g.anchor[own]


def _prefers_continuum(
    pg: np.ndarray, model_g: np.ndarray, n_lines: int, noise_var: float, t: float
) -> bool:
    """Model selection on white grid data (module docstring, step 3)."""
    pw = np.abs(pg) ** 2 / noise_var
    keep = pw >= t
    cost_c = float(pw[~keep].sum()) + t * int(keep.sum())
    cost_l = float(np.sum(np.abs(pg - model_g) ** 2)) / noise_var + 1.5 * t * n_lines
    return cost_c < cost_l


def extract_components(scan: BandScan, **kw: Unpack[_ExtractOptions]) -> BandComponents:
    """Turn a band's detections into lines and continuum coefficients (module docstring).

    Keyword arguments are those of :func:`_extract`.  The fit's linear algebra is on
    matrices of tens to hundreds of rows, where a multi-threaded BLAS only adds overhead
    (3× slower on a loaded 2-core machine, measured): it runs single-threaded.
    """
    with _blas_controller().limit(limits=1, user_api="blas"):
        return _extract(scan, **kw)


_BLAS: list[ThreadpoolController] = []


def _blas_controller() -> ThreadpoolController:
    """One controller for the process: ``threadpool_limits`` re-discovers every loaded
    library on each call (6 ms with scipy and finufft loaded, measured; 20% of a small
    adaptive probe's time). The fit's BLAS is numpy's, loaded with numpy before this
    module, so the first call's discovery holds for the rest."""
    if not _BLAS:
        _BLAS.append(ThreadpoolController())
    return _BLAS[0]


def _extract(
    scan: BandScan,
    *,
    merge_bins: float = 8.0,
    joint_bins: float = 64.0,
    max_lines_per_cluster: int = 24,
    min_separation: float = 0.35,
    max_condition: float = 100.0,
    max_grid_points: int = 20_000,
    reprobe: Callable[[np.ndarray], npt.ArrayLike] | None = None,
    taper: bool = True,
) -> BandComponents:
    """The fit of :func:`extract_components`.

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
        Bound on the Gram condition number of a cluster's lines (a line that would break it
        is not added) and of each joint solve (the weakest line is dropped).
    max_grid_points : int
        Bound on the 1/W grid points re-probed for model selection in one band; clusters
        beyond it keep the outcome of the constrained line fit.
    reprobe : callable(float64[n]) -> complex128[n], optional
        Computes ``p_f`` at given frequencies (DC lobe not removed); default the batched
        exact engine :func:`probing.reprobe.probe_many` (within ~5·10⁻¹² of M/W of the
        direct sum, tested to 10⁻¹⁰), called once for all 1/W grids of the band and once
        for all its lines; the low band's grids use :func:`probing.lowband.grid_probe`.
        The comb prober passes its interpolant (:mod:`probing.comb`), which
        agrees with the direct sum to ≲ 10⁻⁹ of the noise level (tested) at a fraction of
        the cost.
    taper : bool
        The low-band treatment of a band whose user band starts near DC (module docstring,
        "The continuum near DC": the m/W grid, the local-level test of lines, the Fejér
        weights); False fits it like any other band and reports coefficients as probed.
    """
    band = scan.band
    win = band.window
    n, w = win.n, win.exposure_s
    w_exact = win.exposure_ticks * win.resolution
    noise_var = band.noise_scale * n / w**2
    thr_power = band.threshold_power
    thr_e = energy_threshold(band.alpha)
    t_noise = thr_power / noise_var
    a_max = 2.0 * (n / w + math.sqrt(thr_power))
    start_w = float(band.start_hz * w_exact)
    step_w = float(band.step_hz * w_exact)
    white = bool(band.dc_aligned) and abs(step_w - 1.0) < 1e-9
    low = taper and near_dc(band, w)
    idx, coef, det = scan.index, scan.coeff, scan.detected
    if not det.any():
        return BandComponents([], 0, 1.0, 0)

    def probe_at(f: np.ndarray) -> np.ndarray:
        if reprobe is not None:
            return np.asarray(reprobe(f), dtype=np.complex128)
        return probe_many(win, f)

    di = idx[det]
    max_gap = max(1, int(merge_bins / step_w))
    brk = np.flatnonzero(np.diff(di) > max_gap)
    c_lo = di[np.r_[0, brk + 1]]
    c_hi = di[np.r_[brk, di.size - 1]]
    # each cluster's data: the kept points from its first to its last detection ± margin
    # (the scan keeps ``margin`` ≤ max_gap/2 neighbours, so clusters share no data point)
    kept_lo = np.searchsorted(idx, c_lo - max_gap // 2, side="left")
    kept_hi = np.searchsorted(idx, c_hi + max_gap // 2, side="right")
    # pass 1: fit every cluster and say which 1/W grid (if any) decides it
    fits = []
    grid_budget = max_grid_points
    for a, b in zip(kept_lo.tolist(), kept_hi.tolist()):
        k = idx[a:b]
        r, dt = coef[a:b], det[a:b]
        k_ref = int(k[np.argmax(np.abs(r) * dt)])
        d = (k - k_ref) * step_w
        s = 2.0 * (start_w + k_ref * step_w)
        pos, cc, explained = _fit_cluster(
            d,
            s,
            r,
            dt,
            thr_power,
            step_w,
            max_lines_per_cluster,
            min_separation,
            a_max,
            max_condition,
        )
        fit = _Fit(k, r, dt, k_ref, d, s, pos, cc, explained)
        if not white:
            fit.grid = _cluster_grid(fit, band, start_w, step_w, w, w_exact, low, grid_budget)
            if fit.grid is not None:
                grid_budget -= fit.grid.x.size
        fits.append(fit)
    # every grid of the band in one batch; the low band's m/W grids by phasor steps
    # (:func:`probing.lowband.grid_probe`: one complex multiply per photon and point)
    grids = [ft.grid for ft in fits if ft.grid is not None]
    if grids:
        if reprobe is None and low:
            pg_all = np.concatenate(grid_probe_stream(win, [g.x for g in grids]))
        else:
            pg_all = probe_at(np.concatenate([g.f for g in grids]))
        pg_all = pg_all - (n / w) * window_kernel(np.concatenate([g.x for g in grids]))
        for g, pg in zip(grids, np.split(pg_all, np.cumsum([g.x.size for g in grids])[:-1])):
            g.p = pg
    # pass 2: lines or continuum, per cluster (module docstring, step 3)
    x_lines: list[tuple[int, float]] = []  # (k_ref, offset in bins) of every line
    # frequency, f·W, coefficient, anchor?
    cont_f: list[np.ndarray] = []
    cont_x: list[np.ndarray] = []
    cont_p: list[np.ndarray] = []
    cont_line: list[np.ndarray] = []
    n_cont = 0
    for ft in fits:
        cont = _decide(ft, band, start_w, step_w, noise_var, t_noise, thr_power, white)
        if cont is None:
            x_lines.extend((ft.k_ref, float(p)) for p in ft.pos)
            continue
        n_cont += 1
        for lst, v in zip((cont_f, cont_x, cont_p, cont_line), cont):
            lst.append(v)
    comps, worst, dropped, unphysical = _solve_lines(
        x_lines,
        band,
        start_w,
        step_w,
        w,
        n,
        noise_var,
        thr_e,
        a_max,
        max_condition,
        joint_bins,
        probe_at,
    )
    if cont_f:
        cf, cx, cp = np.concatenate(cont_f), np.concatenate(cont_x), np.concatenate(cont_p)
        cl = np.concatenate(cont_line)
        order = np.argsort(cx)
        cf, cx, cp, cl = cf[order], cx[order], cp[order].copy(), cl[order]
        for ln in comps:  # remove the lines' lobes from the continuum coefficients near them
            xl = ln.frequency * float(w_exact)
            lo_i, hi_i = np.searchsorted(cx, [xl - joint_bins, xl + joint_bins])
            if hi_i > lo_i:
                z = ln.coefficient
                seg = cx[lo_i:hi_i]
                cp[lo_i:hi_i] -= z * window_kernel(seg - xl) + np.conj(z) * window_kernel(seg + xl)
        e = 2.0 * np.abs(cp) ** 2 / noise_var
        keep = e >= thr_e
        if taper:
            cp = cp * fejer_weights(cf, band.spec, w)
        comps.extend(
            Component(float(f), complex(p), float(ee), "line" if is_line else "continuum")
            for f, p, ee, is_line in zip(cf[keep], cp[keep], e[keep], cl[keep])
        )
    comps = sorted((c for c in comps if band.owns(c.frequency)), key=lambda c: c.frequency)
    return BandComponents(comps, len(c_lo), worst, dropped, n_cont, unphysical)


def _solve_lines(
    x_lines: list[tuple[int, float]],
    band: Band,
    start_w: float,
    step_w: float,
    w: float,
    n: int,
    noise_var: float,
    thr_e: float,
    a_max: float,
    max_condition: float,
    joint_bins: float,
    probe_at: Callable[[np.ndarray], np.ndarray],
) -> tuple[list[Component], float, int, int]:
    """Exact re-probing and joint Gram solves of the lines (module docstring, steps 4–5).

    Returns ``(components, worst condition, n dropped, n unphysical)``."""
    if not x_lines:
        return [], 1.0, 0, 0
    x_lines.sort(key=lambda kp: kp[0] * step_w + kp[1])
    k_refs = np.array([kp[0] for kp in x_lines], dtype=np.int64)
    offs = np.array([kp[1] for kp in x_lines])
    f_all = (band.frequency(k_refs) + offs / w).astype(np.float64)
    x_all = start_w + k_refs * step_w + offs  # f·W in bins (float64 is exact enough here)
    p_all = probe_at(f_all) - (n / w) * window_kernel(x_all)  # DC lobe removed
    # joint Gram solves over groups of lines within joint_bins of each other
    gbrk = np.flatnonzero(np.diff(x_all) > joint_bins)
    g_lo = np.r_[0, gbrk + 1]
    g_hi = np.r_[gbrk + 1, x_all.size]
    comps: list[Component] = []
    worst = 1.0
    dropped = unphysical = 0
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
            big = 2.0 * np.abs(cc) > a_max
            if big.any() or cond > max_condition:
                bad = big if big.any() else np.ones(kidx.size, bool)
                keep[kidx[bad]] = False
                unphysical += int(bad.sum())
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
    return comps, worst, dropped, unphysical


def naive_components(scan: BandScan, *, dc: float) -> FluxFunction:
    """The seed's FLUXREC as written: one component per detected grid frequency.

    Kept as a baseline (it overstates amplitudes by ≈1/0.6 where 0.6/W oversamples lobes,
    and turns sidelobes into components); see the module docstring.
    """
    band = scan.band
    k = scan.index[scan.detected]
    p = scan.coeff[scan.detected]
    return FluxFunction(dc, band.frequency(k), 2.0 * np.abs(p), np.angle(p))


def unmatched(found_hz: npt.ArrayLike, reference_hz: npt.ArrayLike, tol_hz: float) -> np.ndarray:
    """Mask of the reference frequencies with no found frequency within ``tol_hz``."""
    f = np.sort(np.asarray(found_hz, dtype=np.float64))
    r = np.asarray(reference_hz, dtype=np.float64)
    if f.size == 0:
        return np.ones(r.size, bool)
    j = np.searchsorted(f, r)
    below = f[np.clip(j - 1, 0, f.size - 1)]
    above = f[np.clip(j, 0, f.size - 1)]
    return np.minimum(np.abs(below - r), np.abs(above - r)) >= tol_hz
