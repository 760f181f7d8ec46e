"""CFAR frequency detection (seed B.9, Eq. 52–56).

Under the null hypothesis (no flux component at f, and the 2f component small against the
photon count), ``Re p_f`` and ``Im p_f`` are independent normals with variance
``N/(2W²)`` (Eq. 53–54), so the normalised energy ``E = |p_f|²·2W²/N`` is χ² with two degrees
of freedom (Corollary 2).  Its inverse CDF is closed-form, ``CDF⁻¹(1−α) = −2 ln α``, so the
detection test of Eq. 56 reads

    |p_f|² ≥ −ln(α) · N / W².

With ``α = 1/#freqs`` (the seed's choice, E.2.1) one false alarm is expected per band.
"""

from __future__ import annotations

import math

import numpy as np

from fluxprobe.errors import InputError

__all__ = ["energy", "energy_threshold", "power_threshold", "false_alarm_probability"]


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
