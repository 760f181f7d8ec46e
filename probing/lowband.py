"""The continuum near DC: a Fejér-weighted Fourier series of the photon measure.

A band that starts near DC (its user band's FMIN below :data:`probing.plan.DC_GUARD_BINS`/W,
"the low band") describes the slow part of the flux: blinking, drift, a scan's bursts.  Its
continuum coefficients are reported with the Fejér weights (:func:`fejer_weights`)

    ``w_m = max(0, 1 − m/(M+1))``,  ``M + 1 = f_c·W + 1``,  ``f_c`` = the user band's FMAX,

on the Fourier series grid ``f = m/W`` of the window.  Why: the empirical coefficients
``p_m = (1/W)Σ_j e^{−2πi m t_j/W}`` are the Fourier series of the photon measure
``μ = Σ_j δ(t − t_j)`` on ``[0, W)``, and

    ``dc + Σ_{1≤|m|≤M} w_m p_m e^{2πi m t/W} = (1/W) Σ_j F_M((t − t_j)/W) ≥ 0``,

with ``F_M(x) = (1/(M+1))·(sin(π(M+1)x)/sin(πx))²`` the Fejér kernel — a positive kernel
smoothing of the non-negative photon measure at the resolution ``≈ 1/f_c``.  The plain
partial sum (weights 1) is the Dirichlet kernel, whose negative lobes ring at every real
intensity jump (Gibbs): on the real HydraHarp files, whose photon counts drop to ~0 in 5 ms
bins, it swings to −0.5·dc in 0–100 Hz.  The Fejér kernel is the shortest non-negative
choice with a linear taper; Jackson's kernel (F_M², non-negative too) or de la
Vallée-Poussin's (flat to M/2, *not* non-negative) were not taken: the first doubles the
bias, the second gives up the bound.

A weighted continuum component keeps the ``energy`` of its probed coefficient (the
detection's χ²₂ statistic); its ``amplitude`` and phase are the weighted coefficient's, so
near ``f_c`` an amplitude may lie below the band's ``threshold``.

What is proved and what is not.  The bound ``≥ 0`` holds for the full sum.  The reported
continuum keeps only the coefficients that pass CFAR (hard thresholding, the noise-level
choice of :mod:`probing.components`), and that sum is not bounded: on the real files it
rang to −0.55·dc (HydraHarp v10) and −1.2·dc (v20, a 124 Hz modulation whose dips to
0.15·dc ring through the missing sub-threshold coefficients).  So a result's low band is
then blended (:func:`positive_blend`, applied by :func:`probing.scan.fluxrec` through
:func:`positive_low_band`): ``(1 − λ)·(thresholded sum) + λ·(the photons' Fejér KDE at
the continuum's extent K)``, with the least λ ∈ [0, 1] that makes it ≥ 0 (closed form on
a grid of 16 points per W/K).  The KDE, ``(1/W)Σ_j F_K((t − t_j)/W)``, is non-negative by
construction, so λ ≤ 1 always exists; λ = 0 (nothing changes) where the thresholded sum
is already ≥ 0.  In coefficients: the kept ones move by λ toward the KDE's, the left-out
ones up to K enter shrunk by λ (a soft threshold set by positivity), the low band's lines
keep 1 − λ of their coefficient (the KDE holds the rest, tapered).  The mean over the
window is kept: every continuum term is at m/W, m ≥ 1 (zero mean over [0, W)), and only
the lines (off the grid) have a window mean, now 1 − λ of theirs.  K is
:func:`continuum_extent` (where kept coefficients stop being denser than false alarms),
at most :data:`MAX_KDE_TERMS` grid points: the price is up to that many continuum terms
in a result (≈ 19 000 on the v20 file).  Measured: every real file ≥ 0.000·dc with
``probe --fmax 1e6`` and ``--band 0:1e5`` (tests/probing/test_real_files.py); on a
sharply blinking simulated emitter the RMSE against the truth drops 1095 → 863 photons/s
(tests/probing/test_positivity.py).

Lines.  Lines are fitted separately and reported unweighted (a taper would halve a 50 Hz
hum in a 0–100 Hz band).  Their lobes are removed from the continuum coefficients before
the weights are applied, so a line is neither attenuated nor counted twice.  But in a
fluctuating source the continuum's own coefficients are χ²-distributed around the
continuum's spectral level, far above white noise, and their peaks would pass a white CFAR
test as lines at the noise floor of the *continuum* — unweighted, dozens of them at 2 %
of dc each add up to −0.24·dc on ``hydraharp_v10_t3.ptu``.  So in the low band a cluster
stays lines only where every line passes the CFAR threshold against the *local* continuum
level (:func:`local_level`, an ordered-statistic CFAR over :data:`LOCAL_BINS` grid points
each side), and every cluster is represented on the grid ``m/W`` (:func:`grid_probe`),
the same Fourier series as the band next to DC.

Cost (measured on the fixed-seed scenes of tests/probing/test_continuum.py): RMSE/oracle
1.40 → 1.58 on the telegraph scene (0–30 Hz: the taper's bias on real jumps), 1.40 → 1.36
on 1/f drift (0–50 Hz: the weights shrink noise-level coefficients), unchanged on the
wandering laser (a band away from DC); all still below the FLUXREC sum's RMSE.
A wandering laser's sidebands inside a band that starts at DC are tapered too: probe a
harmonic in a band of its own (as the adaptive plan does).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .plan import DC_GUARD_BINS

__all__ = [
    "LOCAL_BINS",
    "MAX_KDE_TERMS",
    "PositiveBlend",
    "continuum_extent",
    "fejer_weights",
    "grid_probe",
    "local_level",
    "near_dc",
    "positive_blend",
]

#: Bound on the terms of the low band's KDE (:func:`positive_blend`): its cutoff in 1/W.
MAX_KDE_TERMS = 20_000

#: Grid points (1/W) each side of a low-band cluster that estimate the local continuum level.
LOCAL_BINS = 24


def near_dc(band, w: float) -> bool:
    """Whether ``band`` belongs to a user band that starts near DC (the low band).

    ``w`` is the window (s)."""
    spec = getattr(band, "spec", None)
    return spec is not None and float(spec.fmin_hz) * w < DC_GUARD_BINS


def fejer_weights(f_hz: np.ndarray, spec, w: float) -> np.ndarray:
    """Fejér weights ``max(0, 1 − f/(f_c + 1/W))`` of continuum coefficients.

    Parameters
    ----------
    f_hz : float64[n]
        Frequencies of the coefficients (Hz).
    spec : BandSpec or None
        The user band; ``f_c`` is its FMAX (Hz).  Weights are 1 unless it starts near DC.
    w : float
        Window (s).
    """
    f = np.asarray(f_hz, dtype=np.float64)
    if spec is None or float(spec.fmin_hz) * w >= DC_GUARD_BINS:
        return np.ones_like(f)
    return np.clip(1.0 - f / (float(spec.fmax_hz) + 1.0 / w), 0.0, 1.0)


def local_level(p_out: np.ndarray, noise_var: float) -> float:
    """Local continuum level in units of ``noise_var`` (≥ 1).

    The median power ``|p|²`` of the grid coefficients ``p_out`` around a cluster over
    ln 2 (an ordered-statistic CFAR: under a locally flat spectrum ``|p|²`` is exponential,
    its median ln 2 × its mean); 1 (white noise) with fewer than 8 points.
    """
    if p_out.size < 8:
        return 1.0
    return max(1.0, float(np.median(np.abs(p_out) ** 2)) / math.log(2.0) / noise_var)


def grid_probe(ticks: np.ndarray, exposure_ticks: int, x: np.ndarray, w: float) -> np.ndarray:
    """Probing coefficients ``(1/W)Σ_j e^{−2πi x t_j/W}`` at integers ``x`` (f = x/W).

    Parameters
    ----------
    ticks : int64[N]
        The window's ticks, from its start.
    exposure_ticks : int
        The window in ticks (``t_j/W = ticks/exposure_ticks``).
    x : float64[n]
        Consecutive integers ≥ 0 (the grid index m of f = m/W).
    w : float
        Window (s), the normalisation.

    Notes
    -----
    The phase ``x·u`` with ``u = ticks/exposure_ticks ∈ [0, 1)`` is formed once for the
    first point (reduced mod 1; float64 keeps it to ≲ 1e-16·x cycles) and stepped by the
    phasor ``e^{−2πi u}`` for the next ones: one complex multiply per photon and point, the
    accumulated rounding ≲ n·1e-16 — far below the noise level for the ≲ 10⁴ points of a
    low-band cluster.
    """
    xs = np.asarray(x, dtype=np.float64)
    if xs.size == 0:
        return np.zeros(0, np.complex128)
    u = np.asarray(ticks, dtype=np.float64) / float(exposure_ticks)
    z = np.exp(-2j * np.pi * np.mod(xs[0] * u, 1.0))
    step = np.exp(-2j * np.pi * u)
    out = np.empty(xs.size, np.complex128)
    for i in range(xs.size):
        out[i] = z.sum()
        z *= step
    return out / w


@dataclass(frozen=True)
class PositiveBlend:
    """The low band's continuum after :func:`positive_blend`.

    Attributes
    ----------
    m : int64[k]
        Grid indices (f = m/W) of the continuum coefficients, ascending.
    coefficient : complex128[k]
        Their coefficients (photons/s; the term is ``2|C|cos(2πft + arg C)``).
    energy : float64[k]
        χ²₂ energies: the probed coefficient's for those kept by CFAR, ``2|b|²/σ²`` of
        the KDE's coefficient for the others.
    kept : bool[k]
        Whether the coefficient was kept by CFAR (the others come from the KDE only).
    lam : float
        The blend weight λ ∈ [0, 1] toward the KDE (0: nothing changed).
    cutoff : int
        The KDE's cutoff K (grid points).
    min_before, min_after, min_kde : float
        Minima of the low band's flux (dc, lines and continuum) over the grid, in units of
        dc: thresholded, blended, and the Fejér KDE at the continuum's extent.
    """

    m: np.ndarray
    coefficient: np.ndarray
    energy: np.ndarray
    kept: np.ndarray
    lam: float
    cutoff: int
    min_before: float
    min_after: float
    min_kde: float


def positive_blend(
    ticks: np.ndarray,
    exposure_ticks: int,
    w: float,
    cont_m: np.ndarray,
    cont_c: np.ndarray,
    line_x: np.ndarray,
    line_c: np.ndarray,
    *,
    oversample: int = 16,
    max_points: int = 1 << 23,
    max_terms: int = MAX_KDE_TERMS,
    cutoff: int | None = None,
) -> PositiveBlend:
    """The thresholded low-band continuum, moved the least distance toward its Fejér KDE
    that keeps the low band's flux non-negative.

    Parameters
    ----------
    ticks : int64[N]
        The window's ticks, from its start.
    exposure_ticks : int
        The window in ticks.
    w : float
        Window W (s).
    cont_m : int64[k]
        Grid indices m ≥ 1 (f = m/W) of the kept (CFAR) continuum coefficients.
    cont_c : complex128[k]
        Their coefficients as reported (Fejér-weighted, lines' lobes removed).
    line_x : float64[l]
        The low band's lines, f·W (bins).
    line_c : complex128[l]
        Their coefficients.
    oversample : int
        Evaluation points per unit of the resolution W/K (K the continuum's extent).
    max_points : int
        Bound on the evaluation grid (a power of two).
    max_terms : int
        Bound on the KDE's cutoff ``K`` (grid points).
    cutoff : int, optional
        The KDE's cutoff ``K`` (grid points; default the largest ``cont_m``), bounded by
        ``max_terms``.  Any ``K`` keeps the bound (the KDE is ≥ 0 for every K); kept
        coefficients beyond it are only shrunk by 1 − λ.

    Returns
    -------
    PositiveBlend

    Notes
    -----
    Let ``y_thr`` be the reported low band (dc + lines + thresholded continuum) and
    ``y_kde`` the same lines plus the Fejér sum of *every* coefficient up to the
    continuum's extent ``K = max m`` (lines' lobes removed): ``dc + Σ_{1≤m≤K}
    (1 − m/(K+1)) b_m e^{2πimt/W} = (1/W)Σ_j F_K((t − t_j)/W) ≥ 0`` with no lines, a kernel
    density estimate of the photons at the continuum's own resolution W/K.  The result
    is ``(1 − λ) y_thr + λ y_kde`` with the smallest λ ∈ [0, 1] that makes it ≥ 0 at every
    grid point (closed form: both are linear in λ), i.e. the kept coefficients move by
    λ toward the KDE's and the left-out ones enter shrunk by λ (a data-driven soft
    threshold).  λ = 0, nothing changes, where the thresholded sum is already ≥ 0.  Both
    terms have mean dc over the window (every m ≥ 1), so the blend does too.

    ``b_m`` are the coefficients of the photons binned to ``L`` bin centres (``L`` a
    power of two ≥ oversample·(K+1) and ≥ 2·(max m + 1)): a non-negative measure too,
    each photon moved by ≤ W/(2L), so its Fejér sum is ≥ 0 exactly; the same ``L`` points
    evaluate the sums (an FFT; the KDE, of degree K, sampled 16 times per W/K).
    """
    m_k = np.asarray(cont_m, dtype=np.int64)
    c_k = np.asarray(cont_c, dtype=np.complex128)
    lx = np.asarray(line_x, dtype=np.float64)
    lc = np.asarray(line_c, dtype=np.complex128)
    n = int(np.asarray(ticks).size)
    dc = n / w
    top = int(m_k.max()) if m_k.size else 0
    big_k = min(top, int(max_terms), top if cutoff is None else max(1, int(cutoff)))
    if big_k < 1 or n == 0:
        e = np.zeros(m_k.size)
        return PositiveBlend(m_k, c_k, e, np.ones(m_k.size, bool), 0.0, 0, 1.0, 1.0, 1.0)
    # 16 points per W/K; at least 2 per W/top (the sparse kept terms beyond K, exact FFT)
    big_l = min(max_points, 1 << max(12, math.ceil(math.log2(oversample * (big_k + 1)))))
    big_l = max(big_l, 1 << math.ceil(math.log2(2 * (top + 1))))
    u = np.arange(big_l) / big_l  # t/W at the evaluation points
    y_lines = np.zeros(big_l)
    for x, z in zip(lx.tolist(), lc.tolist()):
        y_lines += 2.0 * np.real(z * np.exp(2j * np.pi * np.mod(x * u, 1.0)))

    def series(c_of_m: np.ndarray) -> np.ndarray:  # 2 Re Σ_m C_m e^{2πimu} at u
        spec = np.zeros(big_l, np.complex128)
        spec[1 : c_of_m.size + 1] = c_of_m
        return 2.0 * np.real(np.fft.ifft(spec)) * big_l

    c_thr = np.zeros(top, np.complex128)
    c_thr[m_k - 1] = c_k
    y_thr = dc + y_lines + series(c_thr)
    # the binned photons' coefficients b_m, m = 1..K (bin centres (k + ½)/L)
    bins = np.minimum(
        (np.asarray(ticks, dtype=np.float64) / float(exposure_ticks) * big_l).astype(np.int64),
        big_l - 1,
    )
    h = np.bincount(bins, minlength=big_l).astype(np.float64)
    m_all = np.arange(1, big_k + 1)
    b = np.fft.fft(h)[1 : big_k + 1] * np.exp(-1j * np.pi * m_all / big_l) / w
    c_kde = np.zeros(top, np.complex128)
    c_kde[:big_k] = (1.0 - m_all / (big_k + 1.0)) * b
    y_kde = dc + series(c_kde)  # the photons' own KDE: its lines are in b, tapered
    neg = y_thr < 0.0
    lam = 0.0
    if neg.any():
        gap = y_kde[neg] - y_thr[neg]
        need = np.where(gap > 0.0, -y_thr[neg] / np.where(gap > 0.0, gap, 1.0), np.inf)
        lam = float(min(1.0, need.max()))
    kept = np.zeros(top, bool)
    kept[m_k - 1] = True
    noise_var = n / w**2
    energy = np.zeros(top)
    energy[:big_k] = 2.0 * np.abs(b) ** 2 / noise_var
    if lam == 0.0:
        e_k = energy[m_k - 1]
        return PositiveBlend(
            m_k,
            c_k,
            e_k,
            np.ones(m_k.size, bool),
            0.0,
            big_k,
            y_thr.min() / dc,
            y_thr.min() / dc,
            y_kde.min() / dc,
        )
    c_new = (1.0 - lam) * c_thr + lam * c_kde
    y_new = (1.0 - lam) * y_thr + lam * y_kde
    sel = kept.copy()
    sel[:big_k] = True
    m_out = np.arange(1, top + 1)[sel]
    return PositiveBlend(
        m_out,
        c_new[sel],
        energy[sel],
        kept[sel],
        lam,
        big_k,
        y_thr.min() / dc,
        y_new.min() / dc,
        y_kde.min() / dc,
    )


def continuum_extent(m: np.ndarray, alpha: float) -> int:
    """The continuum's extent K (grid points): the largest kept m whose octave
    ``[m/2, m]`` holds at least ``max(3, 4·(expected false alarms))`` kept coefficients.

    A continuum's kept coefficients are dense up to its extent; beyond it only false
    alarms pass CFAR, about ``α`` per grid point (≤ ``α·(m/2)/0.6`` in an octave, the
    0.6/W grid being the finest of the low band).  So a large α, or an isolated far-off
    detection, does not stretch the KDE over the whole band, while the continuum's own
    extent — its resolution — is kept.  With no dense octave, the largest m.

    Parameters
    ----------
    m : int64[k]
        Grid indices of the kept continuum coefficients.
    alpha : float
        CFAR false-alarm probability per grid point.
    """
    ms = np.sort(np.asarray(m, dtype=np.int64))
    if ms.size == 0:
        return 0
    lo = np.searchsorted(ms, ms / 2.0, side="left")
    count = np.arange(1, ms.size + 1) - lo
    need = np.maximum(3.0, 4.0 * alpha * (ms / 2.0) / 0.6)
    dense = np.flatnonzero(count >= need)
    return int(ms[dense[-1]] if dense.size else ms[-1])


def positive_low_band(bands, comps):
    """Apply :func:`positive_blend` to every low band of a result.

    Parameters
    ----------
    bands : list of Band
        The result's bands.
    comps : list of (int, Component)
        The result's components (band index, component), sorted by frequency.

    Returns
    -------
    comps : list of (int, Component)
        The same list where the low bands' continuum is blended (sorted by frequency).
    report : list of dict
        Per window of low bands: ``window`` (s), ``lam``, ``extent_hz`` (K/W),
        ``min_before``, ``min_after``, ``min_kde`` (units of dc), ``n_added``.
    """
    from .components import Component

    groups: dict[int, list[int]] = {}
    for i, b in enumerate(bands):
        if near_dc(b, b.window.exposure_s):
            groups.setdefault(id(b.window), []).append(i)
    if not groups:
        return comps, []
    out = list(comps)
    report = []
    for members in groups.values():
        win = bands[members[0]].window
        w = win.exposure_s
        w_exact = float(win.exposure_ticks * win.resolution)
        mine = set(members)
        cont = [(b, c) for b, c in out if b in mine and c.kind == "continuum"]
        if not cont:
            continue
        lines = [c for b, c in out if b in mine and c.kind != "continuum"]
        m = np.array([round(c.frequency * w_exact) for _, c in cont], dtype=np.int64)
        blend = positive_blend(
            win.ticks,
            win.exposure_ticks,
            w,
            m,
            np.array([c.coefficient for _, c in cont]),
            np.array([c.frequency * w_exact for c in lines]),
            np.array([c.coefficient for c in lines]),
            cutoff=continuum_extent(m, max(float(bands[i].alpha) for i in members)),
        )
        report.append(
            {
                "window": w,
                "lam": blend.lam,
                "extent_hz": float(m.max() / w_exact),
                "kde_cutoff_hz": float(blend.cutoff / w_exact),
                "min_before": blend.min_before,
                "min_after": blend.min_after,
                "min_kde": blend.min_kde,
                "n_added": int(blend.m.size - m.size),
            }
        )
        if blend.lam == 0.0:
            continue
        old_e = {int(mm): c.energy for mm, (_, c) in zip(m, cont)}
        f = blend.m / w_exact
        owner = np.full(f.size, members[0])
        for i in members:
            owner[bands[i].owns(f)] = i
        new = [
            (
                int(bi),
                Component(float(ff), complex(cc), float(old_e.get(int(mm), ee)), "continuum"),
            )
            for bi, ff, cc, ee, mm in zip(owner, f, blend.coefficient, blend.energy, blend.m)
        ]
        # the lines are in the KDE too (tapered): the blend keeps 1 − λ of each
        scaled = [
            (b, Component(c.frequency, (1.0 - blend.lam) * c.coefficient, c.energy, c.kind))
            for b, c in out
            if b in mine and c.kind != "continuum" and blend.lam < 1.0
        ]
        drop = {id(c) for b, c in out if b in mine}
        out = [bc for bc in out if id(bc[1]) not in drop] + new + scaled
    out.sort(key=lambda bc: bc[1].frequency)
    return out, report
