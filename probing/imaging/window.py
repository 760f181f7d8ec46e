"""The constant term of a rendered series, so that it integrates to the photon count.

Probing a pixel over its dwell ``[0, W)`` (own time t) gives ``dc = N/W`` and the line
coefficients ``p_f``.  The series ``dc + Σ_f 2Re(p_f e^{2πift})`` does *not* integrate to
``N`` over the dwell: a line whose frequency is not a whole number of cycles per dwell
(``fW ∉ ℤ``: every blade harmonic of a 108 Hz fan in a 50 ms dwell) has a window mean

    m_f = (1/W) ∫_0^W e^{2πift} dt = e^{iπx} sin(πx)/(πx),   x = fW,

and adds ``2Re(p_f m_f)`` to the series' dwell mean (6 % on the seed's fan pixels).  Given
the lines, the least-squares constant of the series (the one that minimises
``∫_0^W (φ(t) − series(t))² dt`` over the constant alone, with ``φ`` the photon stream) is

    c0 = N/W − Σ_f 2Re(p_f m_f),

and with it the rendered series integrates to exactly ``N`` over the dwell.  In common time
``T = t − o`` (origin ``o``, :mod:`probing.imaging.align`) the coefficients are
``p'_f = p_f e^{2πifo}`` and the dwell is ``[−o, W − o)``, whose window mean is
``m'_f = e^{−2πifo} m_f``: the product ``p'_f m'_f = p_f m_f`` does not depend on the origin.

``frac(fW)`` is formed exactly (the float64 frequency times the exact dwell, a 128-bit word) and
``e^{iπx} sin(πx) = e^{iπr} sin(πr)`` with ``r = frac(x)``, so a whole number of cycles gives
exactly 0 and a 15 GHz line in an hour-long dwell keeps its phase.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import numpy.typing as npt

from fluxprobe.errors import InputError

from ..phase import cycles_words, exact_resolution, phase_words, word_to_radians

__all__ = ["origin_rotation", "series_offset", "window_means"]


def window_means(frequencies: npt.ArrayLike, window_s: float | Fraction | str) -> np.ndarray:
    """``m_f = (1/W)∫_0^W e^{2πift} dt`` for each frequency (see the module docstring).

    Parameters
    ----------
    frequencies : float64[K]
        Hz (any sign; 0 gives 1).
    window_s : float, Fraction or str
        Dwell W (s, exact: pass the scan's ``dwell_ticks·Q`` as a Fraction).

    Returns
    -------
    complex128[K]
    """
    w = exact_resolution(window_s, name="window")
    f = np.asarray(frequencies, np.float64).ravel()
    if not np.all(np.isfinite(f)):
        raise InputError("frequencies must be finite")
    hi, lo = cycles_words(f, w)  # frac(f·W) exactly, as a 128-bit word
    r = hi.astype(np.float64) / 2.0**64 + lo.astype(np.float64) / 2.0**128  # [0, 1)
    x = f * float(w)
    out = np.ones(f.size, np.complex128)
    nz = f != 0  # e^{iπx} sin(πx) = e^{iπr} sin(πr)
    out[nz] = np.exp(1j * np.pi * r[nz]) * np.sin(np.pi * r[nz]) / (np.pi * x[nz])
    return out


def series_offset(
    dc: npt.ArrayLike,
    frequencies: npt.ArrayLike,
    coefficients: npt.ArrayLike,
    *,
    window_s: float | Fraction | str,
    origins: npt.ArrayLike | None = None,
    resolution_s: float | Fraction | str | None = None,
    block: int = 256,
) -> np.ndarray:
    """The constant term ``c0`` that makes each pixel's series integrate to ``N`` over its dwell.

    Parameters
    ----------
    dc : float64[P]
        ``N/W`` (photons/s).
    frequencies : float64[K]
        Hz.
    coefficients : complex128[P, K]
        ``p_f`` (photons/s): in each pixel's own time, or relative to its common-time
        origin when ``origins`` is given.
    window_s : float, Fraction or str
        Dwell W (s, exact).
    origins : int64[P], optional
        Tick of common time 0 in each pixel's own ticks (``coefficients`` are then
        ``p_f e^{2πifo}``).
    resolution_s : float, Fraction or str
        Tick Q (s); needed with ``origins``.

    Returns
    -------
    float64[P]
        ``c0 = dc − Σ_f 2Re(p_f m_f)`` (photons/s).
    """
    dc = np.asarray(dc, np.float64).ravel()
    fr = np.asarray(frequencies, np.float64).ravel()
    c = np.asarray(coefficients, np.complex128)
    if c.shape != (dc.size, fr.size):
        raise InputError(f"coefficients must be [{dc.size}, {fr.size}], got {c.shape}")
    m = window_means(fr, window_s)
    if origins is None:
        return dc - 2.0 * (c @ m).real
    if resolution_s is None:
        raise InputError("series_offset: origins need resolution_s")
    o = np.asarray(origins, np.int64).ravel()
    if o.size != dc.size:
        raise InputError(f"origins must have {dc.size} entries, got {o.size}")

    hi, lo = cycles_words(fr, exact_resolution(resolution_s))
    out = np.empty(dc.size)
    for p0 in range(0, dc.size, block):
        sl = slice(p0, p0 + block)
        own = c[sl] * np.conj(origin_rotation(o[sl], hi, lo))  # back to own time
        out[sl] = dc[sl] - 2.0 * (own @ m).real
    return out


def _signed_words(n: np.ndarray, hi: np.ndarray, lo: np.ndarray) -> np.ndarray:
    """Phase words of signed ticks (int64[...]): ``word(−n) = −word(n)`` (to 2^-64 cycles)."""
    n = np.asarray(n, dtype=np.int64)
    neg = n < 0
    w = phase_words(np.abs(n), hi, lo)
    return np.where(neg, np.uint64(0) - w, w)


def origin_rotation(origins: npt.ArrayLike, hi: np.ndarray, lo: np.ndarray) -> np.ndarray:
    """``exp(+2πi f·origin)`` for origins int64[P] (ticks) and frequency words [K] → [P, K]."""
    o = np.asarray(origins, dtype=np.int64).reshape(-1, 1)
    return np.exp(1j * word_to_radians(_signed_words(o, hi[None, :], lo[None, :])))
