"""TDC over USB with pyusb: discovery, configuration, T2 streaming, loss accounting.

The wire protocol (vendor control requests, one bulk IN endpoint of T2 records) is
documented in :mod:`drivers.picoharp_protocol`; it is the protocol of fluxprobe's
simulated PicoHarp, not PicoQuant's proprietary one, so a real PicoHarp 300 is driven
through :mod:`drivers.tdc_phlib` instead.  The same code runs against the simulated
device (:class:`drivers.sim_usb.SimulatedUsbBackend`) and against libusb.

Each :meth:`UsbTdc.read_events` polls STATUS once and then makes one bulk transfer, so
every record received is returned by the call that received it: a disconnect raises
:class:`~probing.errors.DeviceDisconnected` only in a call that received nothing, after
all earlier records were delivered.  The status poll gives the device's counters, from
which the driver books FIFO overruns and lost records, and on a disconnect the records
the device had produced but never delivered.

A :class:`UsbTdc` is driven from one thread at a time (the daemon's acquisition task).
"""

from __future__ import annotations

import array
import errno
import logging
from collections.abc import Mapping

import numpy as np
import usb.core
import usb.util

from fluxprobe.errors import DeviceDisconnected, DeviceError, DeviceTimeout, InputError

from . import picoharp_protocol as php
from .tdc import AcquisitionStats, EventBatch, Tdc, TdcSettings, acquisition_time_ms, parse_settings

__all__ = ["UsbTdc", "translate_usb_error"]

logger = logging.getLogger(__name__)

_LIBUSB_ERROR_NO_DEVICE = -4
_LIBUSB_ERROR_PIPE = -9


def _is_disconnect(exc: usb.core.USBError) -> bool:
    return exc.errno == errno.ENODEV or exc.backend_error_code == _LIBUSB_ERROR_NO_DEVICE


def translate_usb_error(exc: usb.core.USBError, what: str, timeout_s: float) -> DeviceError:
    """Our exception for a pyusb error raised during ``what``."""
    if isinstance(exc, usb.core.USBTimeoutError):
        return DeviceTimeout(f"TDC did not answer {what} within {timeout_s:g} s")
    if _is_disconnect(exc):
        return DeviceDisconnected(f"TDC disconnected during {what}: {exc.strerror or exc}")
    if exc.errno == errno.EPIPE or exc.backend_error_code == _LIBUSB_ERROR_PIPE:
        return DeviceError(f"TDC refused {what} (endpoint stalled)")
    return DeviceError(f"USB error during {what}: {exc.strerror or exc}")


