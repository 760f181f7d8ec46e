"""``fluxprobe image`` and ``fluxprobe render`` on a simulated fan scan store.

Real subprocesses, real stores (read back with plain zarr), truth from the simulator's
analytic flux.  A 8×6 serpentine scan at 50 ms per pixel whose pixels all start at lab time
0 (``start_phase="aligned"``: the store has no marker records yet, so this is the case the
image store can call aligned), and the marker/sync path through a reader that offers
per-pixel records.
"""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import zarr

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "probing"))
from imaging_sim import fan_scan, write_scan  # noqa: E402


def run(*args):
    return subprocess.run(
        [sys.executable, "-m", "fluxprobe.cli", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=300,
    )


class _Done:
    def __init__(self, code, out, err):
        self.returncode, self.stdout, self.stderr = code, out, err


def run_here(capsys, *args):
    """The CLI in this process (cheaper than a subprocess on a loaded machine)."""
    from fluxprobe.cli.main import main

    capsys.readouterr()
    code = main([str(a) for a in args])
    cap = capsys.readouterr()
    return _Done(code, cap.out, cap.err)


def one_line_error(proc, match):
    assert proc.returncode != 0
    assert "Traceback" not in proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, proc.stderr
    assert match in lines[0], lines[0]


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    d = tmp_path_factory.mktemp("image")
    scan = fan_scan(nx=8, ny=6, dwell_s=0.05, seed=1, start_phase="aligned")
    write_scan(d / "scan.zarr", scan, start_phase="aligned")
    p = run("image", d / "scan.zarr", "-o", d / "img.zarr", "--fundamentals", "20e6,108")
    assert p.returncode == 0, p.stderr
    assert "alignment common-start" in p.stdout
    return d, scan


def test_image_store_reads_with_plain_zarr_in_image_order(made):
    d, scan = made
    g = zarr.open_group(str(d / "img.zarr"), mode="r")
    assert g.attrs["format"] == "fluxprobe-image"
    f = g["frequencies"][:]
    amp, ph, dc = g["amplitude"][:], g["phase"][:], g["dc"][:]
    assert amp.shape == ph.shape == (6, 8, f.size) and dc.shape == (6, 8)
    assert f.size == 750 + 925 + 750 * 4  # laser to 15 GHz, blades to 100 kHz, ±2 side lines
    # serpentine undone: scan pixel i is at (iy[i], ix[i]); dc = N/W there
    for i in (9, 17, 22):  # row 1 runs right to left
        assert dc[scan.iy[i], scan.ix[i]] == pytest.approx(scan.ticks[i].size / 0.05)
    assert scan.ix[9] == 6 and scan.iy[9] == 1
    assert g.attrs["alignment"]["method"] == "common-start"
    assert g.attrs["plan"]["expansion"]["harmonics"] == [750, 925]
    assert np.all(amp <= 2 * dc[..., None] + 1e-6 * dc.max())


def test_render_npy_matches_the_analytic_flux_at_1kfps(made, capsys):
    d, scan = made
    p = run_here(
        capsys, "render", d / "img.zarr", "--fps", "1e3", "--frames", "9", "-o", d / "f.npy"
    )
    assert p.returncode == 0, p.stderr
    fr = np.load(d / "f.npy")
    assert fr.shape == (9, 6, 8) and fr.dtype == np.float64
    bright = [i for i in range(scan.n_pixels) if scan.ticks[i].size > 500]
    truth = np.empty((9, len(bright)))
    for k, i in enumerate(bright):
        ff, t0 = scan.low_flux(i, 0)
        st = np.arange(9) / 1000
        truth[:, k] = ff.frame_means(st, st + 1e-3, origin=t0)
    got = fr[:, scan.iy[bright], scan.ix[bright]]
    rel = np.sqrt(np.mean((got - truth) ** 2) / np.mean(truth**2))
    assert rel < 0.15  # measured ≈ 0.09 at this seed


def test_render_gif_and_histogram_baseline(made, capsys):
    from PIL import Image

    d, _ = made
    p = run_here(
        capsys,
        "render", d / "img.zarr", "--fps", "250e9", "--start", "9e-9", "--frames", "5",
        "--method", "histogram", "-o", d / "h.gif",
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    im = Image.open(d / "h.gif")
    assert im.size == (64, 48)  # 8 x 6 at --scale 8: no overlays (storage.overlay)
    # a GIF shows identical consecutive frames as one held for their summed time (Pillow):
    # five frames at --display-fps 10 play for 500 ms however many differ
    shown = []
    for k in range(im.n_frames):
        im.seek(k)
        shown.append(im.info["duration"])
    assert 1 <= len(shown) <= 5 and sum(shown) == 500
    p = run_here(
        capsys, "render", d / "img.zarr", "--fps", "1e3", "--frames", "3", "-o", d / "pngs"
    )
    assert p.returncode == 0, p.stderr
    assert len(list((d / "pngs").glob("frame_*.png"))) == 3
    # a zoom in time: 1 kfps above 250 Gfps, one row each, in one sheet
    p = run_here(
        capsys, "render", d / "img.zarr", "--fps", "1e3,250e9", "--start", "0,9e-9",
        "--frames", "3", "-o", d / "sheet.png",
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    assert Image.open(d / "sheet.png").size == (3 * (64 + 4) - 4, 2 * (48 + 14 + 4) - 4)
    p = run_here(
        capsys, "render", d / "img.zarr", "--zoom", "1e3:250e9", "--start", "11e-9",
        "--frames", "3", "-o", d / "zoom.gif",
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    assert Image.open(d / "zoom.gif").n_frames == 3


def test_render_mp4_without_ffmpeg_on_the_path(made, capsys, monkeypatch):
    """``-o x.mp4`` on a fresh install: the ffmpeg of the imageio-ffmpeg wheel, whatever
    the PATH holds; the file read back by the same library has every frame, at the size
    --scale gives (8 × 6 pixels × 8)."""
    import imageio_ffmpeg

    d, _ = made
    monkeypatch.setenv("PATH", "/nonexistent")
    out = d / "v.mp4"
    p = run_here(capsys, "render", d / "img.zarr", "--fps", "1e3", "--frames", "7", "-o", out)
    assert p.returncode == 0, p.stderr
    n, _ = imageio_ffmpeg.count_frames_and_secs(str(out))
    assert n == 7
    reader = imageio_ffmpeg.read_frames(str(out))
    meta = next(reader)
    assert tuple(meta["size"]) == (64, 48)
    frames = list(reader)
    assert len(frames) == 7 and all(len(f) == 64 * 48 * 3 for f in frames)


def test_bad_inputs_are_one_line_errors(made, tmp_path, capsys):
    d, _ = made

    def run(*a):
        return run_here(capsys, *a)

    one_line_error(run("image", d / "nope.zarr", "-o", tmp_path / "x.zarr", "--fmax", "1e9"),
                   "does not exist")  # fmt: skip
    one_line_error(run("image", d / "scan.zarr", "-o", tmp_path / "x.zarr"), "give --frequencies")
    one_line_error(run("image", d / "scan.zarr", "-o", tmp_path / "x.zarr", "--band", "0:5000",
                       "--refine-pixels", "-1"), "--refine-pixels must be")  # fmt: skip
    one_line_error(run("image", d / "scan.zarr", "-o", d / "img.zarr", "--fundamentals", "2e7"),
                   "already exists")  # fmt: skip
    one_line_error(run("render", d / "img.zarr", "--fps", "-1", "-o", tmp_path / "a.npy"),
                   "--fps must be positive")  # fmt: skip
    one_line_error(run("render", d / "scan.zarr", "--fps", "1e3", "-o", tmp_path / "a.npy"),
                   "format")  # fmt: skip


def test_image_work_cap(made, tmp_path, capsys):
    """A discovery band (per discovery pixel, at the 0.6/dwell step) and --frequencies on
    every pixel count against --max-frequencies; refused before anything is probed."""
    d, _ = made
    n_disc = int(1e9 * 0.05 / 0.6) + 1  # band 0:1 GHz, 50 ms dwell
    p = run_here(capsys, "image", d / "scan.zarr", "-o", tmp_path / "a.zarr", "--band",
                 "0:1e9", "--discovery-pixels", "2", "--max-frequencies", "1e6")  # fmt: skip
    one_line_error(p, f"needs {2 * n_disc:.3g} frequencies")
    assert "--max-frequencies" in p.stderr and not (tmp_path / "a.zarr").exists()
    p = run_here(capsys, "image", d / "scan.zarr", "-o", tmp_path / "b.zarr", "--frequencies",
                 "1e3,2e3,3e3", "--max-frequencies", "100")  # fmt: skip
    one_line_error(p, f"needs {3 * 48:.3g} frequencies")


class _MarkedScan:
    """A scan store reader that also offers per-pixel sync/marker records (as the scan
    stores with marker records will)."""

    def __init__(self, reader, scan):
        self._r, self._s = reader, scan
        self.n_pixels, self.resolution, self.attrs = reader.n_pixels, reader.resolution, {}

    def pixel_markers(self, i):
        t = np.concatenate([self._s.sync_ticks[i], self._s.marker_ticks[i]])
        c = np.concatenate([np.zeros(self._s.sync_ticks[i].size, np.uint8), self._s.marker_bits[i]])
        o = np.argsort(t, kind="stable")
        return t[o], c[o]


def test_scan_alignment_uses_sync_and_marker_records(tmp_path):
    from fluxprobe.storage import open_scan
    from fluxprobe.storage.imaging import scan_alignment

    scan = fan_scan(nx=3, ny=2, dwell_s=0.02, seed=2)
    write_scan(tmp_path / "s.zarr", scan)
    rd = open_scan(tmp_path / "s.zarr")
    assert scan_alignment(rd).method == "none"
    al = scan_alignment(_MarkedScan(rd, scan))
    assert al.method == "sync+marker"
    # pulse 0 is a sync edge: its lab time is a whole number of laser periods
    for i in range(scan.n_pixels):
        lab_t = scan.lab_time(i, al.origins[i])
        assert abs(lab_t * 20_000_000 - round(lab_t * 20_000_000)) < 1e-6


def test_image_discovers_the_set_on_the_brightest_pixel(made, tmp_path, capsys):
    d, scan = made
    p = run_here(
        capsys, "image", d / "scan.zarr", "-o", tmp_path / "disc.zarr", "--band", "0:5000",
        "--band", "0:2e8@0.002", "--discovery-pixels", "1",
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    g = zarr.open_group(str(tmp_path / "disc.zarr"), mode="r")
    plan = g.attrs["plan"]
    assert plan["discovery"][0]["pixel"] == int(np.argmax([t.size for t in scan.ticks]))
    laser, blades = g.attrs["fundamentals_hz"]
    assert abs(laser - 20e6) < 0.01 and abs(blades - 108) < 1.0
    assert plan["expansion"]["harmonic_max_hz"] == [15e9, 1e5]
    # refined jointly over the bright pixels (default --refine-pixels 16): recorded
    rec = {round(r["after_hz"], 6): r for r in plan["joint_refinement"]}
    assert rec[round(blades, 6)]["pixels"] and abs(rec[round(blades, 6)]["before_hz"] - 108) < 1


def test_render_rgb_from_three_stores(made, capsys):
    from PIL import Image

    d, _ = made
    img = d / "img.zarr"
    args = ["render", img, "--rgb", img, img, img, "--gains", "1,0.5,0.25", "--fps", "1e3",
            "--frames", "2", "--gamma", "1", "--no-scale-bar"]  # fmt: skip
    p = run_here(capsys, *args, "-o", d / "rgb.npy")
    assert p.returncode == 0, p.stderr
    raw = np.load(d / "rgb.npy")
    assert raw.shape == (2, 6, 8, 3)
    assert np.allclose(raw[..., 1], 0.5 * raw[..., 0]) and np.allclose(raw[..., 2], raw[..., 1] / 2)
    p = run_here(capsys, *args, "--scale", "8", "-o", d / "rgb")
    assert p.returncode == 0, p.stderr
    px = np.asarray(Image.open(d / "rgb" / "frame_000000.png")).astype(float)
    red = raw[..., 0]
    iy, ix = (2 + np.unravel_index(np.argmax(red[0, 2:]), red[0, 2:].shape)[0],
              np.unravel_index(np.argmax(red[0, 2:]), red[0, 2:].shape)[1])  # fmt: skip
    r, g, b = px[8 * iy + 4, 8 * ix + 4]  # below the time stamp
    want = 255 * red[0, iy, ix] / red.max()  # normalised by the red channel's maximum
    assert abs(r - want) <= 1 and abs(g - want / 2) <= 1 and abs(b - want / 4) <= 1
    one_line_error(run_here(capsys, *args[:-5], "--gains", "1,2", "-o", d / "x.npy"), "--gains")


def test_scale_bar_is_a_round_length_over_the_pixel_pitch(made, capsys):
    """The image store records what a pixel spans (mm on the fan plane, 0.8 m, of the
    simulated scene); the drawn bar is ``round(L / pitch · scale)`` display pixels long,
    the pitch computed here from the scan grid alone, and a render without the bar differs
    exactly there."""
    import math

    from PIL import Image

    d, scan = made
    g = zarr.open_group(str(d / "img.zarr"), mode="r").attrs["geometry"]
    assert g["units"] == "mm" and g["distance_m"] == 0.8
    # grid: columns at x = -6 … 6 mechanical degrees, 8 of them; the ray is (tan 2x, ·, 1)
    pitch = 1e3 * 0.8 * (math.tan(math.radians(12)) - math.tan(math.radians(-12))) / 7
    assert g["pitch_x"] == pytest.approx(pitch, rel=1e-12)
    # a round length ≤ 30 % of the 8-pixel width (≈ 117 mm): 100 mm; at --scale 16 the
    # frame is 128 x 96 display pixels, large enough for overlays (storage.overlay)
    length = 100.0
    px = round(length / pitch * 16)
    assert px == 33
    args = ["render", d / "img.zarr", "--fps", "1e3", "--frames", "1", "--scale", "16"]
    assert run_here(capsys, *args, "-o", d / "bar.png").returncode == 0
    assert run_here(capsys, *args, "--no-scale-bar", "-o", d / "nobar.png").returncode == 0
    a = np.asarray(Image.open(d / "bar.png").convert("RGB")).astype(int)
    b = np.asarray(Image.open(d / "nobar.png").convert("RGB")).astype(int)
    h = a.shape[0]
    row = np.all(a[h - 4] == 255, axis=-1)  # the bar: 2 rows of pure white, 3 px from the edges
    assert row[3 : 3 + px].all() and not row[3 + px] and not row[2]
    assert np.array_equal(row, np.all(a[h - 5] == 255, axis=-1))
    differ = np.any(a != b, axis=-1)
    assert differ[h - 5 : h - 3, 3 : 3 + px].all()  # drawn …
    assert not differ[: h - 20].any()  # … at the bottom only (bar and its label)
    # the label states the length: the image store's units
    from fluxprobe.storage.scalebar import choose_bar

    assert choose_bar(dict(g), 8, 16) == (length, "mm", "100 mm", px)
    # at the default --scale 8 the 8 x 6 scan is 64 x 48 display pixels: no overlay at
    # all, the PNG is the raw frame's tone map (max-normalised, gamma 1, inferno) alone
    import matplotlib

    small = ["render", d / "img.zarr", "--fps", "1e3", "--frames", "1", "--gamma", "1"]
    assert run_here(capsys, *small, "-o", d / "small.png").returncode == 0
    assert run_here(capsys, *small, "-o", d / "small.npy").returncode == 0
    raw = np.load(d / "small.npy")[0]
    cm = matplotlib.colormaps["inferno"]
    want = (cm(np.clip(raw / raw.max(), 0, 1))[..., :3] * 255 + 0.5).astype(np.uint8)
    got = np.asarray(Image.open(d / "small.png").convert("RGB"))
    assert got.shape == (48, 64, 3)
    assert np.array_equal(got, want.repeat(8, axis=0).repeat(8, axis=1))


def test_scale_bar_states_beam_angle_when_no_distance_is_known():
    """A real scan (no simulated scene) knows only galvo angles: the bar is in mrad of
    beam angle, twice the mechanical one."""
    import math

    from fluxprobe.storage.scalebar import choose_bar, scan_geometry

    attrs = {"nx": 11, "ny": 5, "x_range": [-5.0, 5.0], "y_range": [0.0, 2.0], "scene": None}
    g = scan_geometry(attrs)
    assert g["units"] == "mrad" and g["distance_m"] is None
    assert g["pitch_x"] == pytest.approx(2 * 1.0 * math.pi / 180 * 1e3, rel=1e-12)
    assert g["pitch_y"] == pytest.approx(2 * 0.5 * math.pi / 180 * 1e3, rel=1e-12)
    # 30 % of 11 px x 34.9 mrad = 115 mrad → a 100 mrad bar, 100/34.9·4 = 11.46 → 11 px
    assert choose_bar(g, 11, 4) == (100.0, "mrad", "100 mrad", round(100 / g["pitch_x"] * 4))
    assert scan_geometry({"nx": 1, "ny": 1, "x_range": [0, 0], "y_range": [0, 0]}) is None
    assert scan_geometry({"nx": 4, "ny": 4}) is None
