"""Flux probing with non-negligible dead time (seed G.2, Figure 24; Algorithm 1).

Setup (G.2.1–G.2.2): DC plus N tones (N = 1 … 50) with frequencies drawn without
replacement from [5 kHz, 100 kHz] in 100 Hz steps, each of amplitude dc/N; dc from
100 kpps to 100 Mpps; 10 ms exposure, 250 ns non-paralyzable dead time, 4 ps ticks.  At
100 Mpps the SPAD is dead 96% of the time and detects ~4% of the photons.

Methods (G.2.3), both on Algorithm 1's scan — the 1/t_exp = 100 Hz grid from 100 Hz to
200 kHz, CFAR with α = 1/#freqs (:func:`probing.nufft.scan_band`):

Detection under dead time.  Eq. 7 takes the null variance of ``p_f`` to be N/W² (Poisson).
Behind a dead time the detections are more regular: the null variance is ``(N/W²)·CV²``
(:func:`probing.deadtime.renewal_fano_factor`), 1/676 of Eq. 7's at 100 Mpps.  With Eq. 7
as written, the compressed lines of the detected flux (a 2·10^7 cps tone at 100 Mpps
leaves ~4·10^4 cps) fall below the threshold and Algorithm 1 finds nothing but 1-tone
fluxes.  The experiment therefore runs Algorithm 1 with both thresholds: ``poisson``
(Eq. 7 verbatim) and ``renewal`` (Eq. 7 × CV², the same α); the headline numbers use the
renewal threshold.  (``scan_band`` thresholds at ``−ln α'·N/W²``; ``α' = α^{CV²}`` gives the
renewal threshold ``−ln α·CV²·N/W²``.)

* **uncompensated** — the seed's Figure 3 algorithm on that grid: ``2|p_f|``, ``arg p_f`` at
  every detected frequency, dc = N/W;
* **compensated** — Algorithm 1: Eq. 85 solved at the detected frequencies
  (:func:`probing.deadtime.compensate`, Toeplitz engine on the grid).  Dead time makes the
  *detected* flux a nonlinear function of the incident one, so intermodulation lines are
  detected too; they stay in the model and come out near zero.

Also reported: compensation at the true frequencies (``oracle``), isolating detection.

Ground truth: the scene's incident flux and lines.  Amplitude ratios are taken over the true
tones (a tone that was not detected counts as amplitude 0); the flux RMSE is over 4001
points of the exposure, relative to dc.
"""

from __future__ import annotations

import logging
import time
from dataclasses import asdict, dataclass

import numpy as np

from fluxprobe.probing.deadtime import DeadTimeSolver, compensate, renewal_fano_factor
from fluxprobe.probing.flux import FluxFunction
from fluxprobe.probing.nufft import scan_band
from fluxprobe.probing.plan import BandSpec, resolve_bands
from fluxprobe.probing.simulate import Scene, scene_from_dict, simulate

from .common import ExperimentResult

