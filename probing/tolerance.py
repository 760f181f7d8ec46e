"""What finufft can achieve: the smallest tolerance it accepts for a transform's shape.

finufft 2.6 made a tolerance below its rounding floor a hard error (``RuntimeError: FINUFFT
eps tolerance too small to achieve``, error 26); before, it was the warning ``ier = 1`` and
the transform ran at the floor's accuracy.  The floor depends on the release, the precision,
the transform type, the longest mode dimension (for type 3: the product of the points' and
targets' half-widths) and the upsampling factor.  Measured on finufft 2.6.0 (this 2-core VM):

======================  ============================  =========================
transform               floor                         e.g.
======================  ============================  =========================
type 1, double, auto σ  ``0.35·ε₆₄·N``                N = 2^20: 8.2e-11
type 1, double, σ 1.25  ≈ 400× higher                 N = 4096: 1.3e-10
type 1, float32         ``0.35·ε₃₂·N``                N = 4096: 1.7e-4
type 3, double          by ``X·S``                    X·S = 10^6: 2.4e-13
======================  ============================  =========================

so nothing here is a constant: every floor is **asked of the installed library**, by
building a plan and setting points of the same shape and extent (a few points: the check is
made before any spreading), bisecting the tolerance on a small shape of the same kind, and
confirming (raising or lowering it, to a factor 1.5) on the real shape.  Results are cached per
shape bucket (mode counts rounded up to powers of two, which only raises the floor), so a
process pays a few milliseconds per kind of transform (≈ 0.2 s for the first 2^23-mode one).

:func:`achievable` is what callers use: ``max(eps, MARGIN · floor)``.  The accuracy a
result claims is then the tolerance actually used (callers record it), not the one asked.
``tests/probing/test_tolerance.py`` builds and runs transforms at :func:`achievable` over a
range of shapes on the installed release and measures their errors against exact sums, so a
release that moves the floor again fails there first.
"""

from __future__ import annotations

import contextlib
import math
import os
import threading
import warnings
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np

__all__ = ["MARGIN", "achievable", "achievable_type3", "floor", "floor_type3", "machine_eps"]

#: Factor above the library's measured floor handed to it (room for the floor's own
#: rounding of the fine-grid length, which a bucket does not see).
MARGIN = 1.25
#: Mode count of the cheap shape the floor is first bisected on.
_SMALL = 1024
_cache: dict[tuple, float] = {}
_lock = threading.RLock()


def machine_eps(precision: str) -> float:
    """ε of the transform's real type (``"double"``/``"float64"`` or ``"float32"``)."""
    return float(np.finfo(np.float32 if _single(precision) else np.float64).eps)


def _single(precision: str) -> bool:
    if precision in ("double", "float64", "complex128"):
        return False
    if precision in ("single", "float32", "complex64"):
        return True
    raise ValueError(f"precision must be double/float64 or single/float32, got {precision!r}")


def _bucket(n: int) -> int:
    return 1 << max(0, math.ceil(math.log2(max(int(n), 1))))


@contextlib.contextmanager
def _quiet_stderr() -> Iterator[None]:
    """finufft's C++ prints its refusal on fd 2; a probe's refusals are expected, not news."""
    try:
        saved = os.dup(2)
    except OSError:  # no fd 2 (a detached daemon): nothing to hide
        yield
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)


def _accepts(eps: float, single: bool, dims: tuple[int, ...], upsampfac: float) -> bool:
    """Does finufft plan a type-1 transform of ``dims`` modes at ``eps`` and set points?"""
    # deferred: heavy (finufft, a native library)
    import finufft  # heavy, optional until a transform is asked for

    real: type[np.floating[Any]] = np.float32 if single else np.float64
    opts: dict[str, Any] = {"upsampfac": upsampfac} if upsampfac else {}
    pts = [np.array([-3.0, 0.5, 3.0], dtype=real) for _ in dims]
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # finufft < 2.6: the floor is a warning (ier 1)
            plan = finufft.Plan(
                1, dims, eps=eps, isign=-1, dtype=np.complex64 if single else np.complex128,
                nthreads=1, **opts,
            )  # fmt: skip
            plan.setpts(*pts)
    except (RuntimeError, Warning, ValueError):
        return False
    return True


def _accepts3(eps: float, single: bool, x_half: float, s_half: float) -> bool:
    # deferred: heavy (finufft, a native library)
    import finufft  # heavy, optional until a transform is asked for

    real: type[np.floating[Any]] = np.float32 if single else np.float64
    x = np.array([-x_half, 0.0, x_half], dtype=real)
    s = np.array([-s_half, 0.0, s_half], dtype=real)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            plan = finufft.Plan(
                3, 1, eps=eps, isign=-1, dtype=np.complex64 if single else np.complex128,
                nthreads=1,
            )  # fmt: skip
            plan.setpts(x, s=s)
    except (RuntimeError, Warning, ValueError):
        return False
    return True


