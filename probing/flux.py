"""Flux functions: ``φ(t) = dc + Σ a_k cos(2π f_k t + φ_k)`` (photons/s, t in s from tick 0).

This is the one form in which every result describes a flux (DESIGN.md).  A
:class:`FluxFunction` evaluates itself at times, integrates analytically over intervals
(frames of a video are integrals), drops components above a cutoff (low-pass) or smooths
them under a non-negative kernel (:meth:`FluxFunction.smooth`), and reports its noise.

Shown and sharp.  A flux built from a result (:meth:`FluxFunction.from_result`,
``ScanResult.flux_function``) carries two sums: the *sharp* one, the unbiased components
as RESULT.json holds them (band-limited: a pulse rings below zero), and the *shown* one,
the same components under the non-negative kernels of :mod:`probing.display` (complete
combs and low bands, physically possible).  Every method evaluates the shown sum unless
called with ``sharp=True``; :attr:`FluxFunction.label` says which a figure draws.  A flux
built from bare lines has one sum, both at once.

Times.  ``f·t`` reaches 10^14 cycles for an hour at 100 GHz, beyond float64.  Times are
therefore given as an exact *origin* plus float64 offsets: ``evaluate(offsets, origin=t0)``
evaluates at ``t0 + offsets``.  The origin may be a float (read as its shortest decimal), a
:class:`fractions.Fraction` or a decimal string, or an integer tick count with a resolution;
``f·t0`` is reduced exactly (mod 1) for every component, and only the small offsets meet
float64.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from fractions import Fraction

import numpy as np
import numpy.typing as npt

from fluxprobe.errors import InputError

from .display import Display, display_of_result, pointwise_sd, smoothing_weights
from .tolerance import achievable

__all__ = ["FluxFunction", "window_means"]

#: a time in seconds, exactly: a float, a Fraction or a decimal str (``"3600.000000000001"``)
Seconds = float | Fraction | str


def _exact(x: Seconds | np.integer) -> Fraction:
    if isinstance(x, Fraction):
        return x
    if isinstance(x, str):
        return Fraction(x)
    if isinstance(x, (int, np.integer)):
        return Fraction(int(x))
    return Fraction(repr(float(x)))


def _frac_products(freqs: np.ndarray, num: int, den: int) -> np.ndarray:
    """``frac(f·num/den)`` for every float64 f, exactly reduced, rounded once to float64."""
    out = np.empty(freqs.size)
    for i, f in enumerate(freqs.tolist()):
        p, q = f.as_integer_ratio()
        qd = q * den
        out[i] = ((p * num) % qd) / qd  # int / int is correctly rounded
    return out


@dataclass(frozen=True)
class FluxFunction:
    """``dc + Σ amplitude·cos(2π·frequency·t + phase)``.

    Parameters
    ----------
    dc : float
        Mean flux (photons/s).
    frequencies : float64[K]
        Hz.
    amplitudes : float64[K]
        photons/s (non-negative).
    phases : float64[K]
        rad, at t = 0 (tick 0).
    """

    dc: float
    frequencies: np.ndarray
    amplitudes: np.ndarray
    phases: np.ndarray
    #: variance of every term's complex coefficient (photons²/s², its weight included);
    #: None: unknown (no noise reported)
    variances: np.ndarray | None = None
    dc_variance: float = 0.0
    #: the shown sum (a flux under non-negative kernels), or None: this sum is shown
    shown: FluxFunction | None = None
    #: how the shown sum was made (RESULT.json's ``display.groups``)
    kernel: tuple = ()
    #: the shown flux is ``shown + envelope·pulse/dc`` (modulated combs,
    #: :func:`probing.display.build_display`): the envelope (dc + the low band) and the
    #: pulse shape (zero mean); None: no product
    envelope: FluxFunction | None = None
    pulse: FluxFunction | None = None

    def __post_init__(self) -> None:
        f = np.ascontiguousarray(self.frequencies, dtype=np.float64).ravel()
        a = np.ascontiguousarray(self.amplitudes, dtype=np.float64).ravel()
        p = np.ascontiguousarray(self.phases, dtype=np.float64).ravel()
        if not (f.size == a.size == p.size):
            raise InputError(
                f"flux function: {f.size} frequencies, {a.size} amplitudes, {p.size} phases"
            )
        for name, arr in (("frequencies", f), ("amplitudes", a), ("phases", p)):
            if not np.all(np.isfinite(arr)):
                raise InputError(f"flux function: {name} must be finite")
        if not math.isfinite(float(self.dc)):
            raise InputError("flux function: dc must be finite")
        object.__setattr__(self, "frequencies", f)
        object.__setattr__(self, "amplitudes", a)
        object.__setattr__(self, "phases", p)
        object.__setattr__(self, "dc", float(self.dc))
        if self.variances is not None:
            v = np.ascontiguousarray(self.variances, dtype=np.float64).ravel()
            if v.size != f.size:
                raise InputError(f"flux function: {v.size} variances for {f.size} terms")
            object.__setattr__(self, "variances", v)
        object.__setattr__(self, "kernel", tuple(self.kernel))

    # ------------------------------------------------------------------ shown and sharp
    def _pick(self, sharp: bool) -> FluxFunction:
        return self if sharp or self.shown is None else self.shown

    def _product(self, sharp: bool) -> tuple[FluxFunction, FluxFunction] | None:
        """``(envelope, pulse)`` when the shown flux carries their product, else None."""
        if sharp or self.pulse is None or self.envelope is None:
            return None
        return self.envelope, self.pulse

    def _rebuild(self, one: Callable[[FluxFunction], FluxFunction]) -> FluxFunction:
        """``one`` (plain FluxFunction -> plain FluxFunction) applied to every part."""
        out = one(self)
        return FluxFunction(
            out.dc,
            out.frequencies,
            out.amplitudes,
            out.phases,
            out.variances,
            out.dc_variance,
            None if self.shown is None else one(self.shown),
            self.kernel,
            None if self.envelope is None else one(self.envelope),
            None if self.pulse is None else one(self.pulse),
        )

    def sharp(self) -> FluxFunction:
        """The unbiased components' plain sum (band-limited: may ring below zero)."""
        return FluxFunction(
            self.dc,
            self.frequencies,
            self.amplitudes,
            self.phases,
            self.variances,
            self.dc_variance,
        )

    @property
    def label(self) -> str:
        """What :meth:`evaluate` shows, for a figure's legend."""
        if self.shown is None:
            return "sharp: may ring below zero" if self.kernel == ("sharp",) else "as given"
        kinds = sorted(
            {
                f"{g['kind']} {g['kernel']}"
                for g in self.kernel
                if isinstance(g, dict) and g.get("kernel") not in (None, "sharp")
            }
        )
        return "non-negative kernels: " + (", ".join(kinds) if kinds else "none needed")

    def white_variance(self, *, sharp: bool = False) -> float | None:
        """The variance of the sum where the flux is at its mean: ``dc_variance +
        Σ 2·variance`` (terms of one window's grid are uncorrelated); None if unknown."""
        ff = self._pick(sharp)
        if ff.variances is None:
            return None
        v = float(ff.dc_variance + 2.0 * ff.variances.sum())
        prod = self._product(sharp)
        if prod is not None and prod[1].variances is not None:
            v += 2.0 * float(prod[1].variances.sum())
        return v

    def noise_sd(
        self,
        t: npt.ArrayLike,
        *,
        origin: Seconds | None = None,
        sharp: bool = False,
        values: np.ndarray | None = None,
    ) -> np.ndarray:
        """Pointwise noise sd of :meth:`evaluate` (photons/s; zeros if unknown).

        ``sqrt(white · max(φ(t), 0)/dc)`` (:func:`probing.display.pointwise_sd`): the
        white variance scaled by the local flux, as a Poisson measure's kernel estimate.
        ``values``: the evaluated flux, if already at hand."""
        y = self.evaluate(t, origin=origin, sharp=sharp) if values is None else values
        wv = self.white_variance(sharp=sharp)
        if wv is None:
            return np.zeros(np.shape(y))
        return pointwise_sd(y, self.dc, wv)

    def smooth(self, cutoff_hz: float) -> FluxFunction:
        """The flux under the non-negative kernel ``f_c·sinc²(f_c·t)``: every term times
        ``max(0, 1 − f/f_c)`` (:func:`probing.display.smoothing_weights`), the shown and
        the sharp sum alike.  A non-negative flux stays non-negative and keeps its mean;
        :meth:`lowpass` (a brick wall) rings."""

        def one(ff: FluxFunction) -> FluxFunction:
            s = smoothing_weights(ff.frequencies, cutoff_hz)
            keep = s > 0
            v = None if ff.variances is None else (ff.variances * s * s)[keep]
            return FluxFunction(
                ff.dc,
                ff.frequencies[keep],
                (ff.amplitudes * s)[keep],
                ff.phases[keep],
                v,
                ff.dc_variance,
            )

        return self._rebuild(one)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_result(cls, result: dict, *, sharp: bool = False) -> FluxFunction:
        """Build from a RESULT.json dictionary (``dc`` and ``components``).

        The flux shown is the result's ``display`` (:mod:`probing.display`: its kernels,
        weights and completion terms); a result without one (an older result, an oracle)
        gets its display from its components alone (combs tapered where they ring, no
        completion).  ``sharp=True``: the plain sum only."""
        comps = result.get("components", [])
        f = np.array([c["frequency"] for c in comps], dtype=np.float64)
        a = np.array([c["amplitude"] for c in comps], dtype=np.float64)
        p = np.array([c["phase"] for c in comps], dtype=np.float64)
        if sharp:
            return cls(result["dc"], f, a, p, kernel=("sharp",))

        disp = display_of_result(result)
        return cls.with_display(result["dc"], f, a, p, disp)

    @classmethod
    def with_display(
        cls, dc: float, f: np.ndarray, a: np.ndarray, p: np.ndarray, disp: Display | None
    ) -> FluxFunction:
        """The sharp sum of the given terms, shown under a :class:`probing.display.Display`."""
        if disp is None:
            return cls(dc, f, a, p)
        w = disp.weights
        cr, er = disp.roles()
        ef, ec, ev = disp.extra_f, disp.extra_c, disp.extra_var

        def part(keep_c: np.ndarray, keep_e: np.ndarray, dc_part: float) -> FluxFunction:
            return cls(
                dc_part,
                np.concatenate([f[keep_c], ef[keep_e]]),
                np.concatenate([(a * w)[keep_c], 2.0 * np.abs(ec[keep_e])]),
                np.concatenate([p[keep_c], np.angle(ec[keep_e])]),
                np.concatenate([(disp.variances * w * w)[keep_c], ev[keep_e]]),
                disp.dc_variance if dc_part else 0.0,
            )

        shown = part(w > 0, er != 2, dc)
        env = pulse = None
        if np.any(er == 2):
            env = part((w > 0) & (cr == 1), er == 1, dc)
            pulse = part(np.zeros(w.size, bool), er == 2, 0.0)
        return cls(
            dc,
            f,
            a,
            p,
            disp.variances,
            disp.dc_variance,
            shown,
            tuple(disp.groups),
            env,
            pulse,
        )

    @classmethod
    def from_lines(cls, dc: float, lines: Iterable[tuple[float, float, float]]) -> FluxFunction:
        """From ``[(frequency, amplitude, phase), …]``."""
        arr = np.array(list(lines), dtype=np.float64).reshape(-1, 3)
        return cls(dc, arr[:, 0], arr[:, 1], arr[:, 2])

    @property
    def n_components(self) -> int:
        return int(self.frequencies.size)

    def lowpass(self, cutoff_hz: float) -> FluxFunction:
        """Terms with frequency ≤ cutoff only (a brick wall: it rings; :meth:`smooth`
        does not), the shown and the sharp sum alike."""

        def one(ff: FluxFunction) -> FluxFunction:
            keep = ff.frequencies <= cutoff_hz
            v = None if ff.variances is None else ff.variances[keep]
            return FluxFunction(
                ff.dc,
                ff.frequencies[keep],
                ff.amplitudes[keep],
                ff.phases[keep],
                v,
                ff.dc_variance,
            )

        return self._rebuild(one)

    # ------------------------------------------------------------------ evaluation
    def _phase_at(self, origin: Seconds | None) -> np.ndarray:
        """Phase (rad, in [−π, π)) of each component at the exact origin time."""
        if origin is None or (not isinstance(origin, (str, Fraction)) and origin == 0):
            return self.phases
        t0 = _exact(origin)
        num, den = t0.numerator, t0.denominator
        out = np.empty_like(self.phases)
        out[:] = self.phases + 2.0 * math.pi * _frac_products(self.frequencies, num, den)
        return np.angle(np.exp(1j * out))

    def evaluate(
        self,
        t: npt.ArrayLike,
        *,
        origin: Seconds | None = None,
        sharp: bool = False,
        clip: bool = False,
        block: int = 1 << 22,
    ) -> np.ndarray:
        """φ(origin + t) in photons/s: the shown sum (module docstring) unless ``sharp``.

        Parameters
        ----------
        t : float64[...]
            Offsets in seconds from ``origin``.
        origin : float, Fraction, str or None
            Exact start time in seconds (default 0).
        sharp : bool
            The unbiased components' plain sum (band-limited: may ring below zero).
        clip : bool
            Clip negative values to 0 (for callers that ask; the shown sum needs no
            clipping, and clipping changes the mean).
        """
        if self.shown is not None and not sharp:
            y = self.shown.evaluate(t, origin=origin, block=block)
            if (prod := self._product(sharp)) is not None:
                env, pulse = prod
                e = env.evaluate(t, origin=origin, block=block)
                y = y + e * pulse.evaluate(t, origin=origin, block=block) / self.dc
            return np.maximum(y, 0.0) if clip else y
        t = np.asarray(t, dtype=np.float64)
        shape = t.shape
        t = t.ravel()
        ph0 = self._phase_at(origin)
        out = np.full(t.size, self.dc)
        k = self.frequencies.size
        if k:
            tb = max(1, block // k)
            w = 2.0 * np.pi * self.frequencies
            for i in range(0, t.size, tb):
                seg = t[i : i + tb]
                out[i : i + tb] += np.cos(np.outer(seg, w) + ph0) @ self.amplitudes
        if clip:
            np.maximum(out, 0.0, out=out)
        return out.reshape(shape)

    def integrate(
        self,
        starts: npt.ArrayLike,
        stops: npt.ArrayLike,
        *,
        origin: Seconds | None = None,
        sharp: bool = False,
        block: int = 1 << 22,
    ) -> np.ndarray:
        """∫ φ over [origin + start, origin + stop] (photons), analytically (the shown sum
        unless ``sharp``).

        Uses ``sin(x+h) − sin(x) = 2 cos(x + h/2) sin(h/2)`` so that picosecond frames of
        GHz components do not cancel catastrophically, written with ``sinc`` so that a 0 Hz
        component integrates exactly to ``a·cos(φ)·(stop − start)``.
        """
        if self.shown is not None and not sharp:
            y = self.shown.integrate(starts, stops, origin=origin, block=block)
            if (prod := self._product(sharp)) is not None:
                env, pulse = prod
                # ∫E·P ≈ ∫E·∫P/(b − a): the envelope is constant over an interval shorter
                # than its resolution, the pulse shape averages out over a longer one
                a = np.asarray(starts, dtype=np.float64)
                b = np.asarray(stops, dtype=np.float64)
                h = np.broadcast_to(b - a, np.shape(y))
                ie = env.integrate(starts, stops, origin=origin, block=block)
                ip = pulse.integrate(starts, stops, origin=origin, block=block)
                safe = np.where(h != 0, h, 1.0)
                y = y + np.where(h != 0, ie * ip / safe, 0.0) / self.dc
            return y
        a = np.asarray(starts, dtype=np.float64)
        b = np.asarray(stops, dtype=np.float64)
        a, b = np.broadcast_arrays(a, b)
        shape = a.shape
        a, b = a.ravel(), b.ravel()
        out = self.dc * (b - a)
        k = self.frequencies.size
        if k:
            ph0 = self._phase_at(origin)
            w = 2.0 * np.pi * self.frequencies
            tb = max(1, block // k)
            for i in range(0, a.size, tb):
                aa, bb = a[i : i + tb], b[i : i + tb]
                mid = np.outer(0.5 * (aa + bb), w) + ph0
                # ∫ a cos(wt+φ) = (a/w)·2 cos(w·mid+φ) sin(w·h/2) = a·h·cos(w·mid+φ)·sinc(f·h)
                h = (bb - aa)[:, None]
                term = np.cos(mid) * (h * np.sinc(h * self.frequencies))
                out[i : i + tb] += term @ self.amplitudes
        return out.reshape(shape)

    def frame_means(
        self,
        starts: npt.ArrayLike,
        stops: npt.ArrayLike,
        *,
        origin: Seconds | None = None,
        sharp: bool = False,
    ) -> np.ndarray:
        """Mean flux over each interval (photons/s): the value of a rendered frame."""
        a = np.asarray(starts, dtype=np.float64)
        b = np.asarray(stops, dtype=np.float64)
        if np.any(b <= a):
            raise InputError("frame intervals must have positive length")
        return self.integrate(a, b, origin=origin, sharp=sharp) / (b - a)

    def grid_means(
        self,
        start: Seconds,
        step_s: Seconds,
        n: int,
        *,
        eps: float = 1e-12,
        sharp: bool = False,
    ) -> np.ndarray:
        """Mean flux over ``n`` consecutive intervals ``[start + i·step, start + (i+1)·step)``.

        The frames of a video (any frame rate) and the slots of a projector's raster are
        such grids. Each line's mean over one interval is ``e^{iπfΔ}·sinc(fΔ)`` times its
        value at the interval's start, and the starts advance by a fixed phase ``2π·fΔ``
        per interval, so all n means are one type-1 NUFFT over the lines (finufft; points
        ``2π·frac(f·Δ)`` and start phases reduced exactly), O(K + n log n) instead of the
        O(K·n) of :meth:`frame_means`. Agrees with :meth:`frame_means` to ~``eps`` of
        ``Σ|a|``.

        Parameters
        ----------
        start : float, Fraction or str
            Exact start of the first interval (s from tick 0).
        step_s : float, Fraction or str
            Interval length (s), read exactly.
        n : int
            Number of intervals.

        Returns
        -------
        float64[n]
            photons/s.
        """
        return self._on_grid(start, step_s, n, eps, sharp, means=True)

    def grid_values(
        self,
        start: Seconds,
        step_s: Seconds,
        n: int,
        *,
        eps: float = 1e-12,
        sharp: bool = False,
    ) -> np.ndarray:
        """φ at ``start + i·step`` for ``i = 0 … n−1``: :meth:`evaluate` on a uniform grid.

        The NUFFT of :meth:`grid_means` without the interval's ``e^{iπfΔ}·sinc(fΔ)``:
        O(K + n log n) instead of :meth:`evaluate`'s O(K·n) (a 10⁴-term low band at 2·10⁵
        points: 0.2 s against 50 s). Agrees with :meth:`evaluate` to ~``eps`` of ``Σ|a|``.
        """
        return self._on_grid(start, step_s, n, eps, sharp, means=False)

    def _on_grid(
        self,
        start: Seconds,
        step_s: Seconds,
        n: int,
        eps: float,
        sharp: bool,
        means: bool,
    ) -> np.ndarray:
        """:meth:`grid_means` (``means``) or :meth:`grid_values` of the shown or sharp sum."""
        what = "grid_means" if means else "grid_values"
        if self.shown is not None and not sharp:
            return self._shown_on_grid(start, step_s, n, eps, means)
        n = int(n)
        if n < 1:
            raise InputError(f"{what}: n must be >= 1, got {n}")
        step = _exact(step_s)
        if step <= 0:
            raise InputError(
                f"{what}: the {'interval length' if means else 'step'} must be positive"
            )
        k = self.frequencies.size
        if k == 0:
            return np.full(n, self.dc)
        sn, sd = step.numerator, step.denominator
        frac = _frac_products(self.frequencies, sn, sd)  # frac(f·Δ), exact
        c0 = 0.5 * self.amplitudes * np.exp(1j * self._phase_at(start))
        if means:
            fd = self.frequencies * float(step)
            c0 = c0 * np.exp(1j * np.pi * fd) * np.sinc(fd)  # mean of e^{2πift} over [0, Δ)
        x = 2.0 * np.pi * frac
        out = np.empty(n)
        chunk = 1 << 20
        for i0 in range(0, n, chunk):
            m = min(chunk, n - i0)
            # advance the start phases to interval i0 exactly: frac(i0·f·Δ)
            c = (
                c0
                if i0 == 0
                else c0 * np.exp(2j * np.pi * _frac_products(self.frequencies, i0 * sn, sd))
            )
            out[i0 : i0 + m] = self.dc + 2.0 * _phase_steps(x, c, m, eps).real
        return out

    def _shown_on_grid(
        self,
        start: Seconds,
        step_s: Seconds,
        n: int,
        eps: float,
        means: bool,
    ) -> np.ndarray:
        """:meth:`_on_grid` of the shown flux: its kernel-weighted terms, plus the
        envelope × pulse product of modulated combs (for means, mean(E·P) ≈ mean(E)·mean(P),
        as in :meth:`integrate`)."""
        assert self.shown is not None  # the caller's branch
        y = self.shown._on_grid(start, step_s, n, eps, False, means)
        if (prod := self._product(False)) is not None:
            env, pulse = prod
            y = y + (
                env._on_grid(start, step_s, n, eps, False, means)
                * pulse._on_grid(start, step_s, n, eps, False, means)
                / self.dc
            )
        return y

    def to_lines(self) -> list[dict]:
        return [
            {"frequency": float(f), "amplitude": float(a), "phase": float(p)}
            for f, a, p in zip(self.frequencies, self.amplitudes, self.phases)
        ]


def window_means(
    flux: FluxFunction, t0: Seconds, t1: Seconds, n: int, *, sharp: bool = False
) -> tuple[float, np.ndarray]:
    """Exact frame means of ``flux`` over ``n`` equal sub-intervals of ``[t0, t1]``.

    The flux viewer's re-sampling: frame means (integrals / width), not point samples, so
    a window of picoseconds shows what the flux does there and a window of seconds shows
    its averages instead of aliased oscillations.

    Parameters
    ----------
    flux : FluxFunction
    t0, t1 : float, Fraction or decimal str
        Window in seconds from tick 0 (``t1 > t0``).  ``t0`` is the exact origin: every
        component's phase at ``t0`` is reduced exactly, and the width ``t1 − t0`` is
        formed exactly before it meets float64, so a 1 ps window at t = 1 h keeps its
        digits.
    n : int
        Number of frames (1 … 65536).

    Returns
    -------
    dt_s : float
        Frame width in seconds; frame ``k`` is ``[t0 + k·dt_s, t0 + (k+1)·dt_s]``.
    means : float64[n]
        Mean flux of every frame (photons/s).

    Notes
    -----
    The frames are a uniform grid: :meth:`FluxFunction.grid_means` (one NUFFT over the
    components, exact phase reduction of the origin and the frame step).
    """
    if not 1 <= int(n) <= 65536:
        raise InputError(f"n must be 1 ... 65536 frames, got {n!r}")
    n = int(n)
    try:
        a, b = _exact(t0), _exact(t1)
    except (ValueError, ZeroDivisionError) as exc:
        raise InputError(f"t0/t1 must be numbers of seconds, got {t0!r}, {t1!r}") from exc
    if not b > a:
        raise InputError(f"the window needs t1 > t0, got t0={t0!r}, t1={t1!r}")
    step = (b - a) / n
    dt = float(step)
    if not dt > 0:
        raise InputError(f"window [{t0}, {t1}] s is too narrow for {n} frames")
    return dt, flux.grid_means(a, step, n, sharp=sharp)


def _phase_steps(x: np.ndarray, c: np.ndarray, m: int, eps: float) -> np.ndarray:
    """``Σ_k c_k·e^{i·j·x_k}`` for ``j = 0 … m−1``: a direct sum where it is tiny, else one
    type-1 NUFFT (modes ``j − m//2``, the coefficients shifted by ``e^{i(m//2)x}``) at a
    tolerance finufft accepts for ``m`` modes."""
    if m * x.size <= 1 << 15:  # tiny: the direct sum is cheaper than a NUFFT plan
        return np.exp(1j * np.outer(np.arange(m), x)) @ c
    import finufft  # deferred: heavy (finufft, a native library)

    h = m // 2
    e = achievable(eps, m)  # never below finufft's floor for m modes
    return finufft.nufft1d1(x, c * np.exp(1j * h * x), m, eps=e, isign=1, modeord=0, nthreads=1)
