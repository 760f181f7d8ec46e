"""``fluxprobe render IMAGE.zarr --fps F --start T0 --frames N -o OUT``: video frames.

Each pixel's flux is integrated exactly over consecutive frame intervals
(:func:`fluxprobe.storage.imaging.render_image`); ``OUT.npy`` holds the raw frames
(float64 [N, ny, nx], mean photons/s), ``OUT.gif``, ``OUT.mp4`` (needs ffmpeg) or a folder
the tone-mapped video (:func:`fluxprobe.storage.video.write_frames`).  ``--method
histogram`` renders the TCSPC baseline from the image's scan (seed Fig. 13).
"""

from __future__ import annotations

from ._common import positive_float


def _norm(text: str):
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


def register(sub) -> None:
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
    p.add_argument("--method", choices=("probing", "histogram"), default="probing")
    p.add_argument("--scan", default=None, help="scan store for --method histogram")
    p.add_argument("--bin", type=positive_float, default=4e-12, help="histogram bin (s)")
    p.add_argument("--norm", type=_norm, default="max", help="'max' or a percentile (99.5)")
    p.add_argument("--gamma", type=positive_float, default=1 / 2.2)
    p.add_argument("--gain", type=positive_float, default=1.0)
    p.add_argument("--cmap", default="inferno", help="matplotlib colour map")
    p.add_argument("--scale", type=int, default=8, help="pixels per image pixel (8)")
    p.add_argument("--display-fps", type=positive_float, default=10.0)
    p.set_defaults(func=run)


def _exact(text: str, what: str):
    from fractions import Fraction

    from fluxprobe.errors import InputError

    try:
        v = Fraction(text)
    except (ValueError, ZeroDivisionError):
        raise InputError(f"{what} must be a number, got {text!r}") from None
    return v


def _label(fps) -> str:
    v = float(fps)
    for unit, scale in (("Tfps", 1e12), ("Gfps", 1e9), ("Mfps", 1e6), ("kfps", 1e3)):
        if v >= scale:
            return f"{v / scale:g} {unit}"
    return f"{v:g} fps"


def run(args) -> int:
    from pathlib import Path

    from fluxprobe.errors import InputError
    from fluxprobe.storage.imaging import render_frames
    from fluxprobe.storage.video import write_frames, write_sheet

    if args.zoom is not None:
        return _zoom(args)
    if args.fps is None:
        raise InputError("give --fps (or --zoom FPS0:FPS1)")
    rates = [_exact(v, "--fps") for v in args.fps.split(",")]
    starts = [_exact(v, "--start") for v in args.start.split(",")]
    if any(f <= 0 for f in rates):
        raise InputError("--fps must be positive")
    if len(starts) == 1:
        starts = starts * len(rates)
    if len(starts) != len(rates):
        raise InputError(f"{len(rates)} frame rates need 1 or {len(rates)} --start values")
    if args.scale < 1:
        raise InputError("--scale must be ≥ 1")
    if len(rates) > 1 and Path(args.output).suffix.lower() != ".png":
        raise InputError("several --fps values are written as one .png sheet")
    steps = [None] * len(rates)
    if args.step is not None:
        steps = [_exact(v, "--step") for v in args.step.split(",")]
        if len(steps) == 1:
            steps = steps * len(rates)
        if len(steps) != len(rates) or any(v <= 0 for v in steps):
            raise InputError(f"--step needs 1 or {len(rates)} positive values")
    if args.rgb is not None:
        return _rgb(args, rates, starts)
    seqs, times = [], []
    for fps, start, step in zip(rates, starts, steps):
        fr, t = render_frames(
            args.image, fps=fps, start_s=start, n_frames=args.frames, step_s=step,
            method=args.method, scan_path=args.scan, bin_s=args.bin,
        )  # fmt: skip
        seqs.append(fr)
        times.append(t)
    if len(rates) > 1 or Path(args.output).suffix.lower() == ".png" and args.frames > 1:
        out = write_sheet(
            args.output, seqs, times_s=times, labels=[_label(f) for f in rates],
            norm=args.norm, gamma=args.gamma, gain=args.gain, cmap=args.cmap, scale=args.scale,
        )  # fmt: skip
    else:
        out = write_frames(
            args.output, seqs[0], times_s=times[0], fps_display=args.display_fps,
            norm=args.norm, gamma=args.gamma, gain=args.gain, cmap=args.cmap, scale=args.scale,
        )  # fmt: skip
    rates_txt = ", ".join(f"{float(f):.6g}" for f in rates)
    print(f"{out}: {args.frames} frames at {rates_txt} fps ({args.method})")
    return 0


def _zoom(args) -> int:
    import math

    import numpy as np

    from fluxprobe.errors import InputError
    from fluxprobe.storage.imaging import render_image
    from fluxprobe.storage.video import write_frames

    try:
        a, b = (float(v) for v in args.zoom.split(":"))
    except ValueError:
        raise InputError(f"--zoom must be FPS0:FPS1, got {args.zoom!r}") from None
    if not (a > 0 and b > 0 and math.isfinite(a) and math.isfinite(b)):
        raise InputError("--zoom frame rates must be positive")
    if args.frames < 2:
        raise InputError("--zoom needs --frames ≥ 2")
    start = _exact(args.start.split(",")[0], "--start")
    rates = [
        _exact(repr(float(f"{a * (b / a) ** (k / (args.frames - 1)):.6g}")), "rate")
        for k in range(args.frames)
    ]
    frames = np.concatenate(
        [
            render_image(
                args.image, fps=f, start_s=start, n_frames=1, method=args.method,
                scan_path=args.scan, bin_s=args.bin,
            )
            for f in rates
        ]
    )  # fmt: skip
    out = write_frames(
        args.output, frames, times_s=np.full(len(rates), float(start)),
        fps_display=args.display_fps, norm=args.norm, gamma=args.gamma, gain=args.gain,
        cmap=args.cmap, scale=args.scale, labels=[_label(f) for f in rates], each=True,
    )  # fmt: skip
    print(f"{out}: zoom through {len(rates)} frame rates {a:g} … {b:g} fps from {float(start):g} s")
    return 0


def _rgb(args, rates, starts) -> int:
    import numpy as np

    from fluxprobe.errors import InputError
    from fluxprobe.probing.imaging import frame_times
    from fluxprobe.storage.imaging import render_image
    from fluxprobe.storage.video import write_frames

    try:
        gains = [float(v) for v in args.gains.split(",")]
    except ValueError:
        raise InputError(f"--gains must be three numbers, got {args.gains!r}") from None
    if len(gains) != 3 or any(not g >= 0 for g in gains):
        raise InputError(f"--gains must be three non-negative numbers, got {args.gains!r}")
    if len(rates) != 1:
        raise InputError("--rgb renders one frame rate")
    chans = [
        g * render_image(
            path, fps=rates[0], start_s=starts[0], n_frames=args.frames, method=args.method,
            bin_s=args.bin,
        )
        for path, g in zip(args.rgb, gains)
    ]  # fmt: skip
    if len({c.shape for c in chans}) != 1:
        raise InputError("the three --rgb image stores have different sizes")
    frames = np.stack(chans, axis=-1)
    times = frame_times(starts[0], rates[0], args.frames)[0]
    out = write_frames(
        args.output, frames, times_s=times, fps_display=args.display_fps, norm=args.norm,
        gamma=args.gamma, gain=args.gain, scale=args.scale,
    )  # fmt: skip
    print(f"{out}: {args.frames} RGB frames at {float(rates[0]):.6g} fps")
    return 0
