"""The raster-scan run: one TDC measurement per galvo position into a scan store."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from fluxprobe.errors import DeviceError, InputError, StorageError

from .checks import check_scan_request
from .devices import Lab, fault_kind
from .marker_timing import MarkerTimedPixels

if TYPE_CHECKING:
    from fluxprobe.drivers.tdc import EventBatch
    from fluxprobe.storage import ScanWriter

    from .config import ScanMarkers

from .runs import (
    SYNC_CHANNEL,
    PixelProgress,
    RunControl,
    RunResult,
    ScanRequest,
    StoreOptions,
    close_unwritable,
    first_line,
)

__all__ = ["ScanRequest", "StoreOptions", "run_scan"]

OnPixel = Callable[[PixelProgress], None] | None
OnState = Callable[[str, int], None] | None


def _pixel_markers(events: EventBatch, keep: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A pixel's marker records in the store's codes: the TDC's external markers (bit
    masks 1..15) and the events of the sync input 0 (code 0) unless 0 is a kept channel."""
    mt, mc = events.marker_ticks, events.marker_bits.astype(np.uint8)
    if SYNC_CHANNEL not in keep:
        sync = events.ticks[events.channels == SYNC_CHANNEL]
        if sync.size:
            mt = np.concatenate([mt, sync])
            mc = np.concatenate([mc, np.zeros(sync.size, np.uint8)])
            order = np.argsort(mt, kind="stable")
            mt, mc = mt[order], mc[order]
    return mt, mc


def _scan_writer(
    path: str | Path, req: ScanRequest, q: float, md: dict[str, Any], store: StoreOptions
) -> ScanWriter:
    """The store's writer: a new store, or the incomplete one ``store.resume`` continues
    (same grid, dwell and filter), waiting up to ``resume_lock_wait_s`` for its lock."""
    from fluxprobe.storage import ScanWriter, open_scan

    flush = store.flush_interval_s
    if not store.resume:
        return ScanWriter(
            path,
            req.nx,
            req.ny,
            q,
            req.dwell_s,
            pattern=req.pattern,
            x_range=req.x_range,
            y_range=req.y_range,
            metadata=md,
            flush_interval_s=flush,
            overwrite=store.overwrite,
        )
    rd = open_scan(path)
    have = {"nx": rd.attrs.get("nx"), "ny": rd.attrs.get("ny"), "pattern": rd.attrs.get("pattern")}
    have["filter"] = rd.attrs.get("filter", "none")
    want = {"nx": req.nx, "ny": req.ny, "pattern": req.pattern}
    want["filter"] = md.get("filter", "none")
    if have != want or abs(rd.dwell_time_s - req.dwell_s) > 1e-12:
        raise InputError(
            f"store {str(path)!r} was started with {have}, dwell {rd.dwell_time_s:g} s; "
            "resume with the same grid"
        )
    if rd.complete:
        raise InputError(f"store {str(path)!r} is already complete")
    deadline = time.monotonic() + store.resume_lock_wait_s  # an orphaned writer may hold it
    while True:
        try:
            return ScanWriter.resume(path, flush_interval_s=flush)
        except Exception:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)


def _pixel_timing(wiring: ScanMarkers | None) -> dict[str, Any]:
    """The store's ``pixel_timing`` attribute for the lab's ``scan_markers`` wiring."""
    if wiring is None:
        return {"source": "measurement-start", "measurement": "one per pixel"}
    return {
        "source": "tdc-markers",
        "measurement": "one for the scan, cut at the pixel markers",
        "pixel_marker_input": f"M{wiring.pixel_input}",
        "line_marker_input": None if wiring.line_input is None else f"M{wiring.line_input}",
    }


