"""Passive reconstruction of a laser pulse train against a synchronised TCSPC histogram
(seed E.2.3, Figure 9), on the simulated lab.

The seed's setup: a planar target lit by a diffused 20 MHz pulsed laser (83 ps FWHM), one
SPAD pixel, a PicoHarp 300 (4 ps ticks).  Two acquisitions:

* **active** — the SPAD synchronised to the laser, the PicoHarp as a TCSPC: 1 s, 267k
  photons, folded onto the 50 ns period in 4 ps bins (here
  :func:`probing.tcspc.tcspc_histogram` against the laser sync, divided by 2000 as the
  simulated lab's marker line passes it);
* **passive** — the first 2657 raw timestamps of a free-running stream (≈ 10 ms), probed
  from 0 to 11 GHz with a step of 60 Hz, α = 1/#freqs (:func:`probing.scan.fluxrec`, one
  band), the flux function then sampled across one period.

The seed reports FWHM 76 ps, peak 4.656 ns (probing) against 72 ps, 4.648 ns (histogram):
the same shape with 100× fewer photons, an 8 ps shift below its TCSPC's 16 ps jitter.

Simulated lab: Gaussian pulses of ``fwhm_s`` at ``repetition_hz``, ``delay_s`` after each
sync edge, ``mean_cps`` incident, a non-paralyzable dead time of ``dead_time_s`` (the
PicoHarp's 231 ns: ≈ 6% of the photons lost at 266 kcps detected) and Gaussian timing
jitter ``jitter_fwhm_s`` (the seed's 16 ps).  The TDC clock and the sync share lab time 0,
so the sync edges are exact ticks ``k·P/Q``.

Ground truth.  Both methods estimate the *detected* flux: the incident pulse, blurred by
the jitter (a Gaussian of FWHM ``√(fwhm² + jitter²)``), times the throughput η of the dead
time.  The dead time spans 4.6 periods and re-arms between pulses, so it scales the train
without changing its shape; η is the simulator's own photon count over its incident
expectation on the 1 s TCSPC stream, never a method's output.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass
from fractions import Fraction
from typing import Any

import numpy as np
import numpy.typing as npt

from fluxprobe.errors import InputError
from fluxprobe.probing.plan import BandSpec
from fluxprobe.probing.scan import fluxrec
from fluxprobe.probing.simulate import Scene, scene_from_dict, simulate
from fluxprobe.probing.stream import Stream
from fluxprobe.probing.tcspc import tcspc_histogram

from ..metrics import flux_rmse, peak_position, pulse_fwhm
from .common import ExperimentResult
from .pulse_train import pulse_flux

__all__ = ["Config", "run", "SEED_REPORTED"]

#: what the seed reports (E.2.3) for comparison: FWHM and peak (s), photons
SEED_REPORTED = {
    "probing": {"fwhm_s": 76e-12, "peak_s": 4.656e-9, "n_photons": 2657},
    "histogram": {"fwhm_s": 72e-12, "peak_s": 4.648e-9, "n_photons": 267_000},
}


@dataclass(frozen=True)
class Config:
    """Parameters of E.2.3 (units in the names)."""

    n_timestamps: int = 2657
    fmax_hz: float = 11e9
    step_hz: float | None = 60.0  # None: 0.6/W of the probed stream
    alpha: float | None = None  # None: 1/#freqs (the seed)
    tcspc_exposure_s: float = 1.0
    bin_s: float = 4e-12
    sync_every: int = 2000
    repetition_hz: float = 20e6
    fwhm_s: float = 83e-12
    delay_s: float = 4.65e-9
    mean_cps: float = 283e3  # incident: 266 kcps detected behind 231 ns dead time
    dead_time_s: float = 231e-9
    jitter_fwhm_s: float = 16e-12
    resolution_s: float = 4e-12
    sample_s: float = 0.25e-12  # flux samples across the period for FWHM and peak
    seed: int = 23
    mode: str = "custom"

    @classmethod
    def full(cls) -> Config:
        """The seed's E.2.3: 2657 timestamps to 11 GHz in 60 Hz steps (1.8·10⁸ frequencies,
        ≈ 20 s on 2 cores), a 1 s TCSPC histogram."""
        return cls(mode="full")

    @classmethod
    def medium(cls) -> Config:
        """The same plan (the full run already takes seconds)."""
        return cls(mode="medium")

    @classmethod
    def quick(cls) -> Config:
        """Test-suite size: 400 timestamps (1.5 ms) to 11 GHz at 0.6/W (2.8·10⁷
        frequencies, a few seconds), a 0.1 s TCSPC histogram."""
        return cls(n_timestamps=400, step_hz=None, tcspc_exposure_s=0.1, mode="quick")


def _scene(cfg: Config, exposure_s: float, seed: int) -> Scene:
    return scene_from_dict(
        {
            "name": "e23-pulse-train",
            "exposure_s": exposure_s,
            "resolution_s": cfg.resolution_s,
            "seed": seed,
            "sources": [
                {
                    "type": "pulse_train",
                    "repetition_hz": cfg.repetition_hz,
                    "fwhm_s": cfg.fwhm_s,
                    "mean_cps": cfg.mean_cps,
                    "delay_s": cfg.delay_s,
                }
            ],
            "detector": {"dead_time_s": cfg.dead_time_s, "jitter_fwhm_s": cfg.jitter_fwhm_s},
        }
    )


def _sync_ticks(cfg: Config, exposure_ticks: int) -> np.ndarray:
    """The laser sync divided by ``sync_every``: edges at k·sync_every periods, exact ticks."""
    every = Fraction(cfg.sync_every) / Fraction(repr(cfg.repetition_hz))
    step = every / Fraction(repr(cfg.resolution_s))
    if step.denominator != 1:
        raise InputError("the divided sync period must be a whole number of ticks")
    return np.arange(0, exposure_ticks, int(step), dtype=np.int64)


def _shape(t: np.ndarray, y: np.ndarray) -> dict[str, float | None]:
    try:
        fwhm = pulse_fwhm(t, y)
    except InputError:  # no clear pulse (too few photons)
        fwhm = None
    return {"fwhm_s": fwhm, "peak_s": peak_position(t, y)}


def run(cfg: Config | None = None) -> ExperimentResult:
    """Run E.2.3 on the simulated lab; see the module docstring.

    Returns
    -------
    ExperimentResult
        ``table``: one row per method (probing, histogram, truth) with photons, FWHM,
        peak (s after the sync edge) and RMSE against the truth at the histogram's bin
        centres; ``summary``: the probing plan, the shift probing − histogram, the photon
        ratio and the seed's figures; ``arrays``: curves for the plot.
    """
    cfg = cfg or Config.quick()
    t0 = time.perf_counter()
    period = 1.0 / cfg.repetition_hz
    # active: the synchronised TCSPC acquisition
    hist_stream = simulate(_scene(cfg, cfg.tcspc_exposure_s, cfg.seed + 1))
    n_bins = round(period / cfg.bin_s)
    h = tcspc_histogram(
        hist_stream.ticks,
        _sync_ticks(cfg, hist_stream.exposure_ticks),
        cfg.resolution_s,
        repr(period),
        n_bins,
    )
    n_periods = hist_stream.exposure_s / period
    hist_rates = h.counts / (h.bin_s * n_periods)
    centres = h.centres_s()
    eta = hist_stream.n / (cfg.mean_cps * hist_stream.exposure_s)
    fwhm_eff = math.hypot(cfg.fwhm_s, cfg.jitter_fwhm_s)

    def truth(t: npt.ArrayLike) -> np.ndarray:
        return eta * pulse_flux(
            t,
            fwhm_s=fwhm_eff,
            mean_cps=cfg.mean_cps,
            repetition_hz=cfg.repetition_hz,
            delay_s=cfg.delay_s,
        )

    # passive: the first n timestamps of a free-running stream, probed
    exp_s = 1.5 * cfg.n_timestamps / (cfg.mean_cps * eta) + 1e-3
    free = simulate(_scene(cfg, exp_s, cfg.seed))
    if free.n < cfg.n_timestamps:
        raise InputError(f"the free-running stream holds only {free.n} timestamps")
    stream = Stream(free.ticks[: cfg.n_timestamps], cfg.resolution_s)
    step = cfg.step_hz if cfg.step_hz is not None else 0.6 / stream.exposure_s
    t1 = time.perf_counter()
    res = fluxrec(stream, [BandSpec(0.0, cfg.fmax_hz, step)], alpha=cfg.alpha)
    probe_s = time.perf_counter() - t1
    # the seed's E.2.3 compares the band-limited reconstruction itself with the histogram:
    # the components' plain sum (sharp), as the plot's label says; the shown flux's
    # non-negative kernel would widen the pulse (probing.display)
    flux = res.flux_function(sharp=True)

    # one period, finely sampled, for FWHM and peak (s after the sync edge: the stream's
    # tick 0 is a sync edge, so t mod P is the phase the histogram measures)
    ts = np.arange(0.0, period, cfg.sample_s)
    y_probe = flux.evaluate(ts)
    y_truth = truth(ts)
    at_bins = truth(centres)
    rows: list[dict[str, Any]] = [
        {"method": "probing", "n_photons": stream.n, **_shape(ts, y_probe),
         "rmse_cps": flux_rmse(flux, at_bins, centres)},
        {"method": "histogram", "n_photons": h.n_photons, **_shape(centres, hist_rates),
         "rmse_cps": flux_rmse(hist_rates, at_bins, centres)},
        {"method": "truth", "n_photons": None, **_shape(ts, y_truth), "rmse_cps": 0.0},
    ]  # fmt: skip
    by = {r["method"]: r for r in rows}
    summary = {
        "probing": {
            "n_timestamps": stream.n,
            "exposure_s": stream.exposure_s,
            "fmax_hz": cfg.fmax_hz,
            "step_hz": step,
            "n_frequencies": int(sum(b.count for b in res.bands)),
            "alpha": res.bands[-1].alpha,
            "n_components": len(res.components),
            "runtime_s": probe_s,
        },
        "histogram": {
            "n_photons": h.n_photons,
            "exposure_s": hist_stream.exposure_s,
            "bin_s": h.bin_s,
            "n_sync": h.n_sync,
        },
        "throughput": eta,
        "truth_fwhm_s": fwhm_eff,
        "shift_probing_minus_histogram_s": by["probing"]["peak_s"] - by["histogram"]["peak_s"],
        "photon_ratio": h.n_photons / stream.n,
        "seed_reported": SEED_REPORTED,
    }
    # curves for the plot: the train over four periods of absolute time (what a histogram
    # cannot show: it folds every pulse onto one), one pulse with the histogram
    tt = np.arange(0.0, 4 * period, 5e-12)
    arrays = {
        "train_t": tt,
        "train_probing": flux.evaluate(tt),
        "pulse_t": ts,
        "pulse_probing": y_probe,
        "pulse_truth": y_truth,
        "hist_t": centres,
        "hist_rates": hist_rates,
    }
    return ExperimentResult(
        "e23", cfg.mode, asdict(cfg), rows, summary, arrays, time.perf_counter() - t0
    )
