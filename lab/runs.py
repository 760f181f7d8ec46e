"""What the runs share: the control flags, the result, the progress records.

The acquisition run (:mod:`fluxprobe.lab.acquisition`) and the raster-scan run
(:mod:`fluxprobe.lab.scan`) stream into their stores (:class:`storage.AcquisitionWriter`,
:class:`storage.ScanWriter`) as the data arrive, book every lost record, and turn a
device fault into a store that keeps everything received, says what happened in its
``events`` and is marked incomplete; the run then returns a :class:`RunResult` with
``state == "failed"`` and a one-line ``error`` instead of raising.  Another thread stops,
pauses or halts a run through its :class:`RunControl`; progress comes back through
callbacks.  A store that cannot be written (a full disk) ends the run the same way: the
devices are stopped, the store keeps what its last flush committed, and the result says so
(:func:`close_unwritable`).
"""

from __future__ import annotations

import contextlib
import logging
import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from fluxprobe.storage._writer import StoreWriter

__all__ = [
    "AcquisitionRequest",
    "RunControl",
    "RunResult",
    "ScanRequest",
    "StoreOptions",
    "AcquisitionProgress",
    "PixelProgress",
    "DETECTOR_CHANNEL",
    "SYNC_CHANNEL",
]

#: the TDC input the SPAD is wired to
DETECTOR_CHANNEL = 1
#: the TDC's sync input (a laser's sync output); its events are markers of code 0
SYNC_CHANNEL = 0


@dataclass(frozen=True)
class AcquisitionRequest:
    """What an acquisition records (:func:`fluxprobe.lab.run_acquisition`), checked by
    :func:`fluxprobe.lab.checks.check_acquisition_request` (the daemon checks the same at
    submission).

    Attributes
    ----------
    exposure_s : float
        Measurement length, whole milliseconds.
    channels : sequence of int, optional
        Keep only photons of these TDC inputs (default: every input). Markers are kept.
    position : (float, float), optional
        Point the galvos here first, degrees (None: where they are).
    """

    exposure_s: float
    channels: Sequence[int] | None = None
    position: tuple[float, float] | None = None


@dataclass(frozen=True)
class ScanRequest:
    """What a raster scan measures (:func:`fluxprobe.lab.run_scan`), checked by
    :func:`fluxprobe.lab.checks.check_scan_request` (the daemon checks the same at
    submission).

    Attributes
    ----------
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
    channels : tuple of int
        TDC inputs whose photons form each pixel's stream (default the detector, 1).
    filter : {"none", "red", "green", "blue"}, optional
        Scan through this colour filter (default the lab's).
    """

    nx: int
    ny: int
    dwell_s: float
    pattern: str = "raster"
    x_range: tuple[float, float] | None = None
    y_range: tuple[float, float] | None = None
    settle_s: float = 0.0
    channels: tuple[int, ...] = (DETECTOR_CHANNEL,)
    filter: str | None = None

    @classmethod
    def from_params(cls, p: Mapping[str, Any]) -> ScanRequest:
        """The request of a run body in the wire contract's names (``dwell_time_s``,
        ``x_range_deg``, ``settle_time_s``, …); values are kept as given (the checks name
        a bad one)."""
        return cls(
            nx=p["nx"],
            ny=p["ny"],
            dwell_s=p["dwell_time_s"],
            pattern=p.get("pattern", "raster"),
            x_range=p.get("x_range_deg"),
            y_range=p.get("y_range_deg"),
            settle_s=p.get("settle_time_s", 0.0),
            filter=p.get("filter"),
        )


@dataclass(frozen=True)
class StoreOptions:
    """How a run writes its store.

    Attributes
    ----------
    resume : bool
        Scans: continue an incomplete store from its first missing pixel (same grid).
    overwrite : bool
        Replace an existing store.
    metadata : mapping, optional
        Further store attributes.
    flush_interval_s : float
        Longest time received data wait in memory before they are committed, seconds.
    resume_lock_wait_s : float
        Scans: how long a resume waits for an orphaned writer's lock, seconds.
    """

    resume: bool = False
    overwrite: bool = False
    metadata: Mapping[str, Any] | None = None
    flush_interval_s: float = 0.5
    resume_lock_wait_s: float = 0.0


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


def first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def close_unwritable(writer: StoreWriter, exc: BaseException) -> int:
    """Close a writer after ``exc`` (a :class:`~fluxprobe.errors.StorageError`) said its
    store cannot be written: the store keeps what its last good flush committed and stays
    marked incomplete.  Returns that committed count (records of an acquisition store,
    pixels of a scan store)."""
    logging.getLogger(__name__).error("store %s cannot be written: %s", writer.path, exc)
    with contextlib.suppress(Exception):
        writer.record_event("storage_error", first_line(exc))
    with contextlib.suppress(Exception):  # its flush fails again while the disk is full
        writer.close(complete=False)
    return int(getattr(writer, "n_committed", getattr(writer, "pixels_committed", 0)))
