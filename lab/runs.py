"""The acquisition run and the raster-scan run, written once for the CLI and the daemon.

Both stream into their stores as the data arrive (:class:`storage.AcquisitionWriter`,
:class:`storage.ScanWriter`), book every lost record, and turn a device fault into a
store that keeps everything received, says what happened in its ``events`` and is marked
incomplete; the run then returns a :class:`RunResult` with ``state == "failed"`` and a
one-line ``error`` instead of raising.  Another thread stops, pauses or halts a run
through its :class:`RunControl`; progress comes back through callbacks.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fluxprobe.drivers.tdc import check_exposure
from fluxprobe.errors import DeviceError, InputError
from fluxprobe.probing.phase import exact_resolution

from .devices import Lab, fault_kind

__all__ = [
    "RunControl",
    "RunResult",
    "AcquisitionProgress",
    "PixelProgress",
    "run_acquisition",
    "run_scan",
    "DETECTOR_CHANNEL",
]

#: the TDC input the SPAD is wired to
DETECTOR_CHANNEL = 1
#: the TDC's sync input (a laser's sync output); its events are markers of code 0
SYNC_CHANNEL = 0


class RunControl:
    """Flags another thread sets to steer a run.

    ``stop``: end an acquisition early, keeping a shorter but whole store;
    ``abort``: end the run (a scan stays resumable); ``interrupt``: the daemon is
    shutting down (the store stays resumable); ``pause`` / ``resume``: a scan waits
    between pixels.
    """

    def __init__(self) -> None:
        self._stop = threading.Event()
        self._abort = threading.Event()
        self._interrupt = threading.Event()
        self._running = threading.Event()
        self._running.set()

    def stop(self) -> None:
        self._stop.set()

    def abort(self) -> None:
        self._abort.set()
        self._running.set()

    def interrupt(self) -> None:
        self._interrupt.set()
        self._running.set()

    def pause(self) -> None:
        self._running.clear()

    def resume(self) -> None:
        self._running.set()

    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    @property
    def paused(self) -> bool:
        return not self._running.is_set()

    def wait_resumed(self) -> None:
        self._running.wait()

    def halted(self) -> str | None:
        """ "interrupted", "aborted" or None."""
        if self._interrupt.is_set():
            return "interrupted"
        if self._abort.is_set():
            return "aborted"
        return None


@dataclass
class RunResult:
    """How a run ended.

    Attributes
    ----------
    state : str
        ``complete``; ``incomplete`` (records lost, e.g. FIFO overrun); ``stopped``
        (acquisition stopped early: a whole, shorter store); ``aborted`` or
        ``interrupted`` (scan halted: resumable); ``failed`` (device fault: ``error``).
    photons, markers : int
        Photons and marker records stored.
    records_lost : int
        Records the device lost (booked in the store).
    exposure_s : float
        Device time covered (acquisition) or dwell per pixel (scan), seconds.
    pixels_done, n_pixels : int or None
        Scans: pixels in the store, pixels of the grid.
    error : str or None
        One line for ``failed`` / ``incomplete``.
    fault : str or None
        Store event kind of the fault (``usb_disconnect``, ``serial_timeout``, ...).
    fault_pixel : int or None
        Scans: the pixel at which the fault happened.
    detail : str or None
        The device error's first line.
    """

    state: str
    photons: int = 0
    markers: int = 0
    overflows: int = 0
    records_lost: int = 0
    exposure_s: float = 0.0
    pixels_done: int | None = None
    n_pixels: int | None = None
    pixels_this_run: int = 0
    error: str | None = None
    fault: str | None = None
    fault_pixel: int | None = None
    detail: str | None = None

    @property
    def ok(self) -> bool:
        return self.state in ("complete", "stopped")


@dataclass
class AcquisitionProgress:
    """An acquisition's progress (at most every ``progress_interval_s`` and at the end)."""

    photons: int
    markers: int
    device_s: float
    exposure_s: float
    records_lost: int
    #: photons per channel since the previous report, and the device time it covers
    channel_counts: dict[int, int] = field(default_factory=dict)
    interval_s: float = 0.0
    finished: bool = False


@dataclass
class PixelProgress:
    """One scan pixel written."""

    index: int
    count: int
    markers: int
    position: tuple[float, float]
    pixels_done: int
    n_pixels: int
    dwell_s: float


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


