"""Render aligned per-pixel flux functions as video frames, exactly, at any frame rate.

A frame is the mean flux over its interval: for ``φ_p(T) = dc_p + Σ_k A_pk cos(2π f_k T +
φ_pk)`` (T in seconds of common time) and frame ``n`` covering ``[T0 + n/F, T0 + (n+1)/F]``

    mean_pn = dc_p + Σ_k A_pk · sinc(f_k/F) · cos(2π f_k m_n + φ_pk),   m_n = T0 + (n+½)/F,

(``sinc(x) = sin(πx)/(πx)``: the exact integral of each cosine, no difference of sines that
would cancel at picosecond frames).  The phases ``f_k·m_n`` are reduced exactly: ``frac(f·T0)``
in rational arithmetic and ``frac((2n+1)·f/(2F))`` with 128-bit phase words
(:mod:`probing.phase`), so a 4 ps frame 0.1 s into the dwell of a 15 GHz line keeps its
phase to 2^-64 cycles.  The sum is one complex matrix product per block of pixels.

:func:`histogram_frames` is the TCSPC baseline (seed Fig. 13): each pixel's aligned ticks
histogrammed over the sync period, played back periodically.  :func:`tone_map` normalises
frames for display (by the maximum or a percentile, gamma 1/2.2, gain).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from fractions import Fraction

import numpy as np
import numpy.typing as npt

from fluxprobe.errors import InputError

from ..phase import TWO64, cycles_words, exact_resolution, phase_words, word_to_radians

#: a time or a rate, exactly: a float, a Fraction or a decimal str
_Exact = float | Fraction | str

__all__ = ["frame_means", "frame_times", "histogram_frames", "tone_map", "MAX_FRAMES"]

MAX_FRAMES = 100_000


def _exact(x: _Exact, name: str) -> Fraction:
    if isinstance(x, Fraction):
        return x
    if isinstance(x, str):
        try:
            return Fraction(x)
        except (ValueError, ZeroDivisionError):
            raise InputError(f"{name} must be a number, got {x!r}") from None
    v = float(x)
    if not math.isfinite(v):
        raise InputError(f"{name} must be finite, got {x!r}")
    return Fraction(repr(v))


def frame_times(start_s: _Exact, fps: _Exact, n_frames: int) -> tuple[np.ndarray, np.ndarray]:
    """Start and stop (s, float64 for display) of each frame."""
    t0, f = _exact(start_s, "start"), _exact(fps, "fps")
    n = np.arange(int(n_frames))
    return float(t0) + n / float(f), float(t0) + (n + 1) / float(f)


def _check(start_s: _Exact, fps: _Exact, n_frames: int) -> tuple[Fraction, Fraction, int]:
    t0 = _exact(start_s, "start")
    f = _exact(fps, "fps")
    if f <= 0:
        raise InputError(f"fps must be positive, got {float(f)!r}")
    n = int(n_frames)
    if not 1 <= n <= MAX_FRAMES:
        raise InputError(f"frames must be 1..{MAX_FRAMES}, got {n_frames!r}")
    return t0, f, n


def _mid_phases(freqs: np.ndarray, t0: Fraction, fps: Fraction, n: int) -> np.ndarray:
    """``2π·frac(f_k·(T0 + (n+½)/F))`` as radians [N, K], exact to 2^-64 cycles."""
    hi, lo = cycles_words(freqs, 1 / (2 * fps))  # f/(2F) cycles per half-frame
    odd = (2 * np.arange(n, dtype=np.int64) + 1)[:, None]
    w = phase_words(odd, hi[None, :], lo[None, :])
    num, den = t0.numerator, t0.denominator
    w0 = np.empty(freqs.size, np.uint64)
    for i, fk in enumerate(freqs.tolist()):
        p, q = fk.as_integer_ratio()
        w0[i] = ((p * num) % (q * den)) * TWO64 // (q * den)
    return word_to_radians(w + w0[None, :])


def frame_means(
    dc: npt.ArrayLike,
    frequencies: npt.ArrayLike,
    coefficients: npt.ArrayLike,
    *,
    start_s: _Exact,
    fps: _Exact,
    n_frames: int,
    block: int = 512,
) -> np.ndarray:
    """Mean flux of every pixel over consecutive frames (photons/s).

    Parameters
    ----------
    dc : float64[P]
        photons/s.
    frequencies : float64[K]
        Hz.
    coefficients : complex128[P, K]
        ``p_f`` relative to the common origin (``A = 2|p|``, ``φ = arg p``).
    start_s : float, Fraction or str
        Common time of the first frame's start (s, exact; a float is read as its shortest
        decimal).
    fps : float, Fraction or str
        Frames per second (exact as above).
    n_frames : int

    Returns
    -------
    float64[N, P]
        Not clipped: noise can make a frame's mean slightly negative.
    """
    t0, f, n = _check(start_s, fps, n_frames)
    dc = np.asarray(dc, np.float64).ravel()
    fr = np.asarray(frequencies, np.float64).ravel()
    c = np.asarray(coefficients, np.complex128)
    if c.shape != (dc.size, fr.size):
        raise InputError(f"coefficients must be [{dc.size}, {fr.size}], got {c.shape}")
    out = np.empty((n, dc.size))
    out[:] = dc[None, :]
    if fr.size == 0:
        return out
    s = 2.0 * np.sinc(fr / float(f))  # [K]
    nb = max(1, (1 << 22) // fr.size)  # frames per block: [nb, K] phases stay ≤ 64 MB
    for n0 in range(0, n, nb):
        n1 = min(n, n0 + nb)
        # frames n0…n1−1 start at T0 + n0/F: their own exact origin
        e = np.exp(1j * _mid_phases(fr, t0 + Fraction(n0) / f, f, n1 - n0))  # [nb, K]
        for p0 in range(0, dc.size, block):
            blk = c[p0 : p0 + block] * s[None, :]
            out[n0:n1, p0 : p0 + block] += (e @ blk.T).real
    return out


def histogram_frames(
    pixel_ticks: Sequence[npt.ArrayLike],
    origins: npt.ArrayLike,
    *,
    resolution_s: _Exact,
    window_s: float,
    sync_hz: _Exact,
    start_s: _Exact,
    fps: _Exact,
    n_frames: int,
    bin_s: float = 4e-12,
) -> np.ndarray:
    """TCSPC baseline frames [N, P] (photons/s): each pixel's histogram over the sync period.

    Ticks are binned by their exact phase ``frac((τ − origin)·Q·f_sync)`` into
    ``ceil(P/bin_s)`` equal bins of the period; the histogram is played back periodically
    and each frame is its exact mean over the frame interval (float64 times, display use).
    """
    t0, f, n = _check(start_s, fps, n_frames)
    q = exact_resolution(resolution_s)
    fs = exact_resolution(sync_hz, name="sync frequency")
    r = q * fs  # periods per tick
    num, den = r.numerator, r.denominator
    if num * den >= 1 << 62:
        raise InputError("sync frequency and tick give too large a period ratio")
    nb = math.ceil(1 / (fs * exact_resolution(bin_s, name="bin width")))
    w = float(window_s)
    ua = float(t0 * fs) + np.arange(n) * float(fs / f)
    du = float(fs / f)
    out = np.empty((n, len(pixel_ticks)))
    o = np.asarray(origins, np.int64)
    for p, t in enumerate(pixel_ticks):
        d = np.asarray(t, np.int64) - o[p]
        rem = ((d % den) * (num % den)) % den
        k = (rem * nb) // den
        rates = np.bincount(k, minlength=nb)[:nb] * (nb / w)
        cum = np.concatenate([[0.0], np.cumsum(rates)]) / nb  # ∫ over [0, j/nb) periods
        out[:, p] = (_periodic_integral(ua + du, ua, cum, nb)) / du
    return out


def _periodic_integral(ub: np.ndarray, ua: np.ndarray, cum: np.ndarray, nb: int) -> np.ndarray:
    """∫_{ua}^{ub} of the periodic step function with cumulative table ``cum`` (periods)."""
    base = np.floor(ua)
    return _g(ub - base, cum, nb) - _g(ua - base, cum, nb)


def _g(u: np.ndarray, cum: np.ndarray, nb: int) -> np.ndarray:
    whole = np.floor(u)
    v = (u - whole) * nb
    j = np.minimum(np.floor(v).astype(np.int64), nb - 1)
    step = cum[j + 1] - cum[j]
    return whole * cum[-1] + cum[j] + (v - j) * step


def tone_map(
    frames: npt.ArrayLike,
    *,
    norm: str | float = "max",
    gamma: float = 1 / 2.2,
    gain: float = 1.0,
    reference: npt.ArrayLike | None = None,
) -> np.ndarray:
    """Display values in [0, 1]: ``clip(gain·(x/scale))^gamma``.

    Parameters
    ----------
    frames : float64[...]
        Mean flux (photons/s).
    norm : "max" or float
        Scale by the maximum, or by this percentile (0–100) of ``reference`` (default the
        frames themselves); the seed normalises by the maximum and takes the power 1/2.2.
    gamma, gain : float
    """
    x = np.asarray(frames, np.float64)
    ref = x if reference is None else np.asarray(reference, np.float64)
    ref = ref[np.isfinite(ref)]
    if norm == "max":
        scale = float(ref.max()) if ref.size else 0.0
    else:
        pct = float(norm)
        if not 0 < pct <= 100:
            raise InputError(f"percentile must be in (0, 100], got {norm!r}")
        scale = float(np.percentile(ref, pct)) if ref.size else 0.0
    if not gamma > 0:
        raise InputError(f"gamma must be positive, got {gamma!r}")
    if not scale > 0:
        return np.zeros_like(x)
    y = np.clip(np.nan_to_num(x / scale * float(gain)), 0.0, 1.0)
    return y ** float(gamma)
