"""Pooled shared-set discovery (:mod:`probing.imaging.discover`, issue 23 item 2).

Truth is the simulator's: the fan lab's blade rate (``FanLab.blade_hz`` = 2 × 54 Hz) and
laser repetition rate (``FanLab.laser_hz``), and the repetition rates written into the
scene dictionaries below.  Fixed seeds; each bound is stated with the value measured at
these seeds and its margin.  The statistical checks of the null (Poisson streams without a
line) state their false-failure rate.
"""

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from fluxprobe.probing.imaging.discover import (
    DiscoveryPlan,
    discover_set,
    gamma_isf,
    is_harmonic,
    pooled_spectrum,
)

sys.path.insert(0, str(Path(__file__).parent))
from imaging_sim import fan_scan  # noqa: E402

Q = 4e-12


def _check_fan(fs, lab, w):
    """Exactly the laser and the blade rate, each within its stated fraction of 1/W."""
    assert fs.fundamentals.size == 2, fs.provenance["discovery"]["fundamentals"]
    laser, blades = sorted(fs.fundamentals.tolist(), reverse=True)
    # the blade rate from the pooled comb (least squares over its harmonics): within 0.05/W
    assert abs(blades - lab.blade_hz) < 0.05 / w
    # the laser, refined on the full dwell: its 750th harmonic (15 GHz) within 0.1/W
    assert abs(laser - lab.laser_hz) * 750 < 0.1 / w
    # no fundamental is a harmonic of another (the lattice has them both as k = 1)
    assert not is_harmonic(laser, w, [(blades, 0.05 / w)])
    return laser, blades


