"""Scan plans: frequency bands, their steps and windows (seed B.10, E.2.1).

A band is written ``FMIN:FMAX[:STEP][@WINDOW]`` (Hz, Hz, Hz, seconds; SI floats such as
``3e6``).  Each band is probed on its own window W — the leading ``WINDOW`` seconds of the
stream, as the seed does for its 3 MHz–10 GHz band (E.2.1) — on the grid
``f_k = f_0 + k·Δf``.

Step rules (B.10):

* ``Δf = 0.6/W`` by default, so that every sinc main lobe (FWHM ≈ 1.2/W) is hit;
* next to DC — below ``DC_GUARD_BINS``/W — ``Δf = 1/W`` on a grid aligned to multiples of
  1/W: the DC lobe ``dc·K(f)``, ``K(f) = e^{−iπfW} sinc(fW)``, vanishes exactly there, so its
  sidelobes cannot become detections.  A band that starts next to DC without an explicit
  STEP is resolved into two parts: the guard part on the 1/W grid and the rest on the
  0.6/W grid (each with its own α).  The scanner also removes the measured DC lobe
  ``p_0·K(f)`` from every coefficient before thresholding (its variance is then
  ``(N/W²)(1−|K|²)`` ≤ the null variance, so the test stays conservative), which makes an
  explicit STEP next to DC safe too.
* DC itself (f = 0) is never part of a band; it is reported as ``dc = N/W``.

``α`` defaults to ``1/#freqs`` per band (E.2.1).  Frequencies above 1/(2Q) are refused
(Proposition 2).

Windows with too few photons.  A band on a window shorter than the stream whose CFAR
threshold, as an amplitude, exceeds the dc — the stream's or the window's, whichever is
smaller — is refused (:func:`check_window_photons`, :func:`sparse_window_error`): every
line it could report, its false alarm (about one per band at the default α) included,
would take the flux below zero (:func:`probing.cfar.min_window_photons`: at the stream's
mean rate, a window needs ``−4 ln α`` photons).  The daemon refuses such a request at
submission from the dataset's photon count at its mean rate
(:meth:`probing.pipeline.ProbeRequest.check` with ``n_photons``), and
:func:`probing.pipeline.run_probe` — which the CLI and every job run — refuses it before
probing on the window's actual photons, naming the shortest leading window of the stream
that would do.  Internal windows (the adaptive coarse pass) are not checked here: they
have their own floor.
"""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass
from fractions import Fraction
from typing import TYPE_CHECKING, overload

from fluxprobe.errors import AliasingError, PlanError

from .cfar import min_window_photons, power_threshold
from .phase import cycles_word
from .stream import Stream

if TYPE_CHECKING:
    import numpy as np

__all__ = [
    "BandSpec",
    "Band",
    "parse_band",
    "resolve_bands",
    "DEFAULT_STEP_FACTOR",
    "MAX_BAND_FREQUENCIES",
    "check_window_photons",
    "sparse_window_error",
]

DEFAULT_STEP_FACTOR = Fraction(3, 5)
DC_GUARD_BINS = 100
#: no band has more frequencies than this, whatever the caller's limit: beyond 2^53 a
#: float64 frequency index is no longer exact (and a step like 5e-324 Hz would ask for
#: ~10^333 of them)
MAX_BAND_FREQUENCIES = 2**53

_TINY = 2.2250738585072014e-308  # the smallest normal float64: smaller steps are subnormal
_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_BAND_RE = re.compile(rf"^\s*({_NUM})\s*:\s*({_NUM})\s*(?::\s*({_NUM}))?\s*(?:@\s*({_NUM}))?\s*$")


@dataclass(frozen=True)
class BandSpec:
    """A band as the user wrote it. ``step_hz``/``window_s``/``alpha`` None mean defaults."""

    fmin_hz: float
    fmax_hz: float
    step_hz: float | None = None
    window_s: float | None = None
    alpha: float | None = None

    def __str__(self) -> str:
        s = f"{self.fmin_hz:g}:{self.fmax_hz:g}"
        if self.step_hz is not None:
            s += f":{self.step_hz:g}"
        if self.window_s is not None:
            s += f"@{self.window_s:g}"
        return s