def _bisect(
    accepts: Callable[[float], bool], lo_exp: float, hi_exp: float, steps: int = 14
) -> float:
    """Smallest ``10^e`` in ``[10^lo, 10^hi]`` that ``accepts`` (``10^hi`` if none below)."""
    if accepts(10.0**lo_exp):
        return 10.0**lo_exp
    for _ in range(steps):
        mid = 0.5 * (lo_exp + hi_exp)
        if accepts(10.0**mid):
            hi_exp = mid
        else:
            lo_exp = mid
    return 10.0**hi_exp


def _confirm(accepts: Callable[[float], bool], guess: float, eps_m: float) -> float:
    """From ``guess``, the real shape's floor to within a factor 1.5: raised by factors of
    1.5 until the shape accepts it (at most 0.5), else lowered while it still does (the
    floor may grow more slowly than the shape)."""
    eps = guess
    if accepts(eps):
        for _ in range(12):
            if eps / 1.5 < eps_m or not accepts(eps / 1.5):
                break
            eps /= 1.5
        return eps
    while not accepts(eps):
        if eps >= 0.5:
            raise RuntimeError("finufft accepts no tolerance below 0.5 for this transform")
        eps = min(0.5, eps * 1.5)
    return eps


def _measured(key: tuple, size: int, accepts: Callable[[float, int], bool], eps_m: float) -> float:
    """The floor of a transform kind whose floor grows with ``size`` (a power of two): bisect
    on ``min(size, _SMALL)``, scale linearly (the rounding of phases grows with the grid),
    and confirm (to a factor 1.5) on ``size`` itself."""
    with _lock:
        if key in _cache:
            return _cache[key]
        small = min(size, _SMALL)
        skey = (*key[:-1], small)
        with _quiet_stderr():
            if skey not in _cache:
                _cache[skey] = _bisect(lambda e: accepts(e, small), math.log10(eps_m) - 0.5, -0.5)
            if size != small:
                guess = _cache[skey] * size / small
                _cache[key] = _confirm(lambda e: accepts(e, size), guess, eps_m)
        return _cache[key]


def floor(
    n_modes: int | tuple[int, ...], precision: str = "double", upsampfac: float = 0.0
) -> float:
    """Smallest tolerance the installed finufft accepts for a type-1/2 transform.

    Parameters
    ----------
    n_modes : int or tuple of int
        Modes per dimension (1 to 3 dimensions).
    precision : {"double", "float32"}
    upsampfac : float
        finufft's ``upsampfac`` (σ); 0 lets finufft choose, as it does by default.

    Returns
    -------
    float
        The floor for the shape's bucket (modes rounded up to powers of two): at or above
        the library's own floor for ``n_modes``.
    """
    dims = (n_modes,) if isinstance(n_modes, int | np.integer) else tuple(n_modes)
    single = _single(precision)
    bucket = tuple(_bucket(d) for d in dims)
    longest = max(bucket)

    def accepts(eps: float, size: int) -> bool:  # the shape scaled to longest side `size`
        shape = tuple(max(1, d * size // longest) for d in bucket)
        return _accepts(eps, single, shape, upsampfac)

    key = ("t1", single, float(upsampfac), tuple(d * 1.0 / longest for d in bucket), longest)
    return _measured(key, longest, accepts, machine_eps(precision))


def floor_type3(x_half: float, s_half: float, precision: str = "double") -> float:
    """Smallest tolerance finufft accepts for a 1-D type-3 transform whose points lie within
    ``x_half`` of their centre and targets within ``s_half`` of theirs (by ``X·S`` bucket:
    finufft's inner grid, and so its floor, grows with the product)."""
    single = _single(precision)
    size = _bucket(math.ceil(max(float(x_half) * float(s_half), 1.0)))

    def accepts(eps: float, xs: int) -> bool:
        r = math.sqrt(xs)
        return _accepts3(eps, single, r, r)

    return _measured(("t3", single, size), size, accepts, machine_eps(precision))


def achievable(
    eps: float,
    n_modes: int | tuple[int, ...],
    precision: str = "double",
    upsampfac: float = 0.0,
) -> float:
    """``max(eps, MARGIN·floor)``: the tolerance to hand finufft for this type-1/2 shape."""
    return max(float(eps), MARGIN * floor(n_modes, precision, upsampfac))


def achievable_type3(eps: float, x_half: float, s_half: float, precision: str = "double") -> float:
    """``max(eps, MARGIN·floor_type3)`` for a 1-D type-3 transform of these extents."""
    return max(float(eps), MARGIN * floor_type3(x_half, s_half, precision))
