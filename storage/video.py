"""Write rendered frames: raw ``.npy``, or a viewable ``.gif`` / folder of PNGs (tone mapped).

Raw frames are float64 [N, ny, nx], mean photons/s per frame, before any tone mapping.  The
viewable forms apply :func:`probing.imaging.tone_map` (normalisation by the maximum or a
percentile of all frames, gamma, gain), a matplotlib colour map, nearest-neighbour
upscaling, a time stamp and a scale bar, both drawn only on frames of at least 96 × 96
display pixels (:mod:`storage.overlay`: overlays never hide a tiny image).  ``.mp4`` is
H.264 (yuv420p) through the ffmpeg that the ``imageio-ffmpeg`` wheel ships, so it needs no
ffmpeg on the PATH.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from fluxprobe.errors import InputError, StorageError
from fluxprobe.probing.imaging import tone_map

from .overlay import draw_stamp
from .scalebar import choose_bar, draw_bar

if TYPE_CHECKING:
    from PIL.Image import Image as PILImage

__all__ = ["Look", "write_frames", "write_sheet", "frame_label", "to_rgb"]


def frame_label(t_s: float) -> str:
    """A time stamp with an SI prefix: ``12.345 ns``."""
    a = abs(t_s)
    for unit, scale in (("s", 1.0), ("ms", 1e-3), ("µs", 1e-6), ("ns", 1e-9), ("ps", 1e-12)):
        if a >= scale or unit == "ps":
            return f"{t_s / scale:.3f} {unit}"
    return f"{t_s:g} s"


def to_rgb(values: np.ndarray, cmap: str = "inferno", scale: int = 1) -> np.ndarray:
    """Display values [..., ny, nx] in [0, 1] → uint8 RGB [..., ny·scale, nx·scale, 3]."""
    import matplotlib  # deferred: heavy (matplotlib), plots only

    try:
        cm = matplotlib.colormaps[cmap]
    except KeyError:
        raise InputError(f"unknown colour map {cmap!r}") from None
    rgb = (cm(np.asarray(values))[..., :3] * 255 + 0.5).astype(np.uint8)
    if scale > 1:
        rgb = rgb.repeat(scale, axis=-3).repeat(scale, axis=-2)
    return rgb


@dataclass(frozen=True)
class Look:
    """How frames are shown: tone mapping (:func:`probing.imaging.tone_map`), colour map,
    display pixels per image pixel, time stamps.

    Attributes
    ----------
    norm : "max" or float
        Normalisation: the frames' maximum, or this percentile of them (in (0, 100]).
    gamma, gain : float
    cmap : str
        Matplotlib colour map (not used for RGB frames).
    scale : int
        Display pixels per image pixel.
    stamp : bool
        Draw each frame's time stamp (where it fits).
    """

    norm: str | float = "max"
    gamma: float = 1 / 2.2
    gain: float = 1.0
    cmap: str = "inferno"
    scale: int = 8
    stamp: bool = True


def _images(
    frames: np.ndarray,
    times: Sequence[float] | np.ndarray,
    *,
    look: Look,
    labels: Sequence[str] | None = None,
    each: bool = False,
    geometry: Mapping[str, Any] | None = None,
) -> list[PILImage]:
    from PIL import Image  # deferred: heavy (Pillow), images only

    norm, gamma, gain, cmap = look.norm, look.gamma, look.gain, look.cmap
    scale, stamp = look.scale, look.stamp
    bar = choose_bar(geometry, frames.shape[2], scale)

    if frames.ndim == 4:  # [N, ny, nx, 3] RGB: normalised by the red channel (seed, F)
        red = frames[..., 0]
        disp = tone_map(frames, norm=norm, gamma=gamma, gain=gain, reference=red)
        rgb = (disp * 255 + 0.5).astype(np.uint8)
        if scale > 1:
            rgb = rgb.repeat(scale, axis=1).repeat(scale, axis=2)
        out = []
        for k, d in enumerate(rgb):
            im = Image.fromarray(d)
            if stamp:
                draw_stamp(im, frame_label(times[k]))
            draw_bar(im, bar)
            out.append(im)
        return out
    if each:  # every frame normalised on its own (a zoom through frame rates)
        disp = np.stack([tone_map(f, norm=norm, gamma=gamma, gain=gain) for f in frames])
    else:
        disp = tone_map(frames, norm=norm, gamma=gamma, gain=gain)
    out = []
    for k, d in enumerate(disp):
        im = Image.fromarray(to_rgb(d, cmap, scale))
        if stamp:
            text = frame_label(times[k]) + (f"  {labels[k]}" if labels else "")
            draw_stamp(im, text)
        draw_bar(im, bar)
        out.append(im)
    return out


def write_frames(
    out: str | Path,
    frames: npt.ArrayLike,
    *,
    times_s: Sequence[float] | np.ndarray,
    fps_display: float = 10.0,
    look: Look | None = None,
    labels: Sequence[str] | None = None,
    each: bool = False,
    geometry: Mapping[str, Any] | None = None,
) -> Path:
    """Write frames to ``out``: ``.npy`` (raw), ``.gif``, ``.mp4`` or a folder of PNGs.

    ``labels`` (one string per frame) are added to the time stamps; ``each`` normalises
    every frame on its own (a zoom through frame rates) instead of all frames together.
    The time stamp and the scale bar are drawn only on frames at least 96 display pixels
    wide and high (``nx·scale``, ``ny·scale``), each only when it fits the width
    (:mod:`storage.overlay`); a smaller frame holds the image alone.  A ``.gif`` shows
    identical consecutive frames as one, held for their summed duration (Pillow's writer),
    so a tiny render of a static stretch has fewer GIF frames but the same playing time.

    Parameters
    ----------
    frames : float64[N, ny, nx] or float64[N, ny, nx, 3]
        Mean flux per frame (photons/s); with a last axis of 3 an RGB video, tone mapped
        by the red channel's maximum or percentile (the seed's colour fan video).
    times_s : float64[N]
        Start of each frame in common time (s), for the time stamp.
    fps_display : float
        Playback rate of a GIF/MP4.
    look : Look, optional
        Tone mapping, colour map, scale, time stamps (default ``Look()``).
    geometry : dict, optional
        What a pixel spans (:func:`storage.scalebar.scan_geometry`, an image store's
        ``geometry`` attribute): draws a scale bar of a round length; None: no bar.
    """
    out = Path(out)
    fr = np.asarray(frames, np.float64)
    if not (fr.ndim == 3 or (fr.ndim == 4 and fr.shape[3] == 3)):
        raise InputError(f"frames must be [N, ny, nx] or [N, ny, nx, 3], got shape {fr.shape}")
    suffix = out.suffix.lower()
    if suffix == ".npy":
        out.parent.mkdir(parents=True, exist_ok=True)
        np.save(out, fr)
        return out
    if suffix not in ("", ".gif", ".mp4", ".png"):
        raise InputError(f"output must be .npy, .gif, .mp4 or a folder, got {out.name!r}")
    ims = _images(fr, times_s, look=look or Look(), labels=labels, each=each, geometry=geometry)
    out.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".gif":
        ims[0].save(
            out, save_all=True, append_images=ims[1:], duration=int(1000 / fps_display), loop=0
        )
    elif suffix == ".png":
        if len(ims) != 1:
            raise InputError("a .png output holds one frame; give a folder for several")
        ims[0].save(out)
    elif suffix == ".mp4":
        _write_mp4(out, ims, fps_display)
    else:
        out.mkdir(parents=True, exist_ok=True)
        for k, im in enumerate(ims):
            im.save(out / f"frame_{k:06d}.png")
    return out


def _write_mp4(out: Path, ims: Sequence[PILImage], fps_display: float) -> None:
    """H.264 in yuv420p (what every player opens) through imageio-ffmpeg's own ffmpeg.

    yuv420p halves the chroma planes, so the frame is padded with black to even width and
    height (one column or row at most); it is never rescaled."""
    import imageio_ffmpeg  # deferred: heavy (ffmpeg lookup), videos only

    w, h = ims[0].size
    pw, ph = w + w % 2, h + h % 2
    writer = imageio_ffmpeg.write_frames(
        str(out), (pw, ph), fps=fps_display, macro_block_size=1, ffmpeg_log_level="error",
    )  # fmt: skip
    try:
        writer.send(None)  # start ffmpeg
        frame = np.zeros((ph, pw, 3), np.uint8)
        for im in ims:
            frame[:h, :w] = np.asarray(im.convert("RGB"))
            writer.send(frame)
    except (OSError, RuntimeError) as exc:
        raise StorageError(f"ffmpeg could not write {out}: {exc}") from exc
    finally:
        writer.close()


def write_sheet(
    out: str | Path,
    rows: Sequence[npt.ArrayLike],
    *,
    times_s: Sequence[Sequence[float] | np.ndarray],
    labels: Sequence[str] | None = None,
    look: Look | None = None,
    gap: int = 4,
    geometry: Mapping[str, Any] | None = None,
) -> Path:
    """One PNG with one row of frames per sequence (e.g. 1 kfps above 250 Gfps), each row
    tone mapped on its own (its own maximum or percentile), time stamps and row labels.

    Row labels sit in a band above each row, outside the frames; time stamps and scale
    bars follow the overlay rule of :func:`write_frames` (frames of ≥ 96 × 96 px only).

    Parameters
    ----------
    rows : list of float64[N, ny, nx]
    times_s : list of float64[N]
    labels : list of str, optional
        Row titles (e.g. ``"1 kfps"``).
    look : Look, optional
        As for :func:`write_frames` (time stamps always drawn).
    geometry : dict, optional
        Scale bar on every frame (as :func:`write_frames`).
    """
    from PIL import Image, ImageDraw  # deferred: heavy (Pillow), images only

    out = Path(out)
    if out.suffix.lower() != ".png":
        raise InputError("a sheet of several frame rates is written as .png")
    look = dataclasses.replace(look or Look(), stamp=True)
    ims = [
        _images(np.asarray(r, np.float64), t, look=look, geometry=geometry)
        for r, t in zip(rows, times_s)
    ]
    w, h = ims[0][0].size
    head = 14 if labels else 0
    cols = max(len(r) for r in ims)
    sheet = Image.new("RGB", (cols * (w + gap) - gap, len(ims) * (h + head + gap) - gap))
    draw = ImageDraw.Draw(sheet)
    for r, row in enumerate(ims):
        y = r * (h + head + gap)
        if labels:
            draw.text((2, y + 1), labels[r], fill=(255, 255, 255))
        for c, im in enumerate(row):
            sheet.paste(im, (c * (w + gap), y + head))
    out.parent.mkdir(parents=True, exist_ok=True)
    sheet.save(out)
    return out
