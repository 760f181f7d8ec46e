"""Non-line-of-sight video: PSNR against photon count (seed G.3, Figure 25).

The seed vectorises 30 frames of 1280×720 px into 27.648 M slots of 36.17 ns — the time a
raster-scanning projector spends on a pixel — and records one second of that flux through
a SPAD with 250 ns dead time, at photon levels from 30 k to 1.6 M per second.

Scaling.  We play a short procedurally generated video (a ring, a rotating bar and a moving
disc on a gradient, anti-aliased; no downloads) with the *same* slot (36.17 ns), dead time
(250 ns ≈ 6.9 slots), tick (4 ps), probing band (up to 7.5 MHz, i.e. ~54% of the slot
Nyquist rate, step 1/t_exp) and CFAR false-alarm probability (0.3%), and at the same
*photons per slot* ρ: a level is quoted as its seed-equivalent photon count
``ρ × 27.648 M``.  What binning sees (≤ 1 photon per slot, saturation from ~1 M) is then
the seed's; the video is shorter (S slots instead of 27.648 M), so the total photon count
— and with it every Fourier coefficient's SNR — is smaller by S/27.648 M, and the absolute
PSNRs are lower than Figure 25's.

Flux and photons.  The flux is piecewise constant (one value per slot, mean ρ/slot).
Arrivals are exact: Poisson counts per slot, uniform positions inside the slot; then the
non-paralyzable dead time (:func:`probing.simulate.apply_dead_time`) and rounding to ticks
(Eq. 21).

Methods (G.3.3), each rendered at the slot centres, reshaped to frames and min–max
rescaled to [0, 255] like the truth:

* **probing** — :func:`probing.scan.fluxrec` on ``0:7.5 MHz`` at step 1/t_exp, α = 0.3%;
* **oracle** — probing at the 0.3% most significant frequencies of the video vector's FFT;
* **binning** — each timestamp to its slot (:func:`research.baselines.bin_timestamps`):
  binary frames.

The probing and oracle reconstructions are clipped at 0 (a flux is non-negative) before the
rescaling; without the clip a single negative ringing lobe sets the black level.

What the scaling costs.  CFAR at α = 0.3% over 7.5 MHz·t_exp frequencies admits ~0.3% of
them as false alarms whatever the photon count, while the detection threshold relative to
the mean flux scales as 1/√N: 0.4% of the mean at the seed's 1.6 M photons, ~9% at the
2.7 k of the medium mode.  Probing therefore recovers only the strongest spatial
frequencies here; its PSNR suffers most, oracle probing least.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import asdict, dataclass

import numpy as np

from fluxprobe.probing.plan import BandSpec
from fluxprobe.probing.scan import fluxrec
from fluxprobe.probing.simulate import apply_dead_time
from fluxprobe.probing.stream import Stream

from ..baselines import bin_timestamps, oracle_flux
from ..metrics import psnr, rescale
from .common import ExperimentResult

__all__ = ["Config", "run", "video_frames", "SEED_SLOTS"]

log = logging.getLogger(__name__)

SEED_SLOTS = 1280 * 720 * 30
"""Slots of the seed's video (27.648 M)."""


@dataclass(frozen=True)
class Config:
    """Parameters of the NLOS experiment (units in the names)."""

    width: int = 128
    height: int = 96
    n_frames: int = 30
    slot_s: float = 36.17e-9
    dead_time_s: float = 250e-9
    resolution_s: float = 4e-12
    fmax_hz: float = 7.5e6
    alpha: float = 0.003
    oracle_fraction: float = 0.003
    seed_equivalent_photons: tuple[float, ...] = (3e4, 1e5, 2e5, 4e5, 8e5, 1.6e6)
    seed: int = 25
    mode: str = "custom"

    @classmethod
    def full(cls) -> Config:
        """128×96 px × 30 frames (368 640 slots, 13.3 ms), six photon levels."""
        return cls(mode="full")

    @classmethod
    def medium(cls) -> Config:
        return cls(width=96, height=64, n_frames=12, mode="medium")

    @classmethod
    def quick(cls) -> Config:
        """Test-suite size: 96×64 px × 8 frames, three levels."""
        return cls(
            width=96, height=64, n_frames=8, seed_equivalent_photons=(1e5, 4e5, 1.6e6), mode="quick"
        )

    @property
    def n_slots(self) -> int:
        return self.width * self.height * self.n_frames


def _soft(d: np.ndarray, px: float) -> np.ndarray:
    """Anti-aliased inside-indicator of a signed distance (negative inside), ~1 px wide."""
    return np.clip(0.5 - d / px, 0.0, 1.0)


def video_frames(width: int, height: int, n_frames: int) -> np.ndarray:
    """The procedural video: float64[F, H, W] in [0, 1]."""
    y, x = np.mgrid[0:height, 0:width]
    u = (x + 0.5) / width
    v = (y + 0.5) / height
    px = 1.0 / min(width, height)
    out = np.empty((n_frames, height, width))
    for k in range(n_frames):
        ph = k / max(n_frames, 1)
        img = 0.06 + 0.12 * v
        # a ring (a "logo") on the left
        r = np.hypot(u - 0.28, v - 0.45)
        img = np.maximum(img, 0.65 * _soft(np.abs(r - 0.17) - 0.035, px))
        # a bar rotating about a point on the right
        ang = 2 * math.pi * ph
        cx, cy = 0.72, 0.35
        du, dv = u - cx, v - cy
        along = du * math.cos(ang) + dv * math.sin(ang)
        across = -du * math.sin(ang) + dv * math.cos(ang)
        bar = np.maximum(np.abs(along) - 0.16, np.abs(across) - 0.03)
        img = np.maximum(img, 0.85 * _soft(bar, px))
        # a disc moving left to right along the bottom
        dx = 0.15 + 0.7 * ph
        img = np.maximum(img, 1.0 * _soft(np.hypot(u - dx, v - 0.78) - 0.09, px))
        out[k] = img
    return out


