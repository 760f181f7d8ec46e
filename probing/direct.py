"""Fourier probing at given frequencies, by exact direct summation.

Implements the Fourier probing measurement of the seed (Proposition 1 with
``p_f(t) = e^{-2πift}/W``, Corollary 1, Eq. 52):

    p_f = (1/W) Σ_{τ ∈ T, τ < W} exp(−2πi f τ),

whose expectation is the Fourier coefficient ``(1/W)∫_0^W φ(t) e^{−2πift} dt`` of the flux;
a component ``a·cos(2πft + φ)`` gives ``p_f ≈ (a/2)·e^{iφ}``, hence amplitude ``2|p_f|`` and
phase ``arg p_f`` (DESIGN.md).  The phase of every term is reduced exactly on integer ticks
(:mod:`probing.phase`), so the result does not depend on how long the stream is.

This is the reference engine: its cost is M·K sine/cosine pairs.  Work is done in blocks of
at most ``block`` elements so memory stays bounded for any M and K.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, overload

import numpy as np
from numpy.typing import ArrayLike

from fluxprobe.errors import AliasingError, InputError

from .phase import cycles_words, phase_words, word_to_radians
from .stream import Stream

__all__ = ["OracleResult", "check_frequencies", "probe", "probe_oracle", "probe_words"]

_BLOCK = 1 << 21


def check_frequencies(
    freqs_hz: ArrayLike, stream: Stream, *, allow_aliasing: bool = False
) -> np.ndarray:
    """Validate probing frequencies (Hz) against the stream's Nyquist limit 1/(2Q).

    Returns the frequencies as a contiguous float64 array.

    Raises
    ------
    InputError
        Non-finite or negative frequencies, or an empty set.
    AliasingError
        A frequency above 1/(2Q) (Proposition 2), unless ``allow_aliasing``.
    """
    f = np.ascontiguousarray(np.asarray(freqs_hz, dtype=np.float64).ravel())
    if f.size == 0:
        raise InputError("no frequencies to probe")
    bad = np.flatnonzero(~np.isfinite(f))
    if bad.size:
        raise InputError(f"frequency at index {bad[0]} is not a finite number: {f[bad[0]]}")
    neg = np.flatnonzero(f < 0)
    if neg.size:
        raise InputError(f"frequency at index {neg[0]} is negative: {f[neg[0]]!r} Hz")
    if not allow_aliasing:
        nyq = stream.nyquist_hz
        over = np.flatnonzero(f > nyq)
        if over.size:
            i = int(over[0])
            raise AliasingError(
                f"frequency {f[i]:.6g} Hz (index {i}) exceeds the Nyquist limit "
                f"1/(2Q) = {nyq:.6g} Hz of the {stream.resolution_s:.3g} s tick and would alias "
                f"(Proposition 2); pass allow_aliasing to probe it anyway"
            )
    return f


@overload
def probe_words(
    ticks: np.ndarray,
    hi: np.ndarray,
    lo: np.ndarray,
    window_s: float,
    *,
    moments: Literal[0] = 0,
    tick_s: float | None = None,
    block: int = _BLOCK,
) -> np.ndarray: ...
@overload
def probe_words(
    ticks: np.ndarray,
    hi: np.ndarray,
    lo: np.ndarray,
    window_s: float,
    *,
    moments: int,
    tick_s: float | None = None,
    block: int = _BLOCK,
) -> np.ndarray | tuple[np.ndarray, ...]: ...
def probe_words(
    ticks: np.ndarray,
    hi: np.ndarray,
    lo: np.ndarray,
    window_s: float,
    *,
    moments: int = 0,
    tick_s: float | None = None,
    block: int = _BLOCK,
) -> np.ndarray | tuple[np.ndarray, ...]:
    """Direct probing sums for frequencies given by their phase words.

    Parameters
    ----------
    ticks : int64[M]
        Timestamps (ticks) inside the window.
    hi, lo : uint64[K]
        128-bit cycles-per-tick words of the frequencies (:func:`probing.phase.cycles_words`).
    window_s : float
        Window W in seconds (the normalisation 1/W).
    moments : {0, 1, 2}
        Also return ``d^k p/df^k`` for k ≤ moments (used by frequency refinement); these
        need ``tick_s``, the tick length as a float (the weights ``(−2πiτ)^k`` are smooth, so
        float64 seconds are accurate there).

    Returns
    -------
    complex128[K] or tuple of them
        ``p_f`` and, if requested, its first and second frequency derivatives (1/Hz, 1/Hz²).
    """
    ticks = np.asarray(ticks, dtype=np.int64)
    hi = np.asarray(hi, dtype=np.uint64).ravel()
    lo = np.asarray(lo, dtype=np.uint64).ravel()
    k_total, m_total = hi.size, ticks.size
    out = [np.zeros(k_total, dtype=np.complex128) for _ in range(moments + 1)]
    if k_total == 0 or m_total == 0:
        return out[0] if moments == 0 else tuple(out)
    if moments and tick_s is None:
        raise InputError("probe_words: moments need tick_s")
    kb = max(1, min(k_total, block // max(1, min(m_total, block))))
    mb = max(1, min(m_total, block // kb))
    for k0 in range(0, k_total, kb):
        k1 = min(k_total, k0 + kb)
        h = hi[k0:k1, None]
        lw = lo[k0:k1, None]
        for m0 in range(0, m_total, mb):
            n = ticks[None, m0 : m0 + mb]
            ang = word_to_radians(phase_words(n, h, lw))
            c = np.cos(ang)
            s = np.sin(ang)
            # exp(−iθ) = cos θ − i sin θ
            out[0][k0:k1] += c.sum(axis=1) - 1j * s.sum(axis=1)
            if moments:
                t = (n * tick_s).astype(np.float64)
                tc = c * t
                ts = s * t
                # d/df e^{−2πifτ} = −2πiτ e^{−2πifτ}
                out[1][k0:k1] += -2j * np.pi * (tc.sum(axis=1) - 1j * ts.sum(axis=1))
                if moments > 1:
                    out[2][k0:k1] += (
                        -4 * np.pi**2 * ((tc * t).sum(axis=1) - 1j * (ts * t).sum(axis=1))
                    )
    inv_w = 1.0 / float(window_s)
    out = [o * inv_w for o in out]
    return out[0] if moments == 0 else tuple(out)


def probe(
    stream: Stream,
    freqs_hz: ArrayLike,
    *,
    window_s: float | None = None,
    allow_aliasing: bool = False,
) -> np.ndarray:
    """Fourier probing measurements ``p_f`` at arbitrary frequencies (exact phase).

    Parameters
    ----------
    stream : Stream
        The timestamps.
    freqs_hz : float64[K]
        Frequencies in Hz, each ≤ 1/(2Q) unless ``allow_aliasing``.
    window_s : float, optional
        Probe only the leading window [0, W) (default: the whole exposure).

    Returns
    -------
    complex128[K]
        ``p_f = (1/W) Σ_{τ<W} exp(−2πifτ)`` in photons per second.
    """
    s = stream if window_s is None else stream.window(window_s)
    f = check_frequencies(freqs_hz, s, allow_aliasing=allow_aliasing)
    hi, lo = cycles_words(f, s.resolution)
    if not s.chunked:
        return probe_words(s.ticks, hi, lo, s.exposure_s)
    out = np.zeros(f.size, dtype=np.complex128)
    for _, ticks in s.chunks():  # linear in the photons: chunk by chunk
        out += probe_words(ticks, hi, lo, 1.0)
    return out / s.exposure_s


@dataclass(frozen=True)
class OracleResult:
    """Known-frequency probing: raw ``2|p_f|`` and ``arg p_f`` for each requested frequency."""

    dc: float
    frequencies: np.ndarray
    amplitudes: np.ndarray
    phases: np.ndarray
    coefficients: np.ndarray
    window_s: float
    n_timestamps: int


def probe_oracle(
    stream: Stream, freqs_hz: ArrayLike, *, allow_aliasing: bool = False
) -> OracleResult:
    """Oracle probing at known frequencies over the whole exposure, no detection.

    Every requested frequency is returned, in order: amplitude ``2|p_f|`` (photons/s) and
    phase ``arg p_f`` (rad); ``dc = N/W``.  A requested frequency of exactly 0 Hz is
    reported with amplitude ``|p_0|`` = N/W and phase 0 (it is the DC term itself).
    """
    f = check_frequencies(freqs_hz, stream, allow_aliasing=allow_aliasing)
    p = probe(stream, f, allow_aliasing=allow_aliasing)
    amp = 2.0 * np.abs(p)
    amp[f == 0] *= 0.5
    return OracleResult(
        dc=stream.n / stream.exposure_s,
        frequencies=f,
        amplitudes=amp,
        phases=np.angle(p),
        coefficients=p,
        window_s=stream.exposure_s,
        n_timestamps=stream.n,
    )
