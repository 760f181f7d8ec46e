"""``fluxprobe acquire``: record one photon stream from the TDC into an acquisition store.

The TDC is the configured one (``--config``), by default the simulated PicoHarp on the
pyusb path fed by the simulated lab (``--scene``, default the fan of E.3.1), paced in
real time like hardware (``--fast``: as fast as the host reads).  Records stream into an
:class:`storage.AcquisitionWriter` that commits every ``--flush-interval`` seconds, so a
reader in another process sees the store grow and a crash loses at most that much.  A
device fault (USB disconnect, timeout) keeps everything received, records the fault in
the store's ``events``, marks it incomplete and exits non-zero with one line.  The run
is :func:`fluxprobe.lab.run_acquisition`, the one the daemon runs.
"""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from fluxprobe.lab.runs import AcquisitionProgress

from ._common import positive_float


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "acquire",
        help="record a photon stream from the TDC (simulated lab by default) into a store",
        description="Record --exposure seconds of T2 events from the TDC into an acquisition "
        "store (Zarr).  Without --config the simulated PicoHarp and the simulated lab are "
        "used; --scene picks a lab scene (fan, bottle), a packaged scene or a scene file.",
    )
    p.add_argument(
        "--exposure",
        type=positive_float,
        required=True,
        metavar="SECONDS",
        help="measurement length (whole milliseconds)",
    )
    p.add_argument(
        "--scene",
        default=None,
        metavar="FILE|NAME",
        help="simulated lab: fan (default), bottle, a packaged scene or a file",
    )
    p.add_argument(
        "--config",
        default=None,
        metavar="FILE",
        help="lab config (JSON/YAML: tdc, galvo, tdc_settings, faults, lab_scene; "
        "see fluxprobe.lab)",
    )
    p.add_argument(
        "--position", default=None, metavar="X,Y", help="point the galvos here first (degrees)"
    )
    p.add_argument(
        "--channels",
        default=None,
        metavar="A,B",
        help="keep only photons of these TDC inputs (default: all; markers are kept)",
    )
    p.add_argument("--fast", action="store_true", help="simulated TDC: do not pace in real time")
    p.add_argument(
        "--flush-interval",
        type=positive_float,
        default=0.5,
        metavar="SECONDS",
        help="commit to the store at least this often (default 0.5 s)",
    )
    p.add_argument("--overwrite", action="store_true", help="replace an existing store")
    p.add_argument("--output", "-o", required=True, metavar="STORE")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress line")
    p.set_defaults(func=run)


class _Line:
    """Real-time progress on stderr (only when it is a terminal)."""

    def __init__(self, exposure_s: float, enabled: bool) -> None:
        import sys

        self.exposure_s = exposure_s
        self.enabled = enabled and sys.stderr.isatty()

    def __call__(self, p: AcquisitionProgress) -> None:
        import sys

        if not self.enabled:
            return
        rate = p.photons / p.device_s if p.device_s > 0 else 0.0
        sys.stderr.write(
            f"\racquire {p.device_s:7.2f}/{self.exposure_s:g} s  {p.photons:>12,} "
            f"photons  {rate:10.4g} cps  lost {p.records_lost}   "
        )
        if p.finished:
            sys.stderr.write("\n")
        sys.stderr.flush()


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from fluxprobe.drivers.tdc import check_exposure
    from fluxprobe.errors import DeviceError, InputError
    from fluxprobe.lab import AcquisitionRequest, StoreOptions, run_acquisition

    from ._hardware import open_lab, parse_pair, quiet_library_logs

    quiet_library_logs()

    check_exposure(args.exposure, "--exposure")
    position = parse_pair(args.position, "--position") if args.position else None
    channels = None
    if args.channels:
        try:
            channels = [int(c) for c in args.channels.split(",")]
        except ValueError:
            raise InputError(
                f"--channels must be a comma list of inputs, got {args.channels!r}"
            ) from None
    out = Path(args.output)
    if out.exists() and not args.overwrite:
        raise InputError(f"store {str(out)!r} exists; give --overwrite to replace it")
    with open_lab(args, need_galvo=position is not None) as lab:
        res = run_acquisition(
            lab,
            out,
            AcquisitionRequest(args.exposure, channels=channels, position=position),
            StoreOptions(flush_interval_s=args.flush_interval, overwrite=args.overwrite),
            on_progress=_Line(args.exposure, not args.quiet),
            progress_interval_s=0.2,
        )
    if res.state == "failed":
        raise DeviceError(res.error)
    rate = res.photons / args.exposure
    state = "complete" if res.ok else f"INCOMPLETE: {res.records_lost} records lost"
    print(
        f"{res.photons} photons, {res.markers} markers in {args.exposure:g} s "
        f"({rate:.4g} cps), {res.overflows} overflows -> {out} ({state})"
    )
    return 0 if res.ok else 1
