"""Passive NLOS video: a raster projector's frames from one pixel's flux (seed E.4, G.3).

A raster-scanning laser projector lights a wall one projector pixel at a time; a SPAD
looking at one point sees the wall's brightness as a function of time, i.e. the video
vectorised in raster order. Given the pixel's flux function
``φ(t) = dc + Σ a·cos(2πft + φ)`` (a :class:`~fluxprobe.probing.flux.FluxFunction`),
:func:`reconstruct_video` undoes the vectorisation, the seed's procedure (E.4, "Reconstructing
individual video frames") made automatic:

1. **Refresh rate from the detected lines** (:func:`estimate_refresh_rate`). Consecutive
   frames are alike, so the flux is nearly periodic with the frame period and its strong
   lines sit at harmonics k·f_r. The rate is searched within ``±range`` of the nominal rate
   (60 Hz for the seed's projector, which ran at 58.7 Hz; the window excludes the
   sub-harmonics that explain every line trivially) by the energy of the lines that fall
   within ``tol`` of a harmonic, then refined by least squares ``f_r = Σk·f_k / Σk²`` over the
   matched harmonics, growing the harmonic range while the predicted error of the k-th
   harmonic ``k·σ_f`` stays below ``tol``.
2. **Refinement by frame stability** (:func:`refine_by_stability`). A wrong rate shears
   the frames (each starts ``ε·T`` later than the last, odd and even rows drift apart), so
   the seed searched by hand for the rate that "produced stable frames in the entire
   acquisition"; here the rate in ``f_r ± 4σ`` whose mean frame over the whole exposure
   is sharpest (epoch folding, computed analytically from the lines) is chosen.
3. **Frame start from the blanking interval** (:func:`frame_start`). The beam is dark
   during the vertical retrace, so the flux folded over the frame period (an analytic
   operation on the components: a Dirichlet factor per line, :func:`fold`) is darkest in a
   window of ``(rows − visible_rows)`` rows; the frame begins where that window ends
   (first to row, then to slot precision). Without retrace rows the start is the stream's
   first tick, and the result says so.
4. **Resampling on the raster including retrace** (1280×920 for 1280×720 visible, as the
   seed does): frame k, row r, column c is the exact mean of φ over its slot
   ``[t₀ + kT + (r·cols + c)·T/(rows·cols), … + T/(rows·cols))`` (frame means, not point
   samples), the visible part is kept, optionally only the odd rows (seed: "only the odd
   rows … are shown in order to improve visual clarity").

Timestamp binning (:func:`bin_video`) puts each photon into the same raster slots, the
seed's baseline (G.3.3): with the slot (36 ns) shorter than the dead time, at most one
photon per pixel and frame, hence binary frames.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np

from fluxprobe.errors import InputError

from .flux import FluxFunction
from .stream import Stream

__all__ = [
    "Raster",
    "parse_raster",
    "estimate_refresh_rate",
    "refine_by_stability",
    "fold",
    "frame_start",
    "sample_frames",
    "bin_video",
    "reconstruct_video",
    "VideoResult",
]


@dataclass(frozen=True)
class Raster:
    """A projector's raster: ``cols × rows`` slots per frame incl. retrace, the visible part
    in the top-left ``visible_cols × visible_rows``."""

    cols: int
    rows: int
    visible_cols: int
    visible_rows: int

    def __post_init__(self) -> None:
        for name in ("cols", "rows", "visible_cols", "visible_rows"):
            if int(getattr(self, name)) < 1:
                raise InputError(f"raster: {name} must be >= 1")
        if self.visible_cols > self.cols or self.visible_rows > self.rows:
            raise InputError(
                f"raster: the visible {self.visible_cols}x{self.visible_rows} does not fit "
                f"the raster {self.cols}x{self.rows}"
            )

    @property
    def slots(self) -> int:
        return self.cols * self.rows


def _wxh(text: str, what: str) -> tuple[int, int]:
    m = re.fullmatch(r"\s*(\d+)\s*[x×]\s*(\d+)\s*", str(text))
    if not m:
        raise InputError(f"{what} must be WIDTHxHEIGHT (e.g. 1280x920), got {text!r}")
    return int(m.group(1)), int(m.group(2))


def parse_raster(raster: str, visible: str | None = None) -> Raster:
    """``"1280x920"`` (and ``"1280x720"`` visible; default the whole raster)."""
    c, r = _wxh(raster, "raster")
    vc, vr = _wxh(visible, "visible size") if visible else (c, r)
    return Raster(c, r, vc, vr)


# ----------------------------------------------------------------------------- 1. rate
def estimate_refresh_rate(
    flux: FluxFunction,
    nominal_hz: float,
    *,
    rel_range: float = 0.05,
    tol_hz: float,
    first_harmonics: int = 12,
) -> dict:
    """The refresh rate from the lines of ``flux`` (step 1 of the module docstring).

    Parameters
    ----------
    flux : FluxFunction
        The pixel's reconstruction (its lines are used, weighted by amplitude²).
    nominal_hz : float
        Nominal frame rate; the rate is searched in ``nominal·(1 ± rel_range)``.
    tol_hz : float
        How far a line may lie from a harmonic and still count (the frequency resolution,
        ~1/W).
    first_harmonics : int
        Harmonics used by the coarse grid search.

    Returns
    -------
    dict
        ``rate_hz``, ``sigma_hz`` (least-squares standard error for lines of precision
        ``tol_hz/2``), ``n_harmonics`` matched, ``highest_harmonic``, ``energy_fraction`` (of
        the lines' energy that the harmonics explain).
    """
    if not (nominal_hz > 0 and math.isfinite(nominal_hz)):
        raise InputError(f"nominal refresh rate must be positive, got {nominal_hz!r}")
    if not 0 < rel_range < 0.5:
        raise InputError("refresh-rate search range must be in (0, 0.5)")
    f = flux.frequencies
    e = flux.amplitudes**2
    lo, hi = nominal_hz * (1 - rel_range), nominal_hz * (1 + rel_range)
    if f.size == 0 or not np.any(f >= lo * 0.99):
        raise InputError(
            "no detected line at or above the refresh-rate search range "
            f"{lo:.6g}–{hi:.6g} Hz: cannot estimate the projector's rate"
        )
    kmax = first_harmonics
    rate = _coarse_rate(f, e, lo, hi, tol_hz, kmax)
    sigma_line = tol_hz / 2.0
    # least squares over matched harmonics, growing k while k·σ_f stays within tol
    ktop = kmax
    sigma = tol_hz
    for _ in range(64):
        k = np.rint(f / rate)
        hit = (k >= 1) & (k <= ktop) & (np.abs(f - k * rate) <= tol_hz)
        if not np.any(hit):
            break
        kk, ff, ww = k[hit], f[hit], e[hit]
        # amplitude-weighted least squares: strong lines have precise frequencies
        rate = float(np.sum(ww * kk * ff) / np.sum(ww * kk * kk))
        s2 = float(np.sum(kk * kk))
        sigma = sigma_line / math.sqrt(s2)
        new_top = int(min(f.max() / rate + 1, max(ktop + 1, tol_hz / (4 * sigma))))
        if new_top <= ktop:
            break
        ktop = new_top
    k = np.rint(f / rate)
    hit = (k >= 1) & (k <= ktop) & (np.abs(f - k * rate) <= tol_hz)
    return {
        "rate_hz": rate,
        "sigma_hz": sigma,
        "n_harmonics": int(np.count_nonzero(hit)),
        "highest_harmonic": int(k[hit].max()) if np.any(hit) else 0,
        "energy_fraction": float(e[hit].sum() / e.sum()) if e.sum() > 0 else 0.0,
        "search_hz": [lo, hi],
    }


def _coarse_rate(
    f: np.ndarray, e: np.ndarray, lo: float, hi: float, tol_hz: float, kmax: int
) -> float:
    """The grid rate in ``[lo, hi]`` whose first ``kmax`` harmonics hold the most line
    energy ``e`` within ``tol_hz`` (the k-th harmonic moves by k·step: step = tol/kmax)."""
    sel = f <= (kmax + 0.5) * hi
    fs, es = f[sel], e[sel]
    step = tol_hz / kmax
    grid = np.arange(lo, hi + step, step)
    score = np.zeros(grid.size)
    for i in range(0, grid.size, 2048):
        g = grid[i : i + 2048, None]
        k = np.rint(fs[None, :] / g)
        hit = (k >= 1) & (np.abs(fs[None, :] - k * g) <= tol_hz)
        score[i : i + 2048] = hit @ es
    if not np.any(score > 0):
        raise InputError("no detected line lies on a harmonic of a rate in the search range")
    return float(grid[int(np.argmax(score))])


# ----------------------------------------------------------------------------- 3. fold
def fold(flux: FluxFunction, period_s: float, n_periods: int, start_s: float = 0.0) -> FluxFunction:
    """The mean over ``n_periods`` periods of ``φ(start + k·period + t)``, t ∈ [0, period).

    Each line is multiplied by the Dirichlet factor ``(1/K) Σ_k e^{2πi f k T}``: folding is
    exact and costs nothing per period.
    """
    if n_periods < 1:
        raise InputError("fold: need at least one period")
    x = np.pi * flux.frequencies * period_s
    n = float(n_periods)
    sx = np.sin(x)
    small = np.abs(sx) < 1e-12  # f·T an integer: every period alike, factor 1
    with np.errstate(invalid="ignore", divide="ignore"):
        mag = np.where(small, np.cos(n * x) / np.cos(x), np.sin(n * x) / (n * sx))
    ph = flux._phase_at(start_s) + (n - 1) * x  # arg of the geometric sum's centre
    amp = flux.amplitudes * mag
    ph = np.where(amp < 0, ph + np.pi, ph)
    return FluxFunction(flux.dc, flux.frequencies, np.abs(amp), np.angle(np.exp(1j * ph)))


def frame_start(
    flux: FluxFunction, rate_hz: float, raster: Raster, *, exposure_s: float
) -> tuple[float, str]:
    """Start of a frame (s from tick 0, in ``[0, T)``) from the dark retrace rows.

    Returns the start and how it was found (``"blanking"`` or ``"stream start"`` when the
    raster has no retrace rows).
    """
    period = 1.0 / rate_hz
    blank_rows = raster.rows - raster.visible_rows
    if blank_rows == 0:
        return 0.0, "stream start (no retrace rows in the raster)"
    n_periods = max(1, int(exposure_s * rate_hz) - 1)
    folded = fold(flux, period, n_periods)
    row_t = period / raster.rows
    edges = np.arange(raster.rows) * row_t
    rows = folded.frame_means(edges, edges + row_t)
    # circular window of blank_rows rows with the least light
    csum = np.concatenate([[0.0], np.cumsum(np.concatenate([rows, rows]))])
    win = csum[blank_rows : blank_rows + raster.rows] - csum[: raster.rows]
    first = int(np.argmin(win))  # window covers rows first … first+blank_rows−1
    end_row = (first + blank_rows) % raster.rows
    # refine to slot precision around that boundary: ±1 row
    slot_t = row_t / raster.cols
    cand = (end_row * raster.cols + np.arange(-raster.cols, raster.cols + 1)) % raster.slots
    lb = blank_rows * raster.cols
    # light in the blanking window ending at each candidate, from slot-resolution means of
    # the window's two ends (the middle is common to every candidate)
    s_edges = np.arange(-raster.cols - lb, raster.cols + 1) + end_row * raster.cols
    vals = folded.frame_means(s_edges * slot_t, (s_edges + 1) * slot_t)
    csum = np.concatenate([[0.0], np.cumsum(vals)])
    j = np.arange(cand.size)  # window of lb slots ending before candidate j
    light = csum[j + lb] - csum[j]
    best = int(np.argmin(light))
    start = float(cand[best] * slot_t)
    return start % period, "blanking (darkest retrace window of the folded flux)"


# ----------------------------------------------------------------------------- 4. frames
def _exact_period(rate_hz: float) -> Fraction:
    return 1 / Fraction(repr(float(rate_hz)))


def sample_frames(
    flux: FluxFunction,
    rate_hz: float,
    start_s: float,
    raster: Raster,
    n_frames: int,
    *,
    first_frame: int = 0,
    odd_rows: bool = False,
    row_step: int = 1,
    col_step: int = 1,
) -> np.ndarray:
    """Exact slot means of the visible raster: float64[n_frames, rows, cols] photons/s.

    The slots of consecutive frames form one uniform grid (retrace included), so all of
    them are one :meth:`FluxFunction.grid_means` call (a NUFFT), whatever the raster.
    """
    period = _exact_period(rate_hz)
    slot = period / raster.slots
    t0 = Fraction(repr(float(start_s))) + first_frame * period
    vals = flux.grid_means(t0, slot, n_frames * raster.slots)
    vid = vals.reshape(n_frames, raster.rows, raster.cols)
    vid = vid[:, : raster.visible_rows, : raster.visible_cols]
    if odd_rows:
        return vid[:, 1::2]
    return vid[:, ::row_step, ::col_step]


def bin_video(
    stream: Stream,
    rate_hz: float,
    start_s: float,
    raster: Raster,
    n_frames: int,
    *,
    first_frame: int = 0,
    odd_rows: bool = False,
) -> np.ndarray:
    """Timestamp binning into the same raster slots (photon counts per slot)."""
    period = _exact_period(rate_hz)
    slot = period / raster.slots
    t0 = Fraction(repr(float(start_s))) + first_frame * period
    # slot index ⌊(τ·Q − t0)/slot⌋ in float64 offsets from t0 (exact to ~1e-16 of the span)
    off = stream.ticks.astype(np.float64) * float(stream.resolution) - float(t0)
    k = np.floor(off / float(slot)).astype(np.int64)
    k = k[(k >= 0) & (k < n_frames * raster.slots)]
    counts = np.bincount(k, minlength=n_frames * raster.slots).reshape(
        n_frames, raster.rows, raster.cols
    )
    vis = counts[:, : raster.visible_rows, : raster.visible_cols].astype(np.float64)
    return vis[:, 1::2] if odd_rows else vis


# ----------------------------------------------------------------------------- 2. stability
def refine_by_stability(
    flux: FluxFunction,
    rate_hz: float,
    sigma_hz: float,
    *,
    exposure_s: float,
    n_candidates: int = 161,
) -> dict:
    """The rate in ``rate ± 4σ`` whose frames are most stable over the whole exposure.

    Frames that stay put from the first to the last period of the exposure average into a
    sharp mean frame; a rate off by ε shears them, and the mean frame blurs. The mean frame
    over K periods is the flux folded at T = 1/r (:func:`fold`), and by Parseval its energy
    is ``Σ a²·D_K(f/r)²/2`` with the Dirichlet factor ``D_K(x) = sin(πKx)/(K sin πx)`` of
    each line: the seed's manual search "for a rate which produced stable frames in the
    entire acquisition interval", computed for every candidate at no sampling cost (epoch
    folding, as in pulsar timing).
    """
    width = max(4.0 * sigma_hz, 1e-12 * rate_hz)
    cands = rate_hz + np.linspace(-width, width, n_candidates)
    k = max(1, math.floor(exposure_s * rate_hz))
    e = flux.amplitudes**2
    score = np.empty(cands.size)
    for i, r in enumerate(cands):
        x = np.pi * flux.frequencies / r
        sx = np.sin(x)
        with np.errstate(invalid="ignore", divide="ignore"):
            d = np.where(np.abs(sx) < 1e-12, 1.0, np.sin(k * x) / (k * sx))
        score[i] = float(np.sum(e * d * d))
    best = int(np.argmax(score))
    return {
        "rate_hz": float(cands[best]),
        "candidates_hz": [float(cands[0]), float(cands[-1])],
        "n_candidates": int(cands.size),
        "periods": k,
        "sharpness_gain": float(score[best] / score[cands.size // 2])
        if score[cands.size // 2] > 0
        else 1.0,
    }


# ----------------------------------------------------------------------------- all
@dataclass
class VideoResult:
    """A reconstructed video and how it was found."""

    frames: np.ndarray  # float64[N, rows, cols], photons/s
    rate_hz: float
    start_s: float
    info: dict = field(default_factory=dict)


def reconstruct_video(
    flux: FluxFunction,
    raster: Raster,
    *,
    exposure_s: float,
    nominal_hz: float = 60.0,
    rel_range: float = 0.05,
    rate_hz: float | None = None,
    refine: bool = True,
    n_frames: int | None = None,
    first_frame: int = 0,
    odd_rows: bool = False,
) -> VideoResult:
    """Steps 1–4 of the module docstring; ``rate_hz`` given skips the estimation."""
    tol = 1.0 / exposure_s
    info: dict = {
        "raster": [raster.cols, raster.rows],
        "visible": [raster.visible_cols, raster.visible_rows],
    }
    if rate_hz is None:
        est = estimate_refresh_rate(flux, nominal_hz, rel_range=rel_range, tol_hz=tol)
        info["estimate"] = est
        rate_hz = est["rate_hz"]
        if refine:
            ref = refine_by_stability(flux, rate_hz, est["sigma_hz"], exposure_s=exposure_s)
            info["refined"] = ref
            rate_hz = ref["rate_hz"]
    else:
        info["rate_given"] = True
    start, how = frame_start(flux, rate_hz, raster, exposure_s=exposure_s)
    info["start_s"], info["start_from"] = start, how
    available = math.floor((exposure_s - start) * rate_hz) - first_frame
    if available < 1:
        raise InputError(
            f"the exposure ({exposure_s:g} s) holds no whole frame at {rate_hz:.6g} Hz "
            f"after frame {first_frame}"
        )
    n = available if n_frames is None else int(n_frames)
    if n < 1 or n > available:
        raise InputError(f"--frames must be 1…{available} here, got {n}")
    frames = sample_frames(
        flux, rate_hz, start, raster, n, first_frame=first_frame, odd_rows=odd_rows
    )
    info["n_frames"] = n
    return VideoResult(frames, float(rate_hz), float(start), info)
