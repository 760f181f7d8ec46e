"""Laser pulse trains: RMSE against the number of timestamps (seed G.1, Figure 4 third panel).

Setup (G.1.1–G.1.2): Gaussian pulses (σ = FWHM/2.355) at 20 MHz, centred at 25 ns in each
50 ns period, mean flux 500 kpps, 250 ns non-paralyzable dead time, 4 ps TDC ticks; the
exposure t_exp varies so that streams hold ~50 to ~1900 timestamps.

Methods (G.1.3), each sampled at the centres of the 4 ps histogram bins of one period:

* **probing** — :func:`probing.scan.fluxrec` on one band ``0:f_max`` with step ``1/t_exp``
  (f_max = 12.5 GHz for 80 ps pulses, 125 GHz for 8 ps; α = 1/#freqs, one false alarm per
  band on average, as in the seed);
* **oracle** — probing at the true harmonics ``k·20 MHz ≤ f_max``
  (:func:`research.baselines.oracle_flux`);
* **histogram** — active histogramming with a 20 MHz sync in 4 ps bins
  (:func:`research.baselines.histogram_flux`).

Ground truth.  Every method estimates the *detected* flux; with 250 ns dead time at 500 kpps
about 11% of the photons are lost, spread (nearly) evenly over the pulse because the dead
time spans five whole periods.  The truth is therefore the incident pulse train times the
throughput η = (detected photons)/(incident photons) of a long calibration stream simulated
with its own seed (≥ 10^5 incident photons in the full mode) — the simulator's analytic flux
and photon count, never the methods' output.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from fluxprobe.probing.plan import BandSpec
from fluxprobe.probing.scan import fluxrec
from fluxprobe.probing.simulate import Scene, scene_from_dict, simulate

from ..baselines import histogram_flux, oracle_flux
from ..metrics import bin_centres, flux_rmse, peak_position, pulse_fwhm
from .common import ExperimentResult

__all__ = ["Config", "run", "pulse_flux"]

log = logging.getLogger(__name__)

_FWHM_TO_SIGMA = 1.0 / (2.0 * math.sqrt(2.0 * math.log(2.0)))


@dataclass(frozen=True)
class Config:
    """Parameters of the pulse-train experiment (units in the names)."""

    fwhms_s: tuple[float, ...] = (80e-12, 8e-12)
    fmax_hz: tuple[float, ...] = (12.5e9, 125e9)
    exposures_s: tuple[float, ...] = tuple(np.linspace(0.1e-3, 3.75e-3, 74).tolist())
    n_streams: int = 20
    mean_cps: float = 500e3
    repetition_hz: float = 20e6
    delay_s: float = 25e-9
    dead_time_s: float = 250e-9
    resolution_s: float = 4e-12
    bin_s: float = 4e-12
    calibration_photons: float = 2e5
    seed: int = 2023
    mode: str = "custom"

    @classmethod
    def full(cls) -> Config:
        """The seed's G.1.3: both trains, 20 streams × 74 exposures in [0.1, 3.75] ms."""
        return cls(mode="full")

    @classmethod
    def medium(cls) -> Config:
        """What fits ~10 minutes on 2 cores: 80 ps × 24 exposures × 5 streams and
        8 ps × 8 exposures × 1 stream (the 8 ps scan reaches 4.7·10^8 frequencies)."""
        return cls(
            exposures_s=tuple(np.linspace(0.1e-3, 3.75e-3, 24).tolist()), n_streams=5, mode="medium"
        )

    @classmethod
    def quick(cls) -> Config:
        """Test-suite size: 80 ps only, 3 exposures × 2 streams (≈ 130–800 timestamps)."""
        return cls(
            fwhms_s=(80e-12,),
            fmax_hz=(12.5e9,),
            exposures_s=(0.3e-3, 0.9e-3, 1.8e-3),
            n_streams=2,
            calibration_photons=3e4,
            mode="quick",
        )


