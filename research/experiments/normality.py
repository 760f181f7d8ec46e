"""Normal distribution of probing measurements (seed G.4, Figure 29; Proposition 3).

A parent stream of ~3.5 million timestamps of a known flux is split into independent
realizations that each hold 2, 5, 10 or 50 timestamps on average, spanning the whole
exposure; each realization is probed at a few frequencies, and the empirical distribution
of ``p_f`` is compared with the normal distribution of Corollary 1 whose mean and
covariance come from the ground-truth flux.

Splitting.  Every parent timestamp gets a colour drawn uniformly from M = λ̄W/n colours.
By the colouring theorem each colour class is an *independent* Poisson process with flux
φ/M — n timestamps on average, exactly the model of Proposition 3 — which the seed's
"thinning into separate realizations" approximates.  The first R classes are used.

Truth (no dead time, as in G.4).  With ``Φ̂(ν) = (1/W)∫_0^W φ(t) e^{−2πiνt} dt`` (analytic
through the window kernel, :mod:`probing.kernel`), a class has

    E p_f = Φ̂(f)/M,   Var Re p_f = (Φ̂(0) + Re Φ̂(2f))/(2WM),
    Var Im p_f = (Φ̂(0) − Re Φ̂(2f))/(2WM),   Cov(Re, Im) = Im Φ̂(2f)/(2WM)

(Prop. 4 with ``cos² = (1 + cos 2x)/2``, ``cos·sin = sin 2x/2``).  One probed frequency is
half a tone's, so that its 2f term makes the real and imaginary variances differ.

Statistics: Kolmogorov–Smirnov distances (and p-values) of the real and imaginary parts
against their normal marginals, and of the squared Mahalanobis radius against χ²₂ for the
joint distribution.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy import stats

from fluxprobe.probing.kernel import window_kernel
from fluxprobe.probing.phase import cycles_words, phase_words, word_to_radians
from fluxprobe.probing.simulate import Scene, scene_from_dict, simulate

from .common import ExperimentResult

__all__ = ["Config", "run", "flux_coefficient"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Config:
    """Parameters of the normality experiment (units in the names)."""

    parent_photons: float = 3.5e6
    n_values: tuple[int, ...] = (2, 5, 10, 50)
    max_realizations: int = 20_000
    exposure_s: float = 0.01
    tones: tuple[tuple[float, float, float], ...] = ((3000.0, 0.6, 0.4), (11_100.0, 0.3, -1.0))
    probe_hz: tuple[float, ...] = (3000.0, 1500.0, 7300.0)
    resolution_s: float = 4e-12
    seed: int = 29
    mode: str = "custom"

    @classmethod
    def full(cls) -> Config:
        """G.4's 3.5 M parent timestamps; up to 20 000 realizations per n."""
        return cls(mode="full")

    @classmethod
    def medium(cls) -> Config:
        return cls(parent_photons=1e6, max_realizations=10_000, mode="medium")

    @classmethod
    def quick(cls) -> Config:
        """Test-suite size: 350 k parent timestamps, up to 7000 realizations."""
        return cls(parent_photons=3.5e5, max_realizations=7000, mode="quick")

    @property
    def dc_cps(self) -> float:
        return self.parent_photons / self.exposure_s


def flux_coefficient(cfg: Config, nu: npt.ArrayLike) -> np.ndarray:
    """``Φ̂(ν) = (1/W)∫_0^W φ e^{−2πiνt} dt`` of the configured flux (photons/s)."""
    nu = np.asarray(nu, dtype=np.float64)
    w = cfg.exposure_s
    dc = cfg.dc_cps
    out = dc * window_kernel(nu * w)
    for g, rel, th in cfg.tones:
        a = rel * dc
        out = out + 0.5 * a * (
            np.exp(1j * th) * window_kernel((nu - g) * w)
            + np.exp(-1j * th) * window_kernel((nu + g) * w)
        )
    return out


def _scene(cfg: Config) -> Scene:
    dc = cfg.dc_cps
    return scene_from_dict(
        {
            "exposure_s": cfg.exposure_s,
            "resolution_s": cfg.resolution_s,
            "seed": cfg.seed,
            "sources": [
                {
                    "type": "sinusoids",
                    "dc_cps": dc,
                    "tones": [
                        {"frequency_hz": g, "amplitude_cps": rel * dc, "phase_rad": th}
                        for g, rel, th in cfg.tones
                    ],
                }
            ],
        }
    )