class UsbTdc(Tdc):
    """A TDC speaking fluxprobe's USB protocol, found by vendor/product id.

    Parameters
    ----------
    backend : usb.backend.IBackend, optional
        pyusb backend; None lets pyusb pick libusb.  Tests pass
        :class:`drivers.sim_usb.SimulatedUsbBackend`.
    vendor_id, product_id : int
        USB ids to discover (default PicoQuant / PicoHarp 300).
    serial : str, optional
        Pick the device with this serial number when several match.
    read_chunk_records : int
        Records per bulk transfer (default PHLib's TTREADMAX, 131072 = 512 KiB).
    command_timeout_s : float
        Timeout of every control transfer.
    """

    def __init__(
        self,
        *,
        backend: object | None = None,
        vendor_id: int = php.VENDOR_ID,
        product_id: int = php.PRODUCT_ID,
        serial: str | None = None,
        read_chunk_records: int = php.TTREADMAX,
        command_timeout_s: float = 1.0,
    ) -> None:
        if not 128 <= read_chunk_records <= 1 << 22:
            raise InputError(f"read_chunk_records {read_chunk_records} not in 128..4194304")
        if not command_timeout_s > 0:
            raise InputError(f"command_timeout_s must be > 0, got {command_timeout_s}")
        self._backend = backend
        self.vendor_id = vendor_id
        self.product_id = product_id
        self.serial = serial
        self.read_chunk_records = int(read_chunk_records)
        self.command_timeout_s = float(command_timeout_s)
        self._dev: usb.core.Device | None = None
        self._buf = array.array("B", bytes(4 * self.read_chunk_records))
        self._decoder = php.T2Decoder()
        self._started = False
        self._finished = False
        self._disconnected = False
        self._last_status: php.Status | None = None
        self._lost_booked = 0
        self.resolution_s = php.BASE_RESOLUTION_S
        self.identity: php.Identity | None = None
        self.settings: TdcSettings | None = None
        self.stats = AcquisitionStats()

    # --- low level --------------------------------------------------------------------

    def _where(self) -> str:
        return f"{self.vendor_id:04x}:{self.product_id:04x}"

    def _require(self) -> usb.core.Device:
        if self._disconnected:
            raise DeviceDisconnected(f"TDC {self._where()} is disconnected")
        if self._dev is None:
            raise DeviceError("TDC is not connected (call connect first)")
        return self._dev

    def _ctrl_in(self, request: int, length: int) -> bytes:
        dev = self._require()
        name = php.REQUEST_NAMES[request]
        try:
            data = dev.ctrl_transfer(
                php.REQTYPE_IN, request, 0, 0, length, timeout=self._timeout_ms()
            )
        except usb.core.USBError as exc:
            raise self._translate(exc, name) from exc
        return bytes(data)

    def _ctrl_out(self, request: int, payload: bytes = b"") -> None:
        dev = self._require()
        name = php.REQUEST_NAMES[request]
        try:
            dev.ctrl_transfer(php.REQTYPE_OUT, request, 0, 0, payload, timeout=self._timeout_ms())
        except usb.core.USBError as exc:
            raise self._translate(exc, name) from exc

    def _start_clock(self) -> int | None:
        """START_CLOCK: the free-running clock at this START, or None (the device STALLs)."""
        dev = self._require()
        try:
            data = dev.ctrl_transfer(
                php.REQTYPE_IN, php.REQ_START_CLOCK, 0, 0, php.START_CLOCK_SIZE,
                timeout=self._timeout_ms(),
            )  # fmt: skip
        except usb.core.USBError as exc:
            if exc.errno == errno.EPIPE:  # no free-running clock on this device
                return None
            raise self._translate(exc, "START_CLOCK") from exc
        return php.unpack_start_clock(bytes(data))

    def _timeout_ms(self, timeout_s: float | None = None) -> int:
        return max(1, round(1000 * (self.command_timeout_s if timeout_s is None else timeout_s)))

    def _translate(self, exc: usb.core.USBError, what: str) -> DeviceError:
        err = translate_usb_error(exc, what, self.command_timeout_s)
        if isinstance(err, DeviceDisconnected):
            return self._on_disconnect(err)
        return err

    def _on_disconnect(self, err: DeviceDisconnected) -> DeviceDisconnected:
        """Book the records the device produced but never delivered, and say so."""
        self._disconnected = True
        self.stats.disconnected = True
        undelivered = 0
        st = self._last_status
        if self._started and st is not None:
            undelivered = max(0, st.records_produced - st.records_lost - self.stats.records_read)
        self.stats.records_lost += undelivered
        msg = (
            f"{err}; {self.stats.records_read} records received and delivered, "
            f"{self.stats.records_lost} records lost"
        )
        if self._started and not self._finished:
            msg += " (at least: records produced after the last status are unknown)"
            self.stats.loss_exact = False
        logger.info(msg)  # raised below: the caller reports it once
        out = DeviceDisconnected(msg)
        out.records_received = self.stats.records_read  # type: ignore[attr-defined]
        out.records_lost = self.stats.records_lost  # type: ignore[attr-defined]
        return out

    def status(self) -> php.Status:
        """Poll the device's STATUS (flags and counters since START)."""
        st = php.Status.unpack(self._ctrl_in(php.REQ_STATUS, php.Status.SIZE))
        self._last_status = st
        return st

    # --- Tdc interface ------------------------------------------------------------------

    def connect(self) -> None:
        if self._dev is not None:
            return
        match = None
        if self.serial is not None:

            def match(d: usb.core.Device) -> bool:
                try:
                    return usb.util.get_string(d, d.iSerialNumber) == self.serial
                except (usb.core.USBError, ValueError):
                    return False

        try:
            dev = usb.core.find(
                backend=self._backend,
                idVendor=self.vendor_id,
                idProduct=self.product_id,
                custom_match=match,
            )
        except usb.core.NoBackendError as exc:
            raise DeviceError("no USB backend available (is libusb installed?)") from exc
        except usb.core.USBError as exc:
            raise translate_usb_error(exc, "discovery", self.command_timeout_s) from exc
        if dev is None:
            serial = f" with serial {self.serial}" if self.serial else ""
            raise DeviceError(f"no TDC with USB id {self._where()}{serial} found")
        try:
            dev.set_configuration()
            usb.util.claim_interface(dev, php.INTERFACE)
        except usb.core.USBError as exc:
            usb.util.dispose_resources(dev)
            raise translate_usb_error(exc, "opening the device", self.command_timeout_s) from exc
        self._dev = dev
        try:
            ident = php.Identity.unpack(self._ctrl_in(php.REQ_IDENTIFY, php.Identity.SIZE))
        except DeviceError as exc:
            self.close()
            raise DeviceError(
                f"USB device {self._where()} does not speak the fluxprobe TDC protocol "
                f"({exc}); a real PicoHarp 300 is driven through PHLib: use kind='phlib'"
            ) from exc
        if ident.magic != php.MAGIC or ident.protocol_version != php.PROTOCOL_VERSION:
            self.close()
            raise DeviceError(
                f"USB device {self._where()} answered IDENTIFY with {ident.magic!r} "
                f"v{ident.protocol_version}, expected {php.MAGIC!r} v{php.PROTOCOL_VERSION}"
            )
        self.identity = ident
        self.resolution_s = ident.base_resolution_fs * 1e-15
        logger.info(
            "connected TDC %s: %d channels, %g s resolution, FIFO %d records",
            self._where(),
            ident.n_channels,
            self.resolution_s,
            ident.fifo_capacity_records,
        )

    def configure(self, settings: TdcSettings | Mapping | None = None) -> TdcSettings:
        s = parse_settings(settings)
        wire = php.DeviceSettingsWire(
            binning=s.binning,
            sync_divider=s.sync_divider,
            channel_mask=s.channel_mask,
            cfd_level_mV=s.cfd_level_mV,
            cfd_zero_cross_mV=s.cfd_zero_cross_mV,
            markers=(~s.marker_mask & 0xF) | (s.marker_falling_mask << 4),
        )
        self._ctrl_out(php.REQ_CONFIGURE, wire.pack())
        applied, resolution_fs = php.unpack_get_config(
            self._ctrl_in(php.REQ_GET_CONFIG, php.DeviceSettingsWire.SIZE + 4)
        )
        if applied != wire:
            raise DeviceError(f"TDC applied {applied} instead of {wire}")
        self.resolution_s = resolution_fs * 1e-15
        self.settings = s
        logger.info("TDC configured: %s", s)
        return s

    def start(self, acquisition_time_s: float | None = None) -> None:
        ms = acquisition_time_ms(acquisition_time_s)
        if self.settings is None:
            self.configure()
        self._ctrl_out(php.REQ_START, php.pack_start(ms))
        self.start_tick = self._start_clock()
        self._decoder = php.T2Decoder()
        self.stats = AcquisitionStats()
        self._started, self._finished = True, False
        self._last_status = None
        self._lost_booked = 0
        logger.info("TDC measurement started for %d ms", ms)

    def read_events(self, max_records: int | None = None, timeout_s: float = 1.0) -> EventBatch:
        if not self._started:
            raise DeviceError("TDC read_events before start")
        if not timeout_s > 0:
            raise InputError(f"timeout_s must be > 0, got {timeout_s}")
        if self._finished:
            return EventBatch.empty(self.resolution_s, finished=True)
        n = self.read_chunk_records if max_records is None else int(max_records)
        if not 1 <= n <= self.read_chunk_records:
            raise InputError(f"max_records {max_records} not in 1..{self.read_chunk_records}")
        st = self.status()
        lost = st.records_lost - self._lost_booked
        self._lost_booked = st.records_lost
        if st.fifo_full or lost:
            logger.warning("TDC FIFO overrun: %d records lost (%d in total)", lost, st.records_lost)
        if st.flags & php.FLAG_SYSERROR:
            raise DeviceError("TDC reports a hardware error (SYSERROR flag)")
        delivered_total = st.records_produced - st.records_lost
        words = np.empty(0, np.uint32)
        if self.stats.records_read < delivered_total or st.active:
            nbytes = self._bulk_read(4 * n, timeout_s)
            words = np.frombuffer(self._buf, dtype="<u4", count=nbytes // 4)
        dec = self._decoder.decode(words)
        finished = not st.active and self.stats.records_read + words.size >= delivered_total
        batch = EventBatch(
            ticks=dec.ticks,
            channels=dec.channels,
            marker_ticks=dec.marker_ticks,
            marker_bits=dec.marker_bits,
            resolution_s=self.resolution_s,
            records=int(words.size),
            overflows=dec.n_overflows,
            records_lost=int(lost),
            fifo_overrun=bool(st.fifo_full or lost),
            finished=finished,
            time_reached_ticks=dec.time_reached,
        )
        self.stats.add(batch)
        self._finished = finished
        return batch

    def _bulk_read(self, nbytes: int, timeout_s: float) -> int:
        dev = self._require()
        view = self._buf if nbytes == len(self._buf) else array.array("B", bytes(nbytes))
        try:
            got = dev.read(php.EP_RECORDS_IN, view, timeout=self._timeout_ms(timeout_s))
        except usb.core.USBTimeoutError:
            return 0
        except usb.core.USBError as exc:
            raise self._translate(exc, "reading T2 records") from exc
        if got % 4:
            raise DeviceError(f"TDC sent {got} bytes, not a whole number of 4-byte records")
        if view is not self._buf:
            self._buf[:got] = view[:got]
        return got

    def stop(self) -> AcquisitionStats:
        if self._dev is not None and not self._disconnected:
            self._ctrl_out(php.REQ_STOP)
            st = self.status()
            lost = st.records_lost - self._lost_booked
            if lost:
                self.stats.records_lost += lost
                self.stats.fifo_overruns += 1
                self._lost_booked = st.records_lost
        logger.info("TDC stopped: %s", self.stats)
        return self.stats

    def close(self) -> None:
        dev, self._dev = self._dev, None
        if dev is not None:
            try:
                usb.util.dispose_resources(dev)
            except usb.core.USBError:  # already gone
                logger.debug("ignoring USB error while releasing a TDC", exc_info=True)
