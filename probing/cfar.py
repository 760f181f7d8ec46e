"""CFAR frequency detection (seed B.9, Eq. 52–56).

Under the null hypothesis (no flux component at f, and the 2f component small against the
photon count), ``Re p_f`` and ``Im p_f`` are independent normals with variance
``N/(2W²)`` (Eq. 53–54), so the normalised energy ``E = |p_f|²·2W²/N`` is χ² with two degrees
of freedom (Corollary 2).  Its inverse CDF is closed-form, ``CDF⁻¹(1−α) = −2 ln α``, so the
detection test of Eq. 56 reads

    |p_f|² ≥ −ln(α) · N / W².

With ``α = 1/#freqs`` (the seed's choice, E.2.1) one false alarm is expected per band.

Detectable amplitude.  A line ``a·cos(2πgt + φ)`` has ``E p_f = (a/2)e^{iφ}K((f−g)W)``, so its
energy is non-central χ²₂ with ``λ = (a/2)²|K|²·2W²/N``; it is detected with probability
``P(χ²₂(λ) ≥ −2 ln α)`` (Marcum Q₁).  On a grid of step ``s/W`` the nearest grid point lies
at most ``s/2`` bins from the line: the scalloping ``|K| ≥ sinc(s/2)`` (0.858 at the default
0.6/W).  :func:`detectable_amplitude` inverts this: the amplitude found with a given
probability wherever the line falls between grid points.

Few photons per window.  As an amplitude the threshold is ``2·√(−ln α·N)/W``, against the
window's dc ``N/W``: ``2·√(−ln α/N)`` dc.  A false alarm (about one per band at the default
α) is a line at about that amplitude, so below :func:`min_window_photons` ``= −4 ln α``
photons every line the band can report — true or false — is larger than the dc, and one
false alarm alone takes the flux below zero (seen on a 10 ms window of a real file: 38
photons, a line at 1.04·dc of the window, 4.4·dc of the file).  The χ²₂ law itself is not
the problem there: with N uniform photons the energy ``2|Σe^{iθ}|²/N`` has a lighter tail
than χ²₂ (it is bounded by 2N), so the false-alarm rate stays ≤ α (tested).
"""

from __future__ import annotations

import math

import numpy as np

from fluxprobe.errors import InputError

__all__ = [
    "detectable_amplitude",
    "energy",
    "energy_threshold",
    "power_threshold",
    "false_alarm_probability",
    "min_window_photons",
]


def energy_threshold(alpha: float) -> float:
    """χ²₂ quantile ``CDF⁻¹(1−α) = −2 ln α`` of the normalised energy (Eq. 56a)."""
    a = float(alpha)
    if not 0.0 < a < 1.0:
        raise InputError(f"false-alarm probability alpha must be in (0, 1), got {a!r}")
    return -2.0 * math.log(a)


def power_threshold(alpha: float, n_timestamps: int, window_s: float) -> float:
    """Threshold on ``|p_f|²`` in (photons/s)² (Eq. 56c): ``−ln(α)·N/W²``."""
    return 0.5 * energy_threshold(alpha) * n_timestamps / float(window_s) ** 2


def energy(p: np.ndarray, n_timestamps: int, window_s: float) -> np.ndarray:
    """Normalised probing energy ``|p_f|²·2W²/N`` (Eq. 55a), χ²₂ under the null."""
    return np.abs(p) ** 2 * (2.0 * float(window_s) ** 2 / n_timestamps)


def false_alarm_probability(e: np.ndarray | float) -> np.ndarray | float:
    """Probability that a null χ²₂ energy exceeds ``e``: ``exp(−e/2)``."""
    return np.exp(-0.5 * np.asarray(e, dtype=np.float64))


def min_window_photons(alpha: float) -> float:
    """Photons a window needs so that its CFAR threshold is at most its dc: ``−4 ln α``.

    ``2·√(−ln α·N)/W ≤ N/W`` ⟺ ``N ≥ −4 ln α`` (module docstring); e.g. 39 photons for
    α = 1/16 591 (a 1 kHz–1 MHz band on a 10 ms window).
    """
    return 2.0 * energy_threshold(alpha)


def detectable_amplitude(
    alpha: float,
    n_timestamps: int,
    window_s: float,
    *,
    probability: float = 0.9,
    grid_step_bins: float = 0.6,
) -> float:
    """Amplitude (photons/s) of a line detected with ``probability`` at the worst grid offset.

    Parameters
    ----------
    alpha : float
        The band's CFAR false-alarm probability.
    n_timestamps : int
        Photons in the window, N.
    window_s : float
        Window W (s).
    probability : float
        Detection probability (default 0.9).
    grid_step_bins : float
        Grid step in units of 1/W (0.6 by default: worst offset 0.3 bins, |K| = 0.858).

    Returns
    -------
    float
        ``2·√(λ·N/(2W²))/sinc(step/2)``, λ the non-centrality with ``P(χ²₂(λ) ≥ −2 ln α) =
        probability`` (module docstring).
    """
    from scipy.optimize import brentq  # deferred: heavy (scipy)
    from scipy.stats import ncx2  # deferred: heavy (scipy)

    t = energy_threshold(alpha)
    pr = float(probability)
    if not 0.0 < pr < 1.0:
        raise InputError(f"detection probability must be in (0, 1), got {pr!r}")
    hi = 4.0 * (t + 10.0)
    while ncx2.sf(t, 2, hi) < pr:
        hi *= 2.0
    lam = brentq(lambda x: ncx2.sf(t, 2, x) - pr, 1e-12, hi, xtol=1e-10)
    k = float(np.sinc(0.5 * float(grid_step_bins)))
    return 2.0 * math.sqrt(lam * n_timestamps / (2.0 * float(window_s) ** 2)) / k
