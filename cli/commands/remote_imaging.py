"""``fluxprobe jobs submit SCAN --image ...``, ``jobs submit IMAGE_JOB --render ...`` and
``jobs download JOB -o FILE``: the daemon's image and render jobs (the options of
``fluxprobe image`` and ``fluxprobe render``, same names and meanings)::

    fluxprobe jobs submit ds_... --image --frequencies 1234.5,1251 --wait
    fluxprobe jobs submit job_... --render --fps 1e4 --frames 20 --wait -o video.gif
    fluxprobe jobs download job_... -o frames.npy        # or video.gif
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any

from fluxprobe.errors import InputError

from .image import _floats, _pixels
from .render import _norm

if TYPE_CHECKING:
    from fluxprobe.client.http import Client
    from fluxprobe.contract import JobPublic

#: ``-o`` suffix → the render job's file
_FILE_OF = {".npy": "frames.npy", ".gif": "video.gif", ".png": "sheet.png"}


def add_arguments(j: argparse.ArgumentParser) -> None:
    """The image/render options of ``fluxprobe jobs``."""
    k = j.add_mutually_exclusive_group()
    k.add_argument("--image", action="store_true", help="submit: an image job on a scan")
    k.add_argument("--render", action="store_true", help="submit: render an IMAGE job")
    g = j.add_argument_group("image jobs (as fluxprobe image)")
    g.add_argument("--fundamentals", type=_floats, default=None, metavar="F1,F2")
    g.add_argument("--discovery-pixels", type=_pixels, default=None, metavar="N|I,J,...")
    g.add_argument("--harmonic-max", type=_floats, default=None, metavar="H1,H2")
    g.add_argument("--cross-orders", type=int, default=None)
    g.add_argument("--alignment", choices=("auto", "none"), default=None)
    g.add_argument("--sync-hz", type=float, default=None)
    g.add_argument("--marker-mask", type=int, default=None)
    r = j.add_argument_group("render jobs (as fluxprobe render)")
    r.add_argument(
        "--fps", default=None,
        help="frames per second (exact decimal); several, comma-separated: a sheet.png",
    )  # fmt: skip
    r.add_argument("--start", default=None, help="common time of the first frame (s)")
    r.add_argument("--zoom", default=None, metavar="FPS0:FPS1", help="a zoom in time")
    r.add_argument(
        "--rgb", nargs=3, default=None, metavar=("JOB_R", "JOB_G", "JOB_B"),
        help="colour video from three image jobs of filter scans (JOB is then the red one)",
    )  # fmt: skip
    r.add_argument("--gains", default=None, metavar="GR,GG,GB", help="channel gains for --rgb")
    r.add_argument("--no-scale-bar", action="store_true", default=None, help="no scale bar")
    r.add_argument("--frames", type=int, default=None, help="number of frames (10)")
    r.add_argument("--step", default=None, help="s between the starts of shown frames")
    r.add_argument("--norm", type=_norm, default=None, help="'max' or a percentile")
    r.add_argument("--method", choices=("probing", "sharp", "histogram"), default=None)
    r.add_argument("--bin", type=float, default=None, help="histogram bin (s)")
    r.add_argument("--gamma", type=float, default=None)
    r.add_argument("--gain", type=float, default=None)
    r.add_argument("--cmap", default=None)
    r.add_argument("--scale", type=int, default=None, help="GIF pixels per image pixel (8)")
    r.add_argument("--display-fps", type=float, default=None, help="GIF playback rate")


_IMAGE = {
    "fundamentals": "fundamentals_hz",
    "discovery_pixels": "discovery_pixels",
    "harmonic_max": "harmonic_max_hz",
    "cross_orders": "cross_orders",
    "alignment": "alignment",
    "sync_hz": "sync_hz",
    "marker_mask": "marker_mask",
}
_RENDER = {
    "start": "start_s",
    "zoom": "zoom",
    "rgb": "rgb_image_job_ids",
    "gains": "gains",
    "frames": "n_frames",
    "step": "step_s",
    "norm": "norm",
    "method": "method",
    "bin": "bin_s",
    "gamma": "gamma",
    "gain": "gain",
    "cmap": "cmap",
    "scale": "scale",
    "display_fps": "display_fps",
}


def _given(args: argparse.Namespace, names: dict[str, str]) -> dict[str, Any]:
    out = {api: getattr(args, a) for a, api in names.items() if getattr(args, a) is not None}
    if names is _RENDER and getattr(args, "no_scale_bar", None):
        out["scale_bar"] = False
    return out


def check_no_foreign(args: argparse.Namespace) -> None:
    """A probe submission refuses the image/render options (one line)."""
    extra = _given(args, _IMAGE) | _given(args, _RENDER)
    if args.fps is not None or extra:
        name = "fps" if args.fps is not None else next(iter(extra))
        raise InputError(f"{name} needs --image or --render")


def submit(
    c: Client,
    args: argparse.Namespace,
    target: str,
    freqs: list[float] | None,
    pixels: list[int] | None,
) -> JobPublic:
    """Submit an image (``target`` a scan dataset) or render (``target`` an image job) job."""
    if args.render:
        if _given(args, _IMAGE) or args.band or freqs or args.fmax or args.dead_time:
            raise InputError("--render takes the render options only (--fps, --frames, ...)")
        if args.fps is None and args.zoom is None:
            raise InputError("--render needs --fps (or --zoom)")
        fields = _given(args, _RENDER)
        rgb = fields.pop("rgb_image_job_ids", None)
        if rgb is not None:
            if target != rgb[0]:
                raise InputError("--rgb JOB_R JOB_G JOB_B: JOB is the red one (JOB_R)")
            return c.submit_rgb_render(rgb, args.fps, priority=args.priority, **fields)
        if "gains" in fields:
            raise InputError("--gains needs --rgb")
        return c.submit_render(target, args.fps, priority=args.priority, **fields)
    if _given(args, _RENDER) or args.fps is not None:
        raise InputError("--fps, --frames, ... are render options: add --render")
    if args.exhaustive or args.channel is not None or pixels:
        raise InputError("--exhaustive, --channel and --pixels are probe options (drop --image)")
    return c.submit_image(
        target,
        bands=args.band,
        frequencies_hz=freqs,
        fmax_hz=args.fmax,
        dead_time_s=args.dead_time,
        engine=args.engine,
        priority=args.priority,
        alpha=args.alpha,
        eps=args.eps,
        **_given(args, _IMAGE),
    )


def download(c: Client, job_id: str, out: str) -> None:
    """Write a render job's file to ``out`` (its suffix picks frames.npy or video.gif)."""
    name = _FILE_OF.get(Path(out).suffix.lower())
    if name is None:
        raise InputError(f"-o must end in .gif, .png or .npy, got {out!r} (.mp4 is not offered)")
    data = c.result_file(job_id, name)
    Path(out).write_bytes(data)
    print(f"{job_id} {name}: {len(data)} bytes -> {out}")


def wants_file(job: JobPublic, out: str | None) -> bool:
    """A done render job with ``-o X.gif|X.npy``: download instead of writing RESULT.json."""
    return job.kind == "render" and out is not None and Path(out).suffix.lower() in _FILE_OF