def parse_band(text: str) -> BandSpec:
    """Parse ``FMIN:FMAX[:STEP][@WINDOW]`` (e.g. ``3e6:10e9@0.1``).

    Raises
    ------
    PlanError
        One line naming what is wrong with the band.
    """
    m = _BAND_RE.match(str(text))
    if not m:
        raise PlanError(
            f"bad band {text!r}: expected FMIN:FMAX[:STEP][@WINDOW] in Hz/seconds, "
            f"e.g. 3e6:10e9@0.1"
        )
    fmin, fmax = float(m.group(1)), float(m.group(2))
    step = float(m.group(3)) if m.group(3) else None
    window = float(m.group(4)) if m.group(4) else None
    if fmin < 0:
        raise PlanError(f"bad band {text!r}: FMIN must be ≥ 0 Hz")
    if fmax <= fmin:
        raise PlanError(f"bad band {text!r}: FMAX must exceed FMIN")
    if not math.isfinite(fmax):
        raise PlanError(f"bad band {text!r}: FMAX must be a finite number of Hz")
    if step is not None and step <= 0:
        raise PlanError(f"bad band {text!r}: STEP must be positive")
    if step is not None and (step < _TINY or (fmax - fmin) / step > MAX_BAND_FREQUENCIES):
        raise PlanError(
            f"bad band {text!r}: STEP {step:.3g} Hz is too small: the band would have more "
            f"than 2^53 frequencies"
        )
    if window is not None and not (_TINY <= window < math.inf):
        raise PlanError(f"bad band {text!r}: WINDOW must be a positive, finite number of seconds")
    return BandSpec(fmin, fmax, step, window)


@dataclass(frozen=True)
class Band:
    """A band resolved against a stream: an exact frequency grid on a window.

    Attributes
    ----------
    spec : BandSpec
    window : Stream
        The leading window of the stream this band probes.
    start_hz, step_hz : Fraction
        Exact grid ``f_k = start + k·step``; ``count`` points, all in [fmin, fmax].
    alpha : float
        CFAR false-alarm probability per frequency.
    dc_aligned : bool
        Whether the grid sits on multiples of 1/W (DC lobe zeros).
    """

    spec: BandSpec
    window: Stream
    start_hz: Fraction
    step_hz: Fraction
    count: int
    alpha: float
    dc_aligned: bool
    own_lo_hz: float = 0.0
    own_hi_hz: float = math.inf
    noise_scale: float = 1.0

    def owns(self, f_hz: np.ndarray) -> np.ndarray:
        """Whether a refined frequency belongs to this band: ``own_lo ≤ f < own_hi``."""
        return (f_hz >= self.own_lo_hz) & (f_hz < self.own_hi_hz)

    @property
    def window_s(self) -> float:
        return self.window.exposure_s

    @property
    def n_timestamps(self) -> int:
        return self.window.n

    @property
    def threshold_power(self) -> float:
        """CFAR threshold on |p_f|² ((photons/s)², Eq. 56c), times ``noise_scale``: the
        ratio of the actual coefficient noise to the Poisson value N/W² (1 without dead
        time; the renewal Fano factor CV² of the detection gaps with it)."""
        return self.noise_scale * power_threshold(self.alpha, self.window.n, self.window.exposure_s)

    @property
    def threshold_amplitude(self) -> float:
        """CFAR threshold expressed as an amplitude 2|p_f| (photons/s)."""
        return 2.0 * math.sqrt(self.threshold_power)

    @property
    def start_word(self) -> int:
        return cycles_word(self.start_hz * self.window.resolution)

    @property
    def step_word(self) -> int:
        return cycles_word(self.step_hz * self.window.resolution)

    @overload
    def frequency(self, k: int) -> float: ...
    @overload
    def frequency(self, k: np.ndarray) -> np.ndarray: ...
    def frequency(self, k: int | np.ndarray) -> float | np.ndarray:
        """Grid frequency (float64 Hz) of index k (scalar or array)."""
        return float(self.start_hz) + k * float(self.step_hz)

    @property
    def fmax_grid_hz(self) -> float:
        return float(self.start_hz + (self.count - 1) * self.step_hz)

    def describe(self) -> dict:
        return {
            "fmin": float(self.start_hz),
            "fmax": self.fmax_grid_hz,
            "spec": str(self.spec),
            "step": float(self.step_hz),
            "window": self.window_s,
            "n_frequencies": int(self.count),
            "alpha": self.alpha,
            "n_timestamps": self.window.n,
        }


def _check_nyquist(spec: BandSpec, win: Stream) -> None:
    """Refuse a band reaching past the window's Nyquist limit 1/(2Q) (Proposition 2)."""
    nyq = win.nyquist_hz
    if spec.fmin_hz > nyq:
        raise AliasingError(
            f"band {spec}: FMIN {spec.fmin_hz:.6g} Hz exceeds the Nyquist limit 1/(2Q) = "
            f"{nyq:.6g} Hz (Proposition 2)"
        )
    if spec.fmax_hz > nyq:
        raise AliasingError(
            f"band {spec}: FMAX {spec.fmax_hz:.6g} Hz exceeds the Nyquist limit 1/(2Q) = "
            f"{nyq:.6g} Hz of the {win.resolution_s:.3g} s tick (Proposition 2); "
            f"lower FMAX or pass allow_aliasing"
        )


