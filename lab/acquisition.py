"""The acquisition run: one photon stream from the TDC into an acquisition store."""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from fluxprobe.errors import DeviceError, StorageError
from fluxprobe.probing.phase import exact_resolution

from .checks import check_acquisition_request
from .devices import Lab, fault_kind
from .runs import AcquisitionProgress, RunControl, RunResult, close_unwritable, first_line

__all__ = ["run_acquisition"]


def run_acquisition(
    lab: Lab,
    path: str | Path,
    exposure_s: float,
    *,
    channels: Sequence[int] | None = None,
    position: tuple[float, float] | None = None,
    metadata: dict[str, Any] | None = None,
    flush_interval_s: float = 0.5,
    overwrite: bool = False,
    control: RunControl | None = None,
    on_progress: Callable[[AcquisitionProgress], None] | None = None,
    progress_interval_s: float = 0.1,
) -> RunResult:
    """Record ``exposure_s`` seconds of T2 events from the lab's TDC into a store.

    Parameters
    ----------
    lab : Lab
        Open devices.
    path : str or Path
        Acquisition store to create.
    exposure_s : float
        Measurement length, whole milliseconds.
    channels : sequence of int, optional
        Keep only photons of these TDC inputs (default: every input). Markers are kept.
    position : (float, float), optional
        Point the galvos here first, degrees (None: where they are).
    metadata : dict, optional
        Further store attributes.
    control : RunControl, optional
        ``stop`` ends early with a whole, shorter store; ``interrupt`` / ``abort`` end it
        leaving an incomplete one.
    on_progress : callable, optional
        Called with an :class:`AcquisitionProgress`.

    Returns
    -------
    RunResult
    """
    from fluxprobe.storage import AcquisitionWriter

    channels = check_acquisition_request(  # the daemon checks the same at submission
        exposure_s,
        channels,
        position,
        lab.galvo_limits if lab.galvo is not None else None,
        has_galvo=lab.galvo is not None,
    )
    control = control or RunControl()
    lab.point(position)
    tdc = lab.tdc
    q = tdc.resolution_s
    md = lab.metadata(
        position_deg=list(lab.position) if lab.galvo is not None else None,
        requested_exposure_s=exposure_s,
        channels_kept=list(channels) if channels else None,
        **(metadata or {}),
    )
    writer = AcquisitionWriter(
        path, q, metadata=md, flush_interval_s=flush_interval_s, overwrite=overwrite
    )
    stop_tick = int(round(exposure_s * 1000) / (1000 * exact_resolution(q)))
    keep = np.asarray(sorted(set(channels)), dtype=np.uint8) if channels else None
    photons = markers = lost_booked = 0
    per_ch: dict[int, int] = {}
    last_report, last_exp = time.monotonic(), 0
    ended = None  # "stopped" / "interrupted" / "aborted" when ended early

    def report(finished: bool) -> None:
        nonlocal last_report, last_exp, per_ch
        if on_progress is None:
            return
        now = time.monotonic()
        if not finished and now - last_report < progress_interval_s:
            return
        exp = writer.exposure_ticks
        on_progress(
            AcquisitionProgress(
                photons=photons,
                markers=markers,
                device_s=exp * q,
                exposure_s=exposure_s,
                records_lost=tdc.stats.records_lost,
                channel_counts=per_ch,
                interval_s=(exp - last_exp) * q,
                finished=finished,
            )
        )
        last_report, last_exp, per_ch = now, exp, {}

    try:
        tdc.start(exposure_s)
        while True:
            batch = tdc.read_events(timeout_s=0.5)
            ticks, chans = batch.ticks, batch.channels
            if keep is not None and ticks.size:
                m = np.isin(chans, keep)
                ticks, chans = ticks[m], chans[m]
            if ticks.size:
                writer.append(ticks, chans)
                photons += int(ticks.size)
                for c, n in zip(*np.unique(chans, return_counts=True)):
                    per_ch[int(c)] = per_ch.get(int(c), 0) + int(n)
            if batch.marker_ticks.size:  # the lab's markers, as the TDC recorded them
                writer.append_markers(batch.marker_ticks, batch.marker_bits)
                markers += int(batch.marker_ticks.size)
            if batch.overflows:
                writer.add_overflows(batch.overflows)
            if batch.records_lost:
                writer.add_lost_records(batch.records_lost)
                lost_booked += batch.records_lost
                writer.record_event("fifo_overrun", {"records_lost": batch.records_lost})
            report(batch.finished)
            if batch.finished:
                break
            ended = control.halted() or ("stopped" if control.stopping else None)
            if ended:
                break
        stats = tdc.stop()
    except DeviceError as exc:
        kind = fault_kind(exc)
        writer.record_event(kind, str(exc))
        lost = tdc.stats.records_lost
        if lost > lost_booked:
            writer.add_lost_records(lost - lost_booked)
        exp = writer.exposure_ticks * q
        writer.close(complete=False)
        report(True)
        return RunResult(
            "failed",
            photons=photons,
            markers=markers,
            records_lost=lost,
            exposure_s=exp,
            fault=kind,
            detail=first_line(exc),
            error=f"{kind.replace('_', ' ')} after {photons} photons ({exp:.3f} s); kept in "
            f"{path} (incomplete): {first_line(exc)}",
        )
    except StorageError as exc:  # the store cannot be written (e.g. the disk is full)
        with contextlib.suppress(Exception):
            tdc.stop()
        kept = close_unwritable(writer, exc)
        report(True)
        return RunResult(
            "failed",
            photons=kept,
            markers=markers,
            records_lost=tdc.stats.records_lost,
            exposure_s=writer.exposure_ticks * q,
            fault="storage_error",
            detail=first_line(exc),
            error=f"the store cannot be written after {photons} photons; {kept} up to the "
            f"last flush kept (incomplete): {first_line(exc)}",
        )
    except BaseException:
        writer.record_event("aborted", "interrupted")
        writer.close(complete=False)
        raise
    result = RunResult(
        "complete",
        photons=photons,
        markers=markers,
        overflows=stats.overflows,
        records_lost=stats.records_lost,
    )
    if ended:
        writer.record_event("stopped", {"reason": ended})
        result.exposure_s = writer.exposure_ticks * q
        # a stopped run is a shorter, whole one; an interrupted one stays incomplete
        result.state = "interrupted" if ended == "interrupted" else "stopped"
        writer.close(complete=ended != "interrupted")
        return result
    writer.set_exposure(max(stop_tick, writer.exposure_ticks))
    result.exposure_s = exposure_s
    if not stats.complete:
        writer.record_event(
            "incomplete", {"records_lost": stats.records_lost, "loss_exact": stats.loss_exact}
        )
        result.state = "incomplete"
        result.error = f"{stats.records_lost} records lost (FIFO overrun)"
    writer.close(complete=stats.complete)
    return result
