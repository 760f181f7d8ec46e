"""``fluxprobe nlos STREAM -o VIDEO``: a raster projector's video from one pixel (seed E.4).

The stream (or a RESULT.json of it) is probed up to ``--fmax`` at the 1/W step with
α = 0.3 % (the seed's choice for NLOS), the projector's refresh rate is estimated from the
detected lines near ``--nominal-rate`` and refined by frame stability, the frame start is
found from the dark retrace rows, and the flux is resampled on the raster including
retrace (:mod:`fluxprobe.probing.nlos`).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TYPE_CHECKING

from fluxprobe.errors import InputError

if TYPE_CHECKING:
    import numpy.typing as npt

    from fluxprobe.probing.flux import FluxFunction
    from fluxprobe.probing.stream import Stream

from ._common import DEFAULT_CAP, exact_seconds, help_fields, load_stream, positive_float, si_float


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "nlos",
        help="passive NLOS video: a raster projector's frames from one stream",
        description="Reconstruct the video a raster-scanning projector plays from the flux "
        "of one pixel that sees its light (seed E.4): refresh rate from the detected lines, "
        "refined by frame stability, frame start from the retrace, exact resampling on the "
        "raster including retrace.  Writes OUT.npy (raw frames, photons/s, float64 "
        "[frames, rows, cols]), OUT.gif or a folder of PNGs, and OUT.json (how).",
    )
    p.add_argument("input", help="a stream (.npy/.ptu/.pt3/store) or its RESULT.json")
    p.add_argument("--output", "-o", required=True, metavar="OUT.npy|OUT.gif|DIR")
    p.add_argument("--resolution", default=None, metavar="SECONDS", help="tick (for .npy)")
    p.add_argument("--channel", type=int, default=None, help="detector channel (0-based)")
    p.add_argument(
        "--nominal-rate",
        type=positive_float,
        default=60.0,
        metavar="HZ",
        help="nominal refresh rate; the rate is searched within --rate-range of it (60)",
    )
    p.add_argument(
        "--rate-range",
        type=positive_float,
        default=0.05,
        help="relative search range around the nominal rate (0.05)",
    )
    p.add_argument(
        "--rate", type=positive_float, default=None, metavar="HZ", help="use this refresh rate"
    )
    p.add_argument("--no-refine", action="store_true", help="skip the stability refinement")
    p.add_argument(
        "--raster",
        default="1280x920",
        metavar="COLSxROWS",
        help="slots per frame including retrace (1280x920)",
    )
    p.add_argument(
        "--visible", default="1280x720", metavar="COLSxROWS", help="visible part (1280x720)"
    )
    p.add_argument("--odd-rows", action="store_true", help="keep only the odd rows")
    p.add_argument("--frames", type=int, default=None, help="number of frames (default: all)")
    p.add_argument("--first-frame", type=int, default=0, help="first frame to write")
    p.add_argument(
        "--fmax", type=positive_float, default=40e6, metavar="HZ", help="probe up to (40e6)"
    )
    p.add_argument("--alpha", type=si_float, default=0.003, help="CFAR α (0.003)")
    cap = p.add_argument(
        "--max-frequencies",
        type=si_float,
        default=None,
        metavar="N",
        help="refuse probing more than N frequencies (default %(cap)s)",
    )
    help_fields(cap, cap=DEFAULT_CAP)
    p.add_argument("--quiet", "-q", action="store_true")
    p.set_defaults(func=run)


def _flux_and_exposure(args: argparse.Namespace) -> tuple[FluxFunction, float, Stream | None]:
    from fluxprobe.probing.flux import FluxFunction  # deferred: fast CLI startup

    path = Path(args.input)
    if path.suffix.lower() == ".json":
        try:
            result = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise InputError(f"cannot read result {args.input!r}: {exc}") from None
        if not isinstance(result, dict) or "components" not in result or "exposure" not in result:
            raise InputError(f"{args.input}: not a RESULT.json of one stream")
        return FluxFunction.from_result(result), float(result["exposure"]), None
    from fluxprobe.probing.pipeline import ProbeRequest, run_probe  # deferred: fast CLI startup

    res_s = exact_seconds(args.resolution) if args.resolution else None
    stream = load_stream(str(path), resolution_s=res_s, channel=args.channel)
    w = float(stream.exposure_s)
    # deferred: fast CLI startup
    from fluxprobe.storage.pipeline import DEFAULT_MAX_FREQUENCIES, check_work

    limit = args.max_frequencies or DEFAULT_MAX_FREQUENCIES
    request = ProbeRequest.build(
        names="cli",
        bands=[f"0:{args.fmax!r}:{1.0 / w!r}"],
        alpha=args.alpha,
        max_frequencies=limit,
    )
    check_work(
        request,
        stream.resolution_s,
        w,
        limit=request.max_frequencies or limit,
        exposure_source=stream.exposure_source,
    )
    result = run_probe(stream, request)
    return FluxFunction.from_result(result), w, stream


def write_video(frames: npt.ArrayLike, out: str) -> list[str]:
    """Raw frames to ``.npy``; min–max scaled, gamma 1/2.2 8-bit frames to ``.gif`` or to a
    folder of PNGs. Returns the paths written."""
    import numpy as np  # deferred: fast CLI startup, heavy (numpy)
    from PIL import Image  # deferred: fast CLI startup, heavy (Pillow), images only

    p = Path(out)
    vid = np.clip(np.asarray(frames, dtype=np.float64), 0, None)
    hi = float(np.percentile(vid, 99.5)) or 1.0
    img = (255 * np.clip(vid / hi, 0, 1) ** (1 / 2.2)).astype(np.uint8)
    suffix = p.suffix.lower()
    p.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".npy":
        np.save(p, np.asarray(frames, dtype=np.float64))
        return [str(p)]
    if suffix == ".gif":
        np.save(p.with_suffix(".npy"), np.asarray(frames, dtype=np.float64))
        ims = [Image.fromarray(f) for f in img]
        ims[0].save(p, save_all=True, append_images=ims[1:], duration=100, loop=0)
        return [str(p), str(p.with_suffix(".npy"))]
    if suffix:
        raise InputError(f"--output must be OUT.npy, OUT.gif or a folder, got {out!r}")
    p.mkdir(exist_ok=True)
    np.save(p / "frames.npy", np.asarray(frames, dtype=np.float64))
    for i, f in enumerate(img):
        Image.fromarray(f).save(p / f"frame{i:05d}.png")
    return [str(p)]


def run(args: argparse.Namespace) -> int:
    from fluxprobe.probing import nlos  # deferred: fast CLI startup

    raster = nlos.parse_raster(args.raster, args.visible)
    flux, exposure_s, stream = _flux_and_exposure(args)
    video = nlos.reconstruct_video(
        flux,
        raster,
        exposure_s=exposure_s,
        nominal_hz=args.nominal_rate,
        rel_range=args.rate_range,
        rate_hz=args.rate,
        refine=not args.no_refine,
        n_frames=args.frames,
        first_frame=args.first_frame,
        odd_rows=args.odd_rows,
    )
    written = write_video(video.frames, args.output)
    out = Path(args.output)
    info_path = out.with_suffix(".json") if out.suffix else out / "video.json"
    info = {
        "input": str(args.input),
        "rate_hz": video.rate_hz,
        "start_s": video.start_s,
        "frames": list(video.frames.shape),
        "odd_rows": bool(args.odd_rows),
        **video.info,
    }
    info_path.write_text(json.dumps(info, indent=1) + "\n")
    if not args.quiet:
        print(
            f"{video.frames.shape[0]} frames of {video.frames.shape[2]}x{video.frames.shape[1]}"
            f" at {video.rate_hz:.9g} Hz (frame start {video.start_s * 1e6:.3f} µs) -> "
            + ", ".join(written)
        )
    return 0
