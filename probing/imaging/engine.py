"""Probe every pixel of a scan at one shared frequency set (batched, exact phases).

For a lattice set (:class:`~probing.imaging.frequencies.FrequencySet`) the probing sum

    p(Σ n_i F_i) = (1/W) Σ_j exp(−i Σ_i n_i x_ij),   x_ij = 2π·frac(F_i τ_j),

is a type-1 NUFFT over the lattice orders with points ``x_ij`` reduced *exactly* from the
integer ticks (128-bit phase words, :mod:`probing.phase`): the harmonics of a fundamental
are one 1-D NUFFT, the sums/differences of two fundamentals' harmonics one 2-D NUFFT over
their bounding box, whatever the number of frequencies.  Frequencies off the lattice (and a
group whose box would be much larger than the group) use the exact direct sum.  Phases are
then referred to each pixel's common-time origin (:mod:`probing.imaging.align`) by the
exact phase word of ``f·origin``.

Engines: ``"lattice"`` (the above, finufft), ``"direct"`` (the exact direct sum for every
frequency, the reference), ``"opencl"`` (the multi-pixel direct-sum kernel of
:mod:`probing.opencl`).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np
import numpy.typing as npt

from fluxprobe.errors import InputError

from ..direct import probe_words
from ..opencl import OpenCLEngine
from ..opencl import require_available as require_opencl
from ..phase import cycles_words, exact_resolution, phase_words, word_to_radians
from ..tolerance import achievable
from .fset import FrequencySet
from .window import origin_rotation, series_offset

__all__ = ["PixelCoefficients", "PixelEngine", "probe_pixels", "origin_rotation", "ENGINES"]

ENGINES = ("lattice", "direct", "opencl")
_BATCH_MAX = 129  # a 2-D block this short in one dimension: one batched 1-D NUFFT
_BOX_SLACK = 16  # a lattice group goes to the NUFFT if its box ≤ 16·count + 4096 modes


@dataclass(frozen=True)
class PixelCoefficients:
    """Probing measurements of P pixels at K shared frequencies.

    Attributes
    ----------
    dc : float64[P]
        ``N/W`` (photons/s).
    offset : float64[P]
        The constant term of the rendered series (photons/s): ``dc`` less the window means
        of the lines, so that the series integrates to ``N`` over the dwell
        (:func:`probing.imaging.window.series_offset`).
    coefficients : complex128[P, K]
        ``p_f`` (photons/s) with phases relative to each pixel's origin: amplitude
        ``2|p_f|``, phase ``arg p_f``.
    n_timestamps : int64[P]
    window_s : float
    engine : dict
        Engine name, seconds, NUFFT blocks.
    """

    dc: np.ndarray
    offset: np.ndarray
    coefficients: np.ndarray
    n_timestamps: np.ndarray
    window_s: float
    engine: dict = field(default_factory=dict)


@dataclass(frozen=True)
class _Block:
    dims: tuple[int, ...]
    lo: np.ndarray  # int64[D]
    shape: tuple[int, ...]
    rows: np.ndarray  # indices into the set
    flat: np.ndarray  # flat indices into the block grid
    small: int | None = None  # 2-D block with a short dimension: batched 1-D NUFFTs over it


def _blocks(fset: FrequencySet) -> tuple[list[_Block], np.ndarray]:
    """Lattice groups (by the fundamentals they use) and the rows left to the direct sum."""
    orders = fset.orders
    support = orders != 0
    blocks: list[_Block] = []
    direct: list[np.ndarray] = [np.flatnonzero(~support.any(axis=1))]
    keys: dict[tuple[int, ...], list[int]] = {}
    for r in np.flatnonzero(support.any(axis=1)):
        keys.setdefault(tuple(np.flatnonzero(support[r]).tolist()), []).append(int(r))
    # the harmonics of F_d ride along with a 2-D group (d, e) whose e-range is short: they
    # are its e-order-0 transform, so one NUFFT serves both (one setpts/execute less)
    for (d,), rows_d in [(k, v) for k, v in keys.items() if len(k) == 1]:
        for k2 in sorted(k for k in keys if len(k) == 2 and d in k):
            e = k2[1 - k2.index(d)]
            if 2 * int(np.abs(orders[keys[k2], e]).max()) + 1 <= _BATCH_MAX:
                keys[k2] = sorted(keys[k2] + rows_d)
                del keys[(d,)]
                break
    for dims, row_list in sorted(keys.items()):
        rows = np.array(row_list, np.int64)
        sub = orders[np.ix_(rows, np.asarray(dims, np.int64))]
        # modes symmetric about 0 (−h … h): the weights need no centring factor
        h = np.abs(sub).max(axis=0)
        lo = -h
        shape = tuple(int(v) for v in 2 * h + 1)
        if len(dims) > 3 or int(np.prod(shape)) > _BOX_SLACK * rows.size + 4096:
            direct.append(rows)
            continue
        flat = np.ravel_multi_index(tuple((sub - lo).T), shape)
        small = None
        if len(dims) == 2 and min(shape) <= _BATCH_MAX:
            small = int(np.argmin(shape))
        blocks.append(_Block(dims, lo.astype(np.int64), shape, rows, flat, small))
    return blocks, np.concatenate(direct).astype(np.int64)


def _plans(blocks: list[_Block], eps: float) -> list:
    import finufft  # deferred: heavy (finufft, a native library)

    plans = []
    for b in blocks:
        if b.small is None:
            shape, n_trans = b.shape, 1
        else:
            shape, n_trans = (b.shape[1 - b.small],), b.shape[b.small]
        plans.append(
            finufft.Plan(
                1,
                shape,
                n_trans=n_trans,
                eps=achievable(eps, shape),  # never below finufft's floor for the shape
                isign=-1,
                modeord=0,
                nthreads=1,
                dtype="complex128",
            )  # fmt: skip
        )
    return plans


#: (fundamental words (hi, lo), blocks, their finufft plans, the rows probed directly)
_Lattice = tuple[list[tuple[np.ndarray, np.ndarray]], list[_Block], list, np.ndarray]


def _lattice_pixel(
    ticks: np.ndarray, lattice: _Lattice, hi: np.ndarray, lo: np.ndarray, w: float, k: int
) -> np.ndarray:
    """One pixel's coefficients: the lattice blocks by NUFFT, the rest by direct sums;
    ``lattice`` is ``(fundamental words, blocks, their plans, direct rows)``."""
    fund_words, blocks, plans, direct_rows = lattice
    out = np.empty(k, np.complex128)
    x = [word_to_radians(phase_words(ticks, h, l_)) for h, l_ in fund_words]
    c = np.full(ticks.size, 1.0 / w, np.complex128)
    for b, plan in zip(blocks, plans):
        xs = [x[d] for d in b.dims]
        if b.small is None:
            plan.setpts(*xs)
            grid = plan.execute(c)
        else:
            # weights e^{−i m y}/W for m = −h … h (powers of e^{−i y}), NUFFT over the other
            y = xs[b.small]
            h = b.shape[b.small] // 2
            z = np.exp(-1j * y)
            wts = np.empty((2 * h + 1, ticks.size), np.complex128)
            wts[h] = c
            for m in range(1, h + 1):
                wts[h + m] = wts[h + m - 1] * z
                wts[h - m] = wts[h - m + 1] * np.conj(z)
            plan.setpts(xs[1 - b.small])
            grid = plan.execute(wts)  # [2h+1, N_big]
            if b.small == 1:
                grid = grid.T
        out[b.rows] = grid.ravel()[b.flat]
    if direct_rows.size:
        out[direct_rows] = probe_words(ticks, hi[direct_rows], lo[direct_rows], w)
    return out


@dataclass(frozen=True)
class PixelEngine:
    """How :func:`probe_pixels` computes the coefficients.

    Attributes
    ----------
    name : {"lattice", "direct", "opencl"}
    eps : float
        finufft tolerance, relative to Σ|weights| = N/W: 1e-9 is ``1e-9·√N`` of the noise
        level √N/W.
    workers : int
        Threads sharing the pixels (finufft and numpy release the GIL).
    """

    name: str = "lattice"
    eps: float = 1e-9
    workers: int = 1


def _probe_opencl(
    pix: list[np.ndarray],
    counts: np.ndarray,
    w: float,
    hi: np.ndarray,
    lo: np.ndarray,
    coef: np.ndarray,
    info: dict,
) -> None:
    require_opencl("engine opencl")  # asked for explicitly: no silent numpy fallback
    eng = OpenCLEngine()
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    allt = np.concatenate(pix) if pix else np.zeros(0, np.int64)
    coef[:] = eng.probe_pixels(allt, offsets, w, hi, lo)
    info["device"] = eng.describe() if hasattr(eng, "describe") else type(eng).__name__


def _probe_numpy(
    pix: list[np.ndarray],
    fset: FrequencySet,
    q: Fraction,
    w: float,
    engine: PixelEngine,
    coef: np.ndarray,
    info: dict,
    progress: Callable[[int, int], None] | None,
) -> None:
    """The lattice (NUFFT blocks) or direct engine, the pixels shared by threads."""
    n_pix, k = len(pix), fset.size
    hi, lo = cycles_words(fset.frequencies, q)
    if engine.name == "lattice":
        blocks, direct_rows = _blocks(fset)
        fund_words = list(zip(*cycles_words(fset.fundamentals, q)))
        info["blocks"] = [{"fundamentals": list(b.dims), "modes": list(b.shape)} for b in blocks]
        info["direct_frequencies"] = int(direct_rows.size)
    done = [0]

    def run(chunk: Iterable[int]) -> None:  # one worker: its own finufft plans
        if engine.name == "lattice":
            lattice = (fund_words, blocks, _plans(blocks, engine.eps), direct_rows)
        else:
            lattice = None
        for p in chunk:
            t = pix[p]
            if t.size:
                if lattice is not None:
                    coef[p] = _lattice_pixel(t, lattice, hi, lo, w, k)
                else:
                    coef[p] = probe_words(t, hi, lo, w)
            done[0] += 1
            if progress is not None:
                progress(done[0], n_pix)

    n_workers = max(1, min(int(engine.workers), n_pix))
    info["workers"] = n_workers
    if n_workers == 1:
        run(range(n_pix))
    else:  # finufft and numpy release the GIL: threads share the pixels
        chunks = [range(i, n_pix, n_workers) for i in range(n_workers)]
        with ThreadPoolExecutor(n_workers) as ex:
            list(ex.map(run, chunks))


def probe_pixels(
    pixel_ticks: Sequence[npt.ArrayLike],
    fset: FrequencySet,
    *,
    resolution_s: float | Fraction | str,
    window_s: float | Fraction | str,
    origins: npt.ArrayLike | None = None,
    engine: PixelEngine | None = None,
    progress: Callable[[int, int], None] | None = None,
    window_offset: bool = True,
) -> PixelCoefficients:
    """Probe every pixel at the shared set (see the module docstring).

    Parameters
    ----------
    pixel_ticks : sequence of int64[M_p]
        Each pixel's ticks from its own start (sorted, in ``[0, W/Q)``).
    fset : FrequencySet
    resolution_s : float, Fraction or str
        Tick Q (s).
    window_s : float, Fraction or str
        Dwell W (s), the same for every pixel (exact: a float is read as its shortest
        decimal; it sets the window means behind ``offset``).
    origins : int64[P], optional
        Tick (in each pixel's own ticks, may lie outside the dwell) of the common time
        origin; phases are referred to it (default 0: the pixel's start).
    engine : PixelEngine, optional
        Engine, finufft tolerance, threads (default ``PixelEngine()``: the lattice, 1e-9,
        one thread).
    progress : callable(done, total), optional
    window_offset : bool
        Compute ``offset`` (the series' constant over the dwell); False leaves it NaN
        (callers that need the coefficients only, e.g. a comb-power search).

    Returns
    -------
    PixelCoefficients
    """
    engine = engine or PixelEngine()
    if engine.name not in ENGINES:
        raise InputError(f"engine must be one of {ENGINES}, got {engine.name!r}")
    t0 = time.perf_counter()
    q = exact_resolution(resolution_s)
    w_exact = exact_resolution(window_s, name="window_s")
    w = float(w_exact)
    pix = [np.asarray(t, dtype=np.int64) for t in pixel_ticks]
    n_pix, k = len(pix), fset.size
    o = np.zeros(n_pix, np.int64) if origins is None else np.asarray(origins, np.int64)
    if o.shape != (n_pix,):
        raise InputError(f"origins must have one entry per pixel ({n_pix}), got {o.shape}")
    hi, lo = cycles_words(fset.frequencies, q)
    counts = np.array([t.size for t in pix], np.int64)
    coef = np.zeros((n_pix, k), np.complex128)
    info: dict = {"name": engine.name}
    if engine.name == "opencl":
        _probe_opencl(pix, counts, w, hi, lo, coef, info)
    else:
        _probe_numpy(pix, fset, q, w, engine, coef, info, progress)
    if window_offset:
        offset = series_offset(counts / w, fset.frequencies, coef, window_s=w_exact)  # own time
    else:
        offset = np.full(n_pix, np.nan)
    if np.any(o != 0):
        for p0 in range(0, n_pix, 256):
            coef[p0 : p0 + 256] *= origin_rotation(o[p0 : p0 + 256], hi, lo)
    info["seconds"] = time.perf_counter() - t0
    return PixelCoefficients(counts / w, offset, coef, counts, w, info)
