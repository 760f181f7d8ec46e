"""Fluxes given by samples: piecewise constant or piecewise linear, periodic or one-shot.

:class:`PiecewiseSource` holds knots ``0 = t_0 < t_1 < … < t_N = P`` and values — one per
interval (``linear=False``: ``φ = v_i`` on ``[t_i, t_{i+1})``) or one per knot
(``linear=True``: straight lines between ``(t_i, v_i)``).  Periodic sources repeat with
period ``P``; one-shot sources are zero outside ``[0, P)``.

Sampling is Çinlar's method, exact: the number of arrivals in ``[a, b)`` is Poisson with
mean ``Λ(b) − Λ(a)`` (``Λ`` the cumulative intensity, exact from the knots), and each
arrival is ``Λ⁻¹`` of a uniform in ``[Λ(a), Λ(b))``: a binary search over the knots, then
``(r − Λ_i)/v_i`` inside a constant piece or the stable root of the quadratic inside a
linear one.  No bound, no rejection: a projector pixel 10⁶ times brighter than its
neighbours costs nothing extra.

Fourier lines of a periodic source are exact (``c_k`` from the jumps of the function or of
its slope), computed for ``k ≤ fmax·P``; they cost O(N·K) and are refused past
:data:`MAX_LINE_WORK` (a video of 10⁷ pixel slots has too many lines to list).

:func:`projector_source` builds the raster-scanning laser projector of seed G.3.1 on it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np
import numpy.typing as npt
from scipy.special import ndtr

from fluxprobe.errors import SceneError

from .sources import Line

__all__ = ["PiecewiseSource", "projector_source", "moving_disc_frames", "MAX_LINE_WORK"]

MAX_LINE_WORK = 5 * 10**7  # knots × harmonics for one lines() call


@dataclass(frozen=True, eq=False)
class PiecewiseSource:
    """Flux from samples (see the module docstring).

    Parameters
    ----------
    knots : float64[N+1]
        ``0 = t_0 < … < t_N = P`` seconds.
    values : float64[N] or float64[N+1]
        Non-negative fluxes (photons/s): per interval (constant) or per knot (linear).
    linear : bool
        Piecewise linear between knots instead of constant.
    periodic : bool
        Repeat with period ``P`` (else zero outside ``[0, P)``).
    offset_s : float
        Time origin: ``flux(t) = base(t + offset_s)``.
    """

    knots: np.ndarray
    values: np.ndarray
    linear: bool = False
    periodic: bool = True
    offset_s: float = 0.0
    _cum: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        t = np.ascontiguousarray(self.knots, dtype=np.float64)
        v = np.ascontiguousarray(self.values, dtype=np.float64)
        if t.ndim != 1 or t.size < 2 or t[0] != 0.0 or np.any(np.diff(t) <= 0):
            raise SceneError("piecewise flux: knots must start at 0 and increase strictly")
        want = t.size if self.linear else t.size - 1
        if v.shape != (want,):
            raise SceneError(
                f"piecewise flux: {v.size} values for {t.size} knots "
                f"(need {want} for {'linear' if self.linear else 'constant'})"
            )
        if not np.all(np.isfinite(v)) or np.any(v < 0):
            raise SceneError("piecewise flux: values must be finite and >= 0")
        if self.linear and self.periodic and v[-1] != v[0]:
            raise SceneError("periodic linear flux: the last value must equal the first")
        dt = np.diff(t)
        mass = v * dt if not self.linear else 0.5 * (v[:-1] + v[1:]) * dt
        cum = np.concatenate([[0.0], np.cumsum(mass)])
        object.__setattr__(self, "knots", t)
        object.__setattr__(self, "values", v)
        object.__setattr__(self, "_cum", cum)

    @property
    def period_s(self) -> float:
        return float(self.knots[-1])

    @property
    def mass(self) -> float:
        """Expected photons in one period (one-shot: in total)."""
        return float(self._cum[-1])

    @property
    def rate_bound_cps(self) -> float:
        return self.mass / self.period_s

    # ---------------------------------------------------------------- evaluation
    def _local(self, t: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """(source time u in [0, P) or NaN outside a one-shot, interval index)."""
        u = np.asarray(t, dtype=np.float64) + self.offset_s
        p = self.period_s
        if self.periodic:
            u = np.mod(u, p)
        else:
            u = np.where((u >= 0) & (u < p), u, np.nan)
        i = np.searchsorted(self.knots, np.nan_to_num(u, nan=0.0), side="right") - 1
        return u, np.clip(i, 0, self.knots.size - 2)

    def flux(self, t: npt.ArrayLike) -> np.ndarray:
        u, i = self._local(t)
        v = self.values
        if self.linear:
            t0, t1 = self.knots[i], self.knots[i + 1]
            out = v[i] + (v[i + 1] - v[i]) * (u - t0) / (t1 - t0)
        else:
            out = v[i]
        return np.where(np.isnan(u), 0.0, out)

    def _big_lambda(self, u: float) -> float:
        """Cumulative intensity from source time 0 to ``u`` (any real u ≥ 0)."""
        p = self.period_s
        if self.periodic:
            m = math.floor(u / p)
            return m * self.mass + self._cum_at(u - m * p)
        return self._cum_at(min(max(u, 0.0), p))

    def _cum_at(self, u: float) -> float:
        i = int(np.clip(np.searchsorted(self.knots, u, side="right") - 1, 0, self.knots.size - 2))
        s = u - self.knots[i]
        v = self.values
        if self.linear:
            h = self.knots[i + 1] - self.knots[i]
            return float(self._cum[i] + v[i] * s + 0.5 * (v[i + 1] - v[i]) * s * s / h)
        return float(self._cum[i] + v[i] * s)

    # ---------------------------------------------------------------- sampling
    def sample(self, exposure_s: float, rng: np.random.Generator) -> np.ndarray:
        a = self.offset_s
        b = a + exposure_s
        if not self.periodic:
            a_c, b_c = max(a, 0.0), min(b, self.period_s)
            if b_c <= a_c:
                return np.zeros(0)
            la, lb = self._cum_at(a_c), self._cum_at(b_c)
        else:
            la, lb = self._big_lambda(a), self._big_lambda(b)
        n = rng.poisson(max(lb - la, 0.0))
        r = rng.uniform(la, lb, n)
        base: np.ndarray | float
        if self.periodic:
            m = np.floor(r / self.mass)
            rem = r - m * self.mass
            base = m * self.period_s
        else:
            rem, base = r, 0.0
        u = base + self._invert(rem)
        t = u - a
        return t[(t >= 0.0) & (t < exposure_s)]

    def _invert(self, rem: np.ndarray) -> np.ndarray:
        cum = self._cum
        i = np.clip(np.searchsorted(cum, rem, side="right") - 1, 0, self.knots.size - 2)
        r = rem - cum[i]
        h = self.knots[i + 1] - self.knots[i]
        v0 = self.values[i]
        if self.linear:
            slope = (self.values[i + 1] - v0) / h
            disc = np.sqrt(np.maximum(v0 * v0 + 2.0 * slope * r, 0.0))
            den = v0 + disc
            s = np.where(den > 0, 2.0 * r / np.where(den > 0, den, 1.0), 0.0)
        else:
            s = r / np.where(v0 > 0, v0, 1.0)
        return self.knots[i] + np.clip(s, 0.0, np.nextafter(h, 0.0))

    # ---------------------------------------------------------------- spectrum
    def lines(self, fmax_hz: float) -> tuple[float, list[Line]]:
        if not self.periodic:
            raise SceneError("a one-shot sampled flux is not periodic: it has no line spectrum")
        p = self.period_s
        kmax = int(math.floor(fmax_hz * p + 1e-9))
        dc = self.mass / p
        if kmax < 1:
            return dc, []
        n = self.knots.size
        if n * kmax > MAX_LINE_WORK:
            raise SceneError(
                f"sampled flux: {kmax} harmonics × {n} knots is too many lines to "
                f"list (limit {MAX_LINE_WORK:.0e}); lower fmax"
            )
        tk = self.knots[:-1]
        v = self.values
        if self.linear:
            slope = np.diff(v) / np.diff(self.knots)
            jumps = slope - np.roll(slope, 1)  # slope change at knot i (periodic wrap)
        else:
            jumps = v - np.roll(v, 1)  # value jump at knot i
        out = []
        step = max(1, MAX_LINE_WORK // (50 * n))
        for k0 in range(1, kmax + 1, step):
            k = np.arange(k0, min(kmax, k0 + step - 1) + 1, dtype=np.float64)
            w = 2 * np.pi * k / p
            # exact phases: k·t_i/P in cycles, reduced mod 1 before the exponential
            cyc = np.mod(np.outer(k, tk / p), 1.0)
            e = np.exp(-2j * np.pi * cyc) @ jumps
            c = -e / (w**2 * p) if self.linear else e / (1j * w * p)
            c = c * np.exp(2j * np.pi * np.mod(k * self.offset_s / p, 1.0))
            out.append((k / p, 2 * np.abs(c), np.angle(c)))
        f = np.concatenate([o[0] for o in out])
        a = np.concatenate([o[1] for o in out])
        ph = np.concatenate([o[2] for o in out])
        keep = a > 1e-13 * max(dc, 1e-300)
        return dc, list(zip(f[keep].tolist(), a[keep].tolist(), ph[keep].tolist()))

    # ---------------------------------------------------------------- transforms
    def shifted(self, offset: Fraction) -> PiecewiseSource:
        if offset == 0:
            return self
        o = Fraction(self.offset_s) + offset
        if self.periodic:
            p = Fraction(self.period_s)
            o = o - math.floor(o / p) * p
        return PiecewiseSource(self.knots, self.values, self.linear, self.periodic, float(o))

    def jittered(self, sigma_s: float) -> _JitteredPiecewise | PiecewiseSource:
        return self if sigma_s <= 0 else _JitteredPiecewise(self, sigma_s)


@dataclass(frozen=True, eq=False)
class _JitteredPiecewise:
    """A piecewise flux seen through Gaussian jitter σ (display and metrics).

    Constant pieces: exact, ``Σ_i v_i [Φ((u − t_i)/σ) − Φ((u − t_{i+1})/σ)]`` over the
    pieces within ±8σ.  Linear pieces: 24-point Gauss–Hermite quadrature of the
    convolution (exact where the flux is linear over ±6σ).
    """

    base: PiecewiseSource
    sigma_s: float

    def flux(self, t: npt.ArrayLike) -> np.ndarray:
        b, s = self.base, self.sigma_s
        t = np.asarray(t, dtype=np.float64)
        if b.linear:
            x, w = np.polynomial.hermite.hermgauss(24)
            out = np.zeros(t.shape)
            for xi, wi in zip(x, w):
                out = out + wi * b.flux(t - math.sqrt(2.0) * s * xi)
            return out / math.sqrt(math.pi)
        u = t + b.offset_s
        p = b.period_s
        if b.periodic:
            u = np.mod(u, p)
        knots, vals = b.knots, b.values
        if b.periodic:  # pad one period's worth of neighbours on each side
            m = min(vals.size, 64)
            knots = np.concatenate([knots[-m - 1 : -1] - p, knots, knots[1 : m + 1] + p])
            vals = np.concatenate([vals[-m:], vals, vals[:m]])
        lo = np.searchsorted(knots, u - 8 * s, side="right") - 1
        hi = np.searchsorted(knots, u + 8 * s, side="left")
        lo = np.clip(lo, 0, vals.size - 1)
        span = int(np.max(hi - lo, initial=1))
        out = np.zeros(u.shape)
        for j in range(span):
            i = lo + j
            ok = i < np.minimum(hi, vals.size)
            ii = np.where(ok, i, 0)
            part = vals[ii] * (ndtr((u - knots[ii]) / s) - ndtr((u - knots[ii + 1]) / s))
            out = out + np.where(ok, part, 0.0)
        return out

    def lines(self, fmax_hz: float) -> tuple[float, list[Line]]:
        dc, ls = self.base.lines(fmax_hz)
        g = 2 * math.pi**2 * self.sigma_s**2
        return dc, [(f, a * math.exp(-g * f * f), ph) for f, a, ph in ls]

    @property
    def rate_bound_cps(self) -> float:
        return self.base.rate_bound_cps

    # the rest of the Source protocol (sources.Source): what modulated and wandering
    # sources wrapping a jittered piecewise flux may ask of it
    def sample(self, exposure_s: float, rng: np.random.Generator) -> np.ndarray:
        raise SceneError(
            "a jittered piecewise flux is for display and metrics only; hint: sample the "
            "piecewise source and jitter its timestamps (the detector does)"
        )

    def shifted(self, offset: Fraction) -> _JitteredPiecewise:
        return _JitteredPiecewise(self.base.shifted(offset), self.sigma_s)

    def jittered(self, sigma_s: float) -> _JitteredPiecewise:  # Gaussians compose
        return _JitteredPiecewise(self.base, math.hypot(self.sigma_s, sigma_s))


def moving_disc_frames(
    width: int,
    height: int,
    n_frames: int,
    radius_px: float,
    background: float = 0.05,
    orbit_px: float | None = None,
) -> np.ndarray:
    """Procedural video: a bright disc (1.0) circling on a dim background.

    Returns float64[n_frames, height, width]; the disc centre moves once around a circle
    of ``orbit_px`` pixels (default a quarter of the smaller side) over the frames.
    """
    orbit = min(width, height) / 4 if orbit_px is None else orbit_px
    yy, xx = np.mgrid[0:height, 0:width]
    out = np.empty((n_frames, height, width))
    for f in range(n_frames):
        a = 2 * np.pi * f / n_frames
        cx, cy = (width - 1) / 2 + orbit * np.cos(a), (height - 1) / 2 + orbit * np.sin(a)
        inside = (xx - cx) ** 2 + (yy - cy) ** 2 <= radius_px**2
        out[f] = np.where(inside, 1.0, background)
    return out


def projector_source(
    frames: np.ndarray,
    *,
    slot_s: float,
    line_retrace_s: float,
    frame_retrace_s: float,
    mean_cps: float,
    black_cps: float = 0.0,
    loop: bool = True,
) -> PiecewiseSource:
    """A raster-scanning laser projector playing ``frames`` (seed G.3.1).

    Each pixel is lit for one ``slot_s`` (36.17 ns for 1280×720 at 30 fps) in raster order,
    row by row; each row is followed by ``line_retrace_s`` and each frame by
    ``frame_retrace_s`` of blanking at ``black_cps``.  Frame values (≥ 0, any unit) are
    scaled so that the mean flux over the whole video, blanking included, is ``mean_cps``.
    Knot times come from index arithmetic (no accumulated rounding).  Memory: ~24 bytes per
    pixel slot (the seed's 720p × 30 frames: 0.7 GB).
    """
    fr = np.asarray(frames, dtype=np.float64)
    if fr.ndim != 3 or min(fr.shape) < 1:
        raise SceneError(f"projector frames must be [n_frames][rows][cols], got {fr.shape}")
    if not np.all(np.isfinite(fr)) or np.any(fr < 0) or not np.any(fr > 0):
        raise SceneError("projector frames must be finite, >= 0 and not all zero")
    nf, h, w = fr.shape
    t_line = w * slot_s + line_retrace_s
    t_frame = h * t_line + frame_retrace_s
    period = nf * t_frame
    blank_total = nf * (h * line_retrace_s + frame_retrace_s)
    signal = mean_cps * period - black_cps * blank_total
    if signal <= 0:
        raise SceneError("projector: black_cps during blanking exceeds mean_cps")
    gain = signal / (slot_s * fr.sum())
    cols = w + (1 if line_retrace_s > 0 else 0)
    c = np.arange(cols, dtype=np.float64) * slot_s
    row_knots = np.arange(h, dtype=np.float64)[:, None] * t_line + c[None, :]
    vals = gain * fr
    if line_retrace_s > 0:
        vals = np.concatenate([vals, np.full((nf, h, 1), black_cps)], axis=2)
    frame_knots = row_knots.ravel()
    vals = vals.reshape(nf, -1)
    if frame_retrace_s > 0:
        frame_knots = np.concatenate([frame_knots, [h * t_line]])
        vals = np.concatenate([vals, np.full((nf, 1), black_cps)], axis=1)
    knots = (np.arange(nf, dtype=np.float64)[:, None] * t_frame + frame_knots[None, :]).ravel()
    knots = np.concatenate([knots, [period]])
    return PiecewiseSource(knots, vals.ravel(), linear=False, periodic=loop)