class _ScanRun:
    """One raster scan (the steps of :func:`run_scan`): the checked request, the open
    writer, the result so far, and the pixel and device stage a fault happens at."""

    def __init__(
        self,
        lab: Lab,
        path: str | Path,
        request: ScanRequest,
        store: StoreOptions,
        control: RunControl,
    ) -> None:
        x_range, y_range = check_scan_request(  # the daemon checks the same at submission
            request,
            has_galvo=lab.galvo is not None,
            limits=lab.galvo_limits if lab.galvo is not None else None,
            default_ranges=lab.default_ranges(),
        )
        req = dataclasses.replace(
            request, nx=int(request.nx), ny=int(request.ny), x_range=x_range, y_range=y_range
        )
        self.keep = np.asarray(sorted(set(req.channels)), dtype=np.uint8)
        if self.keep.size == 0:
            raise InputError("a scan needs at least one channel")
        self.lab, self.path, self.req, self.control = lab, path, req, control
        from fluxprobe.storage import grid_positions

        self.wiring = lab.config.scan_markers
        md = lab.metadata(
            settle_s=req.settle_s,
            position_units="deg",
            channels_kept=self.keep.tolist(),
            pixel_timing=_pixel_timing(self.wiring),
            **(store.metadata or {}),
        )
        self.writer = _scan_writer(path, req, lab.resolution_s, md, store)
        self.pos = grid_positions(req.nx, req.ny, req.pattern, x_range, y_range)
        self.n = req.nx * req.ny
        self.start = self.writer.pixels_done
        self.result = RunResult("complete", exposure_s=req.dwell_s, n_pixels=self.n)
        self.i, self.stage = self.start, "tdc"
        self.timed = None
        if self.wiring is not None:
            self.timed = MarkerTimedPixels(lab.tdc, self.wiring, req.dwell_s, req.settle_s)

    def run(self, on_pixel: OnPixel, on_state: OnState) -> RunResult:
        """Every missing pixel, then the store closed; a device fault or an unwritable
        store ends the run with a ``failed`` result (the store resumable)."""
        writer, timed = self.writer, self.timed
        if on_state is not None:
            on_state("running", self.start)
        try:
            if timed is not None:
                timed.start()
                if self.start > 0 and not timed.device_clock:
                    # a new measurement restarts the clock: its pixels share no timeline
                    # with the first run's, so they keep host-clock starts only
                    writer.record_event("timeline_break", {"pixel": self.start})
            for i in range(self.start, self.n):
                self.i = i
                if self.halted(i, on_state):
                    return self.result
                self.pixel(i, on_pixel)
        except DeviceError as exc:
            return self.device_fault(exc)
        except StorageError as exc:  # the store cannot be written (e.g. the disk is full)
            return self.unwritable(exc)
        except BaseException:
            self.stop_timing()
            writer.record_event("aborted", {"pixel": self.i})
            writer.close(complete=False)
            raise
        return self.finish()

    def stop_timing(self) -> None:
        if self.timed is not None:
            self.timed.stop()

    def halted(self, i: int, on_state: OnState) -> bool:
        """Wait while paused; on ``abort``/``interrupt`` close the store resumable."""
        control = self.control
        if control.paused:
            if on_state is not None:
                on_state("paused", i)
            control.wait_resumed()
            if not control.halted() and on_state is not None:
                on_state("running", i)
        halted = control.halted()
        if not halted:
            return False
        self.stop_timing()
        self.writer.record_event(halted, {"pixel": i})
        self.result.pixels_done = self.writer.pixels_done
        self.writer.close(complete=False)
        self.result.state = halted
        return True

    def acquire(self, i: int) -> tuple[EventBatch, int, bool, int | None]:
        """Pixel ``i``'s events, records lost, completeness and start tick."""
        tdc, timed = self.lab.tdc, self.timed
        if timed is None:
            events, stats = tdc.acquire(self.req.dwell_s)
            return events, stats.records_lost, stats.complete, tdc.start_tick
        px = timed.pixel(i)
        start_tick = px.start_tick if self.start == 0 or timed.device_clock else None
        return px.events, px.records_lost, not px.fifo_overrun, start_tick

    def pixel(self, i: int, on_pixel: OnPixel) -> None:
        """Move to pixel ``i``, measure it and write it."""
        req, writer, result = self.req, self.writer, self.result
        x, y = float(self.pos[i, 0]), float(self.pos[i, 1])
        self.stage = "galvo"
        self.lab.move(x, y, req.settle_s)
        self.stage = "tdc"
        start_ns = time.time_ns()
        events, lost, complete, start_tick = self.acquire(i)
        ticks = events.ticks[np.isin(events.channels, self.keep)]
        mt, mc = _pixel_markers(events, self.keep)
        if not complete or lost:
            result.records_lost += lost
            writer.record_event("fifo_overrun", {"pixel": i, "records_lost": lost})
        writer.write_pixel(
            i, ticks, position=(x, y), marker_ticks=mt, marker_channels=mc, start_ns=start_ns,
            start_tick=start_tick,
        )  # fmt: skip
        result.photons += int(ticks.size)
        result.markers += int(mt.size)
        result.pixels_this_run += 1
        if on_pixel is not None:
            on_pixel(
                PixelProgress(
                    index=i,
                    count=int(ticks.size),
                    markers=int(mt.size),
                    position=(x, y),
                    pixels_done=i + 1,
                    n_pixels=self.n,
                    dwell_s=req.dwell_s,
                )
            )

    def device_fault(self, exc: DeviceError) -> RunResult:
        self.stop_timing()
        i, n, result = self.i, self.n, self.result
        kind = fault_kind(exc)
        if self.stage == "galvo" and kind == "device_timeout":
            kind = "serial_timeout"
        self.writer.record_event(kind, {"pixel": i, "detail": str(exc)})
        done = self.writer.pixels_done
        self.writer.close(complete=False)
        result.state, result.fault, result.fault_pixel, result.pixels_done = (
            "failed",
            kind,
            i,
            done,
        )
        result.detail = first_line(exc)
        result.error = (
            f"{kind.replace('_', ' ')} at pixel {i}: {done} of {n} pixels kept in {self.path} "
            f"(resume continues from there): {first_line(exc)}"
        )
        return result

    def unwritable(self, exc: StorageError) -> RunResult:
        self.stop_timing()
        i, n, result = self.i, self.n, self.result
        done = close_unwritable(self.writer, exc)
        result.state, result.fault, result.fault_pixel, result.pixels_done = (
            "failed",
            "storage_error",
            i,
            done,
        )
        result.detail = first_line(exc)
        result.error = (
            f"the store cannot be written at pixel {i}: {done} of {n} pixels kept (resume "
            f"continues from there): {first_line(exc)}"
        )
        return result

    def finish(self) -> RunResult:
        timed, writer, result = self.timed, self.writer, self.result
        if timed is not None:
            timed.stop()
            writer.record_event(
                "marker_timing",
                {"pixels": timed.pixels, "line_markers": timed.lines_marked, "rows": self.req.ny},
            )
        result.pixels_done = writer.pixels_done
        if result.records_lost:
            result.state = "incomplete"
            result.error = f"{result.records_lost} records lost (FIFO overrun)"
        writer.close(complete=result.records_lost == 0)
        return result


