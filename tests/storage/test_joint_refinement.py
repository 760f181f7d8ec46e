"""Fundamentals refined jointly over several bright pixels (issue 12), against the simulator.

The 8×6 fan scan at 50 ms per pixel (seed 0; truth: blades at exactly 108 Hz).  Its brightest
pixel sees the blade comb to ~30 harmonics only: discovery there gives 107.43 Hz.  The bound
the issue asks for, 0.1/(W·926) = 2.2 mHz, is out of statistical reach for this scan: the
Cramér–Rao bound of the blade rate from the simulator's own lines at the ~10 pixels that see
the fan, all 926 harmonics to 100 kHz included, is σ ≈ 8.5 mHz (``_crb``:
``var F ≥ 6 / (4π² W² Σ_pixels Σ_k k² ρ_k)``, ``ρ_k = a_k² W / (4 dc)`` the expected excess
normalised power of harmonic k; it falls as 1/√(pixels·W³)).  So the test checks the
refined rate within 3σ of that bound for the pixels and harmonics used (a ~0.3 % false
failure of a Gaussian estimator at its bound; measured: 1.9 mHz, 0.09σ of σ = 20 mHz at
32 harmonics, 10 pixels), a ≥ 10× gain over the single pixel, and that the 1 kfps frames do not get
worse against the analytic flux.
"""

import sys
from pathlib import Path

import numpy as np
import pytest

from fluxprobe.storage.image import open_image
from fluxprobe.storage.imaging import ImagePlan, image_scan, render_image

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "probing"))
from imaging_sim import fan_scan, write_scan  # noqa: E402

BLADES = 108.0
KW = {
    "bands": None,
    "harmonic_max_hz": [1e9, 1e5],
    "cross_orders": 0,
    "alignment": "none",
}


@pytest.fixture(scope="module")
def images(tmp_path_factory):
    from fluxprobe.probing.plan import parse_band

    d = tmp_path_factory.mktemp("joint")
    scan = fan_scan(nx=8, ny=6, dwell_s=0.05, seed=0)
    path = write_scan(d / "scan.zarr", scan)
    kw = dict(KW, bands=[parse_band("0:5000"), parse_band("0:2e8@0.002")])
    single = image_scan(path, d / "single.zarr", ImagePlan(refine_pixels=0, **kw))
    joint = image_scan(path, d / "joint.zarr", ImagePlan(refine_pixels=16, **kw))
    return scan, open_image(d / "single.zarr"), open_image(d / "joint.zarr"), single, joint


def _crb(scan, pixels, k_max: int) -> float:
    """Cramér–Rao bound (Hz, 1σ) of the blade rate from harmonics ≤ k_max at these pixels,
    from the simulator's analytic lines (see the module docstring)."""
    w = scan.dwell_s
    info = 0.0
    for p in pixels:
        g = scan.throughput(p)
        dc, lines = scan.scene(p).detected_lines(BLADES * k_max * 1.001)
        for f, a, _ in lines:
            k = round(f / BLADES)
            if 1 <= k <= k_max and abs(f - k * BLADES) < 1e-6:
                info += k * k * (a * g) ** 2 * w / (4 * dc * g)
    return float(np.sqrt(6 / (4 * np.pi**2 * w**2 * info)))


def _blade(fund) -> float:
    return min(fund)


def test_joint_refinement_is_recorded_in_the_store(images):
    scan, single, joint, _, summary = images
    rec = joint.attrs["plan"]["joint_refinement"]
    assert len(rec) == 2  # laser and blades
    bright = set(np.argsort(-np.array([t.size for t in scan.ticks]), kind="stable")[:16].tolist())
    for r, f_single, f_joint in zip(rec, single.fundamentals_hz, joint.fundamentals_hz):
        assert r["before_hz"] == f_single  # the single-pixel discovery
        assert r["after_hz"] == f_joint  # what the store's lattice uses
        assert r["pixels"] and set(r["pixels"]) <= bright
        assert len(r["excess_sigma"]) == len(r["pixels"]) and min(r["excess_sigma"]) >= 4
    assert summary["joint_refinement"] == rec
    assert "joint_refinement" not in single.attrs["plan"]
    # the lattice is the refined fundamentals' harmonics
    orders = np.asarray(joint.orders)
    assert np.allclose(joint.frequencies, orders @ np.asarray(joint.fundamentals_hz), rtol=1e-15)


