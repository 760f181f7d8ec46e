"""Reconstruction error against run time, as a user means it (``fluxprobe bench --reconstruction``).

``fluxprobe bench`` measures the engines' round-off against exact sums; this module measures
what a user trades for time: how much of the *flux* comes back.  For simulated scenes with
known truth (:data:`CASES`) it runs FLUXREC over a sweep of the knobs that cost time — the
band window ``@W``, the step, α, exhaustive vs adaptive, ``fmax``, the adaptive coarse
window, the NUFFT tolerance, the engine, dead-time compensation — one knob at a time around
two anchors (the ``--fmax`` adaptive default and ``--fmax --exhaustive``), and scores every
run against the simulator's analytic flux (:meth:`Scene.detected_flux`, the recorded flux
without dead-time losses, and :meth:`Scene.detected_lines`):

* ``rmse`` — flux RMSE (photons/s) at the case's sample times (uniform over the exposure;
  4–16 ps bin centres over whole periods for pulse scenes, as in seed G.1.3), also relative
  to the truth's standard deviation there (``rmse_rel``: 1 is as good as reporting the mean
  flux alone) and per frequency band (``rmse_bands``: the estimate's and the truth's lines
  inside the band, DC excluded);
* ``missed`` / ``expected`` — true lines with amplitude ≥ ``A_ref`` (the CFAR threshold of
  the exhaustive default: α = 1/#freqs over 0…fmax at 0.6/W on the whole exposure) with no
  reported line within ``tol = 1/W_band``; ``spurious`` — reported lines above the case's
  ``line_floor_hz`` minus the distinct true lines they hit (unrelated lines and duplicates);
* ``amp_err_rel`` / ``phase_err_rad`` — median |Δa|/a and |Δφ| over the matched lines;
* ``pulse`` — peak height, peak position and FWHM of the reconstructed pulse against the
  truth's, where the scene has pulses.

Baselines on the same streams: the seed's FLUXREC sum (one component per detected grid
point, :func:`~probing.components.naive_components`, on the exhaustive default's scans),
timestamp binning (:func:`~research.baselines.bin_timestamps`) at several slot lengths,
synchronised histogramming (:func:`~research.baselines.histogram_flux`, given the true
repetition rate) where the scene is one pulse train, and two oracles that know the true
frequencies: the seed's (raw probing there) and a joint one (the window Gram system solved
over each cluster of true lines, :func:`~probing.components.solve_gram`; dead-time scenes:
Eq. 85).  Oracles use the truth and are not on the Pareto front.

Adding a scene is one line in :func:`research.bench_truth.cases` (a scene dict or a packaged
scene file); the scoring lives there too.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from fluxprobe.probing.adaptive import AdaptivePlan, adaptive_fluxrec
from fluxprobe.probing.components import naive_components, solve_gram
from fluxprobe.probing.direct import probe_oracle
from fluxprobe.probing.flux import FluxFunction
from fluxprobe.probing.kernel import window_kernel
from fluxprobe.probing.nufft import NufftSettings
from fluxprobe.probing.opencl import available
from fluxprobe.probing.plan import DEFAULT_STEP_FACTOR, parse_band, resolve_bands

from .baselines import bin_timestamps, histogram_flux, oracle_flux
from .bench_truth import (
    KNOBS,
    Case,
    Prepared,
    _tones_near_threshold,
    cases,
    has_line_list,
    prepare,
    score,
)

if TYPE_CHECKING:
    from fluxprobe.probing.parallel import Executor
    from fluxprobe.probing.scan import ScanResult

__all__ = [
    "KNOBS",
    "Case",
    "Prepared",
    "Setting",
    "baseline_rows",
    "cases",
    "prepare",
    "run_setting",
    "score",
    "settings_grid",
    "sweep",
]


# ----------------------------------------------------------------------------- settings
@dataclass(frozen=True)
class Setting:
    """One FLUXREC run: the knobs a user sets.

    mode : "adaptive" (``--fmax``) or "exhaustive" (``--fmax --exhaustive`` / ``--band``).
    fmax_scale : fmax as a multiple of the case's.
    window : band window ``@W`` as a fraction of the exposure (exhaustive).
    step : band STEP in units of 1/W_band (None: the plan's rule, 0.6/W and 1/W next to DC).
    alpha : CFAR α per frequency (None: 1/#freqs per band / stage).
    coarse : adaptive coarse window as a fraction of the exposure (None: automatic).
    eps : NUFFT tolerance.  engine : "auto", "nufft", "direct" or "opencl".
    precision : "float64" or "float32" (the float32 detection tier of the NUFFT engine;
        same detections, so the errors are the float64 run's and only the time differs).
    dead_time : compensate the scene's dead time (exhaustive; the default where it has one).
    """

    mode: str = "adaptive"
    fmax_scale: float = 1.0
    window: float = 1.0
    step: float | None = None
    alpha: float | None = None
    coarse: float | None = None
    eps: float = 1e-9
    engine: str = "auto"
    precision: str = "float64"
    dead_time: bool = False

    def label(self) -> str:
        base = Setting(mode=self.mode)
        diff = []
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name == "mode" or v == getattr(base, f.name):
                continue
            diff.append(f"{f.name}={v:.4g}" if isinstance(v, float) else f"{f.name}={v}")
        return " ".join([self.mode, *diff])


def default_setting(prep: Prepared) -> Setting:
    """What ``fluxprobe probe --fmax F`` does (``--exhaustive --dead-time`` behind a dead
    time, since the adaptive plan does not compensate)."""
    if prep.dead_time_s:
        return Setting(mode="exhaustive", dead_time=True)
    return Setting()


def exhaustive_anchor(prep: Prepared) -> Setting:
    """``--fmax F --exhaustive`` (``@W`` for scenes whose full scan is out of reach)."""
    return Setting(
        mode="exhaustive", window=prep.case.exhaustive_window, dead_time=bool(prep.dead_time_s)
    )


def settings_grid(prep: Prepared, quick: bool) -> list[Setting]:
    """The default, then one knob changed at a time around both anchors."""
    dt = bool(prep.dead_time_s)
    ex = exhaustive_anchor(prep)
    ad = Setting()
    rep = dataclasses.replace
    grid = [default_setting(prep)]
    if quick:
        variants = [ex, rep(ex, window=ex.window / 10)]
        variants += [rep(ex, dead_time=False)] if dt else [ad, rep(ad, coarse=1 / 30)]
    else:
        by_knob = {
            "window": [rep(ex, window=ex.window * v) for v in (1 / 3, 1 / 10)],
            "step": [rep(ex, step=v) for v in (0.3, 0.6, 1.0)],
            "alpha": [rep(ex, alpha=v) for v in (1e-3, 1e-9)],
            "fmax": [rep(ex, fmax_scale=0.5)],
            "eps": [rep(ex, eps=v) for v in (1e-6, 1e-12)],
            "engine": [rep(ex, engine=v) for v in ("nufft", "direct", "opencl")],
            "precision": [rep(ex, precision="float32")],
            "dead_time": [rep(ex, dead_time=False)] if dt else [],
            "adaptive": [] if dt else [ad],
            "coarse": [] if dt else [rep(ad, coarse=v) for v in (1 / 30, 1 / 3)],
            "adaptive_alpha": [] if dt else [rep(ad, alpha=v) for v in (1e-3, 1e-9)],
            "adaptive_fmax": [] if dt else [rep(ad, fmax_scale=0.5)],
            "adaptive_eps": [] if dt else [rep(ad, eps=1e-6)],
        }
        variants = [ex]
        for k in prep.case.knobs or KNOBS:
            variants += by_knob[k]
    for v in variants:
        if v not in grid:
            grid.append(v)
    return grid


# ----------------------------------------------------------------------------- runs
_DIRECT_MAX_WORK = 3e8  # M·K beyond which the exact direct sums are skipped (~15 s)


def plan_size(prep: Prepared, st: Setting) -> tuple[list, list, float]:
    """Band specs of an exhaustive setting, its resolved bands and the band window (s)."""
    w = prep.stream.exposure_s
    fmax = min(prep.case.fmax_hz * st.fmax_scale, prep.stream.nyquist_hz)
    wb = w * st.window
    text = f"0:{fmax!r}"
    if st.step is not None:
        text += f":{st.step / wb!r}"
    if st.window < 1:
        text += f"@{wb!r}"
    specs = [parse_band(text)]
    return specs, resolve_bands(prep.stream, specs, step_factor=DEFAULT_STEP_FACTOR), wb


def run_setting(
    prep: Prepared,
    st: Setting,
    *,
    executor: Executor | None = None,
    repeats: int = 1,
    repeat_budget_s: float = 10.0,
    max_frequencies: float = math.inf,
) -> dict:
    """Run one setting, score it, return its row.

    The wall time is the median of up to ``repeats`` runs; runs stop repeating once they
    have taken ``repeat_budget_s`` together (the row says how many ran).  Exhaustive plans
    of more than ``max_frequencies`` are skipped (the row says why)."""
    from fluxprobe.probing.scan import fluxrec  # deferred: heavy (pulls finufft)

    settings = NufftSettings(eps=st.eps, precision=st.precision)
    row: dict[str, Any] = {
        "scene": prep.case.name,
        "method": f"fluxrec-{st.mode}",
        "setting": st.label(),
    }
    row.update(dataclasses.asdict(st))
    fmax = min(prep.case.fmax_hz * st.fmax_scale, prep.stream.nyquist_hz)
    row["fmax_hz"] = fmax
    if st.mode == "exhaustive":
        specs, bands, wb = plan_size(prep, st)
        n = sum(b.count for b in bands)
        row["frequencies"] = n
        if n > max_frequencies:
            row["skipped"] = f"{n:.3g} frequencies > the sweep's {max_frequencies:.3g}"
            return row
        if st.engine in ("direct", "opencl") and prep.stream.n * n > _DIRECT_MAX_WORK:
            row["skipped"] = f"M·K = {prep.stream.n * n:.3g} > {_DIRECT_MAX_WORK:.0e}"
            return row
        if st.engine == "opencl":
            if not available():
                row["skipped"] = "no OpenCL device"
                return row

        def call() -> ScanResult:
            return fluxrec(
                prep.stream,
                specs,
                alpha=st.alpha,
                settings=settings,
                engine=st.engine,
                executor=executor,
                dead_time_s=prep.dead_time_s if st.dead_time else None,
            )
    else:
        wb = prep.stream.exposure_s
        wc = st.coarse * wb if st.coarse else min(wb / 10, float(DEFAULT_STEP_FACTOR) * 2e8 / fmax)
        n_coarse = fmax * wc / float(DEFAULT_STEP_FACTOR)
        if n_coarse > max_frequencies:
            row["skipped"] = f"coarse pass {n_coarse:.3g} frequencies > {max_frequencies:.3g}"
            return row
        if st.engine != "auto":
            settings = dataclasses.replace(settings, engine=st.engine)

        def call() -> ScanResult:
            return adaptive_fluxrec(
                prep.stream,
                fmax,
                AdaptivePlan(
                    coarse_window_s=st.coarse * prep.stream.exposure_s if st.coarse else None,
                    alpha=st.alpha,
                ),
                settings=settings,
                executor=executor,
            )

    times: list[float] = []
    while len(times) < max(1, repeats) and (not times or sum(times) < repeat_budget_s):
        t0 = time.perf_counter()
        res = call()
        times.append(time.perf_counter() - t0)
    row["seconds"] = float(np.median(times))
    row["repeats"] = len(times)
    if st.mode == "adaptive":
        row["frequencies"] = int(res.engine["adaptive"]["frequencies_probed"])
    else:
        row["frequencies"] = int(sum(b.count for b in res.bands))
    # the bench scores the unbiased components (sharp), as the oracle is scored
    row.update(score(res.flux_function(sharp=True), prep, band_window_s=wb))
    row["_result"] = res
    return row


def _step_function(slot_s: float, rates: np.ndarray) -> Callable[[npt.ArrayLike], np.ndarray]:
    def f(t: npt.ArrayLike) -> np.ndarray:
        k = np.clip((np.asarray(t) / slot_s).astype(np.int64), 0, rates.size - 1)
        return rates[k]

    return f


def _clusters(freqs: np.ndarray, gap_hz: float) -> list[np.ndarray]:
    order = np.argsort(freqs)
    cuts = np.flatnonzero(np.diff(freqs[order]) > gap_hz) + 1
    return np.split(order, cuts)


def joint_oracle(prep: Prepared) -> FluxFunction:
    """Probing at the true frequencies with the leakage between close lines removed: the
    window Gram system solved over each cluster of lines closer than 20/W (no dead time),
    or Eq. 85 over all lines (dead time)."""
    from fluxprobe.probing.scan import oracle_result  # deferred: heavy (pulls finufft)

    s = prep.stream
    f = np.array(sorted({float(x) for x, _, _ in prep.truth_lines or [] if x > 0}))
    if prep.dead_time_s:
        return FluxFunction.from_result(oracle_result(s, f, dead_time_s=prep.dead_time_s))
    o = probe_oracle(s, f)
    w = s.exposure_s
    p = o.amplitudes / 2 * np.exp(1j * o.phases)
    r = p - o.dc * window_kernel(f * w)  # the DC lobe, as the scanner removes it
    c = np.empty_like(p)
    for idx in _clusters(f, 20.0 / w):
        ref = f[idx[0]]
        if idx.size == 1 and ref * w > 20.0:
            c[idx] = r[idx]  # isolated, far from its mirror: nothing leaks
            continue
        c[idx], _, _ = solve_gram((f[idx] - ref) * w, r[idx], 2 * ref * w, s.n / w**2)
    return FluxFunction(o.dc, f, 2 * np.abs(c), np.angle(c))


def baseline_rows(prep: Prepared, fluxrec_default: dict | None) -> list[dict]:
    """Seed FLUXREC sum, binning, histogramming and the oracles on the case's stream."""
    s = prep.stream
    rows = []
    base = {"scene": prep.case.name}
    if fluxrec_default is not None and "_result" in fluxrec_default:
        res = fluxrec_default["_result"]
        parts = [naive_components(sc, dc=s.n / s.exposure_s) for sc in res.scans]
        ff = FluxFunction(
            s.n / s.exposure_s,
            np.concatenate([p.frequencies for p in parts]),
            np.concatenate([p.amplitudes for p in parts]),
            np.concatenate([p.phases for p in parts]),
        )
        rows.append(
            {
                **base,
                "method": "seed-fluxrec-sum",
                "setting": f"every detection of: {fluxrec_default['setting']}",
                "seconds": fluxrec_default["seconds"],
                "frequencies": fluxrec_default["frequencies"],
                **score(ff, prep),
            }
        )
    for slot in prep.case.slots_s:
        t0 = time.perf_counter()
        b = bin_timestamps(s, slot)
        secs = time.perf_counter() - t0
        rows.append(
            {
                **base,
                "method": "binning",
                "setting": f"slot={slot:g}s",
                "seconds": secs,
                **score(_step_function(b.slot_s, b.rates), prep),
            }
        )
    if prep.case.histogram_hz:
        for bin_s in (4e-12, 16e-12, 64e-12):
            t0 = time.perf_counter()
            h = histogram_flux(s, prep.case.histogram_hz, bin_s=bin_s)
            secs = time.perf_counter() - t0
            rows.append(
                {
                    **base,
                    "method": "histogram (sync)",
                    "setting": f"bin={bin_s * 1e12:g}ps",
                    "seconds": secs,
                    **score(h.evaluate, prep),
                }
            )
    if prep.truth_lines and has_line_list(prep):
        f = np.array(sorted({float(x) for x, _, _ in prep.truth_lines or [] if x > 0}))
        t0 = time.perf_counter()
        ff = oracle_flux(s, f)
        secs = time.perf_counter() - t0
        rows.append(
            {
                **base,
                "method": "oracle (seed)",
                "setting": f"{f.size} true frequencies",
                "seconds": secs,
                "frequencies": int(f.size),
                "uses_truth": True,
                **score(ff, prep),
            }
        )
        t0 = time.perf_counter()
        ff = joint_oracle(prep)
        secs = time.perf_counter() - t0
        rows.append(
            {
                **base,
                "method": "oracle (joint)",
                "setting": f"{f.size} true frequencies, leakage removed",
                "seconds": secs,
                "frequencies": int(f.size),
                "uses_truth": True,
                **score(ff, prep),
            }
        )
    return rows


def warm_up(executor: Executor | None = None) -> float:
    """One small untimed scan (imports, finufft and FFTW planning); returns its seconds."""
    from fluxprobe.probing.scan import fluxrec  # deferred: heavy (pulls finufft)

    # deferred: heavy (pulls scipy)
    from fluxprobe.probing.simulate import scene_from_dict, simulate

    t0 = time.perf_counter()
    s = simulate(scene_from_dict(_tones_near_threshold(0.02)))

    fluxrec(s, [parse_band("0:2e5")], executor=executor)
    return time.perf_counter() - t0


def sweep(
    quick: bool = False,
    *,
    only: Sequence[str] | None = None,
    repeats: int | None = None,
    max_frequencies: float | None = None,
    executor: Executor | None = None,
    on_row: Callable[[dict], None] | None = None,
) -> list[dict]:
    """Every case × setting, then the baselines; rows in order (see module docstring).

    Parameters
    ----------
    quick : bool
        Short scenes, few settings, one repeat.
    only : iterable of str, optional
        Case names to run.
    repeats : int, optional
        Repeats per setting (default: 1 quick; 3 full, fewer once 10 s are spent).
    max_frequencies : float, optional
        Skip exhaustive plans larger than this (default 4·10⁶ quick, 2·10⁹ full).
    on_row : callable(row), optional
        Called after each row (progress, partial reports).
    """
    rows = []
    cap = max_frequencies or (4e6 if quick else 2e9)
    for case in cases(quick):
        if only and case.name not in only:
            continue
        prep = prepare(case)
        default = default_setting(prep)
        anchor = exhaustive_anchor(prep)
        fluxrec_rows = []
        for st in settings_grid(prep, quick):
            if quick and st.mode not in case.quick_modes:
                row: dict[str, Any] = {
                    "scene": case.name,
                    "method": f"fluxrec-{st.mode}",
                    "setting": st.label(),
                }
                row["skipped"] = f"--quick runs only {'/'.join(case.quick_modes)} here"
                row["default"] = st == default
                row["M"] = prep.stream.n
                rows.append(row)
                if on_row:
                    on_row(row)
                continue
            row = run_setting(
                prep,
                st,
                executor=executor,
                repeats=repeats or (1 if quick else 3),
                max_frequencies=cap,
            )
            row["default"] = st == default
            row["M"] = prep.stream.n
            rows.append(row)
            if "_result" in row and st.mode == "exhaustive" and st.alpha is None:
                fluxrec_rows.append((st != anchor, row))
            if on_row:
                on_row(row)
        first = min(fluxrec_rows, key=lambda x: x[0])[1] if fluxrec_rows else None
        for r in baseline_rows(prep, first):
            r["M"] = prep.stream.n
            rows.append(r)
            if on_row:
                on_row(r)
        for r in rows:
            r.pop("_result", None)
    return rows
