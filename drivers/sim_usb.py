"""A simulated PicoHarp 300 behind a pyusb backend.

:class:`SimulatedPicoHarp` emulates the device side of fluxprobe's USB TDC protocol
(:mod:`drivers.picoharp_protocol`): descriptors, the vendor control requests, and a FIFO
of T2 records drained through bulk endpoint 0x82.  :class:`SimulatedUsbBackend`
implements ``usb.backend.IBackend`` on top of it, so the driver runs exactly the pyusb
code path it runs on real hardware::

    backend = SimulatedUsbBackend(SimulatedPicoHarp(PoissonSource(1e6)))
    dev = usb.core.find(backend=backend, idVendor=0x0E0D, idProduct=0x0003)

Time.  With ``paced=True`` the device clock is the wall clock since START: every call
first produces the records whose time has come, and a host that does not read fast
enough overruns the FIFO as a real one would.  With ``paced=False`` device time advances
only as fast as the host drains the FIFO (records wait in a staging queue until there is
room, and the FIFO is kept topped up to two read chunks), so tests run at full speed and
never lose a record unless a fault is injected.

The free-running clock (START_CLOCK).  The device answers START_CLOCK with the tick its
free-running clock showed at the last START: a photon source that knows the lab's clock
(``source.clock_tick()``: the lab time of the coming measurement's tick 0, in ticks, as
:class:`drivers.sim_lab.LabPhotonSource` does) sets it, so each pixel's start is exactly
the simulator's truth; otherwise measurements follow one another on the device clock with
no gap (each START at the previous measurement's last device tick).

``free_running_clock=False`` makes the device STALL START_CLOCK, as a PicoHarp 300 behind
PHLib would: each measurement's ticks then stand alone.

Marker inputs.  :meth:`SimulatedPicoHarp.pulse_marker` is a TTL edge on the marker inputs
M1..M4 (a scan controller's pixel and line markers): recorded as a marker record at the
device time of the call (paced; unpaced: at the time produced so far), with the source's
own markers, for the inputs CONFIGURE left enabled.  :attr:`SimulatedPicoHarp.marker_log`
keeps the (tick, bits) of every such record the device encoded.

Faults.  :meth:`SimulatedPicoHarp.unplug` (or ``disconnect_after_records``) makes every
later transfer fail with ``USBError`` errno 19 (ENODEV), as libusb does when a device is
pulled; :meth:`SimulatedPicoHarp.stall_host` lets device time pass without the host
reading, so the FIFO overruns, photon records are dropped and counted, and the FIFO-full
flag is latched until the next STATUS.  Overflow records are never dropped.
"""

from __future__ import annotations

import array
import errno
import logging
import threading
import time
from collections import deque
from types import SimpleNamespace

import numpy as np
import usb.backend
import usb.core

from fluxprobe.errors import InputError

from . import picoharp_protocol as php
from .photon_source import PhotonSource

__all__ = ["SimulatedPicoHarp", "SimulatedUsbBackend"]

logger = logging.getLogger(__name__)

_GET_DESCRIPTOR = 0x06
_DESC_STRING = 0x03
_SPEED_HIGH = 3  # usb.util.SPEED_HIGH


def _no_device() -> usb.core.USBError:
    return usb.core.USBError("No such device (it may have been disconnected)", -4, errno.ENODEV)


def _stall() -> usb.core.USBError:
    return usb.core.USBError("Pipe error", -9, errno.EPIPE)


def _timeout() -> usb.core.USBTimeoutError:
    return usb.core.USBTimeoutError("Operation timed out", -7, errno.ETIMEDOUT)