def test_blade_rate_within_the_bound_and_far_better_than_one_pixel(images):
    scan, single, joint, _, _ = images
    rec = joint.attrs["plan"]["joint_refinement"]
    blades = next(r for r in rec if r["before_hz"] < 1e3)
    err_single = abs(_blade(single.fundamentals_hz) - BLADES)
    err_joint = abs(_blade(joint.fundamentals_hz) - BLADES)
    sigma = _crb(scan, blades["final_pixels"], blades["harmonics"])
    # all 926 harmonics at these pixels: the best this scan allows, above the 2.2 mHz
    assert _crb(scan, blades["pixels"], 926) > 0.1 / (scan.dwell_s * 926)
    assert err_joint < 3 * sigma, (err_joint, sigma)  # measured 1.9 mHz, σ = 20 mHz
    assert err_joint < err_single / 10, (err_joint, err_single)  # measured 565 mHz single
    assert blades["harmonics"] >= 32  # longer than the single pixel's significant comb


def test_1kfps_frames_do_not_get_worse(images):
    scan, single, joint, _, _ = images
    fan = [
        p
        for p in range(scan.n_pixels)
        if scan.ticks[p].size > 500
        and any(d.get("type") == "gated" for d in scan.lab.sources_at(*scan.positions[p]))
    ]
    assert len(fan) >= 8
    n = 50  # the whole 50 ms dwell, each pixel from its own start (no alignment)
    st = np.arange(n) / 1000
    truth = []
    for p in fan:
        ff, t0 = scan.low_flux(p, 0)
        truth.append(ff.frame_means(st, st + 1e-3, origin=t0))
    truth = np.array(truth).T
    rel = []
    for im in (single, joint):
        fr = render_image(im.path, fps=1000, n_frames=n)
        got = fr[:, scan.iy[fan], scan.ix[fan]]
        rel.append(float(np.sqrt(np.mean((got - truth) ** 2) / np.mean(truth**2))))
    assert rel[1] <= rel[0] * 1.02, rel  # measured 0.106 single, 0.0975 joint


def test_comb_significance_is_unbiased_under_dead_time():
    """Line-free streams at 2 Mcps behind 231 ns dead time: their floor is (1+λd)^-2 ≈ 0.47
    of N/W² below ~1/d, so an excess against N/W² reads ≈ −6σ at 128 harmonics; against the
    floor midway between the lines it is ~N(0, 1): 8 streams all within ±4σ (false failure
    ≈ 8·6e-5)."""
    from fluxprobe.probing.imaging.refine import _comb_power, comb_significance
    from fluxprobe.probing.stream import Stream

    q, w, d = 4e-12, 0.05, 231e-9
    rng = np.random.default_rng(7)
    streams = []
    for _ in range(8):
        t = np.cumsum(rng.exponential(1 / 2e6, 120_000))  # Poisson arrivals, then dead time
        keep, last = [], -1.0
        for x in t[t < w].tolist():
            if x >= last + d:
                keep.append(x)
                last = x
        streams.append(Stream((np.array(keep) / q).astype(np.int64), "4e-12", "0.05"))
    z = comb_significance(streams, BLADES, 128)
    assert np.abs(z).max() < 4, z
    ticks = [s.ticks for s in streams]
    naive = _comb_power(ticks, BLADES, 128, streams[0].resolution, w, "lattice").sum(1) - 128
    assert (naive / np.sqrt(128)).max() < -4  # the Poisson floor would hide a real comb
