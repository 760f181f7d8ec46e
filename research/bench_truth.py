"""Scenes with known truth for ``bench --reconstruction``, and scoring against that truth.

The scenes (:func:`cases`) are simulated once each (:func:`prepare`); a reconstruction — a
:class:`~probing.flux.FluxFunction` or any callable flux — is scored by :func:`score`
against the simulator's analytic flux and lines (see :mod:`research.bench_reconstruction`
for what each error means).  Adding a scene is one line in :func:`cases`.
"""

from __future__ import annotations

import copy
import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib.resources import files
from typing import TYPE_CHECKING, Any

import numpy as np

from fluxprobe.errors import FluxprobeError, SceneError
from fluxprobe.probing.cfar import power_threshold
from fluxprobe.probing.flux import FluxFunction
from fluxprobe.probing.plan import DEFAULT_STEP_FACTOR

from .metrics import flux_at, peak_position, pulse_fwhm, rmse

if TYPE_CHECKING:
    from fluxprobe.probing.simulate import Scene
    from fluxprobe.probing.stream import Stream

#: a reconstruction: a flux function, or a callable(t_s) -> photons/s (a baseline)
Reconstruction = FluxFunction | Callable[[np.ndarray], np.ndarray]

__all__ = ["KNOBS", "Case", "Prepared", "cases", "has_line_list", "prepare", "score"]


# ----------------------------------------------------------------------------- scenes
def _tones_near_threshold(exposure_s: float = 0.1) -> dict:
    """40k photons; a strong close pair (1.65/W apart), a strong tone, and four tones at
    1.0, 1.5, 2 and 3 × the exhaustive CFAR threshold amplitude (≈ 1.3·10⁴ photons/s)."""
    tones = [
        (1234.5, 1.2e5, 0.3),
        (1251.0, 8e4, 2.0),
        (50003.3, 4e4, -1.0),
        (7777.7, 1.3e4, 0.7),
        (23456.7, 1.95e4, -2.2),
        (61234.5, 2.6e4, 1.4),
        (150003.3, 3.9e4, 2.6),
    ]
    return {
        "name": "tones",
        "exposure_s": exposure_s,
        "seed": 7,
        "sources": [
            {
                "type": "sinusoids",
                "dc_cps": 4e5,
                "tones": [
                    {"frequency_hz": f, "amplitude_cps": a, "phase_rad": p} for f, a, p in tones
                ],
            }
        ],
    }


def _pulse_train(exposure_s: float = 5e-3) -> dict:
    """80 ps pulses every 50 ns (seed G.1), 2000 photons whatever the exposure."""
    return {
        "name": "pulse_train",
        "exposure_s": exposure_s,
        "seed": 4,
        "sources": [
            {
                "type": "pulse_train",
                "repetition_hz": 20e6,
                "fwhm_s": 80e-12,
                "mean_cps": 2000 / exposure_s,
                "delay_s": 25e-9,
            }
        ],
    }


def _dead_time_tones(exposure_s: float = 0.02) -> dict:
    """2·10⁶ photons/s behind 231 ns (φd ≈ 0.46): the detected flux ≈ φ/(1+φd) has
    harmonics and intermodulation products that are not lines of the incident flux."""
    return {
        "name": "deadtime",
        "exposure_s": exposure_s,
        "seed": 5,
        "sources": [
            {
                "type": "sinusoids",
                "dc_cps": 2e6,
                "tones": [
                    {"frequency_hz": 1000.0, "amplitude_cps": 1.2e6, "phase_rad": 0.4},
                    {"frequency_hz": 3300.0, "amplitude_cps": 5e5, "phase_rad": -1.3},
                ],
            }
        ],
        "detector": {"dead_time_s": 231e-9},
    }


def _drift(exposure_s: float = 0.1) -> dict:
    """A non-line scene: a linear drift over the exposure (sampled flux, not periodic), a
    slow sinusoid far below 1/W (3 Hz at W = 0.1 s) and one tone."""
    return {
        "name": "drift",
        "exposure_s": exposure_s,
        "seed": 9,
        "sources": [
            {
                "type": "sampled",
                "values_cps": [2e5, 3.2e5, 2.4e5, 3.6e5, 2.8e5],
                "interpolation": "linear",
            },
            {
                "type": "sinusoids",
                "dc_cps": 1e5,
                "tones": [
                    {"frequency_hz": 3.0, "amplitude_cps": 6e4, "phase_rad": 0.5},
                    {"frequency_hz": 4321.0, "amplitude_cps": 3e4, "phase_rad": 1.1},
                ],
            },
        ],
    }


#: the tone beside each non-line scene of part 2 (4321 Hz, 3·10⁴ photons/s)
_TONE_BESIDE = {
    "type": "sinusoids",
    "dc_cps": 3e4,
    "tones": [{"frequency_hz": 4321.0, "amplitude_cps": 3e4, "phase_rad": 1.1}],
}


