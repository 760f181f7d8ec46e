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
choice of :mod:`probing.components`), so the sum is the Fejér smoothing of μ minus the
Fejér-weighted coefficients left out, each below the detection threshold; that difference
is not bounded by a useful constant, and the bound is measured, not proved, for the
thresholded sum (tests/probing/test_real_files.py: ≥ −0.25·dc on every real file in
0–100 Hz).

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
from fractions import Fraction

import numpy as np

from .phase import cycles_word, phase_words, split_word, word_to_radians
from .plan import DC_GUARD_BINS, Band, BandSpec
from .stream import Stream, map_halves
from .tolerance import achievable

__all__ = [
    "LOCAL_BINS",
    "fejer_weights",
    "grid_probe",
    "grid_probe_stream",
    "local_level",
    "near_dc",
]

#: Grid points (1/W) each side of a low-band cluster that estimate the local continuum level.
LOCAL_BINS = 24


def near_dc(band: Band, w: float) -> bool:
    """Whether ``band`` belongs to a user band that starts near DC (the low band).

    ``w`` is the window (s)."""
    spec = getattr(band, "spec", None)
    return spec is not None and float(spec.fmin_hz) * w < DC_GUARD_BINS


def fejer_weights(f_hz: np.ndarray, spec: BandSpec, w: float) -> np.ndarray:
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


#: Largest mode count of one low-band grid transform (:func:`grid_probe_stream`).
GRID_MAX_MODES = 1 << 22
#: NUFFT tolerance of the low-band grids (relative to M/W), raised tenfold at a time up to
#: 1e-9 where finufft says it cannot reach it for the mode count.
GRID_EPS = 1e-12


def grid_probe_stream(window: Stream, grids: list[np.ndarray]) -> list[np.ndarray]:
    """:func:`grid_probe` of every grid in ``grids`` on a window: ``(1/W)Σ_j e^{−2πi m
    t_j/W}``, by type-1 NUFFTs over the photons chunk by chunk (the sums are linear in the
    photons), so time is ~M·w + n log n rather than M·n and memory that of one chunk.

    Points and weights are exact: ``x_j = 2π·frac(t_j/W)`` and the centre phasor
    ``e^{−2πi m_c t_j/W}`` come from the phase words of ``1/W`` and ``m_c/W`` (integer
    ticks, :mod:`probing.phase`); the transform adds at most its tolerance
    :data:`GRID_EPS` of M/W (finufft's error is relative to the ℓ¹ norm of the weights).

    Parameters
    ----------
    window : probing.stream.Stream
        The window (W its exposure).
    grids : list of float64[n]
        Each a run of consecutive integers ``m`` ≥ 0 (f = m/W), ascending.

    Returns
    -------
    list of complex128[n]
        Per grid, the coefficients (photons/s).
    """
    xs = [np.asarray(x, dtype=np.float64) for x in grids]
    out = [np.zeros(x.size, np.complex128) for x in xs]
    live = [i for i, x in enumerate(xs) if x.size]
    if not live:
        return out
    lo = min(int(xs[i][0]) for i in live)
    hi = max(int(xs[i][-1]) for i in live)
    if hi - lo + 1 <= GRID_MAX_MODES:
        segments = [(lo, hi, live)]
    else:
        segments = [(int(xs[i][0]), int(xs[i][-1]), [i]) for i in live]
    e = window.exposure_ticks
    step = cycles_word(Fraction(1, e))  # cycles per tick of f = 1/W
    s_hi, s_lo = split_word(step)
    for lo_m, hi_m, members in segments:
        n = hi_m - lo_m + 1
        b = n + (n & 1)
        mc = lo_m + b // 2  # mode k = 0 ↔ m = mc; index of m: m − lo_m
        c_hi, c_lo = split_word(mc * step)

        def part(
            a: int, z: int, b: int = b, c_hi: np.uint64 = c_hi, c_lo: np.uint64 = c_lo
        ) -> np.ndarray:
            total = np.zeros(b, np.complex128)
            for _, ticks in window.chunks(a, z):
                x = word_to_radians(phase_words(ticks, s_hi, s_lo))
                c = np.exp(-1j * word_to_radians(phase_words(ticks, c_hi, c_lo)))
                total += _nufft1(x, c, b)
            return total

        parts = map_halves(window, part)  # a chunked window's halves in two threads
        total = parts[0]
        for extra in parts[1:]:
            total += extra
        for i in members:
            k = xs[i].astype(np.int64) - lo_m
            out[i] = total[k]
    w = window.exposure_s
    return [o / w for o in out]


def _nufft1(x: np.ndarray, c: np.ndarray, b: int) -> np.ndarray:
    # deferred: heavy (finufft, a native library)
    import finufft  # heavy: only where a grid is large enough for a NUFFT

    # GRID_EPS where finufft reaches it for b modes, else its floor (probing.tolerance)
    return finufft.nufft1d1(x, c, b, eps=achievable(GRID_EPS, b), isign=-1, modeord=0)