def _grid_parts(spec: BandSpec, w_exact: Fraction, step_factor: Fraction) -> list[tuple]:
    """A band's exact grids on a window of ``w_exact`` seconds, as ``(start, step, stop,
    dc_aligned, own_lo, own_hi)`` (ownership half-open): the user's step if given; near dc
    the 1/W grid up to the guard and ``step_factor``/W beyond it; else ``step_factor``/W."""
    fmax_exact = Fraction(spec.fmax_hz)
    lo, hi = float(spec.fmin_hz), float(spec.fmax_hz)
    if spec.step_hz is not None:
        step = Fraction(spec.step_hz)
        fmin = Fraction(spec.fmin_hz)
        return [(fmin if fmin > 0 else step, step, fmax_exact, False, lo, hi)]
    if spec.fmin_hz * float(w_exact) < DC_GUARD_BINS:  # near dc
        step = 1 / w_exact
        start = max(1, math.ceil(Fraction(spec.fmin_hz) * w_exact)) / w_exact
        guard = Fraction(DC_GUARD_BINS) / w_exact
        g = float(guard)
        parts = [(start, step, min(fmax_exact, guard), True, lo, min(g, hi))]
        if fmax_exact > guard:
            fine = step_factor / w_exact
            parts.append((guard + fine, fine, fmax_exact, False, g, hi))
        return parts
    return [(Fraction(spec.fmin_hz), step_factor / w_exact, fmax_exact, False, lo, hi)]


