"""The raster-scan run: one TDC measurement per galvo position into a scan store."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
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

from .runs import (
    DETECTOR_CHANNEL,
    SYNC_CHANNEL,
    PixelProgress,
    RunControl,
    RunResult,
    close_unwritable,
    first_line,
)

__all__ = ["run_scan"]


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
    path: str | Path,
    nx: int,
    ny: int,
    q: float,
    dwell_s: float,
    pattern: str,
    x_range: Sequence[float] | None,
    y_range: Sequence[float] | None,
    md: dict[str, Any],
    resume: bool,
    overwrite: bool,
    flush: float,
    wait_s: float,
) -> ScanWriter:
    from fluxprobe.storage import ScanWriter, open_scan

    if not resume:
        return ScanWriter(
            path,
            nx,
            ny,
            q,
            dwell_s,
            pattern=pattern,
            x_range=x_range,
            y_range=y_range,
            metadata=md,
            flush_interval_s=flush,
            overwrite=overwrite,
        )
    rd = open_scan(path)
    have = {"nx": rd.attrs.get("nx"), "ny": rd.attrs.get("ny"), "pattern": rd.attrs.get("pattern")}
    have["filter"] = rd.attrs.get("filter", "none")
    want = {"nx": nx, "ny": ny, "pattern": pattern, "filter": md.get("filter", "none")}
    if have != want or abs(rd.dwell_time_s - dwell_s) > 1e-12:
        raise InputError(
            f"store {str(path)!r} was started with {have}, dwell {rd.dwell_time_s:g} s; "
            "resume with the same grid"
        )
    if rd.complete:
        raise InputError(f"store {str(path)!r} is already complete")
    deadline = time.monotonic() + wait_s  # an orphaned writer may still hold the lock
    while True:
        try:
            return ScanWriter.resume(path, flush_interval_s=flush)
        except Exception:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)


def run_scan(
    lab: Lab,
    path: str | Path,
    nx: int,
    ny: int,
    dwell_s: float,
    *,
    pattern: str = "raster",
    x_range: Sequence[float] | None = None,
    y_range: Sequence[float] | None = None,
    settle_s: float = 0.0,
    channels: Sequence[int] = (DETECTOR_CHANNEL,),
    resume: bool = False,
    overwrite: bool = False,
    metadata: dict[str, Any] | None = None,
    flush_interval_s: float = 0.5,
    resume_lock_wait_s: float = 0.0,
    control: RunControl | None = None,
    on_pixel: Callable[[PixelProgress], None] | None = None,
    on_state: Callable[[str, int], None] | None = None,
    filter: str | None = None,
) -> RunResult:
    """Raster-scan the galvos, one TDC measurement of ``dwell_s`` per pixel, into a store.

    Parameters
    ----------
    lab : Lab
        Open devices, galvo included.
    path : str or Path
        Scan store to create (or to continue with ``resume``).
    nx, ny : int
        Pixels per row, rows.
    dwell_s : float
        Exposure per pixel, whole milliseconds.
    pattern : {"raster", "serpentine"}
    x_range, y_range : (float, float), optional
        Galvo coordinates of the first and last column / row, degrees (default: the
        simulated scene's; required for real devices).
    settle_s : float
        Extra wait after the galvos report settled, seconds.
    channels : sequence of int
        TDC inputs whose photons form each pixel's stream (default the detector, 1).
        Every pixel also keeps its marker records (external markers, and the sync input's
        events as code 0) and the host clock at its start; where the TDC keeps a
        free-running clock (:attr:`drivers.tdc.Tdc.start_tick`: the simulated one), that
        clock's tick at the start too (the store's ``start_clock`` is then ``"device"``).
        With the lab's ``scan_markers`` (the galvo controller's pixel markers cabled to a
        TDC marker input) the scan is one continuous measurement cut at the markers
        (:mod:`fluxprobe.lab.marker_timing`): every pixel's start is then a tick of the
        TDC's clock, on any TDC.  The store's ``pixel_timing`` attribute says which.
    resume : bool
        Continue an incomplete store from its first missing pixel (same grid).
    control : RunControl, optional
        ``pause``/``resume`` between pixels, ``abort``/``interrupt`` (store resumable).
    on_pixel : callable, optional
        Called with a :class:`PixelProgress` after each pixel.
    on_state : callable, optional
        Called as ``on_state(state, pixels_done)`` on ``running`` and ``paused``.
    filter : {"none", "red", "green", "blue"}, optional
        Scan through this colour filter (default the lab's, :attr:`Lab.filter`); the
        lab's filter is restored afterwards.  Recorded in the store's ``filter`` (and,
        simulated, ``scene.filter``) attributes.

    Returns
    -------
    RunResult
    """
    if filter is not None and filter != lab.filter:
        kw = dict(locals())  # the parameters, as given
        kw["filter"], previous = None, lab.filter
        lab.use_filter(filter)
        try:
            return run_scan(**kw)
        finally:
            lab.use_filter(previous)
    nx, ny = int(nx), int(ny)
    x_range, y_range = check_scan_request(  # the daemon checks the same at submission
        nx,
        ny,
        dwell_s,
        x_range,
        y_range,
        settle_s,
        has_galvo=lab.galvo is not None,
        limits=lab.galvo_limits if lab.galvo is not None else None,
        default_ranges=lab.default_ranges(),
    )
    keep = np.asarray(sorted(set(channels)), dtype=np.uint8)
    if keep.size == 0:
        raise InputError("a scan needs at least one channel")
    control = control or RunControl()
    from fluxprobe.storage import grid_positions

    wiring = lab.config.scan_markers
    if wiring is None:
        timing: dict[str, str | None] = {
            "source": "measurement-start",
            "measurement": "one per pixel",
        }
    else:
        timing = {
            "source": "tdc-markers",
            "measurement": "one for the scan, cut at the pixel markers",
            "pixel_marker_input": f"M{wiring.pixel_input}",
            "line_marker_input": None if wiring.line_input is None else f"M{wiring.line_input}",
        }
    md = lab.metadata(
        settle_s=settle_s,
        position_units="deg",
        channels_kept=keep.tolist(),
        pixel_timing=timing,
        **(metadata or {}),
    )
    writer = _scan_writer(
        path,
        nx,
        ny,
        lab.resolution_s,
        dwell_s,
        pattern,
        x_range,
        y_range,
        md,
        resume,
        overwrite,
        flush_interval_s,
        resume_lock_wait_s,
    )
    pos = grid_positions(nx, ny, pattern, x_range, y_range)
    n = nx * ny
    start = writer.pixels_done
    result = RunResult("complete", exposure_s=dwell_s, n_pixels=n)
    if on_state is not None:
        on_state("running", start)
    i, stage = start, "tdc"
    timed = None if wiring is None else MarkerTimedPixels(lab.tdc, wiring, dwell_s, settle_s)
    try:
        if timed is not None:
            timed.start()
            if start > 0 and not timed.device_clock:
                # a new measurement restarts the clock: its pixels share no timeline with
                # the first run's, so they keep host-clock starts only
                writer.record_event("timeline_break", {"pixel": start})
        for i in range(start, n):
            if control.paused:
                if on_state is not None:
                    on_state("paused", i)
                control.wait_resumed()
                if not control.halted() and on_state is not None:
                    on_state("running", i)
            halted = control.halted()
            if halted:
                if timed is not None:
                    timed.stop()
                writer.record_event(halted, {"pixel": i})
                result.pixels_done = writer.pixels_done
                writer.close(complete=False)
                result.state = halted
                return result
            x, y = float(pos[i, 0]), float(pos[i, 1])
            stage = "galvo"
            lab.move(x, y, settle_s)
            stage = "tdc"
            start_ns = time.time_ns()
            if timed is None:
                events, stats = lab.tdc.acquire(dwell_s)
                lost, complete, start_tick = stats.records_lost, stats.complete, lab.tdc.start_tick
            else:
                px = timed.pixel(i)
                events, lost, complete = px.events, px.records_lost, not px.fifo_overrun
                start_tick = px.start_tick if start == 0 or timed.device_clock else None
            ticks = events.ticks[np.isin(events.channels, keep)]
            mt, mc = _pixel_markers(events, keep)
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
                        n_pixels=n,
                        dwell_s=dwell_s,
                    )
                )
    except DeviceError as exc:
        if timed is not None:
            timed.stop()
        kind = fault_kind(exc)
        if stage == "galvo" and kind == "device_timeout":
            kind = "serial_timeout"
        writer.record_event(kind, {"pixel": i, "detail": str(exc)})
        done = writer.pixels_done
        writer.close(complete=False)
        result.state, result.fault, result.fault_pixel, result.pixels_done = (
            "failed",
            kind,
            i,
            done,
        )
        result.detail = first_line(exc)
        result.error = (
            f"{kind.replace('_', ' ')} at pixel {i}: {done} of {n} pixels kept in {path} "
            f"(resume continues from there): {first_line(exc)}"
        )
        return result
    except StorageError as exc:  # the store cannot be written (e.g. the disk is full)
        if timed is not None:
            timed.stop()
        done = close_unwritable(writer, exc)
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
    except BaseException:
        if timed is not None:
            timed.stop()
        writer.record_event("aborted", {"pixel": i})
        writer.close(complete=False)
        raise
    if timed is not None:
        timed.stop()
        writer.record_event(
            "marker_timing",
            {"pixels": timed.pixels, "line_markers": timed.lines_marked, "rows": ny},
        )
    result.pixels_done = writer.pixels_done
    if result.records_lost:
        result.state = "incomplete"
        result.error = f"{result.records_lost} records lost (FIFO overrun)"
    writer.close(complete=result.records_lost == 0)
    return result