class SimulatedPicoHarp:
    """Device side of the simulated TDC.

    Parameters
    ----------
    source : PhotonSource
        Where photons come from; its ``resolution_s`` is the device's base resolution.
    paced : bool
        Produce records in real time (True) or as fast as the host reads (False).
    fifo_capacity_records : int
        FIFO size; photon records that do not fit are dropped and counted.
    serial : str
        USB serial number string.
    disconnect_after_records : int, optional
        Unplug after delivering this many records (fault injection).
    """

    def __init__(
        self,
        source: PhotonSource,
        *,
        paced: bool = True,
        fifo_capacity_records: int = 1 << 21,
        serial: str = "SIM00001",
        disconnect_after_records: int | None = None,
        bus: int = 1,
        address: int = 7,
        free_running_clock: bool = True,
    ) -> None:
        if not isinstance(source, PhotonSource):
            raise InputError("source must implement PhotonSource (photons, resolution_s)")
        if fifo_capacity_records < 1024:
            raise InputError(f"fifo_capacity_records {fifo_capacity_records} < 1024")
        self.source = source
        self.paced = bool(paced)
        self.fifo_capacity_records = int(fifo_capacity_records)
        self.serial = serial
        self.disconnect_after_records = disconnect_after_records
        self.bus, self.address = bus, address
        res_fs = source.resolution_s * 1e15
        self.resolution_fs = round(res_fs)
        if self.resolution_fs < 1 or abs(res_fs - self.resolution_fs) > 1e-6 * res_fs:
            raise InputError(f"source resolution {source.resolution_s} s is not whole fs")
        self.plugged = True
        self.free_running_clock = bool(free_running_clock)
        self.settings = php.DeviceSettingsWire(0, 1, 0b11, (100, 100), (10, 10))
        self._pulses: list[tuple[int, int]] = []  # marker-input edges not yet encoded
        self.marker_log: list[tuple[int, int]] = []
        self._lock = threading.RLock()
        self.start_clock: int | None = None  # free-running clock at the last START (ticks)
        self._fifo: deque[np.ndarray] = deque()
        self._fifo_head = 0  # records already sent from _fifo[0]
        self._reset_counters()
        self.strings = {1: "PicoQuant GmbH", 2: "PicoHarp 300 (fluxprobe simulation)", 3: serial}

    # --- state ------------------------------------------------------------------------

    def _reset_counters(self) -> None:
        self.active = False
        self.ctc_done = False
        self.records_produced = 0
        self.records_lost = 0
        self.records_sent = 0
        self.fifo_fill = 0
        self._fifo.clear()
        self._fifo_head = 0
        self._staging: deque[np.ndarray] = deque()
        self._staged = 0
        self._fifo_full_latch = False
        self._now_tick = 0
        self._stop_tick = 0
        self._t0 = 0.0
        self._encoder = php.T2Encoder()
        self._pulses = []
        self.marker_log = []
        self._sync_count = 0
        self._span_ticks = max(1, round(1e-3 / self.source.resolution_s))

    def unplug(self) -> None:
        """Pull the cable: every later transfer fails with ENODEV."""
        with self._lock:
            if self.plugged:
                logger.info("simulated TDC %s unplugged", self.serial)
            self.plugged = False

    def stall_host(self, duration_s: float) -> None:
        """Let ``duration_s`` of device time pass without the host reading."""
        with self._lock:
            if not self.active:
                return
            if self.paced:
                self._t0 -= duration_s
                self._advance_paced()
            else:
                self._produce_until(self._now_tick + round(duration_s / self.source.resolution_s))
                self._drain_staging(lossless=False)

    def pulse_marker(self, bits: int) -> None:
        """A TTL pulse on the marker inputs ``bits`` (bit i: M(i+1)) now; ignored while no
        measurement runs, as on the hardware."""
        if not 1 <= int(bits) <= 0xF:
            raise InputError(f"marker bits must be 1..15, got {bits}")
        with self._lock:
            if not self.active:
                return
            tick = self._now_tick
            if self.paced:
                tick = max(tick, int((time.monotonic() - self._t0) / self.source.resolution_s))
            self._pulses.append((tick, int(bits)))

    @property
    def now_tick(self) -> int:
        """Device time: ticks produced so far since START."""
        return self._now_tick

    # --- production -----------------------------------------------------------------------

    def _produce_until(self, target_tick: int) -> None:
        """Generate the records of device time up to ``target_tick`` into the staging queue."""
        target = min(target_tick, self._stop_tick)
        max_span = max(1, round(0.05 / self.source.resolution_s))
        while self._now_tick < target:
            b = min(target, self._now_tick + max_span)
            self._produce(self._now_tick, b)
        if self._now_tick >= self._stop_tick and self.active:
            self.active = False
            self.ctc_done = True

    def _produce(self, a: int, b: int) -> None:
        ticks, channels = self.source.photons(a, b)
        enabled = [i for i in range(php.N_CHANNELS) if self.settings.channel_mask >> i & 1]
        keep = np.isin(channels, enabled)
        if self.settings.sync_divider > 1:
            sync = np.flatnonzero(channels == 0)
            order = (self._sync_count + np.arange(sync.size)) % self.settings.sync_divider
            keep[sync[order != 0]] = False
            self._sync_count += sync.size
        if not keep.all():
            ticks, channels = ticks[keep], channels[keep]
        mt, mb = np.empty(0, np.int64), np.empty(0, np.uint8)
        markers = getattr(self.source, "markers", None)
        if callable(markers):  # the lab's external markers (chopped beam, mains phase)
            mt, mb = markers(a, b)
        due = [p for p in self._pulses if p[0] < b]
        if due:  # the marker inputs' edges (a scan controller's pixel and line markers)
            self._pulses = [p for p in self._pulses if p[0] >= b]
            mt = np.concatenate([mt, np.array([max(t, a) for t, _ in due], np.int64)])
            mb = np.concatenate([mb, np.array([bits for _, bits in due], np.uint8)])
            order = np.argsort(mt, kind="stable")
            mt, mb = mt[order], mb[order]
        if mt.size:
            mb = (np.asarray(mb, np.uint8) & np.uint8(self.settings.marker_mask)).astype(np.uint8)
            mt, mb = np.asarray(mt, np.int64)[mb != 0], mb[mb != 0]
            self.marker_log.extend(zip((mt & ~np.int64(0xF)).tolist(), mb.tolist()))
        words = self._encoder.encode(ticks, channels, b, mt, mb)
        self._now_tick = b
        if words.size:
            self._staging.append(words)
            self._staged += int(words.size)

    def _drain_staging(self, lossless: bool) -> None:
        """Move staged records into the FIFO.

        ``lossless`` (unpaced): only what fits; the rest waits, as if its time had not come.
        Otherwise the records' time has come: what does not fit is dropped (photon
        records only; overflow records are always kept).
        """
        while self._staging:
            words = self._staging[0]
            space = self.fifo_capacity_records - self.fifo_fill
            if lossless:
                if space <= 0:
                    return
                if words.size > space:
                    self._staging[0] = words[space:]
                    words = words[:space]
                else:
                    self._staging.popleft()
            else:
                self._staging.popleft()
            self._staged -= int(words.size)
            self.records_produced += int(words.size)
            if words.size > space:
                # overflow and marker records are kept (the time base and the markers
                # survive an overrun); photon records are dropped
                overflow = (words >> np.uint32(28)) == np.uint32(php.SPECIAL_CHANNEL)
                room = max(space - int(overflow.sum()), 0)
                kept = overflow.copy()
                kept[np.flatnonzero(~overflow)[:room]] = True
                lost = int(words.size - kept.sum())
                if lost:
                    self.records_lost += lost
                    self._fifo_full_latch = True
                    words = words[kept]
            if words.size:
                self._fifo.append(words)
                self.fifo_fill += int(words.size)

    @property
    def busy(self) -> bool:
        """Measuring, or records of past device time still waiting for FIFO space."""
        return self.active or self._staged > 0

    def _advance_paced(self) -> None:
        if self.active:
            elapsed_s = time.monotonic() - self._t0
            self._produce_until(int(elapsed_s / self.source.resolution_s))
        self._drain_staging(lossless=False)

    def _advance(self, want_records: int) -> None:
        if self.paced:
            self._advance_paced()
            return
        want = min(want_records, self.fifo_capacity_records)
        span = self._span_ticks
        while self.busy and self.fifo_fill < want:
            if not self._staged:
                before = self._now_tick
                self._produce_until(self._now_tick + span)
                if self._staged < want // 8 and self._now_tick > before:
                    span = min(span * 2, max(1, round(1.0 / self.source.resolution_s)))
            self._drain_staging(lossless=True)
        self._span_ticks = span

    # --- requests (called by the backend with the lock held) ----------------------------

    def _check(self) -> None:
        if not self.plugged:
            raise _no_device()

    def control_in(self, request: int, length: int) -> bytes:
        with self._lock:
            self._check()
            if request == php.REQ_IDENTIFY:
                return php.Identity(
                    php.MAGIC,
                    php.PROTOCOL_VERSION,
                    php.N_CHANNELS,
                    self.resolution_fs,
                    self.fifo_capacity_records,
                ).pack()[:length]
            if request == php.REQ_STATUS:
                self._advance(2 * php.TTREADMAX)
                flags = (
                    (php.FLAG_ACTIVE if self.busy else 0)
                    | (php.FLAG_FIFOFULL if self._fifo_full_latch else 0)
                    | (php.FLAG_CTC_DONE if self.ctc_done else 0)
                )
                self._fifo_full_latch = False
                return php.Status(
                    flags,
                    self.fifo_fill,
                    self.records_produced,
                    self.records_lost,
                    self._now_tick,
                ).pack()[:length]
            if request == php.REQ_GET_CONFIG:
                return php.pack_get_config(self.settings, self.resolution_fs)[:length]
            if (
                request == php.REQ_START_CLOCK
                and self.start_clock is not None
                and self.free_running_clock
            ):
                return php.pack_start_clock(self.start_clock)[:length]
            raise _stall()

    def control_out(self, request: int, payload: bytes) -> None:
        with self._lock:
            self._check()
            if request == php.REQ_CONFIGURE:
                if len(payload) != php.DeviceSettingsWire.SIZE:
                    raise _stall()
                wire = php.DeviceSettingsWire.unpack(payload)
                if wire.problems():
                    logger.info("simulated TDC refuses CONFIGURE: %s", wire.problems())
                    raise _stall()
                self.settings = wire
            elif request == php.REQ_START:
                if len(payload) != 4:
                    raise _stall()
                ms = php.unpack_start(payload)
                if not php.ACQ_TIME_MIN_MS <= ms <= php.ACQ_TIME_MAX_MS:
                    raise _stall()
                last = None if self.start_clock is None else self.start_clock + self._now_tick
                self._reset_counters()
                clock = getattr(self.source, "clock_tick", None)
                self.start_clock = int(clock()) if callable(clock) else (last or 0)
                self._stop_tick = ms * 10**12 // self.resolution_fs
                self._t0 = time.monotonic()
                self.active = True
            elif request == php.REQ_STOP:
                self._advance_paced()
                self.active = False
            else:
                raise _stall()

    def read_records(self, max_records: int, timeout_s: float) -> np.ndarray:
        """Bulk IN: up to ``max_records`` records, waiting up to ``timeout_s`` for one."""
        deadline = time.monotonic() + timeout_s
        while True:
            with self._lock:
                self._check()
                self._advance(2 * php.TTREADMAX)
                if self.fifo_fill:
                    return self._pop(max_records)
                idle = not self.busy
            left = deadline - time.monotonic()
            if left <= 0:
                raise _timeout()
            # an idle device with an empty FIFO only NAKs: wait out the timeout
            time.sleep(min(left, 0.05 if idle else 0.0005))

    def _pop(self, max_records: int) -> np.ndarray:
        n = min(max_records, self.fifo_fill)
        if self.disconnect_after_records is not None:
            budget = self.disconnect_after_records - self.records_sent
            if budget <= 0:
                self.unplug()
                raise _no_device()
            n = min(n, budget)
        parts = []
        need = n
        while need:
            head = self._fifo[0]
            take = min(need, head.size - self._fifo_head)
            parts.append(head[self._fifo_head : self._fifo_head + take])
            self._fifo_head += take
            need -= take
            if self._fifo_head == head.size:
                self._fifo.popleft()
                self._fifo_head = 0
        self.fifo_fill -= n
        self.records_sent += n
        return parts[0] if len(parts) == 1 else np.concatenate(parts)

    # --- descriptors ------------------------------------------------------------------

    def device_descriptor(self) -> SimpleNamespace:
        return SimpleNamespace(
            bLength=18,
            bDescriptorType=1,
            bcdUSB=0x0200,
            bDeviceClass=0,
            bDeviceSubClass=0,
            bDeviceProtocol=0,
            bMaxPacketSize0=64,
            idVendor=php.VENDOR_ID,
            idProduct=php.PRODUCT_ID,
            bcdDevice=0x0100,
            iManufacturer=1,
            iProduct=2,
            iSerialNumber=3,
            bNumConfigurations=1,
            address=self.address,
            bus=self.bus,
            port_number=1,
            port_numbers=(1,),
            speed=_SPEED_HIGH,
        )

    def string_descriptor(self, index: int) -> bytes:
        if index == 0:
            return bytes([4, _DESC_STRING, 0x09, 0x04])  # English (US)
        text = self.strings.get(index)
        if text is None:
            raise _stall()
        body = text.encode("utf-16-le")
        return bytes([2 + len(body), _DESC_STRING]) + body