def run_scan(
    lab: Lab,
    path: str | Path,
    request: ScanRequest,
    store: StoreOptions | None = None,
    *,
    control: RunControl | None = None,
    on_pixel: Callable[[PixelProgress], None] | None = None,
    on_state: Callable[[str, int], None] | None = None,
) -> RunResult:
    """Raster-scan the galvos, one TDC measurement of ``dwell_s`` per pixel, into a store.

    Parameters
    ----------
    lab : Lab
        Open devices, galvo included.
    path : str or Path
        Scan store to create (or to continue with ``store.resume``).
    request : ScanRequest
        The grid, dwell, galvo ranges, settle time, channels and filter, e.g.
        ``run_scan(lab, "s.zarr", ScanRequest(nx=8, ny=6, dwell_s=0.01))``.  Every pixel
        keeps the photons of ``request.channels`` and its marker records (external
        markers, and the sync input's events as code 0) and the host clock at its start;
        where the TDC keeps a free-running clock (:attr:`drivers.tdc.Tdc.start_tick`: the
        simulated one), that clock's tick at the start too (the store's ``start_clock`` is
        then ``"device"``).  With the lab's ``scan_markers`` (the galvo controller's pixel
        markers cabled to a TDC marker input) the scan is one continuous measurement cut
        at the markers (:mod:`fluxprobe.lab.marker_timing`): every pixel's start is then a
        tick of the TDC's clock, on any TDC.  The store's ``pixel_timing`` attribute says
        which.  A ``filter`` other than the lab's is used for this scan only (the lab's
        filter is restored afterwards) and recorded in the store's ``filter`` (and,
        simulated, ``scene.filter``) attributes.
    store : StoreOptions, optional
        Resume, overwrite, further metadata, flush interval.
    control : RunControl, optional
        ``pause``/``resume`` between pixels, ``abort``/``interrupt`` (store resumable).
    on_pixel : callable, optional
        Called with a :class:`PixelProgress` after each pixel.
    on_state : callable, optional
        Called as ``on_state(state, pixels_done)`` on ``running`` and ``paused``.

    Returns
    -------
    RunResult
    """
    if request.filter is not None and request.filter != lab.filter:
        previous = lab.filter
        lab.use_filter(request.filter)
        try:
            unfiltered = dataclasses.replace(request, filter=None)
            return run_scan(
                lab, path, unfiltered, store, control=control, on_pixel=on_pixel, on_state=on_state
            )
        finally:
            lab.use_filter(previous)
    run = _ScanRun(lab, path, request, store or StoreOptions(), control or RunControl())
    return run.run(on_pixel, on_state)