def _beside_a_tone(name: str, seed: int, source: dict, exposure_s: float) -> dict:
    """A non-line scene of part 2: the fluctuating ``source`` and :data:`_TONE_BESIDE`."""
    return {
        "name": name,
        "exposure_s": exposure_s,
        "seed": seed,
        "sources": [source, copy.deepcopy(_TONE_BESIDE)],
    }


def _telegraph(exposure_s: float = 0.5) -> dict:
    """A blinking emitter (random telegraph, 2·10⁵ ↔ 2·10⁴ photons/s, mean dwell 20 ms
    on, 30 ms off: a Lorentzian spectrum below ~30 Hz) beside the tone."""
    source = {"type": "telegraph", "on_cps": 2e5, "off_cps": 2e4, "mean_on_s": 0.02,
              "mean_off_s": 0.03, "seed": 3}  # fmt: skip
    return _beside_a_tone("telegraph", 11, source, exposure_s)


def _drift_1f(exposure_s: float = 0.5) -> dict:
    """1/f drift (β = 1, 2–400 Hz, 30 % rms of 2·10⁵ photons/s) beside the tone."""
    source = {"type": "drift", "mean_cps": 2e5, "depth": 0.3, "exponent": 1.0,
              "fmin_hz": 2.0, "fmax_hz": 400.0, "knots": 4000, "seed": 3}  # fmt: skip
    return _beside_a_tone("drift_1f", 12, source, exposure_s)


def _packaged(name: str, **overrides: Any) -> dict[str, Any]:
    data = json.loads((files("fluxprobe.probing") / "scenes" / f"{name}.json").read_text())
    data.update(overrides)
    return data


@dataclass(frozen=True)
class Case:
    """A simulated scene with known truth and how to score it.

    Attributes
    ----------
    name : str
    scene : dict
        Scene dictionary (:func:`probing.simulate.scene_from_dict`).
    fmax_hz : float
        Default top of the plan (Hz).
    bands_hz : tuple of float
        Edges of the per-band RMSE (Hz).
    line_floor_hz : float
        Reported lines below this are not counted as spurious (drift lives there).
    pulse : (repetition_hz, delay_s) or None
        The pulse train whose peak and width are scored (one pulse near mid-exposure).
    period_samples : (period_s, bin_s, n_periods) or None
        RMSE at bin centres over whole periods instead of uniformly over the exposure.
    histogram_hz : float or None
        Sync rate for the histogramming baseline (one-pulse-train scenes).
    slots_s : tuple of float
        Slot lengths of the binning baseline (s).
    exhaustive_window : float
        Window (fraction of the exposure) of the exhaustive anchor: 0.1 for scenes whose
        full-exposure scan is out of reach (the seed's E.2.1 plan probes 3 MHz–10 GHz @0.1 s).
    knobs : tuple of str or None
        Knobs of the full sweep (None: all of :data:`KNOBS`), for scenes where a run costs
        a minute.
    quick_modes : tuple of str
        Modes run by ``--quick`` (others get a "skipped" row).
    """

    name: str
    scene: dict
    fmax_hz: float
    bands_hz: tuple = ()
    line_floor_hz: float = 0.0
    pulse: tuple | None = None
    period_samples: tuple | None = None
    histogram_hz: float | None = None
    slots_s: tuple = ()
    exhaustive_window: float = 1.0
    knobs: tuple | None = None
    quick_modes: tuple = ("adaptive", "exhaustive")


KNOBS = (
    "window",
    "step",
    "alpha",
    "fmax",
    "eps",
    "engine",
    "precision",
    "dead_time",
    "adaptive",
    "coarse",
    "adaptive_alpha",
    "adaptive_fmax",
    "adaptive_eps",
)