def pulse_flux(
    t: npt.ArrayLike, *, fwhm_s: float, mean_cps: float, repetition_hz: float, delay_s: float
) -> np.ndarray:
    """Incident flux (photons/s) of the pulse train at times t (s): Gaussian pulses
    truncated to the period centred on each pulse (G.1.1)."""
    t = np.asarray(t, dtype=np.float64)
    p = 1.0 / repetition_hz
    s = fwhm_s * _FWHM_TO_SIGMA
    u = np.mod(t - delay_s + 0.5 * p, p) - 0.5 * p
    z = math.erf(0.5 * p / (s * math.sqrt(2.0)))
    return mean_cps * p * np.exp(-0.5 * (u / s) ** 2) / (s * math.sqrt(2 * math.pi) * z)


def _scene(cfg: Config, fwhm: float, exposure: float, seed: int) -> Scene:
    return scene_from_dict(
        {
            "exposure_s": exposure,
            "resolution_s": cfg.resolution_s,
            "seed": seed,
            "sources": [
                {
                    "type": "pulse_train",
                    "repetition_hz": cfg.repetition_hz,
                    "fwhm_s": fwhm,
                    "mean_cps": cfg.mean_cps,
                    "delay_s": cfg.delay_s,
                }
            ],
            "detector": {"dead_time_s": cfg.dead_time_s},
        }
    )


def _throughput(cfg: Config, fwhm: float) -> float:
    exposure = cfg.calibration_photons / cfg.mean_cps
    s = simulate(_scene(cfg, fwhm, exposure, cfg.seed + 999_983))
    return s.n / (cfg.mean_cps * s.exposure_s)