__all__ = ["Config", "run", "draw_tones"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Config:
    """Parameters of the dead-time experiment (units in the names)."""

    rates_cps: tuple[float, ...] = (1e5, 1e6, 1e7, 1e8)
    n_tones: tuple[int, ...] = (1, 5, 10, 50)
    n_seeds: int = 3
    exposure_s: float = 10e-3
    dead_time_s: float = 250e-9
    resolution_s: float = 4e-12
    f_lo_hz: float = 5e3
    f_hi_hz: float = 100e3
    f_step_hz: float = 100.0
    scan_max_hz: float = 200e3
    trace_s: float = 0.5e-3
    seed: int = 24
    mode: str = "custom"

    @classmethod
    def full(cls) -> Config:
        """Figure 24's grid: 4 rates × 4 tone counts, 3 seeds each."""
        return cls(mode="full")

    @classmethod
    def medium(cls) -> Config:
        return cls(n_seeds=1, mode="medium")

    @classmethod
    def quick(cls) -> Config:
        """Test-suite size: 1 and 5 tones at 1 Mpps and 100 Mpps, one seed."""
        return cls(rates_cps=(1e6, 1e8), n_tones=(1, 5), n_seeds=1, mode="quick")


def draw_tones(
    cfg: Config, rate: float, n: int, rng: np.random.Generator
) -> tuple[np.ndarray, float, np.ndarray]:
    """G.2.1: frequencies without replacement on the grid, amplitudes dc/n, random phases."""
    grid = np.arange(round(cfg.f_lo_hz / cfg.f_step_hz), round(cfg.f_hi_hz / cfg.f_step_hz) + 1)
    f = np.sort(rng.choice(grid, n, replace=False)) * cfg.f_step_hz
    ph = rng.uniform(-np.pi, np.pi, n)
    # a hair below dc/n so that the flux stays non-negative in float arithmetic
    return f, rate / n * (1.0 - 1e-9), ph


def _scene(cfg: Config, rate: float, f: np.ndarray, a: float, ph: np.ndarray, seed: int) -> Scene:
    return scene_from_dict(
        {
            "exposure_s": cfg.exposure_s,
            "resolution_s": cfg.resolution_s,
            "seed": seed,
            "sources": [
                {
                    "type": "sinusoids",
                    "dc_cps": rate,
                    "tones": [
                        {"frequency_hz": float(x), "amplitude_cps": float(a), "phase_rad": float(p)}
                        for x, p in zip(f, ph)
                    ],
                }
            ],
            "detector": {"dead_time_s": cfg.dead_time_s},
        }
    )


def _tone_amplitudes(freqs: np.ndarray, amps: np.ndarray, truth_f: np.ndarray) -> np.ndarray:
    out = np.zeros(truth_f.size)
    for i, ft in enumerate(truth_f):
        j = np.flatnonzero(np.abs(freqs - ft) < 1e-6 * ft)
        if j.size:
            out[i] = amps[j[0]]
    return out


def run(cfg: Config | None = None) -> ExperimentResult:
    """Run the experiment; see the module docstring.

    Returns
    -------
    ExperimentResult
        ``table``: one row per (rate, tones, seed): detections, loss, amplitude ratios
        (compensated/uncompensated/oracle, mean and std over the true tones), dc ratios,
        flux RMSE/dc, condition; ``summary``: the same averaged per (rate, tones) and the
        headline numbers at the highest rate; ``arrays``: short flux traces for plots.
    """
    cfg = cfg or Config.quick()
    t0 = time.perf_counter()
    rows, arrays = [], {}
    t_eval = np.linspace(0.0, cfg.exposure_s, 4001)
    t_trace = np.linspace(0.0, cfg.trace_s, 2001)
    for ri, rate in enumerate(cfg.rates_cps):
        for ni, n in enumerate(cfg.n_tones):
            for k in range(cfg.n_seeds):
                seed = cfg.seed + 10_000 * ri + 100 * ni + k
                rng = np.random.default_rng(seed)
                f, a, ph = draw_tones(cfg, rate, n, rng)
                scene = _scene(cfg, rate, f, a, ph, seed)
                s = simulate(scene)
                w = s.exposure_s
                t1 = time.perf_counter()
                spec = BandSpec(0.0, cfg.scan_max_hz, 1.0 / w)
                (band,) = resolve_bands(s, [spec])
                fano = renewal_fano_factor(s)
                (band_r,) = resolve_bands(s, [spec], alpha=band.alpha**fano)
                found = {}
                for name, b in (("renewal", band_r), ("poisson", band)):
                    sc = scan_band(b)
                    df = b.frequency(sc.index[sc.detected])
                    found[name] = (
                        df,
                        sc.coeff[sc.detected],
                        compensate(
                            s, df, cfg.dead_time_s, solver=DeadTimeSolver(grid_step_hz=1.0 / w)
                        ),
                    )
                t_alg = time.perf_counter() - t1
                det_f, det_p, comp = found["renewal"]
                pf, _, pcomp = found["poisson"]
                orc = compensate(s, f, cfg.dead_time_s, solver=DeadTimeSolver(grid_step_hz=1.0 / w))
                unc_ff = FluxFunction(s.n / w, det_f, 2 * np.abs(det_p), np.angle(det_p))
                truth = scene.flux(t_eval)
                a_c = _tone_amplitudes(comp.frequencies, comp.amplitudes, f) / a
                a_u = _tone_amplitudes(det_f, 2 * np.abs(det_p), f) / a
                a_o = orc.amplitudes / a
                hits = int(np.sum(_tone_amplitudes(det_f, np.ones(det_f.size), f)))

                def rel_rmse(
                    ff: FluxFunction, truth: np.ndarray = truth, rate: float = rate
                ) -> float:
                    return float(np.sqrt(np.mean((ff.evaluate(t_eval) - truth) ** 2)) / rate)

                rows.append(
                    {
                        "rate_cps": rate,
                        "n_tones": n,
                        "seed": seed,
                        "n_incident_expected": rate * w,
                        "n_timestamps": s.n,
                        "loss_fraction": 1.0 - s.n / (rate * w),
                        "active_fraction": comp.active_fraction,
                        "fano_factor": fano,
                        "n_detected_frequencies": int(det_f.size),
                        "tones_detected": hits,
                        "n_detected_poisson": int(pf.size),
                        "tones_detected_poisson": int(
                            np.sum(_tone_amplitudes(pf, np.ones(pf.size), f))
                        ),
                        "amp_ratio_compensated_poisson_mean": float(
                            (_tone_amplitudes(pcomp.frequencies, pcomp.amplitudes, f) / a).mean()
                        ),
                        "amp_ratio_compensated_mean": float(a_c.mean()),
                        "amp_ratio_compensated_std": float(a_c.std()),
                        "amp_ratio_uncompensated_mean": float(a_u.mean()),
                        "amp_ratio_oracle_mean": float(a_o.mean()),
                        "amp_ratio_oracle_std": float(a_o.std()),
                        "amp_error_oracle_rel": float(
                            np.mean(np.asarray(orc.amplitude_errors)) / a
                        ),
                        "dc_ratio_compensated": comp.dc / rate,
                        "dc_ratio_uncompensated": s.n / w / rate,
                        "dc_ratio_throughput_model": 1.0 / (1.0 + rate * cfg.dead_time_s),
                        "rmse_rel_compensated": rel_rmse(comp.flux_function()),
                        "rmse_rel_uncompensated": rel_rmse(unc_ff),
                        "rmse_rel_oracle": rel_rmse(orc.flux_function()),
                        "condition": comp.condition,
                        "method": comp.method,
                        "runtime_algorithm1_s": t_alg,
                    }
                )
                if k == 0:
                    key = f"r{ri}_n{ni}"
                    arrays[key + "_truth"] = scene.flux(t_trace)
                    arrays[key + "_compensated"] = comp.flux_function().evaluate(t_trace)
                    arrays[key + "_uncompensated"] = unc_ff.evaluate(t_trace)
                log.info(
                    "dead time: %.0e cps, %d tones: N=%d, detected %d freqs, amp ratio "
                    "comp %.3f unc %.4f",
                    rate,
                    n,
                    s.n,
                    det_f.size,
                    a_c.mean(),
                    a_u.mean(),
                )
    arrays["t"] = t_trace
    summary = _summarise(cfg, rows)
    return ExperimentResult(
        "dead-time", cfg.mode, asdict(cfg), rows, summary, arrays, time.perf_counter() - t0
    )


def _summarise(cfg: Config, rows: list[dict]) -> dict:
    cells = []
    keys = [
        "loss_fraction",
        "active_fraction",
        "fano_factor",
        "n_detected_frequencies",
        "tones_detected",
        "n_detected_poisson",
        "tones_detected_poisson",
        "amp_ratio_compensated_poisson_mean",
        "amp_ratio_compensated_mean",
        "amp_ratio_uncompensated_mean",
        "amp_ratio_oracle_mean",
        "amp_error_oracle_rel",
        "dc_ratio_compensated",
        "dc_ratio_uncompensated",
        "rmse_rel_compensated",
        "rmse_rel_uncompensated",
        "rmse_rel_oracle",
        "condition",
        "runtime_algorithm1_s",
    ]
    for rate in cfg.rates_cps:
        for n in cfg.n_tones:
            sel = [r for r in rows if r["rate_cps"] == rate and r["n_tones"] == n]
            cell = {"rate_cps": rate, "n_tones": n}
            for key in keys:
                cell[key] = float(np.mean([r[key] for r in sel]))
            cells.append(cell)
    top = max(cfg.rates_cps)
    hi = [c for c in cells if c["rate_cps"] == top]
    return {
        "cells": cells,
        "highest_rate_cps": top,
        "highest_rate_mean_loss": float(np.mean([c["loss_fraction"] for c in hi])),
        "highest_rate_amp_ratio_compensated": float(
            np.mean([c["amp_ratio_compensated_mean"] for c in hi])
        ),
        "highest_rate_amp_ratio_uncompensated": float(
            np.mean([c["amp_ratio_uncompensated_mean"] for c in hi])
        ),
        "highest_rate_dc_ratio_compensated": float(
            np.mean([c["dc_ratio_compensated"] for c in hi])
        ),
    }