def run(cfg: Config | None = None) -> ExperimentResult:
    """Run the experiment; see the module docstring.

    Returns
    -------
    ExperimentResult
        ``table``: one row per (n, frequency) with the predicted mean and covariance, the
        empirical ones, and KS distances/p-values (real, imaginary, joint radius);
        ``summary``: per n the largest KS distance and smallest p-value; ``arrays``: the
        samples ``p_{n}`` (complex128[R, F]) with ``mu_{n}`` and ``cov_{n}`` for plots.
    """
    cfg = cfg or Config.quick()
    t0 = time.perf_counter()
    s = simulate(_scene(cfg))
    w = s.exposure_s
    rng = np.random.default_rng(cfg.seed + 1)
    f = np.asarray(cfg.probe_hz, dtype=np.float64)
    hi, lo = cycles_words(f, s.resolution)
    # e^{−2πifτ} for every parent timestamp, exact phases (F × N)
    ang = word_to_radians(phase_words(s.ticks[None, :], hi[:, None], lo[:, None]))
    cos_t, sin_t = np.cos(ang), np.sin(ang)
    mean0 = flux_coefficient(cfg, 0.0).real * w  # expected parent count
    rows, arrays = [], {}
    summary: dict[str, Any] = {"per_n": []}
    phi_f = flux_coefficient(cfg, f)
    phi_0 = float(flux_coefficient(cfg, 0.0).real)
    phi_2f = flux_coefficient(cfg, 2 * f)
    for n in cfg.n_values:
        m_col = max(1, int(round(mean0 / n)))
        r = min(m_col, cfg.max_realizations)
        lab = rng.integers(0, m_col, s.n)
        keep = lab < r
        lab = lab[keep]
        p = np.empty((r, f.size), dtype=np.complex128)
        for j in range(f.size):
            re = np.bincount(lab, weights=cos_t[j, keep], minlength=r)
            im = -np.bincount(lab, weights=sin_t[j, keep], minlength=r)
            p[:, j] = (re + 1j * im) / w
        counts = np.bincount(lab, minlength=r)
        mu = phi_f / m_col
        var_re = (phi_0 + phi_2f.real) / (2 * w * m_col)
        var_im = (phi_0 - phi_2f.real) / (2 * w * m_col)
        cov_ri = phi_2f.imag / (2 * w * m_col)
        arrays[f"p_{n}"] = p
        arrays[f"mu_{n}"] = mu
        arrays[f"cov_{n}"] = np.stack([var_re, cov_ri, var_im], axis=1)
        ks_all, pv_all = [], []
        for j in range(f.size):
            x, y = p[:, j].real, p[:, j].imag
            ks_re = stats.kstest(x, stats.norm(mu[j].real, math.sqrt(var_re[j])).cdf)
            ks_im = stats.kstest(y, stats.norm(mu[j].imag, math.sqrt(var_im[j])).cdf)
            c = np.array([[var_re[j], cov_ri[j]], [cov_ri[j], var_im[j]]])
            dx = np.stack([x - mu[j].real, y - mu[j].imag], axis=1)
            d2 = np.einsum("ij,jk,ik->i", dx, np.linalg.inv(c), dx)
            ks_r = stats.kstest(d2, stats.chi2(2).cdf)
            rows.append(
                {
                    "n_mean": n,
                    "n_realizations": r,
                    "n_observed_mean": float(counts.mean()),
                    "frequency_hz": float(f[j]),
                    "mean_re": float(mu[j].real),
                    "mean_im": float(mu[j].imag),
                    "sample_mean_re": float(x.mean()),
                    "sample_mean_im": float(y.mean()),
                    "var_re": float(var_re[j]),
                    "var_im": float(var_im[j]),
                    "cov_re_im": float(cov_ri[j]),
                    "sample_var_re": float(x.var()),
                    "sample_var_im": float(y.var()),
                    "ks_re": float(ks_re.statistic),
                    "p_re": float(ks_re.pvalue),
                    "ks_im": float(ks_im.statistic),
                    "p_im": float(ks_im.pvalue),
                    "ks_joint": float(ks_r.statistic),
                    "p_joint": float(ks_r.pvalue),
                }
            )
            ks_all += [ks_re.statistic, ks_im.statistic, ks_r.statistic]
            pv_all += [ks_re.pvalue, ks_im.pvalue, ks_r.pvalue]
        summary["per_n"].append(
            {
                "n_mean": n,
                "n_realizations": r,
                "max_ks": float(max(ks_all)),
                "min_p": float(min(pv_all)),
            }
        )
        log.info("normality: n=%d, R=%d, max KS %.4f, min p %.3g", n, r, max(ks_all), min(pv_all))
    summary["parent_timestamps"] = s.n
    return ExperimentResult(
        "normality", cfg.mode, asdict(cfg), rows, summary, arrays, time.perf_counter() - t0
    )
