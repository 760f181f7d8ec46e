"""Pixels cut from one continuous TDC measurement at the galvo controller's pixel markers.

A scan controller wired as in docs/hardware.md pulses a TTL *pixel marker* into one of
the TDC's marker inputs when a move has settled (and a *line marker* into another at the
first pixel of a line).  :class:`MarkerTimedPixels` runs one T2 measurement for the whole
scan and, for every pixel, reads until it has that pixel's marker ``m`` and the device
has proven (:attr:`drivers.tdc.EventBatch.time_reached_ticks`) that the pixel's window

    [m + settle, m + settle + dwell)         (ticks of the one measurement)

has passed; the pixel's photons and other markers are those of the window, in ticks from
its start, and its start on the TDC's clock is ``start_tick + m + settle``
(``start_tick`` the device's free-running clock at the measurement start where it has
one, else 0: the measurement's own clock, one for the whole scan).  The host moves on
only after that, so the mirrors never move inside a window.  The marker records of the
controller's own lines are consumed here; the others (a chopped beam, the mains) stay
with the pixel.

A missing marker is judged on the device's time, not the host's: the pixel fails once the
stream proves ``timeout_s`` (+ dwell + settle) of device time beyond the moment the galvos
settled (the host's clock since the measurement started, which a TDC counts with it to
within its USB latency), so a slow reader or a loaded host is never mistaken for a
missing cable; a stream that proves no new time for 30 s has stopped.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from fluxprobe.drivers import EventBatch, Tdc
from fluxprobe.errors import DeviceError, DeviceTimeout
from fluxprobe.probing.phase import exact_resolution

from .config import ScanMarkers

__all__ = ["MarkerTimedPixels", "MarkedPixel"]

log = logging.getLogger(__name__)

_READ_S = 0.05  # one read's wait
_STALL_S = 30.0  # a stream that proves no time for this long has stopped


@dataclass(frozen=True)
class MarkedPixel:
    """One pixel cut at its marker.

    Attributes
    ----------
    events : EventBatch
        Photons and the other marker records of the window, ticks from its start.
    start_tick : int
        The window's start on the TDC's clock (see the module docstring).
    line_marked : bool
        The pixel marker came with a line marker.
    records_lost : int
        Records the device reported lost while this pixel was read.
    fifo_overrun : bool
        The FIFO overran while this pixel was read (the loss may be inexact).
    """

    events: EventBatch
    start_tick: int
    line_marked: bool
    records_lost: int
    fifo_overrun: bool


class MarkerTimedPixels:
    """The continuous measurement of a marker-timed scan (see the module docstring).

    Parameters
    ----------
    tdc : Tdc
        Connected and configured, with the marker inputs of ``wiring`` enabled.
    wiring : ScanMarkers
        Which marker inputs the controller's pixel and line markers are cabled to.
    dwell_s, settle_s : float
        Each pixel's exposure and the wait after its marker, seconds.
    """

    def __init__(
        self, tdc: Tdc, wiring: ScanMarkers, dwell_s: float, settle_s: float = 0.0
    ) -> None:
        self.tdc = tdc
        self.wiring = wiring
        self.dwell_s, self.settle_s = float(dwell_s), float(settle_s)
        q = exact_resolution(tdc.resolution_s)
        self.resolution_s = tdc.resolution_s
        # the scan store's dwell_ticks (storage.scan: the dwell rounded up to whole ticks)
        self.dwell_ticks = math.ceil(Fraction(repr(self.dwell_s)) / q)
        self.settle_ticks = round(Fraction(repr(self.settle_s)) / q)
        self.own_bits = wiring.pixel_bit | wiring.line_bit
        self.lines_marked = 0
        self.pixels = 0
        self._reset_buffers()
        self._after = 0  # ticks before this belong to earlier pixels
        self._reached = 0
        self._running = False
        self.clock_origin = 0

    def _reset_buffers(self) -> None:
        e64, e8 = np.empty(0, np.int64), np.empty(0, np.uint8)
        self._t, self._c, self._mt, self._mb = e64, e8, e64, e8
        self._lost, self._overrun = 0, False

    def start(self) -> None:
        """Start the measurement (the TDC's longest, 100 h; :meth:`stop` ends it)."""
        self.tdc.start(None)
        self._t0 = time.monotonic()
        self._running = True
        self.clock_origin = 0 if self.tdc.start_tick is None else int(self.tdc.start_tick)

    @property
    def device_clock(self) -> bool:
        """The TDC keeps a free-running clock across measurements (pixel starts of a
        resumed scan then share the first run's timeline)."""
        return self.tdc.start_tick is not None

    def _read(self) -> None:
        b = self.tdc.read_events(timeout_s=_READ_S)
        if b.ticks.size:
            self._t = np.concatenate([self._t, b.ticks])
            self._c = np.concatenate([self._c, b.channels])
        if b.marker_ticks.size:
            self._mt = np.concatenate([self._mt, b.marker_ticks])
            self._mb = np.concatenate([self._mb, b.marker_bits.astype(np.uint8)])
        self._lost += b.records_lost
        self._overrun = self._overrun or b.fifo_overrun
        self._reached = max(self._reached, b.time_reached_ticks)
        if b.finished:
            raise DeviceError("the TDC ended the scan's measurement before the scan ended")

    def _pixel_marker(self) -> int | None:
        own = ((self._mb & self.wiring.pixel_bit) != 0) & (self._mt >= self._after)
        idx = np.flatnonzero(own)
        return None if idx.size == 0 else int(idx[0])

    def pixel(self, index: int) -> MarkedPixel:
        """Read until pixel ``index`` (the move just settled) is complete; cut it out.

        Raises
        ------
        DeviceTimeout
            No pixel marker within the dwell + settle + ``wiring.timeout_s`` (a cable, or
            a controller that does not mark).
        DeviceError
            The measurement failed or ended.
        """
        limit_s = self.dwell_s + self.settle_s + self.wiring.timeout_s
        now = time.monotonic()
        # the device time by which the marker must have come (see the module docstring)
        due = int((now - self._t0 + limit_s) / self.resolution_s)
        stalled_at, last = now + _STALL_S, self._reached
        k = None
        while True:
            if k is None:
                k = self._pixel_marker()
            if k is not None:
                m = int(self._mt[k])
                start = m + self.settle_ticks
                end = start + self.dwell_ticks
                if self._reached >= end:
                    break
            if k is None and self._reached >= due:
                raise DeviceTimeout(
                    f"pixel {index}: no pixel marker on TDC marker input "
                    f"M{self.wiring.pixel_input} within {limit_s:g} s of the galvos settling "
                    "(check the marker cable and the controller's firmware)"
                )
            if self._reached > last:
                stalled_at, last = time.monotonic() + _STALL_S, self._reached
            elif time.monotonic() > stalled_at:
                raise DeviceTimeout(
                    f"pixel {index}: the TDC's stream proved no new time for {_STALL_S:g} s"
                )
            self._read()
        # lines marked at the same instant as the pixel (one record, or records within the
        # 16 ticks a marker time carries)
        near = np.abs(self._mt - m) <= 15
        line = bool(self.wiring.line_bit) and bool(
            ((self._mb[near] & self.wiring.line_bit) != 0).any()
        )
        t_in = (self._t >= start) & (self._t < end)
        other = self._mb & ~np.uint8(self.own_bits)
        m_in = (self._mt >= start) & (self._mt < end) & (other != 0)
        events = EventBatch(
            ticks=self._t[t_in] - start,
            channels=self._c[t_in],
            marker_ticks=self._mt[m_in] - start,
            marker_bits=other[m_in].astype(np.uint8),
            resolution_s=self.resolution_s,
            records_lost=self._lost,
            fifo_overrun=self._overrun,
        )
        out = MarkedPixel(events, self.clock_origin + start, line, self._lost, self._overrun)
        keep_t, keep_m = self._t >= end, self._mt >= end
        self._t, self._c = self._t[keep_t], self._c[keep_t]
        self._mt, self._mb = self._mt[keep_m], self._mb[keep_m]
        self._lost, self._overrun = 0, False
        self._after = end
        self.pixels += 1
        self.lines_marked += int(line)
        return out

    def stop(self) -> None:
        """End the measurement (idempotent; errors while stopping after a fault are
        logged, not raised)."""
        if not self._running:
            return
        self._running = False
        try:
            self.tdc.stop()
        except DeviceError as exc:
            log.debug("stopping the scan's measurement: %s", exc)
