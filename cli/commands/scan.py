"""``fluxprobe scan``: a 2-D galvo raster scan, one TDC measurement per pixel, into a store.

For every pixel in scan order the galvos move (serial driver; by default the simulated
controller on a pseudo-terminal, which points the simulated lab), settle, and the TDC
measures ``--dwell`` seconds; the pixel's photons go to a :class:`storage.ScanWriter`
store.  ``--resume`` continues an incomplete store from its first missing pixel.  A USB
disconnect or a serial timeout keeps every finished pixel, records the fault in the
store's ``events`` and exits non-zero with one line saying how to resume.  The run is
:func:`fluxprobe.lab.run_scan`, the one the daemon runs; each pixel keeps the photons of
the detector input (1).
"""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from fluxprobe.lab.runs import PixelProgress

from ._common import positive_float


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "scan",
        help="raster-scan the galvos and record one photon stream per pixel into a store",
        description="Scan an NX x NY grid of galvo positions, measuring --dwell seconds per "
        "pixel, into a scan store (Zarr).  Without --config the simulated galvo, TDC and lab "
        "are used.",
    )
    p.add_argument("--nx", type=int, required=True, help="pixels per row")
    p.add_argument("--ny", type=int, required=True, help="rows")
    p.add_argument(
        "--dwell",
        type=positive_float,
        required=True,
        metavar="SECONDS",
        help="exposure per pixel (whole milliseconds)",
    )
    p.add_argument(
        "--scene",
        default=None,
        metavar="FILE|NAME",
        help="simulated lab: fan (default), bottle, a packaged scene or a file",
    )
    p.add_argument("--config", default=None, metavar="FILE", help="devices config")
    p.add_argument(
        "--filter",
        choices=("none", "red", "green", "blue"),
        default=None,
        help="colour filter in front of the SPAD (default the config's, none); the "
        "simulated fan scene renders its colours through it",
    )
    p.add_argument(
        "--x-range",
        default=None,
        metavar="A,B",
        help="galvo x of the first and last column, degrees (default: the "
        "scene's; write --x-range=-5,5 for negative numbers)",
    )
    p.add_argument(
        "--y-range",
        default=None,
        metavar="A,B",
        help="galvo y of the first and last row, degrees (default: the scene's)",
    )
    p.add_argument("--pattern", choices=("raster", "serpentine"), default="raster")
    p.add_argument(
        "--settle",
        type=float,
        default=0.0,
        metavar="SECONDS",
        help="extra wait after the galvos report settled (default 0)",
    )
    p.add_argument("--fast", action="store_true", help="simulated TDC: do not pace in real time")
    p.add_argument("--resume", action="store_true", help="continue an incomplete store")
    p.add_argument("--overwrite", action="store_true", help="replace an existing store")
    p.add_argument("--output", "-o", required=True, metavar="STORE")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from fluxprobe.drivers.tdc import check_exposure
    from fluxprobe.errors import DeviceError, InputError
    from fluxprobe.lab import ScanRequest, StoreOptions, run_scan

    from ._common import Progress
    from ._hardware import open_lab, parse_pair, quiet_library_logs

    quiet_library_logs()

    if args.nx < 1 or args.ny < 1:
        raise InputError(f"--nx and --ny must be >= 1, got {args.nx} x {args.ny}")
    if args.nx * args.ny > 10**7:
        raise InputError(f"{args.nx} x {args.ny} pixels is more than 10^7")
    if not args.settle >= 0:
        raise InputError(f"--settle must be >= 0 seconds, got {args.settle}")
    check_exposure(args.dwell, "--dwell")
    if args.resume and args.overwrite:
        raise InputError("--resume and --overwrite are exclusive")
    x_arg = parse_pair(args.x_range, "--x-range") if args.x_range else None
    y_arg = parse_pair(args.y_range, "--y-range") if args.y_range else None
    out = Path(args.output)
    resume = False
    if out.exists() and not args.overwrite:
        if not args.resume:
            raise InputError(
                f"store {str(out)!r} exists; give --resume to continue it or "
                "--overwrite to replace it"
            )
        resume = True
    with open_lab(args, need_galvo=True) as lab:
        if (x_arg is None or y_arg is None) and lab.scene is None:
            raise InputError("give --x-range and --y-range for a real scanner")
        bar = Progress("scan", enabled=False if args.quiet else None, unit="pix")
        first: list[int] = []

        def on_pixel(p: PixelProgress) -> None:
            if not first:
                first.append(p.index)
            bar(p.index + 1 - first[0], p.n_pixels - first[0])

        try:
            request = ScanRequest(
                args.nx,
                args.ny,
                args.dwell,
                pattern=args.pattern,
                x_range=x_arg,
                y_range=y_arg,
                settle_s=args.settle,
                filter=args.filter,
            )
            store = StoreOptions(resume=resume, overwrite=args.overwrite)
            res = run_scan(lab, out, request, store, on_pixel=on_pixel)
        finally:
            bar.close()
    n = args.nx * args.ny
    if res.state == "failed":
        raise DeviceError(
            f"{(res.fault or 'fault').replace('_', ' ')} at pixel {res.fault_pixel}: "
            f"{res.pixels_done} of {n} pixels kept in {out} (rerun with --resume): {res.detail}"
        )
    state = "complete" if res.ok else f"INCOMPLETE: {res.records_lost} records lost"
    print(
        f"{res.pixels_this_run} pixels ({args.nx} x {args.ny}, {args.dwell:g} s each), "
        f"{res.photons} photons -> {args.output} ({state})"
    )
    return 0 if res.ok and res.pixels_done == n else 1