def cases(quick: bool = False) -> list[Case]:
    """The benchmark scenes (``quick``: shorter exposures and lower fmax where it costs)."""
    f1 = _packaged("figure1", **({"exposure_s": 0.02} if quick else {}))
    f1_fmax = 1e9 if quick else 10e9
    return [
        Case("tones", _tones_near_threshold(), 2e5, (0, 2e3, 2e4, 2e5), slots_s=(1e-3, 1e-5)),
        Case(
            "pulse_train",
            _pulse_train(1e-3 if quick else 2e-3),
            12.5e9,
            (0, 1e9, 5e9, 12.5e9),
            pulse=(20e6, 25e-9),
            period_samples=(50e-9, 8e-12 if quick else 4e-12, 1 if quick else 2),
            histogram_hz=20e6,
            slots_s=(1e-6, 1e-8),
            knobs=("window", "step", "fmax", "eps", "coarse"),
            quick_modes=("exhaustive",),
        ),
        Case(
            "figure1",
            f1,
            f1_fmax,
            (0, 1e4, 1e8, 1e9) if quick else (0, 1e4, 1e8, 2e9, 10e9),
            pulse=(40000210.0, 6.1e-9),
            period_samples=(1 / 3000137.0, 16e-12, 1),
            slots_s=(1e-4, 1e-6),
            exhaustive_window=0.1,
            knobs=("window", "coarse"),
            quick_modes=("exhaustive",),
        ),
        Case(
            "deadtime",
            _dead_time_tones(0.01 if quick else 0.02),
            1e5,
            (0, 5e3, 1e5),
            slots_s=(1e-3, 1e-5),
        ),
        Case("drift", _drift(), 2e5, (0, 2e3, 2e5), line_floor_hz=200.0, slots_s=(1e-2, 1e-4)),
    ] + [  # the non-line scenes of part 2 (probing/simulate/fluctuating.py): one set-up
        Case(
            name,
            build(),
            2e4,
            (0, 500, 2e4),
            line_floor_hz=500.0,
            slots_s=(1e-2, 1e-4),
            quick_modes=("exhaustive",),
        )  # fmt: skip
        for name, build in (("telegraph", _telegraph), ("drift_1f", _drift_1f))
    ]


# ----------------------------------------------------------------------------- truth
@dataclass
class Prepared:
    """A case simulated once: stream, truth samples and lines, reference threshold."""

    case: Case
    scene: Scene
    stream: Stream
    times: np.ndarray
    origin: float
    truth_values: np.ndarray
    # [(f, a, φ)] of the recorded flux without dead-time losses
    truth_lines: list[tuple[float, float, float]] | None
    a_ref: float
    dead_time_s: float
    extra: dict = field(default_factory=dict)


def _lines_of(scene: Scene, fmax_hz: float) -> list[tuple[float, float, float]]:
    """Truth lines; for scenes with non-line sources, the lines of the line sources."""
    try:
        return scene.detected_lines(fmax_hz)[1]
    except SceneError:
        pass
    from fluxprobe.probing.simulate import scene_from_dict  # deferred: heavy (pulls scipy)

    out = []
    data = scene.model_dump()
    for spec in data["sources"]:
        try:
            out.extend(scene_from_dict({**data, "sources": [spec]}).detected_lines(fmax_hz)[1])
        except SceneError:
            continue
    return out


def prepare(case: Case) -> Prepared:
    """Simulate the case's scene and sample its analytic flux at the scoring times."""
    # deferred: heavy (pulls scipy)
    from fluxprobe.probing.simulate import scene_from_dict, simulate

    scene = scene_from_dict(case.scene)
    s = simulate(scene)
    w = s.exposure_s
    if case.period_samples:
        period, bin_s, n_per = case.period_samples
        n_bins = int(round(period / bin_s))
        centres = (np.arange(n_bins) + 0.5) * (period / n_bins)
        # whole periods at the start of the middle and of the last tenth of the exposure
        starts = [math.floor(x * w / period) * period for x in (0.5, 0.9)][:n_per]
        origin = starts[0]
        times = np.concatenate([st - origin + centres for st in starts])
    else:
        origin = 0.0
        times = np.linspace(0.0, w, 20_001)
    truth = np.asarray(scene.detected_flux(origin + times), dtype=np.float64)
    lines = _lines_of(scene, case.fmax_hz)
    n_ex = case.fmax_hz * w / float(DEFAULT_STEP_FACTOR)
    a_ref = 2.0 * math.sqrt(power_threshold(1.0 / n_ex, s.n, w))
    return Prepared(case, scene, s, times, origin, truth, lines, a_ref, scene.detector.dead_time_s)


# ----------------------------------------------------------------------------- scoring
def _band_flux(ff: FluxFunction, lo: float, hi: float) -> FluxFunction:
    keep = (ff.frequencies >= lo) & (ff.frequencies < hi) & (ff.frequencies > 0)
    return FluxFunction(0.0, ff.frequencies[keep], ff.amplitudes[keep], ff.phases[keep])


def _evaluate(ff: Reconstruction, prep: Prepared) -> np.ndarray:
    if isinstance(ff, FluxFunction):
        return flux_at(ff, prep.times, origin=repr(prep.origin))
    return np.asarray(ff(prep.origin + prep.times), dtype=np.float64)  # baselines: callables