def _photons(cfg: Config, values: np.ndarray, rho: float, rng: np.random.Generator) -> Stream:
    """Exact arrivals of the piecewise-constant flux, dead time, ticks."""
    lam = values * (rho / values.mean())  # expected incident photons per slot
    counts = rng.poisson(lam)
    idx = np.repeat(np.arange(values.size), counts)
    t = (idx + rng.random(idx.size)) * cfg.slot_s
    t.sort()
    t = t[apply_dead_time(t, cfg.dead_time_s)]
    q = cfg.resolution_s
    exposure = values.size * cfg.slot_s
    n_exp = math.ceil(exposure / q - 1e-9)
    ticks = np.floor(t / q + 0.5).astype(np.int64)
    ticks = ticks[(ticks >= 0) & (ticks < n_exp)]
    if ticks.size == 0:
        ticks = np.zeros(1, dtype=np.int64)  # a stream must not be empty
    return Stream(ticks, q, n_exp * q)


def _oracle_frequencies(values: np.ndarray, exposure_s: float, fraction: float) -> np.ndarray:
    spec = np.abs(np.fft.rfft(values - values.mean()))
    spec[0] = 0.0
    n_keep = max(1, int(round(fraction * values.size)))
    top = np.argsort(spec)[::-1][:n_keep]
    return np.sort(top[top > 0]) / exposure_s


def run(cfg: Config | None = None) -> ExperimentResult:
    """Run the experiment; see the module docstring.

    Returns
    -------
    ExperimentResult
        ``table``: one row per photon level with the PSNR (dB) of each method, photon
        counts, detected components, the number of distinct grey levels of each method's
        frames and their correlation with the truth; ``arrays``: the truth video and each
        method's video (rescaled to [0, 255]) per level, for plots.
    """
    cfg = cfg or Config.quick()
    t0 = time.perf_counter()
    frames = video_frames(cfg.width, cfg.height, cfg.n_frames)
    values = frames.ravel()
    exposure = values.size * cfg.slot_s
    centres = (np.arange(values.size) + 0.5) * cfg.slot_s
    f_oracle = _oracle_frequencies(values, exposure, cfg.oracle_fraction)
    truth = rescale(frames)
    rng = np.random.default_rng(cfg.seed)
    rows, arrays = [], {"truth": truth}
    for li, n_seed in enumerate(cfg.seed_equivalent_photons):
        rho = n_seed / SEED_SLOTS
        s = _photons(cfg, values, rho, rng)
        w = s.exposure_s
        t1 = time.perf_counter()
        res = fluxrec(s, [BandSpec(0.0, cfg.fmax_hz, 1.0 / w)], alpha=cfg.alpha)
        t_probe = time.perf_counter() - t1
        # the components' accuracy (the seed's comparison): the plain sum, clipped as before
        probing = res.flux_function(sharp=True).evaluate(centres, clip=True).reshape(frames.shape)
        oracle = oracle_flux(s, f_oracle[f_oracle <= s.nyquist_hz]).evaluate(centres, clip=True)
        oracle = oracle.reshape(frames.shape)
        binning = bin_timestamps(s, cfg.slot_s, values.size).indicator.astype(np.float64)
        binning = binning.reshape(frames.shape)
        row = {
            "seed_equivalent_photons": n_seed,
            "photons_per_slot": rho,
            "n_incident_expected": rho * values.size,
            "n_timestamps": s.n,
            "exposure_s": w,
            "n_components": len(res.components),
            "n_frequencies": int(sum(b.count for b in res.bands)),
            "n_oracle_frequencies": int(f_oracle.size),
            "runtime_probing_s": t_probe,
        }
        for name, vid in (("probing", probing), ("oracle", oracle), ("binning", binning)):
            r8 = rescale(vid)
            row[f"psnr_{name}"] = psnr(vid, frames)
            row[f"levels_{name}"] = int(np.unique(np.round(r8)).size)
            sd = float(vid.std())
            row[f"corr_{name}"] = float(np.corrcoef(vid.ravel(), values)[0, 1]) if sd > 0 else 0.0
            arrays[f"level{li}_{name}"] = r8
        rows.append(row)
        log.info(
            "nlos: %.3g photons (seed-equivalent), N=%d, PSNR p/o/b %.2f/%.2f/%.2f",
            n_seed,
            s.n,
            row["psnr_probing"],
            row["psnr_oracle"],
            row["psnr_binning"],
        )
    summary = {
        "n_slots": values.size,
        "exposure_s": exposure,
        "video": [cfg.n_frames, cfg.height, cfg.width],
        "max_levels_binning": max(r["levels_binning"] for r in rows),
        "min_levels_probing": min(r["levels_probing"] for r in rows),
        "psnr": {m: [r[f"psnr_{m}"] for r in rows] for m in ("probing", "oracle", "binning")},
        "corr": {m: [r[f"corr_{m}"] for r in rows] for m in ("probing", "oracle", "binning")},
    }
    return ExperimentResult(
        "nlos", cfg.mode, asdict(cfg), rows, summary, arrays, time.perf_counter() - t0
    )
