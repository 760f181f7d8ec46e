"""``fluxprobe render IMAGE.zarr --fps F --start T0 --frames N -o OUT``: video frames.

Each pixel's flux is integrated exactly over consecutive frame intervals
(:func:`fluxprobe.storage.imaging.render_image`); ``OUT.npy`` holds the raw frames
(float64 [N, ny, nx], mean photons/s), ``OUT.gif``, ``OUT.mp4`` (H.264, through the ffmpeg
of the imageio-ffmpeg wheel) or a folder the tone-mapped video
(:func:`fluxprobe.storage.video.write_frames`) with a time stamp and a scale bar, both only
on frames of at least 96 × 96 display pixels
(:mod:`fluxprobe.storage.overlay`; a larger ``--scale`` brings them to a tiny scan).
``--method histogram`` renders the TCSPC baseline from the image's scan (seed Fig. 13).
The request is :func:`fluxprobe.storage.rendering.parse_render`, the one the daemon's
render job checks.
"""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from fluxprobe.storage.rendering import RenderRequest

from ._common import positive_float


def _norm(text: str) -> str | float:
    import argparse

    if text == "max":
        return "max"
    try:
        v = float(text.rstrip("%"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--norm is 'max' or a percentile, got {text!r}") from None
    if not 0 < v <= 100:
        raise argparse.ArgumentTypeError("--norm percentile must be in (0, 100]")
    return v


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "render",
        help="render an image store as video frames at any frame rate",
        description="Integrate every pixel's flux over consecutive frames of 1/FPS s from "
        "common time START; write raw frames (.npy) or a viewable video (.gif, .mp4, folder).",
    )
    p.add_argument("image", metavar="IMAGE.zarr")
    p.add_argument(
        "--fps", default=None,
        help="frames per second (e.g. 1e3, 250e9); several, comma-separated, with a .png "
        "output: one row of frames per rate (a zoom in time)",
    )  # fmt: skip
    p.add_argument(
        "--start", default="0",
        help="common time of the first frame (s, exact); comma-separated: one per --fps",
    )  # fmt: skip
    p.add_argument("--frames", type=int, default=10, help="number of frames (10)")
    p.add_argument(
        "--step", default=None,
        help="seconds between the starts of shown frames (default 1/FPS: consecutive "
        "frames); comma-separated: one per --fps",
    )  # fmt: skip
    p.add_argument("--output", "-o", required=True, metavar="OUT(.npy|.gif|.mp4|folder)")
    p.add_argument(
        "--zoom", default=None, metavar="FPS0:FPS1",
        help="a zoom in time: --frames frames at log-spaced rates from FPS0 to FPS1, each "
        "starting at --start and normalised on its own (the seed's 'freezing time at all "
        "timescales'); --fps is then ignored",
    )  # fmt: skip
    p.add_argument(
        "--rgb", nargs=3, default=None, metavar=("R.zarr", "G.zarr", "B.zarr"),
        help="colour video from three filter scans' image stores (IMAGE is then ignored)",
    )  # fmt: skip
    p.add_argument(
        "--gains", default="1,1,1", metavar="GR,GG,GB",
        help="channel gains for --rgb (the seed's filters: 1,0.75,0.4)",
    )  # fmt: skip
    p.add_argument("--method", choices=("probing", "sharp", "histogram"), default="probing")
    p.add_argument("--scan", default=None, help="scan store for --method histogram")
    p.add_argument("--bin", type=positive_float, default=4e-12, help="histogram bin (s)")
    p.add_argument("--norm", type=_norm, default="max", help="'max' or a percentile (99.5)")
    p.add_argument("--gamma", type=positive_float, default=1 / 2.2)
    p.add_argument("--gain", type=positive_float, default=1.0)
    p.add_argument("--cmap", default="inferno", help="matplotlib colour map")
    p.add_argument(
        "--scale",
        type=int,
        default=8,
        help="pixels per image pixel (8); the time stamp and scale bar are drawn only "
        "on frames of at least 96x96 pixels",
    )
    p.add_argument("--display-fps", type=positive_float, default=10.0)
    p.add_argument(
        "--no-scale-bar", action="store_true",
        help="no scale bar (default: a bar of a round length in the image store's units, "
        "mm at the simulated scene or mrad of beam angle)",
    )  # fmt: skip
    p.set_defaults(func=run)


def request(args: argparse.Namespace) -> RenderRequest:
    """The :class:`fluxprobe.storage.rendering.RenderRequest` of these arguments."""
    from fluxprobe.storage.rendering import parse_render

    return parse_render(
        args.rgb if args.rgb is not None else args.image,
        fps=args.fps, start=args.start, step=args.step, n_frames=args.frames, zoom=args.zoom,
        gains=args.gains if args.rgb is not None else None, method=args.method,
        scan_path=args.scan, bin_s=args.bin, norm=args.norm, gamma=args.gamma, gain=args.gain,
        cmap=args.cmap, scale=args.scale, display_fps=args.display_fps,
        scale_bar=not args.no_scale_bar,
    )  # fmt: skip


def run(args: argparse.Namespace) -> int:
    from fluxprobe.storage.rendering import render, write_render

    req = request(args)
    out = write_render(render(req), req, args.output)
    what = "RGB frames" if req.rgb else "frames"
    if req.zoom is not None:
        a, b = req.zoom
        print(f"{out}: zoom through {len(req.fps)} frame rates {a:g} … {b:g} fps from "
              f"{float(req.start[0]):g} s ({req.method})")  # fmt: skip
    else:
        rates = ", ".join(f"{float(f):.6g}" for f in req.fps)
        print(f"{out}: {req.n_frames} {what} at {rates} fps ({req.method})")
    return 0
