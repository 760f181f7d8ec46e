"""Banded type-1 NUFFT scanning of a frequency grid (finufft), exact phases, float64.

A band's grid ``f_k = f_0 + k·Δf`` is cut into sub-bands of ``B`` frequencies centred on
``f_c``; for each one

    p_{f_c + mΔf} = (1/W) Σ_j  e^{−2πi f_c τ_j} · e^{−i m x_j},   x_j = 2π·frac(Δf·τ_j),

which is a type-1 NUFFT (isign −1, modes m = −B/2 … B/2−1) with weights
``c_j = e^{−2πi f_c τ_j}``.  Both the weights' phases and the points ``x_j`` are reduced
exactly from integer ticks with 128-bit phase words (:mod:`probing.phase`); nothing is ever
formed as ``f·τ`` in floating point.  The points do not depend on the sub-band, so one
finufft plan serves the whole band.  float64 throughout: finufft's float32 cannot resolve
mode indices of 10^7 (``m·x_j`` loses all digits).

Each sub-band's coefficients are thresholded as soon as they exist and then dropped
(streaming, :class:`BandScan`): memory is O(B + detections), independent of the number of
frequencies scanned.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .errors import Cancelled
from .kernel import window_kernel
from .phase import TWO128, phase_words, word_to_radians
from .plan import Band

__all__ = ["BandScan", "NufftSettings", "scan_band"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class NufftSettings:
    """Settings of the banded NUFFT engine.

    eps : requested finufft tolerance (relative); the achieved error against the exact sum
        is measured by ``fluxprobe bench``.
    sub_band : frequencies per NUFFT call (B); rounded up to an even number.
    upsampfac : finufft's upsampling factor σ (2.0, or 1.25 when the FFT dominates).
    nthreads : threads per call (0 = finufft's default).
    margin : grid neighbours kept on each side of a detection (for refinement).
    envelope_points : number of max-pooled points kept per band for spectrum plots.
    """

    eps: float = 1e-9
    sub_band: int = 1 << 20
    upsampfac: float = 0.0
    nthreads: int = 0
    margin: int = 2
    envelope_points: int = 4096

    def describe(self) -> dict:
        return {
            "eps": self.eps,
            "sub_band": self.sub_band,
            "upsampfac": self.upsampfac or "auto",
            "nthreads": self.nthreads or "auto",
        }


@dataclass
class BandScan:
    """What a band scan keeps: the detected grid points (with neighbours) and an envelope.

    Attributes
    ----------
    index : int64[D]
        Grid indices kept (detections and ``margin`` neighbours), ascending.
    coeff : complex128[D]
        ``p_f`` at those indices, with the window's DC lobe ``p_0·K(f)`` removed.
    detected : bool[D]
        Whether the point passed the CFAR threshold.
    env_freq, env_amp : float64[E]
        Max-pooled ``2|p_f|`` for plotting (frequency of each pool's start, Hz).
    """

    band: Band
    index: np.ndarray
    coeff: np.ndarray
    detected: np.ndarray
    env_freq: np.ndarray
    env_amp: np.ndarray
    runtime_s: float = 0.0
    settings: dict = field(default_factory=dict)

    @property
    def n_detected(self) -> int:
        return int(self.detected.sum())


def _dc_lobe_limit(n: int) -> float:
    """|νW| beyond which the DC lobe p_0|K| is < 10^-3 of the noise level √N/W."""
    return 1e3 * math.sqrt(n) / math.pi + 10.0


def scan_band(
    band: Band,
    settings: NufftSettings | None = None,
    *,
    progress: Callable[[int], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> BandScan:
    """Scan one band with the banded NUFFT and threshold it on the fly (Eq. 56c).

    Parameters
    ----------
    band : Band
        Resolved band (exact grid and window).
    settings : NufftSettings
    progress : callable(int), optional
        Called with the number of frequencies done after each sub-band.
    should_stop : callable() -> bool, optional
        Polled between sub-bands; a True answer raises :class:`~probing.errors.Cancelled`.
    """
    import finufft

    t0 = time.perf_counter()
    settings = settings or NufftSettings()
    win = band.window
    ticks = win.ticks
    n = win.n
    w = win.exposure_s
    w_exact = win.exposure_ticks * win.resolution
    thr = band.threshold_power
    p0 = n / w
    b_size = int(min(settings.sub_band, band.count + (band.count & 1)))
    b_size += b_size & 1
    step_word = band.step_word
    start_word = band.start_word
    x = word_to_radians(phase_words(ticks, np.uint64(step_word >> 64),
                                    np.uint64(step_word & ((1 << 64) - 1))))
    upsamp = settings.upsampfac
    if not upsamp:
        # FFT-dominated (few points per mode): the smaller grid wins.
        # (σ = 1.25 cannot reach tolerances below ~1e-9: its kernel width caps at 16)
        upsamp = 1.25 if (n < b_size // 8 and settings.eps >= 1e-9) else 2.0
    opts = {"upsampfac": upsamp, "modeord": 0}
    if settings.nthreads:
        opts["nthreads"] = settings.nthreads
    plan = finufft.Plan(1, (b_size,), n_trans=1, eps=settings.eps, isign=-1,
                        dtype="complex128", **opts)
    plan.setpts(x)
    start_w = float(band.start_hz * w_exact)
    step_w = float(band.step_hz * w_exact)
    lobe_lim = _dc_lobe_limit(n)
    pool = max(1, math.ceil(band.count / settings.envelope_points))
    idx_parts, coef_parts, det_parts = [], [], []
    env_f, env_a = [], []
    margin = settings.margin
    m_idx = np.arange(b_size, dtype=np.int64) - b_size // 2
    for k0 in range(0, band.count, b_size):
        if should_stop is not None and should_stop():
            raise Cancelled("scan cancelled")
        kc = k0 + b_size // 2
        wc = (start_word + kc * step_word) % TWO128
        theta = word_to_radians(phase_words(ticks, np.uint64(wc >> 64),
                                            np.uint64(wc & ((1 << 64) - 1))))
        c = np.exp(-1j * theta)
        p = plan.execute(c)
        p *= 1.0 / w
        valid = min(b_size, band.count - k0)
        p = p[:valid]
        ks = k0 + np.arange(valid, dtype=np.int64)
        # remove the DC lobe where it matters
        if start_w + k0 * step_w < lobe_lim:
            nu_w = start_w + ks * step_w
            near = nu_w < lobe_lim
            p[near] -= p0 * window_kernel(nu_w[near])
        power = p.real**2 + p.imag**2
        hit = np.flatnonzero(power >= thr)
        if hit.size:
            keep = np.unique(
                np.clip((hit[:, None] + np.arange(-margin, margin + 1)[None, :]).ravel(),
                        0, valid - 1)
            )
            idx_parts.append(ks[keep])
            coef_parts.append(p[keep].copy())
            det_parts.append(power[keep] >= thr)
        # envelope: max-pool 2|p|, pools aligned to the global grid
        g0 = (k0 // pool) * pool
        off = k0 - g0
        padded = np.concatenate([np.zeros(off), power])
        npool = math.ceil(padded.size / pool)
        padded = np.concatenate([padded, np.zeros(npool * pool - padded.size)])
        mx = padded.reshape(npool, pool).max(axis=1)
        env_f.append(band.frequency(g0 + pool * np.arange(npool)))
        env_a.append(2.0 * np.sqrt(mx))
        if progress is not None:
            progress(valid)
        del p, power, c, theta
    del m_idx
    if idx_parts:
        index = np.concatenate(idx_parts)
        coeff = np.concatenate(coef_parts)
        detected = np.concatenate(det_parts)
    else:
        index = np.zeros(0, np.int64)
        coeff = np.zeros(0, np.complex128)
        detected = np.zeros(0, bool)
    ef = np.concatenate(env_f)
    ea = np.concatenate(env_a)
    # pools split across sub-bands appear twice: keep the max
    uf, inv = np.unique(ef, return_inverse=True)
    ua = np.zeros(uf.size)
    np.maximum.at(ua, inv, ea)
    return BandScan(
        band=band,
        index=index,
        coeff=coeff,
        detected=detected,
        env_freq=uf,
        env_amp=ua,
        runtime_s=time.perf_counter() - t0,
        settings={"engine": "nufft", **settings.describe(), "upsampfac": upsamp},
    )
