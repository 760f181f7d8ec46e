"""Image stores from scan stores (storage.imaging): order, attributes, dead time, errors."""

import sys
from pathlib import Path

import numpy as np
import pytest

from fluxprobe.errors import InputError, StorageError
from fluxprobe.storage import open_scan
from fluxprobe.storage.image import ImageData, open_image, write_image
from fluxprobe.storage.imaging import ImagePlan, image_scan, render_image

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "probing"))
from imaging_sim import fan_scan, write_scan  # noqa: E402


@pytest.fixture(scope="module")
def scan_store(tmp_path_factory):
    d = tmp_path_factory.mktemp("imgstore")
    scan = fan_scan(nx=4, ny=3, dwell_s=0.02, seed=3, start_phase="aligned")
    return write_scan(d / "scan.zarr", scan, start_phase="aligned"), scan


def test_dead_time_compensated_dc(scan_store, tmp_path):
    path, scan = scan_store
    d = 231e-9
    freqs = 20e6 * np.arange(1, 9)
    summary = image_scan(path, tmp_path / "dt.zarr", ImagePlan(frequencies=freqs, dead_time_s=d))
    im = open_image(tmp_path / "dt.zarr")
    assert im.attrs["plan"]["dead_time"]["applied"] is True
    assert summary["alignment"]["method"] == "common-start"
    rd = open_scan(path)
    for i in range(rd.n_pixels):
        r = rd.counts[i] / rd.dwell_time_s
        if rd.counts[i] < 100:
            continue
        ix, iy = rd.pixel_xy(i)
        # a constant flux λ is recorded at r = λ/(1 + λd): λ = r/(1 − r·d)
        assert im.dc[iy, ix] == pytest.approx(r / (1 - r * d), rel=5e-3)


def test_probing_render_equals_the_stored_flux(scan_store, tmp_path):
    path, _ = scan_store
    image_scan(path, tmp_path / "i.zarr", ImagePlan(fundamentals=[20e6, 108.0], cross_orders=0))
    im = open_image(tmp_path / "i.zarr")
    fr = render_image(tmp_path / "i.zarr", fps=1, start_s=0, n_frames=1, method="sharp")
    # a 1 s frame averages every line of the set away (sinc(f·1 s) = 0, f integer Hz): the
    # series' constant is left
    assert np.allclose(fr[0], im.offset, rtol=1e-9)
    # over the dwell (common start: origin 0) the series holds exactly the photons counted,
    # though 108 Hz is 2.16 cycles of the 20 ms dwell (its lines leak into the dwell mean);
    # so does the shown flux (the lattice under Fejér's kernel, issue 24): its constant
    # takes back what the taper removes from the dwell mean
    w = im.dwell_time_s
    for method in ("sharp", "probing"):
        fr = render_image(
            tmp_path / "i.zarr", fps=f"{50 / w}", start_s=0, n_frames=50, method=method
        )
        assert np.allclose(fr.mean(axis=0), im.counts / w, rtol=1e-9), method
    assert np.abs(im.offset / im.dc - 1).max() > 1e-3  # the correction is not a no-op


def test_write_image_refuses_bad_shapes_and_clobbering(tmp_path):
    args = dict(
        frequencies=[1.0, 2.0], coefficients=np.zeros((2, 3, 2)), dc=np.zeros((2, 3)),
        counts=np.zeros((2, 3), int), origins=np.zeros((2, 3), int), resolution_s=4e-12,
        dwell_time_s=0.1, alignment={}, plan={}, provenance={},
    )  # fmt: skip
    write_image(tmp_path / "a.zarr", ImageData(**args))
    with pytest.raises(StorageError, match="already exists"):
        write_image(tmp_path / "a.zarr", ImageData(**args))
    with pytest.raises(ValueError, match="coefficients"):
        write_image(tmp_path / "b.zarr", ImageData(**{**args, "frequencies": [1.0]}))


def test_a_device_clock_scan_aligns_on_that_clock(tmp_path):
    scan = fan_scan(nx=3, ny=2, dwell_s=0.005, seed=5)  # random lab starts
    dev = write_scan(tmp_path / "dev.zarr", scan, device_clock=True)
    host = write_scan(tmp_path / "host.zarr", scan)
    rd = open_scan(dev)
    assert rd.attrs["start_clock"] == "device"
    assert np.array_equal(rd.device_start_ticks, scan.device_starts)  # the simulator's truth
    assert (
        open_scan(host).attrs["start_clock"] == "host"
        and open_scan(host).device_start_ticks is None
    )
    out = image_scan(dev, tmp_path / "i.zarr", ImagePlan(frequencies=[20e6, 108.0]))
    al = out["alignment"]
    assert al["method"] == "device-clock" and al["reference_tick"] == int(scan.device_starts[0])
    im = open_image(tmp_path / "i.zarr")
    for i in range(scan.n_pixels):  # common time 0 is pixel 0's start, on every pixel
        assert im.origins[scan.iy[i], scan.ix[i]] == scan.device_starts[0] - scan.device_starts[i]
    # a host-clock store is never aligned on its host starts
    assert (
        image_scan(host, tmp_path / "h.zarr", ImagePlan(frequencies=[20e6]))["alignment"]["method"]
        == "none"
    )
    with pytest.raises(InputError, match="host clock only"):
        image_scan(
            host, tmp_path / "h2.zarr", ImagePlan(frequencies=[20e6], alignment="device-clock")
        )
