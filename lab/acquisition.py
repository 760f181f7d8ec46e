"""The acquisition run: one photon stream from the TDC into an acquisition store."""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from fluxprobe.drivers.tdc import AcquisitionStats, EventBatch
from fluxprobe.errors import DeviceError, StorageError
from fluxprobe.probing.phase import exact_resolution

from .checks import check_acquisition_request
from .devices import Lab, fault_kind
from .runs import (
    AcquisitionProgress,
    AcquisitionRequest,
    RunControl,
    RunResult,
    StoreOptions,
    close_unwritable,
    first_line,
)

__all__ = ["AcquisitionRequest", "run_acquisition"]


class _Acquisition:
    """One acquisition run (the steps of :func:`run_acquisition`): the open writer, the
    counts so far, and the progress reports."""

    def __init__(
        self, lab: Lab, path: str | Path, request: AcquisitionRequest, store: StoreOptions
    ) -> None:
        from fluxprobe.storage import AcquisitionWriter

        exposure_s = request.exposure_s
        channels = check_acquisition_request(  # the daemon checks the same at submission
            exposure_s,
            request.channels,
            request.position,
            lab.galvo_limits if lab.galvo is not None else None,
            has_galvo=lab.galvo is not None,
        )
        self.path, self.exposure_s = path, exposure_s
        lab.point(request.position)
        self.tdc = lab.tdc
        q = self.q = self.tdc.resolution_s
        md = lab.metadata(
            position_deg=list(lab.position) if lab.galvo is not None else None,
            requested_exposure_s=exposure_s,
            channels_kept=list(channels) if channels else None,
            **(store.metadata or {}),
        )
        self.writer = AcquisitionWriter(
            path, q, metadata=md, flush_interval_s=store.flush_interval_s, overwrite=store.overwrite
        )
        self.stop_tick = int(round(exposure_s * 1000) / (1000 * exact_resolution(q)))
        self.keep = np.asarray(sorted(set(channels)), dtype=np.uint8) if channels else None
        self.photons = self.markers = self.lost_booked = 0
        self.per_ch: dict[int, int] = {}
        self.last_report, self.last_exp = time.monotonic(), 0

    def report(
        self,
        finished: bool,
        on_progress: Callable[[AcquisitionProgress], None] | None,
        interval_s: float,
    ) -> None:
        """An :class:`AcquisitionProgress` at most every ``interval_s`` (and at the end)."""
        if on_progress is None:
            return
        now = time.monotonic()
        if not finished and now - self.last_report < interval_s:
            return
        exp, q = self.writer.exposure_ticks, self.q
        on_progress(
            AcquisitionProgress(
                photons=self.photons,
                markers=self.markers,
                device_s=exp * q,
                exposure_s=self.exposure_s,
                records_lost=self.tdc.stats.records_lost,
                channel_counts=self.per_ch,
                interval_s=(exp - self.last_exp) * q,
                finished=finished,
            )
        )
        self.last_report, self.last_exp, self.per_ch = now, exp, {}

    def store(self, batch: EventBatch) -> None:
        """One batch of events into the store: kept photons, markers, overflows, losses."""
        writer = self.writer
        ticks, chans = batch.ticks, batch.channels
        if self.keep is not None and ticks.size:
            m = np.isin(chans, self.keep)
            ticks, chans = ticks[m], chans[m]
        if ticks.size:
            writer.append(ticks, chans)
            self.photons += int(ticks.size)
            for c, n in zip(*np.unique(chans, return_counts=True)):
                self.per_ch[int(c)] = self.per_ch.get(int(c), 0) + int(n)
        if batch.marker_ticks.size:  # the lab's markers, as the TDC recorded them
            writer.append_markers(batch.marker_ticks, batch.marker_bits)
            self.markers += int(batch.marker_ticks.size)
        if batch.overflows:
            writer.add_overflows(batch.overflows)
        if batch.records_lost:
            writer.add_lost_records(batch.records_lost)
            self.lost_booked += batch.records_lost
            writer.record_event("fifo_overrun", {"records_lost": batch.records_lost})

    def device_fault(self, exc: DeviceError) -> RunResult:
        writer, photons = self.writer, self.photons
        kind = fault_kind(exc)
        writer.record_event(kind, str(exc))
        lost = self.tdc.stats.records_lost
        if lost > self.lost_booked:
            writer.add_lost_records(lost - self.lost_booked)
        exp = writer.exposure_ticks * self.q
        writer.close(complete=False)
        return RunResult(
            "failed",
            photons=photons,
            markers=self.markers,
            records_lost=lost,
            exposure_s=exp,
            fault=kind,
            detail=first_line(exc),
            error=f"{kind.replace('_', ' ')} after {photons} photons ({exp:.3f} s); kept in "
            f"{self.path} (incomplete): {first_line(exc)}",
        )

    def unwritable(self, exc: StorageError) -> RunResult:
        with contextlib.suppress(Exception):
            self.tdc.stop()
        kept = close_unwritable(self.writer, exc)
        return RunResult(
            "failed",
            photons=kept,
            markers=self.markers,
            records_lost=self.tdc.stats.records_lost,
            exposure_s=self.writer.exposure_ticks * self.q,
            fault="storage_error",
            detail=first_line(exc),
            error=f"the store cannot be written after {self.photons} photons; {kept} up to "
            f"the last flush kept (incomplete): {first_line(exc)}",
        )

    def finish(self, stats: AcquisitionStats, ended: str | None) -> RunResult:
        """The store closed: a stopped run is a shorter, whole one; an interrupted one
        stays incomplete; a run with records lost is incomplete."""
        writer = self.writer
        result = RunResult(
            "complete",
            photons=self.photons,
            markers=self.markers,
            overflows=stats.overflows,
            records_lost=stats.records_lost,
        )
        if ended:
            writer.record_event("stopped", {"reason": ended})
            result.exposure_s = writer.exposure_ticks * self.q
            result.state = "interrupted" if ended == "interrupted" else "stopped"
            writer.close(complete=ended != "interrupted")
            return result
        writer.set_exposure(max(self.stop_tick, writer.exposure_ticks))
        result.exposure_s = self.exposure_s
        if not stats.complete:
            writer.record_event(
                "incomplete", {"records_lost": stats.records_lost, "loss_exact": stats.loss_exact}
            )
            result.state = "incomplete"
            result.error = f"{stats.records_lost} records lost (FIFO overrun)"
        writer.close(complete=stats.complete)
        return result


