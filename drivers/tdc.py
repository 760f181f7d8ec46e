"""The TDC interface: what every time-to-digital converter backend offers.

Backends (:class:`drivers.tdc_usb.UsbTdc` over pyusb, real or simulated device;
:class:`drivers.tdc_phlib.PhlibTdc` over PicoQuant's PHLib) implement :class:`Tdc`;
:func:`drivers.connect.connect_tdc` picks one from a config.  Code above ``drivers/`` sees
only this module's types.

Loss accounting.  Every batch says how many records were lost since the previous batch
and whether the device FIFO overran; :class:`AcquisitionStats` sums them.  A stream is
complete only when ``stats.records_lost == 0`` and ``stats.loss_exact`` is true.
"""

from __future__ import annotations

import logging
import math
import time
from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from fluxprobe.errors import DeviceError, DeviceTimeout, InputError

from . import picoharp_protocol as php

__all__ = [
    "Tdc",
    "TdcSettings",
    "EventBatch",
    "AcquisitionStats",
    "parse_settings",
    "check_exposure",
]

logger = logging.getLogger(__name__)


class TdcSettings(BaseModel):
    """Measurement settings of a two-input PicoHarp-class TDC.

    Parameters
    ----------
    binning : int
        Histogram/T3 bin width is ``base_resolution · 2^binning`` (0..7); T2 time tags
        always count the base resolution, as on the PicoHarp 300.
    sync_divider : int
        Keep every n-th event of input 0 (the sync input), 1..8.
    cfd_level_mV : (int, int)
        Constant-fraction discriminator level per input, 0..800 mV.
    cfd_zero_cross_mV : (int, int)
        CFD zero-cross level per input, 0..20 mV.
    channels_enabled : (bool, bool)
        Record events of input 0 / input 1.
    marker_enabled : (bool, bool, bool, bool)
        Record the TTL marker inputs M1..M4 (marker bits 1, 2, 4, 8 of the T2 records).
    marker_rising : (bool, bool, bool, bool)
        Active edge of each marker input: rising (True) or falling.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    binning: int = Field(0, ge=0, le=php.BINNING_MAX)
    sync_divider: int = Field(1, ge=php.SYNC_DIV_MIN, le=php.SYNC_DIV_MAX)
    cfd_level_mV: tuple[int, int] = (100, 100)
    cfd_zero_cross_mV: tuple[int, int] = (10, 10)
    channels_enabled: tuple[bool, bool] = (True, True)
    marker_enabled: tuple[bool, bool, bool, bool] = (True, True, True, True)
    marker_rising: tuple[bool, bool, bool, bool] = (True, True, True, True)

    @field_validator("cfd_level_mV")
    @classmethod
    def _levels(cls, v: tuple[int, int]) -> tuple[int, int]:
        for x in v:
            if not php.CFD_LEVEL_MIN_MV <= x <= php.CFD_LEVEL_MAX_MV:
                raise ValueError(f"{x} mV not in {php.CFD_LEVEL_MIN_MV}..{php.CFD_LEVEL_MAX_MV} mV")
        return v

    @field_validator("cfd_zero_cross_mV")
    @classmethod
    def _zero_cross(cls, v: tuple[int, int]) -> tuple[int, int]:
        for x in v:
            if not php.CFD_ZC_MIN_MV <= x <= php.CFD_ZC_MAX_MV:
                raise ValueError(f"{x} mV not in {php.CFD_ZC_MIN_MV}..{php.CFD_ZC_MAX_MV} mV")
        return v

    @property
    def channel_mask(self) -> int:
        return sum(1 << i for i, on in enumerate(self.channels_enabled) if on)

    @property
    def marker_mask(self) -> int:
        """Marker bits recorded (bit i: input M(i+1))."""
        return sum(1 << i for i, on in enumerate(self.marker_enabled) if on)

    @property
    def marker_falling_mask(self) -> int:
        """Marker inputs triggered on the falling edge (bit i: input M(i+1))."""
        return sum(1 << i for i, up in enumerate(self.marker_rising) if not up)


def one_line(exc: ValidationError, what: str) -> str:
    """A pydantic validation error as one line naming each bad field."""
    parts = []
    for err in exc.errors():
        loc = ".".join(str(p) for p in err["loc"]) or what
        parts.append(f"{loc}: {err['msg']}")
    return f"invalid {what}: " + "; ".join(parts)


def parse_settings(settings: TdcSettings | Mapping | None) -> TdcSettings:
    """Validate TDC settings at the door.

    Raises
    ------
    InputError
        One line naming every bad field.
    """
    if settings is None:
        return TdcSettings()
    if isinstance(settings, TdcSettings):
        return settings
    try:
        return TdcSettings.model_validate(dict(settings))
    except ValidationError as exc:
        raise InputError(one_line(exc, "TDC settings")) from None
    except TypeError as exc:
        raise InputError(f"invalid TDC settings: {exc}") from None


def check_exposure(seconds: float, what: str) -> None:
    """Refuse an exposure the TDC cannot measure: whole milliseconds, 1 ms … 100 h (the CLI
    and the daemon check requests with this before anything starts)."""
    ms = seconds * 1000
    if not math.isfinite(ms) or ms < 1 or abs(ms - round(ms)) > 1e-6 * max(1.0, ms):
        raise InputError(f"{what} must be a whole number of milliseconds >= 1 ms, got {seconds!r}")
    if ms > php.ACQ_TIME_MAX_MS:
        raise InputError(f"{what} of {seconds:g} s exceeds the TDC's 100 h")


def acquisition_time_ms(acquisition_time_s: float | None) -> int:
    """Acquisition time in whole ms as the hardware takes it (None: the maximum, 100 h)."""
    if acquisition_time_s is None:
        return php.ACQ_TIME_MAX_MS
    if not isinstance(acquisition_time_s, int | float) or not math.isfinite(acquisition_time_s):
        raise InputError(f"acquisition_time_s must be a finite number, got {acquisition_time_s!r}")
    ms = round(acquisition_time_s * 1000)
    if not php.ACQ_TIME_MIN_MS <= ms <= php.ACQ_TIME_MAX_MS:
        raise InputError(
            f"acquisition_time_s {acquisition_time_s} s not in "
            f"0.001..{php.ACQ_TIME_MAX_MS // 1000} s"
        )
    return ms


@dataclass(frozen=True)
class EventBatch:
    """Events from one read.

    Attributes
    ----------
    ticks : int64[N]
        Absolute photon times, ticks of ``resolution_s`` since the measurement start.
    channels : uint8[N]
        Input channel per photon.
    marker_ticks : int64[M]
        Absolute marker times.
    marker_bits : uint8[M]
        Marker lines per marker.
    resolution_s : float
        Tick length in seconds.
    records : int
        Raw T2 records received (photons + markers + overflows).
    overflows : int
        Overflow (wrap) records among them.
    records_lost : int
        Records the device reported lost since the previous batch.
    fifo_overrun : bool
        The device FIFO overran since the previous batch.
    finished : bool
        The measurement has ended and every record it produced was delivered or counted
        as lost; later reads return nothing.
    time_reached_ticks : int
        Device time (ticks since the measurement start) that the records read so far
        prove has passed: the latest record's time, or the last counter wrap (overflow
        record) after it.  Every record of an earlier time has been delivered (the
        device streams in time order).
    """

    ticks: np.ndarray
    channels: np.ndarray
    marker_ticks: np.ndarray
    marker_bits: np.ndarray
    resolution_s: float
    records: int = 0
    overflows: int = 0
    records_lost: int = 0
    fifo_overrun: bool = False
    finished: bool = False
    time_reached_ticks: int = 0

    @classmethod
    def empty(cls, resolution_s: float, **kw: object) -> EventBatch:
        e64, e8 = np.empty(0, np.int64), np.empty(0, np.uint8)
        return cls(e64, e8, e64, e8, resolution_s, **kw)  # type: ignore[arg-type]

    @classmethod
    def concatenate(cls, batches: list[EventBatch], resolution_s: float) -> EventBatch:
        if not batches:
            return cls.empty(resolution_s)
        return cls(
            ticks=np.concatenate([b.ticks for b in batches]),
            channels=np.concatenate([b.channels for b in batches]),
            marker_ticks=np.concatenate([b.marker_ticks for b in batches]),
            marker_bits=np.concatenate([b.marker_bits for b in batches]),
            resolution_s=resolution_s,
            records=sum(b.records for b in batches),
            overflows=sum(b.overflows for b in batches),
            records_lost=sum(b.records_lost for b in batches),
            fifo_overrun=any(b.fifo_overrun for b in batches),
            finished=batches[-1].finished,
            time_reached_ticks=max(b.time_reached_ticks for b in batches),
        )


@dataclass
class AcquisitionStats:
    """Counters of one acquisition (reset by ``start``).

    ``records_lost`` counts records the device dropped (FIFO overrun) or produced but
    never delivered (disconnect); ``loss_exact`` is false where the device cannot say how
    many records it dropped (PHLib reports only a FIFO-full flag).
    """

    records_read: int = 0
    photons: int = 0
    markers: int = 0
    overflows: int = 0
    records_lost: int = 0
    fifo_overruns: int = 0
    loss_exact: bool = True
    disconnected: bool = False
    finished: bool = False
    extra: dict[str, object] = field(default_factory=dict)

    @property
    def complete(self) -> bool:
        """True when the acquisition ended with no record lost."""
        return self.finished and self.records_lost == 0 and self.loss_exact

    def add(self, batch: EventBatch) -> None:
        self.records_read += batch.records
        self.photons += int(batch.ticks.size)
        self.markers += int(batch.marker_ticks.size)
        self.overflows += batch.overflows
        self.records_lost += batch.records_lost
        self.fifo_overruns += int(batch.fifo_overrun)
        self.finished = self.finished or batch.finished


class Tdc(ABC):
    """A time-to-digital converter streaming T2 events.

    Life cycle: ``connect → configure → start → read_events… → stop → close``.  Use as a
    context manager to close on exit.  Every call that waits on the device has a timeout.

    Attributes
    ----------
    resolution_s : float
        Tick length of the event times, known after ``connect``.
    stats : AcquisitionStats
        Counters of the current (or last) acquisition.
    start_tick : int or None
        Device clock at the last measurement's start (see below).
    """

    resolution_s: float
    stats: AcquisitionStats
    #: the device's free-running clock (ticks of ``resolution_s``) at the start of the last
    #: measurement: its tick τ is device time ``start_tick + τ``, one timeline across
    #: measurements.  None where the device restarts its clock at every measurement and
    #: keeps no other (PHLib's PicoHarp 300) or does not say: then only the host clock
    #: dates a measurement.
    start_tick: int | None = None

    @abstractmethod
    def connect(self) -> None:
        """Find and open the device."""

    @abstractmethod
    def configure(self, settings: TdcSettings | Mapping | None = None) -> TdcSettings:
        """Apply settings (validated at the door) and return those in force."""

    @abstractmethod
    def start(self, acquisition_time_s: float | None = None) -> None:
        """Start a T2 measurement lasting ``acquisition_time_s`` (None: 100 h)."""

    @abstractmethod
    def read_events(self, max_records: int | None = None, timeout_s: float = 1.0) -> EventBatch:
        """Read what the device has, waiting at most ``timeout_s`` for the first record.

        Raises
        ------
        DeviceDisconnected
            The device went away; every record received before was already returned.
            Its ``records_received`` and ``records_lost`` attributes give the counts
            (``records_lost`` is a lower bound, or None where the device cannot tell).
        DeviceError
            Any other device fault.
        """

    @abstractmethod
    def stop(self) -> AcquisitionStats:
        """Stop measuring; records still in the device FIFO can be read afterwards."""

    @abstractmethod
    def close(self) -> None:
        """Release the device (idempotent)."""

    def acquire(
        self, acquisition_time_s: float, *, timeout_s: float | None = None
    ) -> tuple[EventBatch, AcquisitionStats]:
        """Run one whole measurement and return all its events.

        Parameters
        ----------
        acquisition_time_s : float
            Measurement length in seconds.
        timeout_s : float, optional
            Wall-clock limit for the whole measurement (default: twice its length + 5 s).

        Raises
        ------
        DeviceTimeout
            The measurement did not finish in ``timeout_s``.
        DeviceError
            Any device fault; its ``events`` attribute holds the events received before.
        """
        acquisition_time_ms(acquisition_time_s)  # validate before any arithmetic
        limit_s = 2.0 * acquisition_time_s + 5.0 if timeout_s is None else timeout_s
        deadline = time.monotonic() + limit_s
        self.start(acquisition_time_s)
        batches: list[EventBatch] = []
        try:
            while True:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise DeviceTimeout(
                        f"TDC measurement of {acquisition_time_s} s did not finish "
                        f"within {limit_s:.1f} s"
                    )
                batch = self.read_events(timeout_s=min(left, 0.5))
                batches.append(batch)
                if batch.finished:
                    break
        except DeviceError as exc:
            # hand what was received to the caller with the error: nothing is dropped
            exc.events = EventBatch.concatenate(batches, self.resolution_s)  # type: ignore[attr-defined]
            self._stop_quietly()
            raise
        except BaseException:  # KeyboardInterrupt, Cancelled, ...: leave the device stopped
            self._stop_quietly()
            raise
        stats = self.stop()
        return EventBatch.concatenate(batches, self.resolution_s), stats

    def _stop_quietly(self) -> None:
        try:
            self.stop()
        except DeviceError:
            logger.debug("stop after a failed acquisition also failed", exc_info=True)

    def __enter__(self) -> Tdc:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