def _pulse_metrics(ff: Reconstruction, prep: Prepared) -> dict[str, float | None] | None:
    assert prep.case.pulse is not None  # the callers ask for a case with a pulse
    rep, delay = prep.case.pulse
    w = prep.stream.exposure_s
    centre = round(0.5 * w * rep) / rep + delay
    off = np.linspace(-1e-9, 1e-9, 4001)
    truth = np.asarray(prep.scene.detected_flux(centre + off), dtype=np.float64)
    if isinstance(ff, FluxFunction):
        y = flux_at(ff, off, origin=repr(centre))
    else:
        y = np.asarray(ff(centre + off), dtype=np.float64)
    out: dict[str, float | None] = {
        "peak_rel_err": float(y.max() / truth.max() - 1.0),
        "peak_shift_ps": float((peak_position(off, y) - peak_position(off, truth)) * 1e12),
        "fwhm_true_ps": float(pulse_fwhm(off, truth, baseline=None) * 1e12),
    }
    try:
        out["fwhm_ps"] = float(pulse_fwhm(off, y, baseline=None) * 1e12)
    except FluxprobeError:
        out["fwhm_ps"] = None
    return out


def score(ff: Reconstruction, prep: Prepared, *, band_window_s: float | None = None) -> dict:
    """Errors of a reconstruction against the truth (module docstring).

    Parameters
    ----------
    ff : FluxFunction or callable(t_s) -> photons/s
        The reconstruction (a baseline's step function is a callable).
    band_window_s : float, optional
        Window the lines were measured on (sets the matching tolerance 1/W_band).
    """
    case = prep.case
    est = _evaluate(ff, prep)
    out: dict[str, Any] = {"rmse": rmse(est, prep.truth_values)}
    out["rmse_rel"] = out["rmse"] / float(np.std(prep.truth_values))
    if not isinstance(ff, FluxFunction):
        if case.pulse:
            out["pulse"] = _pulse_metrics(ff, prep)
        return out
    if prep.truth_lines is not None and case.bands_hz and has_line_list(prep):
        truth_ff = FluxFunction.from_lines(0.0, prep.truth_lines)
        per = {}
        for lo, hi in zip(case.bands_hz[:-1], case.bands_hz[1:]):
            e = flux_at(_band_flux(ff, lo, hi), prep.times, origin=repr(prep.origin))
            t = flux_at(_band_flux(truth_ff, lo, hi), prep.times, origin=repr(prep.origin))
            per[f"{lo:g}-{hi:g}"] = rmse(e, t)
        out["rmse_bands"] = per
    if prep.truth_lines is not None:
        out.update(_line_errors(ff, prep, band_window_s or prep.stream.exposure_s))
    if case.pulse:
        out["pulse"] = _pulse_metrics(ff, prep)
    return out


def has_line_list(prep: Prepared) -> bool:
    try:
        prep.scene.lines(1.0)
        return True
    except SceneError:
        return False


def _line_errors(ff: FluxFunction, prep: Prepared, window_s: float) -> dict:
    tol = 1.0 / window_s
    lines = prep.truth_lines or []  # the callers check there are some
    tf = np.array([f for f, _, _ in lines], dtype=np.float64)
    ta = np.array([a for _, a, _ in lines], dtype=np.float64)
    tp = np.array([p for _, _, p in lines], dtype=np.float64)
    found = ff.frequencies
    order = np.argsort(found)
    fs = found[order]
    expected = ta >= prep.a_ref
    missed = 0
    amp_err, ph_err = [], []
    for f, a, p in zip(tf[expected], ta[expected], tp[expected]):
        if fs.size == 0:
            missed += 1
            continue
        j = int(np.clip(np.searchsorted(fs, f), 1, fs.size - 1)) if fs.size > 1 else 0
        cand = [j - 1, j] if fs.size > 1 else [0]
        k = min(cand, key=lambda i: abs(fs[i] - f))
        if abs(fs[k] - f) >= tol:
            missed += 1
            continue
        i = order[k]
        amp_err.append(abs(ff.amplitudes[i] - a) / a)
        ph_err.append(abs(math.remainder(ff.phases[i] - p, 2 * math.pi)))
    above = found[found >= prep.case.line_floor_hz]
    hit = set()
    if tf.size and above.size:
        ts = np.sort(tf)
        jj = np.clip(np.searchsorted(ts, above), 1, max(ts.size - 1, 1))
        lo = ts[np.clip(jj - 1, 0, ts.size - 1)]
        hi = ts[np.clip(jj, 0, ts.size - 1)]
        near = np.where(np.abs(lo - above) <= np.abs(hi - above), lo, hi)
        ok = np.abs(near - above) < tol
        hit = set(near[ok].tolist())
    return {
        "expected": int(expected.sum()),
        "missed": missed,
        "spurious": int(above.size - len(hit)),
        "n_lines": int(found.size),
        "amp_err_rel": float(np.median(amp_err)) if amp_err else None,
        "phase_err_rad": float(np.median(ph_err)) if ph_err else None,
        "tolerance_hz": tol,
        "a_ref": prep.a_ref,
    }