# ------------------------------------------------------------------------- acquisition
def run_acquisition(
    lab: Lab,
    path: str | Path,
    exposure_s: float,
    *,
    channels: Sequence[int] | None = None,
    position: tuple[float, float] | None = None,
    metadata: dict | None = None,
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

    check_exposure(exposure_s, "exposure_s")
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
            detail=_first_line(exc),
            error=f"{kind.replace('_', ' ')} after {photons} photons ({exp:.3f} s); kept in "
            f"{path} (incomplete): {_first_line(exc)}",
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


# ------------------------------------------------------------------------- scan
def _pixel_markers(events, keep: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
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


def _check_range(r, name: str) -> tuple[float, float]:
    try:
        a, b = (float(v) for v in r)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be two numbers (first, last), got {r!r}") from None
    if not (math.isfinite(a) and math.isfinite(b)):
        raise InputError(f"{name} must be finite, got {r!r}")
    return a, b


def _scan_writer(
    path, nx, ny, q, dwell_s, pattern, x_range, y_range, md, resume, overwrite, flush, wait_s
):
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
    want = {"nx": nx, "ny": ny, "pattern": pattern}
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
    metadata: dict | None = None,
    flush_interval_s: float = 0.5,
    resume_lock_wait_s: float = 0.0,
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
        events as code 0) and the host clock at its start.
    resume : bool
        Continue an incomplete store from its first missing pixel (same grid).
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
    check_exposure(dwell_s, "dwell_time_s")
    nx, ny = int(nx), int(ny)
    if nx < 1 or ny < 1:
        raise InputError(f"nx and ny must be >= 1, got {nx} x {ny}")
    if nx * ny > 10**7:
        raise InputError(f"{nx} x {ny} pixels is more than 10^7")
    if not settle_s >= 0:
        raise InputError(f"settle time must be >= 0 seconds, got {settle_s}")
    if lab.galvo is None:
        raise DeviceError("a scan needs the galvos, and none is open")
    dx, dy = lab.default_ranges()
    x_range, y_range = x_range or dx, y_range or dy
    if x_range is None or y_range is None:
        raise InputError("give the x and y ranges of the scan for a real scanner")
    x_range, y_range = _check_range(x_range, "x range"), _check_range(y_range, "y range")
    for x, y in ((x_range[0], y_range[0]), (x_range[1], y_range[1])):
        lab.galvo_limits.check(x, y)
    keep = np.asarray(sorted(set(channels)), dtype=np.uint8)
    if keep.size == 0:
        raise InputError("a scan needs at least one channel")
    control = control or RunControl()
    from fluxprobe.storage import grid_positions

    md = lab.metadata(
        settle_s=settle_s, position_units="deg", channels_kept=keep.tolist(), **(metadata or {})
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
    i, stage = start, "galvo"
    try:
        for i in range(start, n):
            if control.paused:
                if on_state is not None:
                    on_state("paused", i)
                control.wait_resumed()
                if not control.halted() and on_state is not None:
                    on_state("running", i)
            halted = control.halted()
            if halted:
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
            events, stats = lab.tdc.acquire(dwell_s)
            ticks = events.ticks[np.isin(events.channels, keep)]
            mt, mc = _pixel_markers(events, keep)
            if not stats.complete:
                result.records_lost += stats.records_lost
                writer.record_event(
                    "fifo_overrun", {"pixel": i, "records_lost": stats.records_lost}
                )
            writer.write_pixel(
                i, ticks, position=(x, y), marker_ticks=mt, marker_channels=mc, start_ns=start_ns
            )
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
        result.detail = _first_line(exc)
        result.error = (
            f"{kind.replace('_', ' ')} at pixel {i}: {done} of {n} pixels kept in {path} "
            f"(resume continues from there): {_first_line(exc)}"
        )
        return result
    except BaseException:
        writer.record_event("aborted", {"pixel": i})
        writer.close(complete=False)
        raise
    result.pixels_done = writer.pixels_done
    if result.records_lost:
        result.state = "incomplete"
        result.error = f"{result.records_lost} records lost (FIFO overrun)"
    writer.close(complete=result.records_lost == 0)
    return result