@pytest.mark.parametrize("seed", [0, 1])
def test_short_dwell_4x3_finds_blades_and_laser_and_no_harmonic(seed):
    # the case of issue 23: 4×3 pixels at 50 ms, fmax 1 GHz (the brightest pixels are
    # laser-lit; the blade comb is found from the pixels pooled).  Measured (seed 0):
    # blades 108.27 Hz (0.27 Hz = 0.014/W off), laser 20 MHz + 8e-4 Hz.
    scan = fan_scan(nx=4, ny=3, dwell_s=0.05, seed=seed)
    fs = discover_set(
        scan.ticks, resolution_s=scan.q, dwell_ticks=scan.dwell_ticks,
        plan=DiscoveryPlan(fmax_hz=1e9, harmonic_max_hz=(15e9, 1e5)),
    )  # fmt: skip
    laser, blades = _check_fan(fs, scan.lab, scan.dwell_s)
    rec = fs.provenance["discovery"]
    assert [f["pass"] for f in rec["fundamentals"]] == ["slow", "coarse"]
    assert rec["slow"]["n_pixels"] == 12
    # the lattice: laser harmonics to 15 GHz (≈750), blade harmonics to 100 kHz (≈925)
    assert fs.provenance["expansion"]["harmonics"] == [int(15e9 // laser), int(1e5 // blades)]


def test_long_dwell_6x4_finds_blades_and_laser():
    # 0.1 s per pixel (the seed's dwell), 6×4 pixels; measured: blades 0.02/W off
    scan = fan_scan(nx=6, ny=4, dwell_s=0.1, seed=3)
    fs = discover_set(
        scan.ticks, resolution_s=scan.q, dwell_ticks=scan.dwell_ticks,
        plan=DiscoveryPlan(fmax_hz=2e9, harmonic_max_hz=(15e9, 1e5), coarse_bins=1 << 21),
    )  # fmt: skip
    _check_fan(fs, scan.lab, scan.dwell_s)


def _two_laser_scan(n_pix: int, dwell_s: float, seed: int, blade_cps: float):
    """Pixels lit by two asynchronous lasers (20 MHz and 31.25 MHz) and ambient light
    chopped at 108 Hz (a blade shadow, duty 1/3), each pixel with its own phases."""
    from fluxprobe.probing.simulate import scene_from_dict, simulate

    rng = np.random.default_rng(seed)
    out = []
    for p in range(n_pix):
        src = [
            {"type": "pulse_train", "repetition_hz": 20e6, "fwhm_s": 100e-12,
             "mean_cps": float(rng.uniform(5e3, 2e4)), "delay_s": float(rng.uniform(0, 5e-8))},
            {"type": "pulse_train", "repetition_hz": 31.25e6, "fwhm_s": 150e-12,
             "mean_cps": float(rng.uniform(5e3, 2e4)), "delay_s": float(rng.uniform(0, 3e-8))},
        ]  # fmt: skip
        if blade_cps:
            src.append(
                {"type": "gated", "frequency_hz": 108.0, "duty": 1 / 3, "edge_s": 2e-5,
                 "phase_rad": float(rng.uniform(0, 2 * np.pi)),
                 "source": {"type": "dc", "rate_cps": blade_cps}}
            )  # fmt: skip
        sc = scene_from_dict(
            {"exposure_s": dwell_s, "resolution_s": Q, "seed": seed * 1000 + p, "sources": src}
        )
        out.append(simulate(sc).ticks)
    return out, math.ceil(dwell_s / Q - 1e-9)


def test_two_lasers_and_a_dim_chopper_found_from_the_pooled_pixels():
    # 48 pixels at 50 ms, ~1.8k photons each, ~330 of them chopped: one pixel's spectrum
    # shows the first blade harmonic only (expected normalised power ≈ 28, 4.7 at k = 2,
    # 1.2 at k = 4: no comb), the 48 pooled show k = 1, 2, 4 (≥ 3 of the first 6).
    # Measured: both lasers' 15 GHz harmonics 0.08/W and 0.15/W off (bound 0.25/W).
    ticks, d = _two_laser_scan(48, 0.05, seed=7, blade_cps=2e4)
    fs = discover_set(
        ticks, resolution_s=Q, dwell_ticks=d,
        plan=DiscoveryPlan(fmax_hz=5e8, harmonic_max_hz=(15e9, 1e5), coarse_bins=1 << 21),
    )  # fmt: skip
    w = d * Q
    f = sorted(fs.fundamentals.tolist())
    assert len(f) == 3, fs.provenance["discovery"]
    assert abs(f[0] - 108.0) < 0.05 / w
    assert abs(f[1] - 20e6) * 750 < 0.25 / w and abs(f[2] - 31.25e6) * 480 < 0.25 / w
    # the brightest pixel alone finds the lasers but not the chopper's comb
    one = max(range(48), key=lambda i: ticks[i].size)
    plan = DiscoveryPlan(fmax_hz=5e8, coarse_bins=1 << 21, refine_k_max=0)
    alone = discover_set([ticks[one]], resolution_s=Q, dwell_ticks=d, plan=plan)
    assert sorted(alone.fundamentals.tolist())[0] > 1e6


def test_harmonic_rule():
    w = 0.05  # a 50 ms window: resolution 20 Hz
    laser = [(20e6, 1e-3)]
    # the laser's second harmonic 27 Hz off (the report), on the 4 ms coarse
    # window (tolerance 1/W_c = 238 Hz): a harmonic, not a new fundamental
    assert is_harmonic(40e6 + 27.0, 0.0042, laser)
    # on the full window a line 27 Hz off 2F is beyond 1/W + 4·2·σ = 20.008 Hz
    assert not is_harmonic(40e6 + 27.0, w, laser)
    assert is_harmonic(40e6 + 19.0, w, laser)
    # a side line of the laser and the blades is no new fundamental either
    both = [(20e6, 1e-3), (108.0, 0.01)]
    assert is_harmonic(20e6 + 2 * 108.0, w, both, cross_orders=2)
    assert not is_harmonic(20e6 + 2 * 108.0, w, both, cross_orders=0)
    # a 20 MHz laser is no harmonic of a 108 Hz fan: k = 185 185 is not determinate at
    # σ = 0.01 Hz (4kσ = 7.4 kHz > F/4), though 20e6 − 185 185·108 = 20 Hz ≤ tolerance
    assert not is_harmonic(20e6, w, [(108.0, 0.01)])
    # a fan harmonic is: k = 7, 4kσ = 0.28 Hz
    assert is_harmonic(7 * 108.0 + 5.0, w, [(108.0, 0.01)])


def test_pooled_null_is_gamma():
    # 32 Poisson streams without a line (2000 photons, 50 ms): each bin of the pooled power
    # is ~Gamma(32, 1).  The mean over 2000 bins (≈1000 independent) is 32 ± 0.18 (1σ);
    # bound 5σ (false failure < 1e-6).  The α = 1e-3 threshold over the band: at most
    # 1 exceedance (P(≥2) < 1e-6 for a Poisson count of mean ≤ 1e-3).
    rng = np.random.default_rng(11)
    d = int(0.05 / Q)
    ticks = [np.sort(rng.integers(0, d, rng.poisson(2000))) for _ in range(32)]
    sp = pooled_spectrum(ticks, dwell_ticks=d, resolution_s=Q, f_lo_hz=100, f_hi_hz=20e3)
    assert sp.n_pixels == 32
    assert abs(sp.power.mean() - 32) < 5 * math.sqrt(32 / (sp.power.size / 2))
    thr = gamma_isf(1e-3 / (sp.power.size / 2), 32)
    assert np.count_nonzero(sp.power > thr) <= 1


def test_gamma_isf_against_scipy():
    from scipy.stats import gamma

    for p, n in [(1e-3, 1), (1e-9, 12), (1e-10, 4096), (0.5, 3)]:
        assert math.isclose(gamma_isf(p, n), gamma.isf(p, n), rel_tol=1e-7)
