"""Colour filter scans of the simulated fan and ``fluxprobe render --rgb`` (issue 12, item 5).

Three scans of the same 3 x 1 pixels through the red, green and blue filters — the first
with ``fluxprobe scan --filter red``, the others through :func:`fluxprobe.lab.run_scan`, the
function that command (and the daemon) runs — each imaged, then rendered as one RGB frame
spanning the whole dwell.  The pixels: the left (green) panel, the fan's red hub, the
right (white) panel lit by the red laser.  Ground truth is the simulator's analytic mean
detected rate per filter (:meth:`LabScene.mean_detected_cps`), never the code under test.
"""

from __future__ import annotations

import numpy as np
import pytest

from fluxprobe.lab import Lab, ScanRequest, run_scan
from fluxprobe.probing.simulate.lab import FanLab

from .test_cli_image import one_line_error, run_here

DWELL = 0.05  # s per pixel
XR, YR = (-3.0, 5.0), (-0.36, -0.36)  # green panel, red hub, white panel (mechanical deg)
GAINS = (1.0, 0.75, 0.4)  # the seed's channel gains
COLOURS = ("red", "green", "blue")


@pytest.fixture(scope="module")
def scans(tmp_path_factory):
    d = tmp_path_factory.mktemp("rgb")
    from fluxprobe.cli.main import main

    code = main(
        ["scan", "--nx", "3", "--ny", "1", "--dwell", str(DWELL), "--fast", "--filter", "red",
         f"--x-range={XR[0]},{XR[1]}", f"--y-range={YR[0]},{YR[1]}", "-q",
         "-o", str(d / "s_red.zarr")]
    )  # fmt: skip
    assert code == 0
    with Lab({"tdc": {"paced": False}}) as lab:
        for f in COLOURS[1:]:
            r = run_scan(
                lab, d / f"s_{f}.zarr", ScanRequest(3, 1, DWELL, x_range=XR, y_range=YR, filter=f)
            )
            assert r.state == "complete"
        assert lab.filter == "none"  # restored after each scan
    for f in COLOURS:
        code = main(["image", str(d / f"s_{f}.zarr"), "-o", str(d / f"i_{f}.zarr"),
                     "--frequencies", "20e6"])  # fmt: skip
        assert code == 0
    return d


def test_filter_is_recorded_from_scan_to_image(scans):
    import zarr

    for f in COLOURS:
        s = zarr.open_group(str(scans / f"s_{f}.zarr"), mode="r").attrs
        assert s["filter"] == f and s["scene"]["filter"] == f
        assert zarr.open_group(str(scans / f"i_{f}.zarr"), mode="r").attrs["filter"] == f


def test_rgb_channels_match_the_analytic_flux_per_filter(scans, capsys):
    d = scans
    imgs = [d / f"i_{f}.zarr" for f in COLOURS]
    p = run_here(capsys, "render", imgs[0], "--rgb", *imgs, "--gains", "1,0.75,0.4",
                 "--fps", str(1 / DWELL), "--frames", "1", "-o", d / "rgb.npy")  # fmt: skip
    assert p.returncode == 0, p.stderr
    rgb = np.load(d / "rgb.npy")
    assert rgb.shape == (1, 1, 3, 3)
    lab = FanLab()
    xs = np.linspace(*XR, 3)
    for c, (f, g) in enumerate(zip(COLOURS, GAINS)):
        lab.set_filter(f)
        truth = np.array([lab.mean_detected_cps(x, YR[0]) for x in xs]) * g
        got = rgb[0, 0, :, c]
        # one frame over the whole dwell at a probed 20 MHz (an integer number of cycles):
        # exactly N/W; Poisson σ = g·√(λW)/W, 5σ: false failure < 1e-6 per comparison
        sigma = g * np.sqrt(truth / g * DWELL) / DWELL
        assert np.all(np.abs(got - truth) < 5 * sigma + 1e-9), (f, got, truth)
    green_panel, hub, white_panel = rgb[0, 0]
    # the red hub comes out red, the green panel green (after the seed's gains)
    assert hub[0] > 10 * hub[1] and hub[0] > 10 * hub[2]
    assert green_panel[1] > 1.5 * green_panel[0] and green_panel[1] > 2 * green_panel[2]
    # and a viewable RGB GIF, tone mapped by the red channel
    p = run_here(capsys, "render", imgs[0], "--rgb", *imgs, "--fps", str(1 / DWELL),
                 "--frames", "1", "-o", d / "rgb.gif")  # fmt: skip
    assert p.returncode == 0, p.stderr


def test_rgb_refuses_mismatched_grids_clocks_and_filters(scans, tmp_path, capsys):
    from fluxprobe.storage.image import ImageData, open_image, write_image

    d = scans
    imgs = [d / f"i_{f}.zarr" for f in COLOURS]
    src = open_image(imgs[1])

    def copy(path, **change):
        kw = dict(
            frequencies=src.frequencies, coefficients=src.coefficients(), dc=src.dc,
            counts=src.counts, origins=src.origins, resolution_s=src.resolution,
            dwell_time_s=src.dwell_time_s, alignment=src.alignment, plan={}, provenance={},
            geometry=src.geometry, filter=src.filter,
        )  # fmt: skip
        kw.update(change)
        write_image(path, ImageData(**kw))
        return path

    def render(*stores):
        return run_here(capsys, "render", stores[0], "--rgb", *stores, "--fps", "10",
                        "--frames", "1", "-o", tmp_path / "x.npy")  # fmt: skip

    wide = copy(tmp_path / "wide.zarr", coefficients=np.concatenate([src.coefficients()] * 2, 1),
                dc=np.concatenate([src.dc] * 2, 1), counts=np.concatenate([src.counts] * 2, 1),
                origins=np.concatenate([src.origins] * 2, 1))  # fmt: skip
    one_line_error(render(imgs[0], wide, imgs[2]), "the grids differ")
    moved = copy(tmp_path / "moved.zarr", geometry={**src.geometry, "x_range": [-4.0, 5.0]})
    one_line_error(render(imgs[0], moved, imgs[2]), "the grids differ")
    tick = copy(tmp_path / "tick.zarr", resolution_s=8e-12)
    one_line_error(render(imgs[0], tick, imgs[2]), "the clocks differ")
    unaligned = copy(tmp_path / "none.zarr", alignment={"method": "none"})
    one_line_error(render(imgs[0], unaligned, imgs[2]), "time origins differ")
    one_line_error(render(imgs[1], imgs[0], imgs[2]), "through the green filter")