_CONFIG = SimpleNamespace(
    bLength=9,
    bDescriptorType=2,
    wTotalLength=9 + 9 + 7,
    bNumInterfaces=1,
    bConfigurationValue=1,
    iConfiguration=0,
    bmAttributes=0x80,
    bMaxPower=250,
    extra_descriptors=[],
)
_INTERFACE = SimpleNamespace(
    bLength=9,
    bDescriptorType=4,
    bInterfaceNumber=php.INTERFACE,
    bAlternateSetting=0,
    bNumEndpoints=1,
    bInterfaceClass=0xFF,
    bInterfaceSubClass=0,
    bInterfaceProtocol=0,
    iInterface=0,
    extra_descriptors=[],
)
_ENDPOINT = SimpleNamespace(
    bLength=7,
    bDescriptorType=5,
    bEndpointAddress=php.EP_RECORDS_IN,
    bmAttributes=0x02,  # bulk
    wMaxPacketSize=php.MAX_PACKET_SIZE,
    bInterval=0,
    bRefresh=0,
    bSynchAddress=0,
    extra_descriptors=[],
)


class _Handle:
    def __init__(self, device: SimulatedPicoHarp) -> None:
        self.device = device
        self.configuration = 0
        self.claimed: set[int] = set()
        self.open = True


