"""Overlays of rendered frames never hide a tiny image (the rule of :mod:`storage.overlay`).

Frames of known values (gamma 1, normalised by the maximum): the image's display pixels
are ``inferno(x / max)`` upscaled by nearest neighbour, computed here.  A frame under
96 × 96 display pixels (a 3×3 or 8×8 scan at the default scale 8) must hold exactly
those pixels in every written form; a 16×12 scan at scale 8 (128 × 96) must differ from
them only by white (or white-blended, anti-aliased) overlay pixels: a time stamp in the
top strip and a scale bar of the hand-computed length in the bottom strip, nothing in
between.
"""

from __future__ import annotations

import math

import matplotlib
import numpy as np
import pytest
from PIL import Image, ImageSequence

from fluxprobe.storage.scalebar import scan_geometry
from fluxprobe.storage.video import Look, write_frames, write_sheet

WHITE = np.array([255, 255, 255])


def _scene(nx, ny, n=3, seed=5):
    rng = np.random.default_rng(seed)
    frames = rng.uniform(1e3, 1e5, size=(n, ny, nx))
    times = 1e-9 * np.arange(n)
    # a real scan's grid (no simulated scene): the bar is in mrad of beam angle
    attrs = {"nx": nx, "ny": ny, "x_range": [-6.0, 6.0], "y_range": [-3.0, 3.0]}
    return frames, times, scan_geometry(attrs)


def _bare(frames, scale):
    cm = matplotlib.colormaps["inferno"]
    rgb = (cm(frames / frames.max())[..., :3] * 255 + 0.5).astype(np.uint8)
    return rgb.repeat(scale, axis=1).repeat(scale, axis=2).astype(int)


def _read(path):
    return np.asarray(Image.open(path).convert("RGB")).astype(int)


@pytest.mark.parametrize("nx, ny", [(3, 3), (8, 8), (11, 12), (12, 11)])
def test_frames_under_96_px_are_written_bare(tmp_path, nx, ny):
    frames, times, geo = _scene(nx, ny)
    assert geo is not None and geo["pitch_x"] > 0  # a bar could be chosen: the rule omits it
    want = _bare(frames, 8)
    kw = {"times_s": times, "look": Look(gamma=1.0, scale=8), "geometry": geo}
    write_frames(tmp_path / "pngs", frames, **kw)
    for k in range(len(frames)):
        assert np.array_equal(_read(tmp_path / "pngs" / f"frame_{k:06d}.png"), want[k])
    write_frames(tmp_path / "v.gif", frames, **kw)
    gif = [np.asarray(f.convert("RGB")).astype(int) for f in ImageSequence.Iterator(
        Image.open(tmp_path / "v.gif"))]  # fmt: skip
    assert len(gif) == len(frames)
    for k, g in enumerate(gif):
        assert np.array_equal(g, want[k])
    # a zoom's labels and a sheet follow the same rule; the sheet's row titles are outside
    write_frames(tmp_path / "z", frames, labels=["1 kfps"] * len(frames), each=False, **kw)
    assert np.array_equal(_read(tmp_path / "z" / "frame_000000.png"), want[0])
    kw.pop("times_s")
    write_sheet(tmp_path / "s.png", [frames], times_s=[times], labels=["1 kfps"], **kw)
    sheet = _read(tmp_path / "s.png")
    h, w = want.shape[1:3]
    assert np.array_equal(sheet[14 : 14 + h, :w], want[0])


def test_a_large_render_keeps_both_overlays_in_its_corner_strips(tmp_path):
    nx, ny, scale = 16, 12, 8  # 128 x 96 display pixels
    frames, times, geo = _scene(nx, ny)
    look = Look(gamma=1.0, scale=scale)
    write_frames(tmp_path / "pngs", frames, times_s=times, look=look, geometry=geo)
    a = _read(tmp_path / "pngs" / "frame_000001.png")
    b = _bare(frames, scale)[1]
    h, w = a.shape[:2]
    assert (w, h) == (128, 96)
    differ = np.any(a != b, axis=-1)
    # every changed pixel is white overlay blended over the image (anti-aliased text)
    assert np.all(a[differ] >= b[differ]) and np.all(a[differ] == WHITE, axis=-1).sum() > 40
    assert differ[:16].sum() > 20  # the time stamp "1.000 ns", top strip
    assert differ[h - 20 :].sum() > 20  # the bar and its label, bottom strip
    assert not differ[16 : h - 20].any()  # the image between them untouched
    # the bar: 100 mrad of a pitch 2·12°/15 → round(100 / pitch · 8) px, 3 px from the edges
    pitch = 2 * 12 / 15 * math.pi / 180 * 1e3
    px = round(100 / pitch * scale)
    assert px == 29
    row = np.all(a[h - 4] == WHITE, axis=-1) & differ[h - 4]
    assert row[3 : 3 + px].all() and not row[3 + px :].any() and not row[:3].any()
    # the same frame without a geometry: the stamp alone, the bottom strip bare
    write_frames(tmp_path / "nobar", frames, times_s=times, look=look)
    c = _read(tmp_path / "nobar" / "frame_000001.png")
    d2 = np.any(c != b, axis=-1)
    assert d2[:16].sum() > 20 and not d2[16:].any()