def run(cfg: Config | None = None) -> ExperimentResult:
    """Run the experiment; see the module docstring.

    Returns
    -------
    ExperimentResult
        ``table``: one row per (train, exposure, stream) with ``n_timestamps`` and the
        RMSE (photons/s) of each method; ``summary``: per train and exposure the mean
        RMSEs and the ordering checks; ``arrays``: the reconstructions of one stream at the
        longest exposure, for plots.
    """
    cfg = cfg or Config.quick()
    t0 = time.perf_counter()
    rows, arrays = [], {}
    summary: dict[str, Any] = {"trains": []}
    centres = bin_centres(1.0 / cfg.repetition_hz, cfg.bin_s)
    if cfg.mode == "medium":
        plan = [(cfg.fwhms_s[0], cfg.fmax_hz[0], cfg.exposures_s, cfg.n_streams)]
        if len(cfg.fwhms_s) > 1:
            plan.append((cfg.fwhms_s[1], cfg.fmax_hz[1], cfg.exposures_s[::3], 1))
    else:
        plan = [
            (fw, fm, cfg.exposures_s, cfg.n_streams) for fw, fm in zip(cfg.fwhms_s, cfg.fmax_hz)
        ]
    for ti, (fwhm, fmax, exposures, n_streams) in enumerate(plan):
        eta = _throughput(cfg, fwhm)
        truth = eta * pulse_flux(
            centres,
            fwhm_s=fwhm,
            mean_cps=cfg.mean_cps,
            repetition_hz=cfg.repetition_hz,
            delay_s=cfg.delay_s,
        )
        harmonics = cfg.repetition_hz * np.arange(1, int(fmax // cfg.repetition_hz) + 1)
        per_exp = []
        for ei, exposure in enumerate(exposures):
            acc: dict[str, list[Any]] = {
                "probing": [],
                "oracle": [],
                "histogram": [],
                "n": [],
                "runtime": [],
            }
            for k in range(n_streams):
                seed = cfg.seed + 100_000 * ti + 1000 * ei + k
                s = simulate(_scene(cfg, fwhm, exposure, seed))
                w = s.exposure_s
                t1 = time.perf_counter()
                res = fluxrec(s, [BandSpec(0.0, fmax, 1.0 / w)])
                t_probe = time.perf_counter() - t1
                # the components' accuracy against the oracle's plain sum: sharp
                probing = res.flux_function(sharp=True)
                oracle = oracle_flux(s, harmonics[harmonics <= s.nyquist_hz])
                hist = histogram_flux(s, cfg.repetition_hz, bin_s=cfg.bin_s)
                e_p = flux_rmse(probing, truth, centres)
                e_o = flux_rmse(oracle, truth, centres)
                e_h = flux_rmse(hist.rates, truth, centres)
                rows.append(
                    {
                        "fwhm_s": fwhm,
                        "exposure_s": w,
                        "stream": k,
                        "seed": seed,
                        "n_timestamps": s.n,
                        "rmse_probing": e_p,
                        "rmse_oracle": e_o,
                        "rmse_histogram": e_h,
                        "n_components": len(res.components),
                        "n_frequencies": int(sum(b.count for b in res.bands)),
                        "runtime_probing_s": t_probe,
                    }
                )
                for key, v in (
                    ("probing", e_p),
                    ("oracle", e_o),
                    ("histogram", e_h),
                    ("n", s.n),
                    ("runtime", t_probe),
                ):
                    acc[key].append(v)
                if ei == len(exposures) - 1 and k == 0:
                    pv = probing.evaluate(centres)
                    arrays[f"train{ti}_t"] = centres
                    arrays[f"train{ti}_truth"] = truth
                    arrays[f"train{ti}_probing"] = pv
                    arrays[f"train{ti}_oracle"] = oracle.evaluate(centres)
                    arrays[f"train{ti}_histogram"] = hist.rates
            log.info(
                "pulse train %.0f ps, t_exp %.3g s: N≈%.0f, RMSE p/o/h %.3g/%.3g/%.3g",
                fwhm * 1e12,
                exposure,
                np.mean(acc["n"]),
                np.mean(acc["probing"]),
                np.mean(acc["oracle"]),
                np.mean(acc["histogram"]),
            )
            per_exp.append(
                {
                    "exposure_s": float(exposure),
                    "mean_n": float(np.mean(acc["n"])),
                    "rmse_probing": float(np.mean(acc["probing"])),
                    "rmse_oracle": float(np.mean(acc["oracle"])),
                    "rmse_histogram": float(np.mean(acc["histogram"])),
                    "runtime_probing_s": float(np.mean(acc["runtime"])),
                }
            )
        big = [e for e in per_exp if e["mean_n"] > 100]
        ordered = [e["rmse_oracle"] <= e["rmse_probing"] <= e["rmse_histogram"] for e in big]
        pulse: dict[str, float | None] = {}
        key = f"train{ti}_probing"
        if key in arrays:
            for name in ("truth", "probing", "oracle"):
                y = arrays[f"train{ti}_{name}"]
                try:
                    pulse[f"fwhm_{name}_s"] = pulse_fwhm(centres, y)
                except Exception:  # a reconstruction without a clear pulse
                    pulse[f"fwhm_{name}_s"] = None
                pulse[f"peak_{name}_s"] = peak_position(centres, y)
        summary["trains"].append(
            {
                "fwhm_s": fwhm,
                "fmax_hz": fmax,
                "throughput": eta,
                "n_streams": n_streams,
                "n_exposures": len(exposures),
                "per_exposure": per_exp,
                "n_exposures_over_100": len(big),
                "ordered_fraction_over_100": (sum(ordered) / len(big)) if big else None,
                "oracle_le_probing_fraction": (
                    sum(e["rmse_oracle"] <= e["rmse_probing"] for e in big) / len(big)
                )
                if big
                else None,
                "probing_le_histogram_fraction": (
                    sum(e["rmse_probing"] <= e["rmse_histogram"] for e in big) / len(big)
                )
                if big
                else None,
                "pulse_longest_exposure": pulse,
            }
        )
    return ExperimentResult(
        "pulse-train", cfg.mode, _config_dict(cfg), rows, summary, arrays, time.perf_counter() - t0
    )


def _config_dict(cfg: Config) -> dict:
    d = asdict(cfg)
    d["exposures_s"] = [float(x) for x in cfg.exposures_s]
    return d