class SimulatedUsbBackend(usb.backend.IBackend):
    """pyusb backend whose bus holds simulated devices.

    Parameters
    ----------
    *devices : SimulatedPicoHarp
        Devices on the simulated bus; unplugged ones are not enumerated.
    """

    def __init__(self, *devices: SimulatedPicoHarp) -> None:
        super().__init__()
        self.devices = list(devices)

    # enumeration and descriptors
    def enumerate_devices(self) -> list[SimulatedPicoHarp]:
        return [d for d in self.devices if d.plugged]

    def get_parent(self, dev: SimulatedPicoHarp) -> None:
        return None

    def get_device_descriptor(self, dev: SimulatedPicoHarp) -> SimpleNamespace:
        return dev.device_descriptor()

    def get_configuration_descriptor(self, dev: SimulatedPicoHarp, config: int) -> SimpleNamespace:
        if config != 0:
            raise IndexError(f"configuration {config}")
        return _CONFIG

    def get_interface_descriptor(
        self, dev: SimulatedPicoHarp, intf: int, alt: int, config: int
    ) -> SimpleNamespace:
        if (config, intf, alt) != (0, 0, 0):
            raise IndexError(f"interface {intf} alt {alt}")
        return _INTERFACE

    def get_endpoint_descriptor(
        self, dev: SimulatedPicoHarp, ep: int, intf: int, alt: int, config: int
    ) -> SimpleNamespace:
        if (config, intf, alt, ep) != (0, 0, 0, 0):
            raise IndexError(f"endpoint {ep}")
        return _ENDPOINT

    # handles
    def open_device(self, dev: SimulatedPicoHarp) -> _Handle:
        if not dev.plugged:
            raise _no_device()
        return _Handle(dev)

    def close_device(self, dev_handle: _Handle) -> None:
        dev_handle.open = False

    def _live(self, h: _Handle) -> SimulatedPicoHarp:
        if not h.device.plugged:
            raise _no_device()
        if not h.open:
            raise usb.core.USBError("Invalid parameter", -2, errno.EINVAL)
        return h.device

    def set_configuration(self, dev_handle: _Handle, config_value: int) -> None:
        self._live(dev_handle)
        if config_value not in (0, _CONFIG.bConfigurationValue):
            raise usb.core.USBError("Entity not found", -5, errno.ENOENT)
        dev_handle.configuration = config_value

    def get_configuration(self, dev_handle: _Handle) -> int:
        self._live(dev_handle)
        return dev_handle.configuration

    def set_interface_altsetting(self, dev_handle: _Handle, intf: int, altsetting: int) -> None:
        self._live(dev_handle)
        if (intf, altsetting) != (0, 0):
            raise usb.core.USBError("Entity not found", -5, errno.ENOENT)

    def claim_interface(self, dev_handle: _Handle, intf: int) -> None:
        self._live(dev_handle)
        if intf != php.INTERFACE:
            raise usb.core.USBError("Entity not found", -5, errno.ENOENT)
        dev_handle.claimed.add(intf)

    def release_interface(self, dev_handle: _Handle, intf: int) -> None:
        dev_handle.claimed.discard(intf)

    def is_kernel_driver_active(self, dev_handle: _Handle, intf: int) -> bool:
        return False

    def detach_kernel_driver(self, dev_handle: _Handle, intf: int) -> None:
        return None

    def attach_kernel_driver(self, dev_handle: _Handle, intf: int) -> None:
        return None

    def clear_halt(self, dev_handle: _Handle, ep: int) -> None:
        self._live(dev_handle)

    def reset_device(self, dev_handle: _Handle) -> None:
        self._live(dev_handle)

    # transfers
    def bulk_write(
        self, dev_handle: _Handle, ep: int, intf: int, data: array.array[int], timeout: int
    ) -> int:
        self._live(dev_handle)
        raise _stall()  # the device has no OUT endpoint

    def bulk_read(
        self, dev_handle: _Handle, ep: int, intf: int, buff: array.array[int], timeout: int
    ) -> int:
        dev = self._live(dev_handle)
        if ep != php.EP_RECORDS_IN or intf not in dev_handle.claimed:
            raise _stall()
        timeout_s = (timeout if timeout else 1000) / 1000.0
        nbytes = len(buff) * buff.itemsize
        words = dev.read_records(nbytes // 4, timeout_s)
        raw = words.astype("<u4", copy=False).tobytes()
        memoryview(buff).cast("B")[: len(raw)] = raw
        return len(raw)

    def ctrl_transfer(
        self,
        dev_handle: _Handle,
        bmRequestType: int,
        bRequest: int,
        wValue: int,
        wIndex: int,
        data: array.array[int],
        timeout: int,
    ) -> int:
        dev = self._live(dev_handle)
        length = len(data) * data.itemsize
        if bmRequestType == 0x80 and bRequest == _GET_DESCRIPTOR:
            if wValue >> 8 != _DESC_STRING:
                raise _stall()
            raw = dev.string_descriptor(wValue & 0xFF)[:length]
        elif bmRequestType == php.REQTYPE_IN:
            raw = dev.control_in(bRequest, length)
        elif bmRequestType == php.REQTYPE_OUT:
            dev.control_out(bRequest, bytes(memoryview(data).cast("B")))
            return length
        else:
            raise _stall()
        memoryview(data).cast("B")[: len(raw)] = raw
        return len(raw)
