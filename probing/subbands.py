"""What every band-scan engine does with a sub-band once it has its coefficients.

The double-precision engines (:mod:`probing.nufft`) and the float32 detection tier
(:mod:`probing.nufft32`) share this: the DC lobe removed next to DC, the CFAR decision
(Eq. 56c) with the kept neighbours, the max-pooled plot envelope (:class:`SubbandPost`),
what a chunk of sub-bands returns (:class:`ChunkScan`), and per-thread scratch arrays.  Its
own module so that the two engines import it, and not each other.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import numpy.typing as npt

from .kernel import window_kernel
from .plan import Band


class _PostSettings(Protocol):
    """What :class:`SubbandPost` reads of a :class:`probing.nufft.NufftSettings` (a
    protocol: probing.nufft imports this module)."""

    @property
    def envelope_points(self) -> int: ...
    @property
    def margin(self) -> int: ...


__all__ = [
    "MEASURE_MAX_B",
    "ChunkScan",
    "SubbandPost",
    "dc_lobe_limit",
    "fftw_measure",
    "scratch",
]

_SCRATCH = threading.local()


#: FFTW_MEASURE planning time grows steeply with size (measured: 5 s at 2^17·1.25 points,
#: 9 s at 2^18, 48 s at 2^20, many minutes at 2^23) while its gain shrinks (≤ 5 % at 2^20),
#: so ``fftw="auto"`` measures only up to this sub-band size.
MEASURE_MAX_B = 1 << 17


def fftw_measure(fftw: str, count: int, b: int, *, big_2d: bool = False) -> bool:
    """Whether a band's finufft plans use FFTW_MEASURE: ``fftw="measure"``, or ``"auto"``
    for bands of ≥ 2·10⁸ frequencies in sub-bands of ≤ :data:`MEASURE_MAX_B` modes (FFTW
    then spends ~5 s once per process and size; larger sizes plan for minutes and gain
    little) — and, with ``big_2d`` (the float32 tier's larger 2-D layouts: ≈ 40 s of
    planning at 2^23, then ~20 % faster transforms), for bands of ≥ 10¹⁰ frequencies."""
    if fftw == "measure":
        return True
    return fftw == "auto" and ((count >= 2e8 and b <= MEASURE_MAX_B) or (big_2d and count >= 1e10))


@dataclass
class ChunkScan:
    """What one chunk of sub-bands keeps."""

    index: np.ndarray
    coeff: np.ndarray
    detected: np.ndarray
    pool_index: np.ndarray
    pool_power: np.ndarray
    count: int
    seconds: float
    stats: dict = field(default_factory=dict)


def dc_lobe_limit(n: int) -> float:
    """|νW| beyond which the DC lobe p_0|K| is < 10^-3 of the noise level √N/W."""
    return 1e3 * math.sqrt(n) / math.pi + 10.0


def scratch(name: str, n: int, dtype: npt.DTypeLike) -> np.ndarray:
    """A per-thread work array of at least ``n`` elements, reused across sub-bands: fresh
    100 MB arrays per 2^23-point sub-band cost ~20 % of the run in page faults."""
    buf = getattr(_SCRATCH, name, None)
    if buf is None or buf.size < n or buf.dtype != dtype:
        buf = np.empty(n, dtype=dtype)
        setattr(_SCRATCH, name, buf)
    return buf[:n]


def _with_neighbours(hit: np.ndarray, m: int, valid: int) -> np.ndarray:
    """The sorted indices within ``m`` of a hit, clipped to ``[0, valid)``: by ``np.unique``
    of the offsets when hits are sparse (the usual case), by a mask when they are dense
    (α near 1, as benchmarks and accuracy tests scan: unique's sort was 1 s of the 9 s of
    ``bench --quick``).  The same array either way."""
    offsets = np.arange(-m, m + 1)
    if hit.size * offsets.size < valid // 16:
        return np.unique(np.clip((hit[:, None] + offsets[None, :]).ravel(), 0, valid - 1))
    mask = np.zeros(valid, dtype=np.bool_)
    for o in offsets.tolist():
        mask[np.clip(hit + o, 0, valid - 1)] = True
    return np.flatnonzero(mask)


class SubbandPost:
    """Per-sub-band post-processing shared by the engines: DC lobe, CFAR, envelope."""

    def __init__(self, band: Band, settings: _PostSettings) -> None:
        win = band.window
        self.band = band
        self.n = win.n
        self.w = win.exposure_s
        w_exact = win.exposure_ticks * win.resolution
        self.thr = band.threshold_power
        self.amp_cut = math.sqrt(self.thr) * (1.0 - 1e-12)
        self.p0 = self.n / self.w
        self.start_w = float(band.start_hz * w_exact)
        self.step_w = float(band.step_hz * w_exact)
        self.lobe_lim = dc_lobe_limit(self.n)
        self.pool = max(1, math.ceil(band.count / settings.envelope_points))
        self.margin = settings.margin
        self.idx: list[np.ndarray] = []
        self.coef: list[np.ndarray] = []
        self.det: list[np.ndarray] = []
        self.pidx: list[np.ndarray] = []
        self.ppow: list[np.ndarray] = []

    def add(self, k0: int, p: np.ndarray) -> None:
        """Threshold and pool one sub-band ``p`` (grid indices ``k0 …``); ``p`` may be
        modified in place and reused by the caller afterwards (kept values are copied).

        Cost matters here (it runs on every coefficient, ~0.3 ms per 2^17): one ``|p|`` pass,
        one comparison, one pooled maximum; the exact ``|p|² ≥ threshold`` decision is made
        only on the candidates ``|p| ≥ √threshold·(1 − 10⁻¹²)``.
        """
        valid = p.size
        if self.start_w + k0 * self.step_w < self.lobe_lim:
            nu_w = self.start_w + (k0 + np.arange(valid, dtype=np.int64)) * self.step_w
            near = nu_w < self.lobe_lim
            p[near] -= self.p0 * window_kernel(nu_w[near])
        amp = np.abs(p, out=scratch("amp", valid, np.float64))
        cand = np.flatnonzero(
            np.greater_equal(amp, self.amp_cut, out=scratch("mask", valid, np.bool_))
        )
        if cand.size:
            pc = p[cand]
            hit = cand[pc.real * pc.real + pc.imag * pc.imag >= self.thr]
            if hit.size:
                keep = _with_neighbours(hit, self.margin, valid)
                pk = p[keep]
                self.idx.append(k0 + keep)
                self.coef.append(pk)
                self.det.append(pk.real * pk.real + pk.imag * pk.imag >= self.thr)
        # envelope: max-pool |p|, pools aligned to the global grid
        pool = self.pool
        g0, g1 = k0 // pool, (k0 + valid - 1) // pool
        groups = np.arange(g0, g1 + 1, dtype=np.int64)
        starts = np.maximum(groups * pool - k0, 0)
        self.pidx.append(groups)
        self.ppow.append(np.maximum.reduceat(amp, starts) ** 2)

    def result(self, count: int, seconds: float) -> ChunkScan:
        def cat(parts: list[np.ndarray], dtype: npt.DTypeLike) -> np.ndarray:
            return np.concatenate(parts) if parts else np.zeros(0, dtype)

        return ChunkScan(
            cat(self.idx, np.int64),
            cat(self.coef, np.complex128),
            cat(self.det, bool),
            cat(self.pidx, np.int64),
            cat(self.ppow, np.float64),
            count,
            seconds,
        )
