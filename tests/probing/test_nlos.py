"""Passive NLOS video (issue 12 item 6, seed E.4/G.3): rate, frame start and frames of a
raster projector from one stream, against the simulated projector's true frames.

Ground truth: the scene's video and its timing (slot, retrace) — the simulator's, never the
code under test's. Statistical parts use fixed seeds; their margins are wide (the PSNR gaps
measured are > 2 dB where ≥ 0.5 dB is asserted), so a false failure would need a stream far
outside its distribution.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest

from fluxprobe.errors import InputError
from fluxprobe.probing import nlos
from fluxprobe.probing.flux import FluxFunction
from fluxprobe.probing.plan import BandSpec
from fluxprobe.probing.scan import fluxrec
from fluxprobe.probing.simulate import scene_from_dict, simulate
from fluxprobe.research.baselines import oracle_flux
from fluxprobe.research.experiments.nlos import video_frames
from fluxprobe.research.metrics import psnr
from tests.probing.shown_flux_checks import sampled

W, H, F, RB = 32, 24, 8, 6  # visible 32×24, 6 retrace rows, an 8-frame loop
SLOT = 36.17e-9
T = (H + RB) * W * SLOT  # frame period: 26 µs (38.4 kHz refresh, scaled like the seed's slot)


def _random_flux(k=300, fmax=5e7, seed=1):
    rng = np.random.default_rng(seed)
    return FluxFunction(
        100.0, rng.uniform(0, fmax, k), rng.uniform(0, 10, k), rng.uniform(-3, 3, k)
    )


@pytest.mark.parametrize(
    "start,step,n",
    [("0.0123", "3.617e-8", 3000), ("0.5", "1e-3", 200), ("3600.000000000004", "4e-12", 3000)],
)
def test_grid_means_equal_exact_frame_means(start, step, n):
    phi = _random_flux()
    got = phi.grid_means(start, step, n)
    offs = np.arange(n) * float(Fraction(step))
    want = phi.frame_means(offs, offs + float(Fraction(step)), origin=start)
    assert np.max(np.abs(got - want)) < 1e-11 * phi.amplitudes.sum()


@pytest.mark.parametrize(
    "start,step,n",
    [("0.0123", "3.617e-8", 3000), ("0.5", "1e-3", 200), ("3600.000000000004", "4e-12", 3000)],
)
def test_grid_values_equal_the_direct_sum(start, step, n):
    # FluxFunction.evaluate is the O(K·n) direct sum, its phases at the origin reduced
    # exactly; its own rounding, ulp(2π·f·t) per term, grows with the offset t
    phi = _random_flux().smooth(2e7)
    offs = np.arange(n) * float(Fraction(step))
    direct = 4 * np.finfo(float).eps * 2 * np.pi * offs[-1] * np.sum(phi.amplitudes * 5e7)
    for sharp in (False, True):
        got = phi.grid_values(start, step, n, sharp=sharp)
        want = phi.evaluate(offs, origin=start, sharp=sharp)
        assert np.max(np.abs(got - want)) < 1e-11 * np.abs(phi.amplitudes).sum() + direct


def test_fold_is_the_mean_over_periods():
    phi = _random_flux(k=50, fmax=2e5)
    period, k = 1.3e-4, 7
    fo = nlos.fold(phi, period, k, start_s=0.01)
    t = np.linspace(0, period, 40)
    brute = np.mean([phi.evaluate(t + 0.01 + i * period) for i in range(k)], axis=0)
    assert np.max(np.abs(fo.evaluate(t) - brute)) < 1e-9 * phi.amplitudes.sum()


def test_refresh_rate_from_harmonics_and_clutter():
    rate = 58.70893
    rng = np.random.default_rng(3)
    k = np.arange(1, 400)
    f = np.concatenate([k * rate + rng.normal(0, 0.05, k.size), rng.uniform(0, 3e4, 200)])
    a = np.concatenate([1e3 / k**0.5, rng.uniform(0, 30, 200)])
    phi = FluxFunction(5e3, f, a, np.zeros(f.size))
    est = nlos.estimate_refresh_rate(phi, 60.0, tol_hz=0.5)
    assert abs(est["rate_hz"] - rate) < 5 * est["sigma_hz"] + 1e-4
    assert est["n_harmonics"] >= 300
    with pytest.raises(InputError, match="search range"):
        nlos.estimate_refresh_rate(phi.lowpass(50.0), 60.0, tol_hz=0.5)


def test_raster_is_checked():
    assert nlos.parse_raster("1280x920", "1280x720") == nlos.Raster(1280, 920, 1280, 720)
    with pytest.raises(InputError, match="WIDTHxHEIGHT"):
        nlos.parse_raster("1280-920")
    with pytest.raises(InputError, match="does not fit"):
        nlos.parse_raster("1280x720", "1280x920")


def _projector_stream(mean_cps, seed, exposure_s=0.012):
    frames, scene = _projector_scene(mean_cps, seed, exposure_s)
    return frames, simulate(scene)


def _projector_scene(mean_cps, seed, exposure_s=0.012):
    frames = video_frames(W, H, F)
    scene = scene_from_dict(
        {
            "exposure_s": exposure_s,
            "resolution_s": 4e-12,
            "seed": seed,
            "sources": [
                {
                    "type": "projector",
                    "mean_cps": mean_cps,
                    "slot_s": SLOT,
                    "frame_retrace_s": RB * W * SLOT,
                    "frames": frames.tolist(),
                }
            ],
            "detector": {"dead_time_s": 250e-9},
        }
    )
    return frames, scene


def _oracle_frequencies(frames, fraction=0.02):
    """The strongest lines of the true (looped, retrace included) video: k/(F·T)."""
    full = np.zeros((F, H + RB, W))
    full[:, :H] = frames
    spec = np.abs(np.fft.rfft(full.ravel()))
    spec[0] = 0
    top = np.argsort(spec)[::-1][: int(fraction * full.size)]
    return np.sort(top) / (F * T)


def test_nlos_video_against_the_true_frames():
    """PSNR per photon level, probing vs oracle vs timestamp binning (printed; -s shows it)."""
    ras = nlos.Raster(W, H + RB, W, H)
    rows = []
    for level, cps in enumerate((0.8e6, 1.6e6)):
        frames, s = _projector_stream(cps, seed=11 + level)
        res = fluxrec(s, [BandSpec(0.0, 5e6, 1.0 / s.exposure_s)], alpha=0.003)
        v = nlos.reconstruct_video(
            res.flux_function(), ras, exposure_s=s.exposure_s, nominal_hz=1.03 / T, n_frames=12
        )
        # the rate: far inside the 1/W resolution of any single line (1/W·T = 2e-6)
        assert abs(v.rate_hz * T - 1) < 2e-6, v.info
        # the frame start (the projector starts frame 0 at t = 0): within 3 % of a frame
        off = (v.start_s / T + 0.5) % 1 - 0.5
        assert abs(off) < 0.03, v.info
        n = v.frames.shape[0]
        truth = frames[np.rint((v.start_s + np.arange(n) / v.rate_hz) / T).astype(int) % F]
        probing = np.clip(v.frames, 0, None)
        binning = nlos.bin_video(s, v.rate_hz, v.start_s, ras, n)
        oracle = nlos.sample_frames(oracle_flux(s, _oracle_frequencies(frames)), 1 / T, 0.0, ras, n)
        truth0 = frames[np.arange(n) % F]
        row = {
            "photons": s.n,
            "psnr_probing": psnr(probing, truth),
            "psnr_oracle": psnr(np.clip(oracle, 0, None), truth0),
            "psnr_binning": psnr(binning, truth),
        }
        rows.append(row)
        assert row["psnr_probing"] > row["psnr_binning"] + 0.5, row
        assert row["psnr_oracle"] > row["psnr_binning"] + 0.5, row
        odd = nlos.reconstruct_video(
            res.flux_function(),
            ras,
            exposure_s=s.exposure_s,
            rate_hz=v.rate_hz,
            n_frames=2,
            odd_rows=True,
        )
        assert odd.frames.shape == (2, H // 2, W)
    print("\nNLOS PSNR (dB) per photon level:")
    for r in rows:
        print(
            f"  {r['photons']:>7d} photons: probing {r['psnr_probing']:.2f}, "
            f"oracle {r['psnr_oracle']:.2f}, binning {r['psnr_binning']:.2f}"
        )


@pytest.mark.parametrize("level", [0, 1])
def test_nlos_shown_flux_is_physically_possible(level):
    # the projector's light is 0 between frames (retrace, 20 % of each frame) and on dark
    # pixels; the 0–5 MHz band over 12 ms (60 000 terms, not held whole) has a scattered
    # continuum and 155/178 lone lines (about 2/3 CFAR false alarms), which as fitted
    # went to −1.65/−1.42·dc there (−32/−41 pointwise sd); shown times the combs (their
    # envelope ≥ 0), +0.004/+0.006·dc (measured; seeds 11, 12)
    cps = (0.8e6, 1.6e6)[level]
    _frames, scene = _projector_scene(cps, seed=11 + level)
    s = simulate(scene)
    res = fluxrec(s, [BandSpec(0.0, 5e6, 1.0 / s.exposure_s)], alpha=0.003)
    ff = res.flux_function()
    t, y = sampled(ff, s.exposure_s, 20_001)
    sd = ff.noise_sd(t, values=y)
    truth = scene.detected_flux(t)  # the simulator's analytic flux
    peak = float(truth.max())
    assert np.all(y >= -(0.02 * peak + 4 * sd)), y.min() / ff.dc
    assert np.all(y >= -sd), float((y / sd).min())  # within its noise
    # the mean over the window is kept (sampled at 40 ns, finer than the band's 5 MHz):
    # the product's cross terms lie more than 1/W off 0
    step = Fraction(repr(s.exposure_s)) / 300_000
    fine = ff.grid_values(step / 2, step, 300_000).mean()
    assert abs(fine / ff.dc - 1) < 0.01, fine / ff.dc
    assert sampled(ff, s.exposure_s, 20_001, sharp=True)[1].min() < -1.0 * ff.dc  # repaired
    low = [g for g in res.display().groups if g["kind"] == "low_band"]
    assert low and low[0]["lines"] == "times the combs"


def _cli(*args, cwd):
    import subprocess
    import sys

    return subprocess.run(
        [sys.executable, "-m", "fluxprobe.cli", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=300,
    )


def test_nlos_command_writes_the_video(tmp_path):
    """``fluxprobe simulate`` a projector scene, then ``fluxprobe nlos`` on the stream: the
    refresh rate is the scene's, the files are there, bad input is one line."""
    import json

    cols, rows, vis_rows, slot = 24, 22, 18, 36.17e-9
    period = rows * cols * slot
    scene = {
        "exposure_s": 0.01,
        "resolution_s": 4e-12,
        "seed": 5,
        "sources": [
            {
                "type": "projector",
                "mean_cps": 1e6,
                "slot_s": slot,
                "frame_retrace_s": (rows - vis_rows) * cols * slot,
                "pattern": {
                    "kind": "moving_disc",
                    "width": cols,
                    "height": vis_rows,
                    "n_frames": 6,
                    "radius_px": 5,
                },
            }
        ],
        "detector": {"dead_time_s": 250e-9},
    }
    (tmp_path / "proj.json").write_text(json.dumps(scene))
    assert _cli("simulate", "proj.json", "-o", "proj.npy", cwd=tmp_path).returncode == 0
    p = _cli(
        "nlos",
        "proj.npy",
        "--nominal-rate",
        1.02 / period,
        "--raster",
        f"{cols}x{rows}",
        "--visible",
        f"{cols}x{vis_rows}",
        "--fmax",
        4e6,
        "--frames",
        6,
        "-o",
        "video.gif",
        cwd=tmp_path,
    )
    assert p.returncode == 0, p.stderr
    info = json.loads((tmp_path / "video.json").read_text())
    assert abs(info["rate_hz"] * period - 1) < 5e-6, info
    frames = np.load(tmp_path / "video.npy")
    assert frames.shape == (6, vis_rows, cols) and np.all(np.isfinite(frames))
    assert (tmp_path / "video.gif").stat().st_size > 0
    bad = _cli("nlos", "proj.npy", "--raster", "24-22", "-o", "v.npy", cwd=tmp_path)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1, bad.stderr
    assert "WIDTHxHEIGHT" in bad.stderr and "Traceback" not in bad.stderr
