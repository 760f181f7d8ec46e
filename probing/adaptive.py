"""Scene-adaptive plans: probe what the scene has, not the whole axis (issue 3, item 6).

Given only ``fmax``, an exhaustive plan probes ``fmax·W/0.6`` frequencies.  The adaptive plan
instead

1. **coarse pass** — scans ``0 … fmax`` on a short leading window ``W_c`` (≈ W/10, or less so
   that the pass has at most ``coarse_max`` frequencies): cheap, and it finds every line
   whose amplitude clears the coarse CFAR threshold ``A_c``;
2. **low band** — scans ``0 … f_low`` exhaustively at full resolution, where ``f_low`` is the
   larger of ``low_bins/W_c`` (the coarse pass cannot resolve what lies within a few 1/W_c
   of DC) and ``low_max`` frequencies' worth (≤ ``low_fraction`` of the axis): slow
   flicker (mains, ballasts, PWM) is found at the exhaustive sensitivity;
3. **refinement** — scans, at full resolution on the whole stream, a narrow band of
   ``±refine_bins/W_c`` around every coarse detection that is not a harmonic of a coarse
   comb; of each coarse comb only the ``seed_harmonics`` lowest harmonics are refined.  A
   component found there is kept only if the photons after the coarse window — independent
   of the coarse detection the band is centred on — pass the band's threshold at its
   frequency too (:func:`_independent_check`; without it the coarse alarm's noise is in the
   test, and the bands held ≈ 3× their α of false lines on pure noise);
4. **comb completion** — finds fundamentals f₀ among the refined lines (≥ ``min_harmonics``
   of the first 2·``min_harmonics`` harmonics present) and probes a narrow band around
   *every* harmonic up to 4× the highest one seen in either pass (capped at ``fmax`` and
   ``max_harmonics``) — plus the sums and differences ``n·f_b ± m·f_a``
   (|m| ≤ ``cross_orders``) of pairs of fundamentals, as the seed does for the fan and the
   laser (E.3.1).  Each comb is probed by :mod:`probing.comb` (one batch of ≈ πDW + 25
   NUFFTs over the harmonic index, whatever the number of harmonics; the same interpolant
   re-probes the fitted lines), in stages: f₀ is re-fitted by least squares over every
   harmonic found so far, and a stage goes only as high in k as the uncertainty of f₀
   keeps the comb's drift 4σ·k within 2/W, so the narrow bands stay narrow; when the
   error of f₀ does not allow the next harmonic, completion stops there.  Fundamentals
   come from lines only (continuum coefficients lie on a 1/W grid, which is no comb), are
   never below twice the matching tolerance (the frequency resolution of the window that
   found them), and count harmonics only as far as ``find_fundamentals`` followed them; a
   pair of strong lines at k = 1 and 2 also seeds a comb, so that weak upper harmonics the
   coarse pass could not see are probed.

Each stage has its own CFAR α (1/#frequencies it probes, ≈ one false alarm per stage).
What is given up is reported: above the low band, lines outside the refined regions and
combs are found only if their amplitude exceeds ``A_c`` instead of the exhaustive
threshold ``A_f``; the result says both, how much of the axis was skipped, and the time of
each stage.  ``missed_below_amplitude`` is the amplitude the coarse pass finds with
probability :data:`MISS_PROBABILITY` wherever a line falls between its grid points
(:func:`probing.cfar.detectable_amplitude`: its own α, photons and window): in the skipped
part, lines below it may be missed.  ``expected_false_lines`` is the stated false-alarm
rate, ``Σ α·#frequencies`` over the stages that report lines (≈ one per stage; the coarse
pass reports none, its detections are re-tested at full resolution); ``summary`` says all
of it in one line (:func:`summary_line`).  ``fluxrec`` with explicit bands remains the
exhaustive mode.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from fractions import Fraction
from typing import TYPE_CHECKING

import numpy as np

from fluxprobe.errors import Cancelled, PlanError

from .cfar import detectable_amplitude, energy, energy_threshold, power_threshold
from .comb import CombCoefficients, comb_coefficients
from .components import Component, unmatched
from .direct import probe
from .nufft import BandScan, NufftSettings, merge_chunks
from .plan import DEFAULT_STEP_FACTOR, Band, BandSpec
from .scan import ScanResult, _collect, _dedupe, fluxrec
from .stream import Stream
from .subbands import SubbandPost

if TYPE_CHECKING:
    from .parallel import Executor

#: components with their band index; fundamentals with the highest harmonic seen
_Found = list[tuple[int, Component]]
_Fundamentals = list[tuple[float, int]]
_Interval = tuple[float, float]

__all__ = [
    "MISS_PROBABILITY",
    "AdaptivePlan",
    "adaptive_fluxrec",
    "find_fundamentals",
    "summary_line",
]


def _merge(intervals: list[tuple[float, float]]) -> list[tuple[float, float]]:
    out: list[list[float]] = []
    for lo, hi in sorted(intervals):
        if out and lo <= out[-1][1]:
            out[-1][1] = max(out[-1][1], hi)
        else:
            out.append([lo, hi])
    return [(a, b) for a, b in out]


#: progress units of :func:`adaptive_fluxrec` (its stages share them, see there)
PROGRESS_UNITS = 1000


def find_fundamentals(
    freqs_hz: np.ndarray,
    tol_hz: float,
    *,
    min_harmonics: int = 3,
    max_candidates: int = 64,
    min_f0_hz: float | None = None,
) -> list[tuple[float, int]]:
    """Fundamentals ``(f₀, highest matched k)`` of combs among the given lines.

    No candidate below ``min_f0_hz`` (default ``2·tol``) is considered: below the frequency
    resolution of the window the lines came from, every line is within tol of *some*
    harmonic (a continuum on the 1/W grid would be a "comb" of f₀ = 1/W and harmonic
    numbers in the billions).

    A candidate (one of the lowest lines) is a fundamental if at least ``min_harmonics``
    of its first ``2·min_harmonics`` harmonics are present; f₀ is then refined by least
    squares ``f₀ = Σk·f_k / Σk²`` while its harmonics are followed upward (each match within
    ``tol`` of k·f₀ with the current f₀), so that the error of f₀ never grows with k; the
    walk stops at the first jump beyond ``2k + 8`` (a random line is within tol of *some*
    multiple of a low f₀ with probability 2·tol/f₀).
    Lines explained by an accepted fundamental are not used as candidates again.
    """
    f = np.sort(np.asarray(freqs_hz, dtype=np.float64))
    f = f[f > 0]
    f0_min = 2.0 * tol_hz if min_f0_hz is None else float(min_f0_hz)
    used = np.zeros(f.size, bool)
    out = []
    for i in range(min(f.size, max_candidates)):
        if used[i] or f[i] < f0_min:
            continue
        f0 = f[i]
        ks: list[int] = []
        fs: list[float] = []
        idx: list[int] = []
        for j in range(i, f.size):
            k = round(f[j] / f0)
            if k < 1 or abs(f[j] - k * f0) >= tol_hz:
                continue
            if ks and (k == ks[-1] or k > 2 * ks[-1] + 8):
                if k > 2 * ks[-1] + 8:
                    break  # a comb seen by CFAR is contiguous; far jumps are chance matches
                continue
            ks.append(k)
            fs.append(f[j])
            idx.append(j)
            ka, fa = np.array(ks, float), np.array(fs)
            f0 = float(np.sum(ka * fa) / np.sum(ka * ka))
        low = sum(1 for k in ks if k <= 2 * min_harmonics)
        if low >= min_harmonics:
            out.append((f0, int(max(ks))))
            used[idx] = True
    return out


def _on_lattice(x: float, funds: list[float], tol: float, orders: int) -> bool:
    """Whether ``x`` is within tol of ``k·f_b + m·f_a`` (k ≥ 1, |m| ≤ orders) for known
    fundamentals f_b, f_a (f_a = 0 included): a harmonic or cross product already probed."""
    for fb in funds:
        for fa in [0.0, *funds]:
            for m in range(-orders, orders + 1) if fa else (0,):
                k = round((x - m * fa) / fb)
                if k >= 1 and abs(x - m * fa - k * fb) < tol:
                    return True
    return False


def _after_coarse(stream: Stream, win_c: Stream) -> Stream | None:
    """The photons after the coarse window, on their own window ``[W_c, W)`` (ticks from
    ``W_c``); None when the coarse window is the whole stream or leaves < 2 photons."""
    n0 = win_c.exposure_ticks
    m = int(np.searchsorted(stream.ticks, n0, side="left"))
    if n0 >= stream.exposure_ticks or stream.n - m < 2:
        return None
    return Stream(
        stream.ticks[m:] - np.int64(n0),
        stream.resolution,
        (stream.exposure_ticks - n0) * stream.resolution,
    )


def _independent_check(
    comps: _Found, rest: Stream | None, low_hz: float, alpha: float
) -> tuple[_Found, int]:
    """Components above the low band that the photons after the coarse window confirm.

    A refinement band is centred on a coarse detection, and the coarse window's photons
    are part of the full stream its test uses: when the coarse detection was noise, that
    noise is still in the full-resolution coefficient, and the band's false-alarm rate is
    above its α (measured: ≈ 3× on pure noise).  The photons after the coarse window are
    independent of the coarse selection, so a component there is kept only if their
    energy at its frequency passes the same threshold (``−2 ln α``, χ²₂): for a false
    alarm of the full test that is at most the band's α again; a true line found by the
    coarse pass (amplitude ≳ the coarse threshold, several times the band's) passes it
    with room to spare.  Returns ``(kept, number dropped)``.
    """
    idx = [i for i, (_, c) in enumerate(comps) if c.frequency > low_hz]
    if rest is None or not idx:
        return comps, 0
    f = np.array([comps[i][1].frequency for i in idx])
    e = energy(probe(rest, f, allow_aliasing=True), rest.n, rest.exposure_s)
    drop = {i for i, ei in zip(idx, e) if ei < energy_threshold(alpha)}
    return [x for i, x in enumerate(comps) if i not in drop], len(drop)


def _fit_f0(matched: dict[int, float], sigma_line: float) -> tuple[float, float]:
    """Least-squares fundamental ``Σk·f_k / Σk²`` of harmonics {k: f_k} and its standard
    error for lines of frequency precision ``sigma_line``."""
    ka = np.array(list(matched), float)
    fa = np.array(list(matched.values()))
    s2 = float(np.sum(ka * ka))
    return float(np.sum(ka * fa) / s2), sigma_line / math.sqrt(s2)


def _comb_bands(
    stream: Stream,
    f0: Fraction,
    b0: Fraction,
    ks: Iterable[int],
    h: int,
    alpha: float,
    fmax_hz: float,
    covered: Iterable[_Interval],
) -> list[tuple[int, Band]]:
    """The narrow band ``k·f₀ + b₀ + (j − h)·Δf``, j = 0 … 2h, of each harmonic k (exact
    Fraction grids on the whole stream), skipping bands outside (0, fmax] or inside an
    interval already scanned."""
    w_exact = stream.exposure_ticks * stream.resolution
    step = DEFAULT_STEP_FACTOR / w_exact
    out = []
    for k in ks:
        start = k * f0 + b0 - h * step
        stop = start + 2 * h * step
        lo, hi = float(start), float(stop)
        if lo <= 0 or hi > fmax_hz or any(a <= lo and hi <= b for a, b in covered):
            continue
        spec = BandSpec(lo, hi, float(step))
        out.append(
            (
                int(k),
                Band(
                    spec,
                    stream,
                    start,
                    step,
                    2 * h + 1,
                    alpha,
                    False,
                    float(start - step / 2),
                    float(stop + step / 2),
                ),
            )
        )
    return out


#: detection probability of :func:`adaptive_fluxrec`'s ``missed_below_amplitude``
MISS_PROBABILITY = 0.9


def summary_line(
    skipped: float,
    fmax_hz: float,
    missed_cps: float,
    dc_cps: float,
    coarse_window_s: float,
    exhaustive_cps: float,
    false_lines: float,
) -> str:
    """What an adaptive plan left out, in one line (the CLI's stderr, the console)."""
    rel = f" ({missed_cps / dc_cps:.2g}·dc)" if dc_cps > 0 else ""
    hz = next((u for u in ((1e9, "GHz"), (1e6, "MHz"), (1e3, "kHz")) if fmax_hz >= u[0]), None)
    top = f"{fmax_hz / hz[0]:.4g} {hz[1]}" if hz else f"{fmax_hz:.4g} Hz"
    return (
        f"skipped {100 * skipped:.1f}% of 0–{top}; there lines below "
        f"{missed_cps:.3g} photons/s{rel} may be missed ({100 * MISS_PROBABILITY:.0f}% are "
        f"found above, by the {coarse_window_s:g} s coarse pass; an exhaustive scan: "
        f"{exhaustive_cps:.3g}); {false_lines:.2g} false lines expected (α = 1/#freqs per "
        "stage)"
    )


@dataclass(frozen=True)
class AdaptivePlan:
    """The knobs of an adaptive plan (see the module docstring); every one has a default.

    Attributes
    ----------
    coarse_window_s : float, optional
        Leading window of the coarse pass, seconds (default ``W/10``, or shorter so that
        the pass has at most ``coarse_max`` frequencies).
    coarse_max : float
        Most frequencies of the default coarse pass.
    low_max, low_fraction, low_bins : float
        The low band scanned at full resolution reaches the larger of ``low_bins/W_c`` and
        ``low_max`` frequencies' worth, at most ``low_fraction`` of the axis.
    refine_bins : float
        Half width of a refinement band around a coarse detection, in ``1/W_c``.
    min_harmonics : int
        Harmonics among the first ``2·min_harmonics`` that make a comb.
    seed_harmonics : int
        The lowest harmonics of a coarse comb that are refined one by one.
    cross_orders : int
        Orders ``|m|`` of the cross products ``n·f_b ± m·f_a`` probed.
    max_harmonics : int
        Highest harmonic a comb is completed to.
    alpha : float, optional
        CFAR false-alarm probability per frequency (default ``1/#frequencies`` per stage).
    allow_aliasing : bool
        Permit frequencies above 1/(2Q) (Proposition 2).
    """

    coarse_window_s: float | None = None
    coarse_max: float = 2e8
    low_max: float = 5e7
    low_fraction: float = 0.02
    low_bins: float = 20.0
    refine_bins: float = 3.0
    min_harmonics: int = 3
    seed_harmonics: int = 8
    cross_orders: int = 2
    max_harmonics: int = 5000
    alpha: float | None = None
    allow_aliasing: bool = False


def _coarse_window(stream: Stream, fmax_hz: float, plan: AdaptivePlan) -> tuple[float, Stream]:
    """The coarse pass's window ``W_c`` (seconds) and its photons; refuses a sparse one."""
    if fmax_hz <= 0:
        raise PlanError("fmax must be positive")
    w = stream.exposure_s
    wc = plan.coarse_window_s or min(
        w / 10.0, float(DEFAULT_STEP_FACTOR) * plan.coarse_max / fmax_hz
    )
    wc = min(wc, w)
    win_c = stream.window(wc)
    if win_c.n < 50:
        raise PlanError(
            f"the coarse window of {wc:g} s holds only {win_c.n} timestamps; give a longer "
            f"coarse window or scan bands exhaustively"
        )
    return wc, win_c


def _refine_targets(
    coarse: ScanResult, low: float, wc: float, fmax_hz: float, plan: AdaptivePlan
) -> tuple[list[_Interval], list[tuple[float, _Interval]], dict[float, int]]:
    """Step 3's selection: each coarse line above the low band gets a refinement interval,
    except the harmonics of a coarse comb above its ``seed_harmonics`` lowest ones, which
    are put off to the comb stage.

    Returns ``(intervals, deferred [(f, interval)], {coarse f₀: highest k seen})``."""
    intervals = [(0.0, low)]
    cf = np.array([c.frequency for _, c in coarse.components])
    cf_lines = np.array([c.frequency for _, c in coarse.components if c.kind == "line"])
    fund_c = find_fundamentals(cf_lines, 2.0 / wc, min_harmonics=plan.min_harmonics)
    k_coarse: dict[float, int] = {}
    deferred: list[tuple[float, tuple[float, float]]] = []
    for f in cf.tolist():
        if f <= low:
            continue
        iv = (max(0.0, f - plan.refine_bins / wc), min(fmax_hz, f + plan.refine_bins / wc))
        member_of = None
        for f0c, kc_seen in fund_c:
            k = round(f / f0c)
            # a member only as far as the coarse f₀ is known (the walk's jump rule)
            if 1 <= k <= 2 * kc_seen + 8 and abs(f - k * f0c) < 0.5 / wc:
                k_coarse[f0c] = max(k_coarse.get(f0c, 0), k)
                if k > plan.seed_harmonics and member_of is None:
                    member_of = f0c
        if member_of is None:
            intervals.append(iv)
        else:
            deferred.append((f, iv))
    return intervals, deferred, k_coarse


def _seed_fundamentals(
    comps: _Found, w: float, a_fine: float, min_harmonics: int
) -> tuple[_Fundamentals, np.ndarray]:
    """Fundamentals ``[(f₀, k seen)]`` to complete, and the line frequencies they came from.

    From lines only (continuum coefficients sit on a 1/W grid: not a comb); a pair of
    strong lines at k = 1, 2 also seeds a comb, so that harmonics the coarse pass could not
    see are completed (a laser comb whose upper harmonics are weak)."""
    line_c = [c for _, c in comps if c.kind == "line"]
    found_f = np.array([c.frequency for c in line_c])
    fund = find_fundamentals(found_f, 2.0 / w, min_harmonics=min_harmonics)
    e_strong = 2.0 * energy_threshold(a_fine)
    strong_f = np.array([c.frequency for c in line_c if c.energy >= e_strong])
    for f0, k2 in find_fundamentals(strong_f, 2.0 / w, min_harmonics=2):
        if not _on_lattice(f0, [g for g, _ in fund], 2.0 / w, 2 * min_harmonics + 2):
            fund.append((f0, k2))
    return fund, found_f


class _AdaptiveRun:
    """One run of :func:`adaptive_fluxrec`: its context, its stages (methods, in order) and
    what they accumulate (the components, scans, bands and band statistics of the result,
    and the counts its report states)."""

    def __init__(
        self,
        stream: Stream,
        fmax_hz: float,
        plan: AdaptivePlan,
        settings: NufftSettings,
        executor: Executor | None,
        progress: Callable[[int, int], None] | None,
        should_stop: Callable[[], bool] | None,
    ) -> None:
        self.stream, self.fmax_hz, self.plan = stream, fmax_hz, plan
        self.settings, self.executor = settings, executor
        self.progress, self.should_stop = progress, should_stop
        self.w = stream.exposure_s
        self.wc, self.win_c = _coarse_window(stream, fmax_hz, plan)
        self.step = float(DEFAULT_STEP_FACTOR) / self.w
        self.exhaustive = fmax_hz / self.step
        self.seconds: dict[str, float] = {}
        self.f_top = min(fmax_hz, stream.nyquist_hz) if not plan.allow_aliasing else fmax_hz
        self.n_comb = self.transforms = self.n_comb_bands = 0
        self.fund_report: list[dict] = []

    def report(self, fraction: float) -> None:
        if self.progress is not None:
            self.progress(int(PROGRESS_UNITS * min(1.0, fraction)), PROGRESS_UNITS)

    def scan(
        self,
        specs: list[BandSpec],
        alpha: float | None,
        progress: Callable[[int, int], None] | None = None,
    ) -> ScanResult:
        """:func:`fluxrec` of these bands with the run's settings."""
        return fluxrec(
            self.stream,
            specs,
            alpha=alpha,
            settings=self.settings,
            executor=self.executor,
            allow_aliasing=self.plan.allow_aliasing,
            progress=progress,
            should_stop=self.should_stop,
        )

    def coarse_pass(self, t0: float) -> ScanResult:
        """Step 1: ``0 … fmax`` on the coarse window (the first half of the progress)."""

        def coarse_progress(done: int, total: int) -> None:
            self.report(0.5 * done / total if total else 0.0)

        spec = BandSpec(0.0, self.fmax_hz, None, self.wc)
        coarse = self.scan([spec], self.plan.alpha, progress=coarse_progress)
        self.report(0.5)
        self.seconds["coarse"] = time.perf_counter() - t0
        return coarse

    def fine_pass(self, coarse: ScanResult) -> ScanResult:
        """Steps 2 and 3: the low band and the refinement bands at full resolution; the
        components above the low band are then kept only where the photons after the
        coarse window confirm them."""
        plan, step, wc = self.plan, self.step, self.wc
        # 2. low band at full resolution: what the coarse pass cannot resolve next to DC,
        #    and a cheap exhaustive start (≤ low_max frequencies, ≤ low_fraction of the axis)
        low = min(
            self.fmax_hz,
            max(plan.low_bins / wc, step * min(plan.low_max, plan.low_fraction * self.exhaustive)),
        )
        intervals, self.deferred, self.k_coarse = _refine_targets(
            coarse, low, wc, self.fmax_hz, plan
        )
        self.low = low
        self.fine_iv = _merge(intervals)
        self.n_fine = sum(int((b - a) / step) + 1 for a, b in self.fine_iv)
        self.a_fine = plan.alpha if plan.alpha is not None else 1.0 / max(self.n_fine, 2)
        t1 = time.perf_counter()
        fine = self.scan([BandSpec(a, b) for a, b in self.fine_iv], self.a_fine)
        self.seconds["fine"] = time.perf_counter() - t1
        self.report(0.75)
        self.t2 = time.perf_counter()
        self.rest = _after_coarse(self.stream, self.win_c)
        self.comps, self.n_gated = _independent_check(
            list(fine.components), self.rest, low, self.a_fine
        )
        self.scans, self.bands = list(fine.scans), list(fine.bands)
        self.stats = list(fine.band_stats)
        return fine

    def half(self, drift: float) -> int:
        """Grid points on each side of a harmonic for a given f₀ drift."""
        return math.ceil((2.0 / self.w + drift) / self.step)

    def probe_comb(
        self, f0: Fraction, b0: Fraction, ks: Iterable[int], d_hz: float, h: int, alpha: float
    ) -> tuple[list[BandScan], CombCoefficients | None, int]:
        """Scan the narrow bands of one comb with one :func:`comb_coefficients` batch.

        Returns ``(scans with detections, the comb's interpolant, frequencies probed)``."""
        stream = self.stream
        todo = _comb_bands(stream, f0, b0, ks, h, alpha, self.f_top, self.fine_iv)
        if not todo:
            return [], None, 0
        kk = np.array([k for k, _ in todo])
        w_exact = stream.exposure_ticks * stream.resolution
        step = float(DEFAULT_STEP_FACTOR / w_exact)
        cc = comb_coefficients(
            stream,
            f0,
            k_lo=int(kk.min()),
            k_hi=int(kk.max()),
            d_hz=max(d_hz, (h + 1) * step),
            b0_hz=b0,
        )
        offs = (np.arange(2 * h + 1) - h) * step
        grid = cc.evaluate(kk[:, None], offs[None, :])
        scans = []
        for (_, band), row in zip(todo, grid):
            post = SubbandPost(band, self.settings)
            post.add(0, row)
            sc = merge_chunks(band, self.settings, [post.result(row.size, 0.0)], 0.0)
            if sc.detected.any():
                scans.append(sc)
        return scans, cc, len(todo) * (2 * h + 1)

    def run_comb(
        self, f0: float, b0: float, ks: Iterable[int], d_drift: float, a_comb: float
    ) -> list[Component]:
        """Probe one comb (or cross comb) and collect its detections; returns the new
        components."""
        if self.should_stop is not None and self.should_stop():
            raise Cancelled("scan cancelled")
        h = self.half(d_drift)
        d_hz = 2.0 / self.w + d_drift
        found_scans, cc, n_f = self.probe_comb(Fraction(f0), Fraction(b0), ks, d_hz, h, a_comb)
        self.n_comb += n_f
        self.n_comb_bands += n_f // (2 * h + 1)
        if cc is not None:
            self.transforms += cc.n_terms
        comps, bands = self.comps, self.bands
        first = len(comps)
        for sc in found_scans:
            assert cc is not None  # probe_comb returns scans only with their comb
            bands.append(sc.band)
            _collect(
                len(bands) - 1,
                sc.band,
                sc,
                self.scans,
                comps,
                self.stats,
                reprobe=cc.probe,
                engine="comb",
            )
        return [c for _, c in comps[first:]]

    def plan_combs(self, fund: _Fundamentals) -> None:
        """The highest harmonic of each comb, the pairs whose cross products are probed,
        and the comb stage's α: 1/#frequencies it may probe (≈ one false alarm in the
        stage); stage bands have ≤ 2·half(2/W)+1 points, cross-comb bands ≤ 2·half(8/W)+1."""
        w, wc, plan = self.w, self.wc, self.plan
        planned = 0
        self.kmax_of: dict[float, int] = {}
        for f0, k_seen in fund:
            near = [k for f0c, k in self.k_coarse.items() if abs(f0c - f0) < 2.0 / wc]
            kc = max([k_seen] + near)
            kmax = int(min(self.f_top, 4.0 * kc * f0) // f0)
            self.kmax_of[f0] = min(kmax, plan.max_harmonics)
            planned += self.kmax_of[f0] * (2 * self.half(2.0 / w) + 1)
        self.pairs = []
        for i, (fa, _) in enumerate(fund):
            for fb, _ in fund[i + 1 :]:
                lo_f, hi_f = sorted((fa, fb))
                if hi_f >= 10 * lo_f:
                    self.pairs.append((lo_f, hi_f))
                    cross = 2 * plan.cross_orders * self.kmax_of[hi_f]
                    planned += cross * (2 * self.half(8.0 / w) + 1)
        self.a_comb = plan.alpha if plan.alpha is not None else 1.0 / max(planned, 2)

    def complete_comb(
        self, f_key: float, k_walk: int, found_f: np.ndarray, strong_e: float
    ) -> tuple[float, float] | None:
        """Step 4 for one fundamental: probe its harmonics in stages, each as high in k as
        the error of the re-fitted f₀ allows.  Returns ``(f₀, σ)`` or None (no harmonic
        matched)."""
        w, sigma_line = self.w, 0.1 / self.w  # conservative precision of a line's frequency
        kmax = self.kmax_of[f_key]
        # harmonics matched so far (one frequency per k) → least-squares f₀, uncertainty
        matched: dict[int, float] = {}
        for fr in found_f.tolist():
            k = round(fr / f_key)
            # harmonics as far as the walk followed them (find_fundamentals' jump rule):
            # beyond, a line within 2/W of k·f₀ is a chance match
            if 1 <= k <= k_walk and abs(fr - k * f_key) < 2.0 / w:
                matched.setdefault(k, fr)
        if not matched:
            return None
        k_lo = 1
        stages = 0
        while k_lo <= kmax and stages < 12:
            f0, sig_f0 = _fit_f0(matched, sigma_line)
            # only as far as the error of f₀ allows: drift 4σ·k ≤ 2/W within this stage
            k_hi = min(kmax, int((2.0 / w) / (4.0 * sig_f0)))
            if k_hi < k_lo:
                break
            got = self.run_comb(f0, 0.0, range(k_lo, k_hi + 1), 4.0 * k_hi * sig_f0, self.a_comb)
            for c in got:
                k = round(c.frequency / f0)
                if (
                    k >= 1
                    and c.energy >= strong_e
                    and abs(c.frequency - k * f0) < 2.0 / w + 4.0 * k * sig_f0
                ):
                    matched.setdefault(k, c.frequency)
            k_lo = k_hi + 1
            stages += 1
        final = _fit_f0(matched, sigma_line)
        self.fund_report.append(
            {
                "frequency": final[0],
                "highest_harmonic_seen": int(max(matched)),
                "harmonics_completed": int(k_lo - 1),
                "stages": stages,
            }
        )
        return final

    def comb_stage(self, fund: _Fundamentals, found_f: np.ndarray) -> None:
        """Step 4: complete every comb, then the cross combs of its pairs."""
        self.plan_combs(fund)
        strong_e = 2.0 * energy_threshold(self.a_comb)  # lines that may steer f₀ (no false alarms)
        f0_final = {}
        k_walk = dict(fund)
        for i_fund, (f_key, _) in enumerate(fund):
            self.report(0.75 + 0.2 * i_fund / max(len(fund), 1))
            final = self.complete_comb(f_key, k_walk[f_key], found_f, strong_e)
            if final is not None:
                f0_final[f_key] = final
        for lo_f, hi_f in self.pairs:
            if lo_f not in f0_final or hi_f not in f0_final:
                continue
            (fl, sl), (fh, sh) = f0_final[lo_f], f0_final[hi_f]
            kmax = self.kmax_of[hi_f]
            for m in range(1, self.plan.cross_orders + 1):
                for sgn in (-1, 1):
                    drift = 4.0 * (kmax * sh + m * sl)
                    if drift > 8.0 / self.w:
                        continue
                    self.run_comb(fh, sgn * m * fl, range(1, kmax + 1), drift, self.a_comb)

    def refine_lost(self) -> None:
        """Coarse lines put off to a comb that no component explains (the comb was not
        completed that far, or the line is not a harmonic after all): refine them one by
        one, confirmed like the refinement bands."""
        comps, deferred, step = self.comps, self.deferred, self.step
        miss = unmatched([c.frequency for _, c in comps], [fr for fr, _ in deferred], 1.0 / self.wc)
        self.lost = [iv for (_, iv), m in zip(deferred, miss) if m]
        self.extra_false = 0.0
        if not self.lost:
            return
        lost_iv = _merge(self.lost)
        n_lost = sum(int((b - a) / step) + 1 for a, b in lost_iv)
        alpha = self.plan.alpha
        extra = self.scan(
            [BandSpec(a, b) for a, b in lost_iv],
            alpha if alpha is not None else 1.0 / max(n_lost, 2),
        )
        self.extra_false = sum(b.alpha * b.count for b in extra.bands)
        a_lost = extra.bands[-1].alpha if extra.bands else self.a_fine
        kept, gated = _independent_check(list(extra.components), self.rest, self.low, a_lost)
        self.n_gated += gated
        off = len(self.bands)
        comps.extend((b + off, c) for b, c in kept)
        self.scans += extra.scans
        self.bands += extra.bands
        self.stats += extra.band_stats
        self.fine_iv = _merge(self.fine_iv + lost_iv)
        self.n_fine += n_lost

    def summary(self, coarse: ScanResult, fine: ScanResult) -> dict:
        """The ``engine["adaptive"]`` block: thresholds, what was given up, counts."""
        stream, w, wc, win_c, fmax_hz = self.stream, self.w, self.wc, self.win_c, self.fmax_hz
        alpha, low, exhaustive = self.plan.alpha, self.low, self.exhaustive
        a_c = coarse.bands[-1].alpha
        thr_c = 2.0 * math.sqrt(power_threshold(a_c, win_c.n, wc))
        a_f = alpha if alpha is not None else 1.0 / max(exhaustive, 2)
        thr_f = 2.0 * math.sqrt(power_threshold(a_f, stream.n, w))
        # what may be missed where only the coarse pass looked: a line found with
        # probability MISS_PROBABILITY wherever it falls between the coarse grid points
        missed = detectable_amplitude(a_c, win_c.n, wc, probability=MISS_PROBABILITY)
        missed_f = detectable_amplitude(a_f, stream.n, w, probability=MISS_PROBABILITY)
        # the stated false-alarm rate: Σ α·#frequencies over every stage that reports
        # lines (the coarse pass reports none: its detections are re-tested at full
        # resolution)
        false_lines = (
            sum(b.alpha * b.count for b in fine.bands)
            + self.a_comb * self.n_comb
            + self.extra_false
        )
        probed = sum(b.count for b in coarse.bands) + self.n_fine + self.n_comb
        skipped = max(0.0, 1.0 - (self.n_fine + self.n_comb) / exhaustive)
        n_iv, n_cb = len(self.fine_iv), self.n_comb_bands
        return {
            "mode": "adaptive",
            "fmax": fmax_hz,
            "coarse_window": wc,
            "coarse_timestamps": win_c.n,
            "coarse_threshold_amplitude": thr_c,
            "exhaustive_threshold_amplitude": thr_f,
            "low_band": low,
            "fundamentals": self.fund_report,
            "n_refine_bands": n_iv,
            "n_deferred_refined": len(self.lost),
            "n_refined_not_confirmed": self.n_gated,
            "n_comb_bands": n_cb,
            "comb_transforms": self.transforms,
            "frequencies_probed": int(probed),
            "exhaustive_frequencies": int(exhaustive),
            "fraction_skipped": skipped,
            "missed_below_amplitude": missed,
            "missed_detection_probability": MISS_PROBABILITY,
            "expected_false_lines": false_lines,
            "exhaustive_missed_below_amplitude": missed_f,
            "summary": summary_line(
                skipped, fmax_hz, missed, stream.n / w, wc, missed_f, false_lines
            ),
            "stage_seconds": self.seconds,
            "given_up": (
                f"above {low:.4g} Hz, outside the {n_iv} refined regions and "
                f"{n_cb} comb bands, lines are found only above {thr_c:.4g} photons/s "
                f"(coarse pass on {wc:g} s) instead of {thr_f:.4g} photons/s (exhaustive "
                f"scan of the full {w:g} s)"
            ),
        }


def adaptive_fluxrec(
    stream: Stream,
    fmax_hz: float,
    plan: AdaptivePlan | None = None,
    *,
    settings: NufftSettings | None = None,
    executor: Executor | None = None,
    progress: Callable[[int, int], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> ScanResult:
    """Adaptive FLUXREC up to ``fmax_hz`` (see the module docstring).

    Parameters
    ----------
    stream : Stream
    fmax_hz : float
        Top of the axis, Hz.
    plan : AdaptivePlan, optional
        The plan's knobs (default ``AdaptivePlan()``), e.g.
        ``adaptive_fluxrec(s, 5e7, AdaptivePlan(coarse_window_s=0.05, alpha=1e-6))``.
    settings : NufftSettings, optional
    executor : probing.parallel executor, optional
        Where band chunks run (results do not depend on it).
    progress : callable(done, total), optional
        Covers the whole plan in :data:`PROGRESS_UNITS` units: the coarse pass (scan and
        fit) the first half, the full-resolution low band and refinement up to 3/4, the
        comb stage (per fundamental) up to 19/20, the rest to the end.
    should_stop : callable() -> bool, optional
        Polled between sub-bands and combs (True raises
        :class:`~fluxprobe.errors.Cancelled`).

    Returns
    -------
    ScanResult
        Its ``engine["adaptive"]`` block reports the coarse window, both thresholds, the
        fundamentals found, the time of each stage and the fraction of the axis probed.
    """
    stream.require_photons("an adaptive scan")
    t0 = time.perf_counter()
    run = _AdaptiveRun(
        stream,
        fmax_hz,
        plan or AdaptivePlan(),
        settings or NufftSettings(),
        executor,
        progress,
        should_stop,
    )
    coarse = run.coarse_pass(t0)
    fine = run.fine_pass(coarse)
    fund, found_f = _seed_fundamentals(run.comps, run.w, run.a_fine, run.plan.min_harmonics)
    run.comb_stage(fund, found_f)
    run.refine_lost()
    run.seconds["comb"] = time.perf_counter() - run.t2
    run.report(1.0)
    comps = _dedupe(run.comps, run.bands)
    report = run.summary(coarse, fine)
    return ScanResult(
        stream=stream,
        bands=run.bands,
        scans=run.scans,
        components=comps,
        band_stats=run.stats,
        runtime_s=time.perf_counter() - t0,
        engine={**fine.engine, "adaptive": report},
    )
