"""Exact phase arithmetic on integer ticks.

The phase of Fourier probing, ``f·τ`` cycles with ``τ = n·Q``, reaches 10^15 cycles for an
hour-long stream at 1 ps probed near 125 GHz; float64 keeps 0.1 cycle of that and float32
nothing (DESIGN.md, numerical rules).  We therefore never form ``f·τ`` in floating point.
Instead the number of cycles per tick, ``c = f·Q``, is held as a 128-bit binary fraction
``C = floor(c·2^128) mod 2^128`` in two unsigned 64-bit words, and the phase of tick ``n`` is

    frac(n·c) ≈ (n·C mod 2^128) / 2^128,

computed with wrapping uint64 arithmetic.  Only the top 64 bits of the product are kept (the
"phase word" ``w``, phase = w/2^64 cycles); the neglected low word and the truncation of ``c``
together contribute less than ``n·2^-128 + 2^-64`` cycles, i.e. < 10^-20 cycles for any
n < 2^63.  The word converts to radians in [-π, π) through its signed view, which rounds to
float64 once (error ≤ 2^-54 cycles).

Exact values.  A frequency is a float64, which is an exact binary rational; it is used as
such.  The tick resolution multiplies tick counts of up to 10^16, so its float64 rounding
(relative 10^-17) would already shift the phase by 0.02 cycles: it is interpreted as the
shortest decimal that round-trips to the given float (``4e-12`` means exactly 4 ps), see
:func:`exact_resolution`.  Times in seconds are ``n·Q`` with that exact ``Q``.
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np

from fluxprobe.errors import InputError

__all__ = [
    "TWO64",
    "TWO128",
    "exact_resolution",
    "parse_exact",
    "cycles_word",
    "cycles_words",
    "grid_words",
    "mulhi64",
    "phase_words",
    "split_word",
    "word_to_radians",
    "word_to_cycles",
]

TWO64 = 1 << 64
TWO128 = 1 << 128
_MASK64 = TWO64 - 1
_M32 = np.uint64(0xFFFFFFFF)
_S32 = np.uint64(32)
_RAD_PER_WORD = 2.0 * math.pi / 2.0**64
#: ticks per block of :func:`phase_words` on a long 1-D array
_WORD_BLOCK = 1 << 16


def exact_resolution(resolution_s: float | Fraction | str, *, name: str = "resolution") -> Fraction:
    """The exact value of a positive quantity such as the tick length in seconds.

    Parameters
    ----------
    resolution_s : float, Fraction or str
        A float is read as the shortest decimal that round-trips to it (``4e-12`` →
        exactly 4/10^12 s); a Fraction, or a decimal or fraction string (``"1/256e9"``,
        :func:`parse_exact`), is exact.
    name : str
        What the value is, for error messages ("resolution", "sync frequency", …).

    Returns
    -------
    Fraction
        Positive rational number.
    """
    if isinstance(resolution_s, Fraction):
        q = resolution_s
    elif isinstance(resolution_s, str):
        q = parse_exact(resolution_s, name=name)
    else:
        x = float(resolution_s)
        if not math.isfinite(x):
            raise InputError(f"{name} must be a finite number, got {x!r}")
        q = Fraction(repr(x))
    if q <= 0:
        raise InputError(f"{name} must be positive, got {float(q)!r}")
    return q


def parse_exact(text: str | Fraction, *, name: str = "value") -> Fraction:
    """The exact number a decimal text writes: ``"4e-12"``, ``"0.000…0390625"``, or a
    fraction of two decimals ``"1/256e9"``; every digit is kept (no float on the way).

    Raises
    ------
    InputError
        One line naming ``name``: not a number, or division by zero.
    """
    num, slash, den = str(text).strip().partition("/")
    try:
        return Fraction(num.strip()) / (Fraction(den.strip()) if slash else 1)
    except ZeroDivisionError:
        raise InputError(f"{name}: division by zero in {text!r}") from None
    except ValueError:
        raise InputError(
            f"{name}: not a number: {text!r} (a decimal such as 4e-12, or a fraction "
            "such as 1/256e9)"
        ) from None


def cycles_word(cycles_per_tick: Fraction) -> int:
    """128-bit fixed-point word of a number of cycles per tick: floor(c·2^128) mod 2^128."""
    return (cycles_per_tick.numerator * TWO128 // cycles_per_tick.denominator) % TWO128


def split_word(word: int) -> tuple[np.uint64, np.uint64]:
    """A 128-bit word (any Python int, reduced mod 2^128) as (hi, lo) uint64 scalars."""
    word %= TWO128
    return np.uint64(word >> 64), np.uint64(word & _MASK64)


def cycles_words(freqs_hz: np.ndarray, resolution: Fraction) -> tuple[np.ndarray, np.ndarray]:
    """Phase-increment words (hi, lo) for arbitrary float64 frequencies.

    Parameters
    ----------
    freqs_hz : float64[K]
        Frequencies in Hz; each float64 value is taken as the exact binary rational it is.
    resolution : Fraction
        Exact tick length in seconds (:func:`exact_resolution`).

    Returns
    -------
    hi, lo : uint64[K]
        ``floor(f·Q·2^128) mod 2^128`` split in two words.
    """
    f = np.asarray(freqs_hz, dtype=np.float64).ravel()
    a, b = resolution.numerator, resolution.denominator
    hi = np.empty(f.size, dtype=np.uint64)
    lo = np.empty(f.size, dtype=np.uint64)
    for i, fi in enumerate(f.tolist()):
        p, q = fi.as_integer_ratio()
        w = (p * a * TWO128 // (q * b)) % TWO128
        hi[i] = w >> 64
        lo[i] = w & _MASK64
    return hi, lo


def grid_words(start: int, step: int, count: int) -> tuple[np.ndarray, np.ndarray]:
    """Words of the arithmetic grid ``start + k·step`` (mod 2^128), k = 0..count-1.

    The grid is exact in 128-bit arithmetic; each word is formed without accumulation.
    """
    k = np.arange(count, dtype=np.uint64)
    s_hi, s_lo = split_word(start)
    d_hi, d_lo = split_word(step)
    lo_k = k * d_lo  # wraps mod 2^64 as intended
    carry_k = mulhi64(k, d_lo)
    lo = s_lo + lo_k
    carry = (lo < s_lo).astype(np.uint64)
    hi = s_hi + k * d_hi + carry_k + carry
    return hi, lo


def mulhi64(a: np.ndarray, b: np.ndarray | np.uint64) -> np.ndarray:
    """High 64 bits of the 128-bit product of unsigned 64-bit integers (elementwise)."""
    a = np.asarray(a, dtype=np.uint64)
    b = np.asarray(b, dtype=np.uint64)
    a0 = a & _M32
    a1 = a >> _S32
    b0 = b & _M32
    b1 = b >> _S32
    p00 = a0 * b0
    p01 = a0 * b1
    p10 = a1 * b0
    p11 = a1 * b1
    mid = (p00 >> _S32) + (p01 & _M32) + (p10 & _M32)
    return p11 + (p01 >> _S32) + (p10 >> _S32) + (mid >> _S32)


def phase_words(
    ticks: np.ndarray | np.integer, hi: np.ndarray | np.uint64, lo: np.ndarray | np.uint64
) -> np.ndarray:
    """Top 64 bits of ``n·C mod 2^128``: the phase of each tick in units of 2^-64 cycles.

    Broadcasts: ``ticks[M]`` with scalar words gives ``uint64[M]``; ``ticks[1, M]`` with
    ``hi[K, 1], lo[K, 1]`` gives ``uint64[K, M]``.
    """
    n = np.asarray(ticks)
    h = np.asarray(hi, dtype=np.uint64)
    lw = np.asarray(lo, dtype=np.uint64)
    if n.ndim == 1 and n.size > 2 * _WORD_BLOCK and h.ndim == 0 and lw.ndim == 0:
        # blocks that stay in cache: mulhi64's dozen temporaries of a whole stream make it
        # memory-bound (measured 6-10x slower at 3·10⁶ ticks); same words bit for bit
        out = np.empty(n.size, dtype=np.uint64)
        for a in range(0, n.size, _WORD_BLOCK):
            m = n[a : a + _WORD_BLOCK].astype(np.uint64, copy=False)
            np.add(m * h, mulhi64(m, lw), out=out[a : a + _WORD_BLOCK])
        return out
    n = n.astype(np.uint64, copy=False)
    return n * h + mulhi64(n, lw)


def word_to_radians(w: np.ndarray) -> np.ndarray:
    """Phase word → radians in [-π, π) (float64)."""
    return np.asarray(w, dtype=np.uint64).view(np.int64) * _RAD_PER_WORD


def word_to_cycles(w: np.ndarray) -> np.ndarray:
    """Phase word → cycles in [-0.5, 0.5) (float64)."""
    return np.asarray(w, dtype=np.uint64).view(np.int64) * (1.0 / 2.0**64)