def resolve_bands(
    stream: Stream,
    specs: list[BandSpec],
    *,
    alpha: float | None = None,
    allow_aliasing: bool = False,
    step_factor: Fraction = DEFAULT_STEP_FACTOR,
    max_frequencies: int | None = None,
) -> list[Band]:
    """Resolve band specs into exact grids on their windows.

    Parameters
    ----------
    stream : Stream
    specs : list of BandSpec
    alpha : float, optional
        False-alarm probability per frequency for every band (default ``1/#freqs``).
    allow_aliasing : bool
        Permit frequencies above 1/(2Q).
    step_factor : Fraction
        Default step in units of 1/W (0.6, B.10).
    max_frequencies : int, optional
        Refuse plans with more frequencies in total.

    Raises
    ------
    PlanError, AliasingError
    """
    if not specs:
        raise PlanError("no bands to scan")
    bands = []
    total = 0
    for spec in specs:
        if spec.window_s is None or spec.window_s >= stream.exposure_s:
            win = stream
        else:
            win = stream.window(spec.window_s)
        if not allow_aliasing:
            _check_nyquist(spec, win)
        parts = _grid_parts(spec, win.exposure_ticks * win.resolution, step_factor)
        counts = [
            int((stop - start) // step) + 1 if start <= stop else 0
            for start, step, stop, *_ in parts
        ]
        if sum(counts) == 0:
            raise PlanError(f"band {spec}: no grid frequency lies in [FMIN, FMAX]")
        spec_count = sum(counts)  # α = 1/#freqs of the user's band, split or not
        for (start, step, _stop, dc_aligned, own_lo, own_hi), count in zip(parts, counts):
            if count == 0:
                continue
            if count > MAX_BAND_FREQUENCIES:
                raise PlanError(
                    f"band {spec} would have ~10^{len(str(count)) - 1} frequencies at a "
                    f"{float(step):.3g} Hz step (at most 2^53 per band)"
                )
            total += count
            if max_frequencies is not None and total > max_frequencies:
                raise PlanError(
                    f"plan needs more than {max_frequencies:,} frequencies (--max-frequencies); "
                    f"band {spec} alone has {count:,} at a {float(step):.6g} Hz step"
                )
            a = (
                alpha
                if alpha is not None
                else (spec.alpha if spec.alpha is not None else 1.0 / max(spec_count, 2))
            )
            if not 0.0 < a < 1.0:
                raise PlanError(f"alpha must be in (0, 1), got {a!r}")
            bands.append(Band(spec, win, start, step, count, float(a), dc_aligned, own_lo, own_hi))
    # the topmost band also owns its upper edge
    top = max(range(len(bands)), key=lambda i: bands[i].own_hi_hz)
    bands[top] = dataclasses.replace(
        bands[top], own_hi_hz=math.nextafter(bands[top].own_hi_hz, math.inf)
    )
    return bands


def sparse_window_error(
    spec: BandSpec | str,
    window_s: float,
    n_window: float,
    alpha: float,
    dc: float,
    *,
    alpha_per_band: bool = True,
    expected: bool = False,
    w_min: float | None = None,
) -> str | None:
    """Why a windowed band holds too few photons, or None (module docstring).

    Parameters
    ----------
    spec : BandSpec or str
        The band, for the message.
    window_s : float
        Its window W (s).
    n_window : float
        Photons in the window (``expected``: the stream's mean rate × W).
    alpha : float
        Its CFAR false-alarm probability per frequency.
    dc : float
        The stream's dc (photons/s), the dc of the flux the result describes.
    alpha_per_band : bool
        α is ``1/#freqs`` (it shrinks as a longer window adds frequencies), not fixed.
    expected : bool
        ``n_window`` is an expectation (the request is checked before the stream is read).
    w_min : float, optional
        The shortest window that passes, when the caller found it on the stream (inf: none
        shorter than the stream); default: computed at the stream's mean rate.

    Returns
    -------
    str or None
        One line: the photons, the threshold as an amplitude against the dc, and the
        shortest window that would hold enough photons at the stream's mean rate.
    """
    w, nw, d = float(window_s), float(n_window), float(dc)
    # 2·√(−ln α·N)/W: the threshold of Eq. 56c as an amplitude; the bound: the smaller dc
    thr = math.sqrt(min_window_photons(alpha) * max(nw, 0.0)) / w
    bound = min(d, nw / w)
    if nw > 0 and thr <= bound:
        return None
    if w_min is None:
        w_min = w
        for _ in range(8):  # W ≥ −4 ln α(W)/dc, with α ∝ 1/W when α = 1/#freqs
            a = min(alpha * w / w_min, 0.5) if alpha_per_band else alpha
            w_min = max(w, min_window_photons(a) / d) if d > 0 else math.inf
    fix = (
        f"use a window of at least {w_min:.3g} s, or none"
        if math.isfinite(w_min)
        else "no window shorter than the stream holds enough: drop the @WINDOW"
    )
    held = f"about {nw:.3g}" if expected else f"{int(nw)}"
    which = (
        "the dc"
        if abs(nw / w - d) <= 1e-9 * d
        else ("the stream's dc" if bound >= d else "the window's dc")
    )
    level = f"{thr / bound:.2g}x {which} ({bound:.4g}/s)" if bound > 0 else "above a zero dc"
    return (
        f"band {spec}: its {w:g} s window holds {held} photons ({d * w:.3g} at the stream's "
        f"mean rate of {d:.4g}/s), too few: its CFAR threshold (alpha {alpha:.3g}) is a line "
        f"of {thr:.3g}/s, {level}, so any line it reports, a false alarm included, takes "
        f"the flux below zero; at least {math.ceil(min_window_photons(alpha))} photons per "
        f"window are needed (-4 ln alpha) at the stream's rate: {fix}"
    )


def check_window_photons(bands: list[Band], stream: Stream, *, alpha_fixed: bool = False) -> None:
    """Refuse windowed bands whose windows hold too few photons (module docstring).

    Parameters
    ----------
    bands : list of Band
        As :func:`resolve_bands` returns them (a user's band split next to DC is checked
        once, on its first part's α).
    stream : Stream
        The whole stream (its dc is the result's).
    alpha_fixed : bool
        The caller fixed α (not ``1/#freqs``): the shortest window is computed at that α.

    Raises
    ------
    PlanError
        One line (:func:`sparse_window_error`).
    """
    dc = stream.n / stream.exposure_s
    seen = set()
    for b in bands:
        if b.window.exposure_ticks >= stream.exposure_ticks or id(b.spec) in seen:
            continue
        seen.add(id(b.spec))
        msg = sparse_window_error(
            b.spec, b.window_s, b.window.n, b.alpha, dc, alpha_per_band=not alpha_fixed
        )
        if msg:
            raise PlanError(
                sparse_window_error(
                    b.spec,
                    b.window_s,
                    b.window.n,
                    b.alpha,
                    dc,
                    alpha_per_band=not alpha_fixed,
                    w_min=_shortest_window(b, stream, dc, alpha_fixed),
                )
            )


def _shortest_window(band: Band, stream: Stream, dc: float, alpha_fixed: bool) -> float:
    """The shortest leading window (s, steps of 1.25×) whose actual photons pass
    :func:`sparse_window_error`, inf when none shorter than the stream does."""
    w = band.window_s
    for k in range(1, 200):
        wk = w * 1.25**k
        if wk >= stream.exposure_s:
            return math.inf
        n = stream.searchsorted(math.ceil(wk / stream.resolution_s))
        a = band.alpha if alpha_fixed else band.alpha * w / wk
        if sparse_window_error(band.spec, wk, n, a, dc) is None:
            return wk
    return math.inf
