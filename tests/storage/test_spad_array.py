"""A simulated SPAD array (seed E.5): one clock, dead time per pixel, compensated image.

Ground truth is the lab scene's analytic incident flux at each pixel's viewing direction
(``PassiveFanLab.mean_flux_cps``, × QE, + dark counts), never the code under test.  The
statistics: a bright pixel records ~65k photons in 20 ms, so the compensated dc has a
relative standard error of ~0.5 %; the 5 % bound is ~10σ (false-failure rate far below
1e-9 per pixel; the seed is fixed anyway).
"""

from __future__ import annotations

import numpy as np
import pytest

from fluxprobe.probing.simulate.lab import PassiveFanLab
from fluxprobe.storage import open_scan, scan_order
from fluxprobe.storage.array import array_view, is_array, simulate_array
from fluxprobe.storage.image import open_image
from fluxprobe.storage.imaging import ImagePlan, image_scan, render_frames

NX, NY, EXPOSURE, DEAD = 8, 6, 0.02, 50e-9
HARMONICS_HZ = 1e4  # the blade gate's lines (100 Hz harmonics) used in the flux model


@pytest.fixture(scope="module")
def array(tmp_path_factory):
    d = tmp_path_factory.mktemp("spad")
    store = simulate_array(d / "array.zarr", nx=NX, ny=NY, exposure_s=EXPOSURE, dead_time_s=DEAD)
    lab = PassiveFanLab(seed=0)
    det = lab.detector
    truth = np.array(
        [
            lab.mean_flux_cps(*p) * det.quantum_efficiency + det.dark_count_cps
            for p in array_view(lab, NX, NY)
        ]
    )
    ix, iy = scan_order(NX, NY, "raster")
    img = np.empty((NY, NX))
    img[iy, ix] = truth
    kw = {"fundamentals": [lab.blade_hz], "harmonic_max_hz": [HARMONICS_HZ]}
    raw = image_scan(store, d / "raw.zarr", ImagePlan(**kw))
    comp = image_scan(store, d / "comp.zarr", ImagePlan(dead_time_s=DEAD, **kw))
    return {"dir": d, "store": store, "truth": img, "raw": raw, "comp": comp}


def test_array_store_is_a_scan_on_one_clock(array):
    scan = open_scan(array["store"])
    assert is_array(scan.attrs)
    assert scan.attrs["array"] == {"clock": "common", "dead_time_s": DEAD}
    assert scan.attrs["dead_time_s"] == DEAD
    assert scan.pixels_done == NX * NY and scan.attrs["complete"]
    # non-paralyzable dead time per pixel: no two recorded photons closer than d, less the
    # detector's timing jitter (70 ps FWHM: 1 ns is > 30σ)
    q = float(scan.resolution)
    for i in range(scan.n_pixels):
        t = scan.pixel_ticks(i)
        assert t.size > 1000
        assert np.diff(t).min() * q >= DEAD - 1e-9


def test_alignment_is_the_common_clock(array):
    for key in ("raw", "comp"):
        assert array[key]["alignment"]["method"] == "common-clock"
    im = open_image(array["dir"] / "comp.zarr")
    assert np.all(im.origins == 0)


def test_dead_time_compensated_dc_within_5_percent(array):
    truth = array["truth"]
    bright = truth > 1e6
    assert bright.sum() >= 15
    comp = open_image(array["dir"] / "comp.zarr").dc
    raw = open_image(array["dir"] / "raw.zarr").dc
    rel = comp[bright] / truth[bright]
    assert np.all(np.abs(rel - 1) < 0.05), rel
    # without compensation a pixel loses ~λd/(1+λd) (17 % on the panels, 7 % on the hub):
    # require at least half of that loss, and 5 % where it exceeds 10 %
    loss = truth[bright] * DEAD / (1 + truth[bright] * DEAD)
    assert np.all(raw[bright] / truth[bright] < 1 - loss / 2)
    assert np.all(raw[bright][loss > 0.1] / truth[bright][loss > 0.1] < 0.95)
    assert array["comp"]["alignment"]["method"] == "common-clock"


def test_render_50kfps_and_5Mfps(array):
    path = array["dir"] / "comp.zarr"
    dc = open_image(path).dc
    # 50 kfps over the whole exposure: 1000 frames, two blade periods, so their mean is the
    # dc exactly (every line of the model integrates to zero over whole periods)
    f50k, t50k = render_frames(path, fps=50e3, n_frames=1000)
    assert f50k.shape == (1000, NY, NX) and np.all(np.isfinite(f50k))
    assert np.allclose(t50k[:2], [0.0, 2e-5])
    np.testing.assert_allclose(f50k.mean(axis=0), dc, rtol=1e-9)
    # 5 Mfps over the first 100 µs: 500 frames whose mean is the mean of the first five
    # 50 kfps frames (the same interval: exact integrals, up to float rounding)
    f5m, _ = render_frames(path, fps=5e6, n_frames=500)
    assert f5m.shape == (500, NY, NX) and np.all(np.isfinite(f5m))
    np.testing.assert_allclose(f5m.mean(axis=0), f50k[:5].mean(axis=0), rtol=1e-9)


def test_cli_simulate_array(tmp_path, capsys):
    from fluxprobe.cli.main import main

    out = tmp_path / "a.zarr"
    args = ["simulate-array", "-o", str(out), "--nx", "3", "--ny", "2", "--exposure", "1e-3"]
    assert main(args) == 0
    scan = open_scan(out)
    assert (scan.nx, scan.ny) == (3, 2) and is_array(scan.attrs)
    assert scan.attrs["array"]["dead_time_s"] == DEAD
    capsys.readouterr()
    # bad input: one clear line and a non-zero exit, no traceback
    assert main(args) != 0  # the store exists
    assert main([*args[:2], str(tmp_path / "b.zarr"), "--dead-time", "-1"]) != 0
    assert main([*args[:2], str(tmp_path / "c.zarr"), "--nx", "0"]) != 0
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert "already exists" in err and "dead_time_s" in err and "--nx" in err
