"""``fluxprobe acquire``: record one photon stream from the TDC into an acquisition store.

The TDC is the configured one (``--config``), by default the simulated PicoHarp on the
pyusb path fed by the simulated lab (``--scene``, default the fan of E.3.1), paced in
real time like hardware (``--fast``: as fast as the host reads).  Records stream into an
:class:`storage.AcquisitionWriter` that commits every ``--flush-interval`` seconds, so a
reader in another process sees the store grow and a crash loses at most that much.  A
device fault (USB disconnect, timeout) keeps everything received, records the fault in
the store's ``events``, marks it incomplete and exits non-zero with one line.
"""

from __future__ import annotations

from ._common import positive_float


def register(sub) -> None:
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
        help="devices config (JSON/YAML: tdc, galvo, tdc_settings sections)",
    )
    p.add_argument(
        "--position", default=None, metavar="X,Y", help="point the galvos here first (degrees)"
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
        import time

        self.exposure_s = exposure_s
        self.enabled = enabled and sys.stderr.isatty()
        self.t0 = time.monotonic()
        self.last = 0.0

    def __call__(self, photons: int, device_s: float, lost: int, final: bool = False) -> None:
        import sys
        import time

        if not self.enabled:
            return
        now = time.monotonic()
        if not final and now - self.last < 0.2:
            return
        self.last = now
        rate = photons / device_s if device_s > 0 else 0.0
        sys.stderr.write(
            f"\racquire {device_s:7.2f}/{self.exposure_s:g} s  {photons:>12,} "
            f"photons  {rate:10.4g} cps  lost {lost}   "
        )
        if final:
            sys.stderr.write("\n")
        sys.stderr.flush()


def run(args) -> int:
    from pathlib import Path

    from fluxprobe.drivers.tdc import check_exposure
    from fluxprobe.errors import DeviceError, InputError
    from fluxprobe.probing.phase import exact_resolution
    from fluxprobe.storage import AcquisitionWriter

    from ._hardware import (
        Devices,
        fault_kind,
        load_config,
        parse_pair,
        quiet_library_logs,
    )

    quiet_library_logs()

    check_exposure(args.exposure, "--exposure")
    position = parse_pair(args.position, "--position") if args.position else None
    out = Path(args.output)
    if out.exists() and not args.overwrite:
        raise InputError(f"store {str(out)!r} exists; give --overwrite to replace it")
    config = load_config(args.config)
    dev = Devices(config, scene=args.scene, fast=args.fast, need_galvo=position is not None)
    try:
        if position is not None:
            dev.move(*position, settle_s=0.0)
        elif dev.source is not None:
            dev.source.set_position(0.0, 0.0)
        tdc = dev.tdc
        q = tdc.resolution_s
        metadata = {
            "device": dev.device_metadata(),
            "dead_time_s": dev.dead_time_s,
            "scene": dev.scene_metadata(),
            "position_deg": list(position) if position is not None else None,
            "requested_exposure_s": args.exposure,
        }
        writer = AcquisitionWriter(
            out,
            q,
            metadata=metadata,
            flush_interval_s=args.flush_interval,
            overwrite=args.overwrite,
        )
        ms = round(args.exposure * 1000)
        stop_tick = int(ms / (1000 * exact_resolution(q)))
        line = _Line(args.exposure, not args.quiet)
        photons = n_markers = lost_booked = 0
        try:
            tdc.start(args.exposure)
            while True:
                batch = tdc.read_events(timeout_s=0.5)
                if batch.ticks.size:
                    writer.append(batch.ticks, batch.channels)
                    photons += int(batch.ticks.size)
                if batch.marker_ticks.size:
                    writer.append_markers(batch.marker_ticks, batch.marker_bits)
                    n_markers += int(batch.marker_ticks.size)
                if batch.overflows:
                    writer.add_overflows(batch.overflows)
                if batch.records_lost:
                    writer.add_lost_records(batch.records_lost)
                    lost_booked += batch.records_lost
                    writer.record_event("fifo_overrun", {"records_lost": batch.records_lost})
                line(photons, writer.exposure_ticks * q, tdc.stats.records_lost)
                if batch.finished:
                    break
            stats = tdc.stop()
        except DeviceError as exc:
            kind = fault_kind(exc)
            writer.record_event(kind, str(exc))
            lost = tdc.stats.records_lost
            if lost > lost_booked:
                writer.add_lost_records(lost - lost_booked)
            writer.close(complete=False)
            line(photons, writer.exposure_ticks * q, lost, final=True)
            raise DeviceError(
                f"{kind.replace('_', ' ')} after {photons} photons "
                f"({writer.exposure_ticks * q:.3f} s); kept in {out} "
                f"(incomplete): {str(exc).splitlines()[0]}"
            ) from None
        except BaseException:
            writer.record_event("aborted", "interrupted")
            writer.close(complete=False)
            raise
        writer.set_exposure(max(stop_tick, writer.exposure_ticks))
        complete = stats.complete
        if not complete:
            writer.record_event(
                "incomplete", {"records_lost": stats.records_lost, "loss_exact": stats.loss_exact}
            )
        writer.close(complete=complete)
        line(photons, args.exposure, stats.records_lost, final=True)
    finally:
        dev.close()
    rate = photons / args.exposure
    state = "complete" if complete else f"INCOMPLETE: {stats.records_lost} records lost"
    print(
        f"{photons} photons, {n_markers} markers in {args.exposure:g} s "
        f"({rate:.4g} cps), {stats.overflows} overflows -> {out} ({state})"
    )
    return 0 if complete else 1
