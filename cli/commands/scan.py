"""``fluxprobe scan``: a 2-D galvo raster scan, one TDC measurement per pixel, into a store.

For every pixel in scan order the galvos move (serial driver; by default the simulated
controller on a pseudo-terminal, which points the simulated lab), settle, and the TDC
measures ``--dwell`` seconds; the pixel's photons go to a :class:`storage.ScanWriter`
store.  ``--resume`` continues an incomplete store from its first missing pixel.  A USB
disconnect or a serial timeout keeps every finished pixel, records the fault in the
store's ``events`` and exits non-zero with one line saying how to resume.
"""

from __future__ import annotations

from ._common import positive_float


def register(sub) -> None:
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


def grid_positions(nx: int, ny: int, pattern: str, x_range, y_range):
    """Galvo (x, y) of every pixel in scan order, degrees: float64[nx·ny, 2]."""
    import numpy as np

    from fluxprobe.storage import scan_order

    ix, iy = scan_order(nx, ny, pattern)
    xs = np.linspace(x_range[0], x_range[1], nx) if nx > 1 else np.array([x_range[0]])
    ys = np.linspace(y_range[0], y_range[1], ny) if ny > 1 else np.array([y_range[0]])
    return np.stack([xs[ix], ys[iy]], axis=1)


def _open_writer(args, q, x_range, y_range, metadata):
    from pathlib import Path

    from fluxprobe.errors import InputError
    from fluxprobe.storage import ScanWriter, open_scan

    out = Path(args.output)
    if out.exists() and not args.overwrite:
        if not args.resume:
            raise InputError(
                f"store {str(out)!r} exists; give --resume to continue it or "
                "--overwrite to replace it"
            )
        rd = open_scan(out)
        want = {"nx": args.nx, "ny": args.ny, "pattern": args.pattern}
        have = (
            {"nx": rd.attrs.get("nx"), "ny": rd.attrs.get("ny"), "pattern": rd.attrs.get("pattern")}
            if hasattr(rd, "attrs")
            else want
        )
        if have != want or abs(rd.dwell_time_s - args.dwell) > 1e-12:
            raise InputError(
                f"store {str(out)!r} was started with {have}, dwell "
                f"{rd.dwell_time_s:g} s; resume with the same grid"
            )
        if rd.complete:
            raise InputError(f"store {str(out)!r} is already complete")
        return ScanWriter.resume(out)
    return ScanWriter(
        out,
        args.nx,
        args.ny,
        q,
        args.dwell,
        pattern=args.pattern,
        x_range=x_range,
        y_range=y_range,
        metadata=metadata,
        overwrite=args.overwrite,
    )


def run(args) -> int:
    from fluxprobe.drivers.tdc import check_exposure
    from fluxprobe.errors import DeviceError, InputError

    from ._common import Progress
    from ._hardware import (
        Devices,
        fault_kind,
        load_config,
        parse_pair,
        quiet_library_logs,
    )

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
    config = load_config(args.config)
    dev = Devices(config, scene=args.scene, fast=args.fast, need_galvo=True)
    try:
        lab = dev.lab
        x_range = x_arg or (lab.x_range_deg if lab is not None else None)
        y_range = y_arg or (lab.y_range_deg if lab is not None else None)
        if x_range is None or y_range is None:
            raise InputError("give --x-range and --y-range for a real scanner")
        limits = dev.galvo.limits()
        for x, y in ((x_range[0], y_range[0]), (x_range[1], y_range[1])):
            limits.check(x, y)
        metadata = {
            "device": dev.device_metadata(),
            "dead_time_s": dev.dead_time_s,
            "scene": dev.scene_metadata(),
            "settle_s": args.settle,
            "position_units": "deg",
        }
        writer = _open_writer(args, dev.tdc.resolution_s, x_range, y_range, metadata)
        pos = grid_positions(args.nx, args.ny, args.pattern, x_range, y_range)
        n = args.nx * args.ny
        start = writer.pixels_done
        bar = Progress("scan", enabled=False if args.quiet else None, unit="pix")
        photons = lost = 0
        channel = 1
        i = start
        try:
            for i in range(start, n):
                x, y = float(pos[i, 0]), float(pos[i, 1])
                stage = "galvo"
                dev.move(x, y, args.settle)
                stage = "tdc"
                events, stats = dev.tdc.acquire(args.dwell)
                ticks = events.ticks[events.channels == channel]
                if not stats.complete:
                    lost += stats.records_lost
                    writer.record_event(
                        "fifo_overrun", {"pixel": i, "records_lost": stats.records_lost}
                    )
                writer.write_pixel(i, ticks, position=(x, y))
                photons += int(ticks.size)
                bar(i + 1 - start, n - start)
        except DeviceError as exc:
            kind = fault_kind(exc)
            kind = (
                {"device_timeout": "serial_timeout"}.get(kind, kind) if stage == "galvo" else kind
            )
            writer.record_event(kind, {"pixel": i, "detail": str(exc)})
            done = writer.pixels_done
            writer.close(complete=False)
            bar.close()
            raise DeviceError(
                f"{kind.replace('_', ' ')} at pixel {i}: {done} of {n} pixels "
                f"kept in {args.output} (rerun with --resume): "
                f"{str(exc).splitlines()[0]}"
            ) from None
        except BaseException:
            writer.record_event("aborted", {"pixel": i})
            writer.close(complete=False)
            raise
        writer.close(complete=lost == 0)
        bar.close()
    finally:
        dev.close()
    state = "complete" if lost == 0 else f"INCOMPLETE: {lost} records lost"
    print(
        f"{n - start} pixels ({args.nx} x {args.ny}, {args.dwell:g} s each), {photons} "
        f"photons -> {args.output} ({state})"
    )
    return 0 if lost == 0 else 1