def run_acquisition(
    lab: Lab,
    path: str | Path,
    request: AcquisitionRequest,
    store: StoreOptions | None = None,
    *,
    control: RunControl | None = None,
    on_progress: Callable[[AcquisitionProgress], None] | None = None,
    progress_interval_s: float = 0.1,
) -> RunResult:
    """Record ``request.exposure_s`` seconds of T2 events from the lab's TDC into a store.

    Parameters
    ----------
    lab : Lab
        Open devices.
    path : str or Path
        Acquisition store to create.
    request : AcquisitionRequest
        Exposure, channels kept, galvo position, e.g.
        ``run_acquisition(lab, "a.zarr", AcquisitionRequest(0.5, channels=(1,)))``.
    store : StoreOptions, optional
        Overwrite, further metadata, flush interval (``resume`` does not apply).
    control : RunControl, optional
        ``stop`` ends early with a whole, shorter store; ``interrupt`` / ``abort`` end it
        leaving an incomplete one.
    on_progress : callable, optional
        Called with an :class:`AcquisitionProgress`, at most every
        ``progress_interval_s`` seconds and at the end.

    Returns
    -------
    RunResult
    """
    control = control or RunControl()
    run = _Acquisition(lab, path, request, store or StoreOptions())
    tdc = run.tdc
    ended = None  # "stopped" / "interrupted" / "aborted" when ended early
    try:
        tdc.start(request.exposure_s)
        while True:
            batch = tdc.read_events(timeout_s=0.5)
            run.store(batch)
            run.report(batch.finished, on_progress, progress_interval_s)
            if batch.finished:
                break
            ended = control.halted() or ("stopped" if control.stopping else None)
            if ended:
                break
        stats = tdc.stop()
    except DeviceError as exc:
        result = run.device_fault(exc)
        run.report(True, on_progress, progress_interval_s)
        return result
    except StorageError as exc:  # the store cannot be written (e.g. the disk is full)
        result = run.unwritable(exc)
        run.report(True, on_progress, progress_interval_s)
        return result
    except BaseException:
        run.writer.record_event("aborted", "interrupted")
        run.writer.close(complete=False)
        raise
    return run.finish(stats, ended)
