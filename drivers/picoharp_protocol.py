"""PicoHarp 300 vendor protocol mirror: T2 record layout and the USB command set.

This module holds bytes and bit layouts only; behaviour (timeouts, loss accounting,
error translation) lives in :mod:`drivers.tdc_usb` and :mod:`drivers.tdc_phlib`.

T2 records
----------
The record layout and the pure codec (overflow correction, markers, the encoder a
device runs) live once in :mod:`probing.t2codec`, shared with the PTU readers of
:mod:`storage.tttr_records`; this module re-exports them and adds :class:`T2Decoder`,
which treats an impossible record as a device fault.  Marker times come out with their
low 4 bits cleared (the hardware puts the marker lines there).

USB discovery
-------------
PicoQuant's USB vendor id is 0x0E0D and the PicoHarp 300's product id is 0x0003 (the ids
of PicoQuant's Linux udev rule for the PicoHarp, ``ATTRS{idVendor}=="0e0d",
ATTRS{idProduct}=="0003"``).  Discovery uses these ids by default.

USB command protocol (fluxprobe's, not PicoQuant's)
---------------------------------------------------
The real PicoHarp 300 speaks a proprietary, undocumented protocol that only PicoQuant's
PHLib implements; real instruments are therefore driven through the ctypes PHLib backend
(:mod:`drivers.tdc_phlib`, ``kind="phlib"``).  The protocol below is the one of fluxprobe's
simulated PicoHarp (:mod:`drivers.sim_usb`) and of any device (firmware, FPGA bridge) that
chooses to implement it.  A device proves it speaks it by answering IDENTIFY with
:data:`MAGIC`; a real PicoHarp does not, and the USB driver then says to use PHLib.

One vendor-specific interface (class 0xFF, number 0, alternate setting 0) with one bulk
IN endpoint, :data:`EP_RECORDS_IN` = 0x82 (512-byte packets), that streams T2 records
from the device FIFO in arrival order.  A bulk read returns what the FIFO holds, up to
the requested length, as whole records; with an empty FIFO the device NAKs, so the read
times out.  Commands are vendor control transfers on endpoint 0, all multi-byte fields
little-endian:

=================  ====  ========  ===========================================  =======
request            code  type      data stage                                   length
=================  ====  ========  ===========================================  =======
IDENTIFY           0x01  IN  0xC0  ``<8sHHII`` magic, protocol version,          20
                                   number of input channels, base resolution in
                                   femtoseconds, FIFO capacity in records
CONFIGURE          0x10  OUT 0x40  ``<BBBBhhhh`` binning, sync divider, channel   12
                                   enable mask (bit i = input i), marker byte
                                   (bits 0..3: marker input M1..M4 *disabled*;
                                   bits 4..7: M1..M4 on the falling edge; 0 =
                                   all enabled, rising, as before this byte),
                                   CFD level ch0 (mV), CFD zero cross ch0 (mV),
                                   CFD level ch1 (mV), CFD zero cross ch1 (mV)
START              0x11  OUT 0x40  ``<I`` acquisition time in ms                  4
                                   (1..360000000); clears the FIFO, the
                                   counters and the time base
STOP               0x12  OUT 0x40  none                                          0
STATUS             0x20  IN  0xC0  ``<IIQQQ`` flags, FIFO fill (records),         32
                                   records produced, records lost (both since
                                   START), elapsed device time (ticks)
GET_CONFIG         0x21  IN  0xC0  CONFIGURE's 12 bytes + ``<I`` T2 resolution     16
                                   in femtoseconds
START_CLOCK        0x22  IN  0xC0  ``<Q`` the device's free-running clock (T2      8
                                   ticks, never reset by START) at the last
                                   START's time-base reset; optional: a device
                                   without such a clock STALLs
=================  ====  ========  ===========================================  =======

START_CLOCK puts every measurement on one device timeline: tick ``τ`` of a measurement
is device time ``start_clock + τ``, exactly (:attr:`drivers.tdc.Tdc.start_tick`).  The
simulated PicoHarp answers it; a device that STALLs it (as PHLib's PicoHarp 300 would, whose
time tags restart at every measurement) leaves only the host clock to date measurements.

Status flags: :data:`FLAG_ACTIVE` (a measurement is running), :data:`FLAG_FIFOFULL`
(records were dropped because the FIFO was full since the previous STATUS; cleared by
reading it; the lost count is in the records-lost field), :data:`FLAG_CTC_DONE` (the
acquisition time has elapsed), :data:`FLAG_SYSERROR` (hardware fault).  A request with
an invalid value is refused with a STALL (pipe error).  As on the PicoHarp, binning
applies to histogram and T3 modes only: T2 time tags always count the base resolution.
A device never drops overflow records, so the time base survives an overrun.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from fluxprobe.errors import DeviceError
from fluxprobe.probing.t2codec import (
    MAX_INPUT_CHANNEL,
    OVERFLOW_RECORD,
    SPECIAL_CHANNEL,
    T2_WRAPAROUND,
    TIME_MASK,
    T2Encoder,
    encode_marker,
    split_t2,
)

__all__ = [
    "VENDOR_ID",
    "PRODUCT_ID",
    "T2_WRAPAROUND",
    "OVERFLOW_RECORD",
    "SPECIAL_CHANNEL",
    "TIME_MASK",
    "MAX_INPUT_CHANNEL",
    "MAGIC",
    "Identity",
    "DeviceSettingsWire",
    "Status",
    "T2Decoder",
    "T2Encoder",
    "DecodedT2",
    "encode_marker",
]

# --- USB identity ---------------------------------------------------------------------
VENDOR_ID = 0x0E0D  # PicoQuant GmbH
PRODUCT_ID = 0x0003  # PicoHarp 300
INTERFACE = 0
EP_RECORDS_IN = 0x82
MAX_PACKET_SIZE = 512
MAGIC = b"FLUXTDC1"
PROTOCOL_VERSION = 1

# --- control requests -------------------------------------------------------------------
REQTYPE_OUT = 0x40  # host-to-device | vendor | device
REQTYPE_IN = 0xC0  # device-to-host | vendor | device
REQ_IDENTIFY = 0x01
REQ_CONFIGURE = 0x10
REQ_START = 0x11
REQ_STOP = 0x12
REQ_STATUS = 0x20
REQ_GET_CONFIG = 0x21
REQ_START_CLOCK = 0x22
REQUEST_NAMES = {
    REQ_IDENTIFY: "IDENTIFY",
    REQ_CONFIGURE: "CONFIGURE",
    REQ_START: "START",
    REQ_STOP: "STOP",
    REQ_STATUS: "STATUS",
    REQ_GET_CONFIG: "GET_CONFIG",
    REQ_START_CLOCK: "START_CLOCK",
}

FLAG_ACTIVE = 0x0001
FLAG_FIFOFULL = 0x0002
FLAG_CTC_DONE = 0x0004
FLAG_SYSERROR = 0x0100

# --- limits (those of PHLib 3.0's phdefin.h for the PicoHarp 300) ----------------------
N_CHANNELS = 2
BINNING_MAX = 7  # BINSTEPSMAX 8 steps: 0..7
SYNC_DIV_MIN, SYNC_DIV_MAX = 1, 8
CFD_LEVEL_MIN_MV, CFD_LEVEL_MAX_MV = 0, 800  # DISCRMIN, DISCRMAX
CFD_ZC_MIN_MV, CFD_ZC_MAX_MV = 0, 20  # ZCMIN, ZCMAX
ACQ_TIME_MIN_MS, ACQ_TIME_MAX_MS = 1, 360_000_000  # ACQTMIN, ACQTMAX (100 h)
TTREADMAX = 131072  # records per FIFO read
BASE_RESOLUTION_S = 4e-12


_IDENTIFY = struct.Struct("<8sHHII")
_SETTINGS = struct.Struct("<BBBBhhhh")
_GET_CONFIG = struct.Struct("<BBBBhhhhI")
_START = struct.Struct("<I")
_STATUS = struct.Struct("<IIQQQ")


@dataclass(frozen=True)
class Identity:
    """IDENTIFY reply."""

    magic: bytes
    protocol_version: int
    n_channels: int
    base_resolution_fs: int
    fifo_capacity_records: int

    SIZE = _IDENTIFY.size

    def pack(self) -> bytes:
        return _IDENTIFY.pack(
            self.magic,
            self.protocol_version,
            self.n_channels,
            self.base_resolution_fs,
            self.fifo_capacity_records,
        )

    @classmethod
    def unpack(cls, data: bytes) -> Identity:
        _check_length("IDENTIFY", data, _IDENTIFY.size)
        return cls(*_IDENTIFY.unpack(bytes(data)))


@dataclass(frozen=True)
class DeviceSettingsWire:
    """CONFIGURE payload (and the first 12 bytes of GET_CONFIG)."""

    binning: int
    sync_divider: int
    channel_mask: int
    cfd_level_mV: tuple[int, int]
    cfd_zero_cross_mV: tuple[int, int]
    #: marker inputs: bits 0..3 disabled, bits 4..7 falling edge (0: all on, rising)
    markers: int = 0

    SIZE = _SETTINGS.size

    @property
    def marker_mask(self) -> int:
        """Marker bits the device records (bit i: input M(i+1))."""
        return ~self.markers & 0xF

    def pack(self) -> bytes:
        return _SETTINGS.pack(
            self.binning,
            self.sync_divider,
            self.channel_mask,
            self.markers,
            self.cfd_level_mV[0],
            self.cfd_zero_cross_mV[0],
            self.cfd_level_mV[1],
            self.cfd_zero_cross_mV[1],
        )

    @classmethod
    def unpack(cls, data: bytes) -> DeviceSettingsWire:
        _check_length("CONFIGURE", data, _SETTINGS.size)
        b, d, m, mk, l0, z0, l1, z1 = _SETTINGS.unpack(bytes(data[: _SETTINGS.size]))
        return cls(b, d, m, (l0, l1), (z0, z1), mk)

    def problems(self) -> list[str]:
        """Range violations, one phrase each (empty when valid)."""
        out = []
        if not 0 <= self.binning <= BINNING_MAX:
            out.append(f"binning {self.binning} not in 0..{BINNING_MAX}")
        if not SYNC_DIV_MIN <= self.sync_divider <= SYNC_DIV_MAX:
            out.append(f"sync divider {self.sync_divider} not in {SYNC_DIV_MIN}..{SYNC_DIV_MAX}")
        if self.channel_mask & ~((1 << N_CHANNELS) - 1):
            out.append(f"channel mask {self.channel_mask:#x} names absent channels")
        for i in range(N_CHANNELS):
            if not CFD_LEVEL_MIN_MV <= self.cfd_level_mV[i] <= CFD_LEVEL_MAX_MV:
                out.append(f"CFD level ch{i} {self.cfd_level_mV[i]} mV out of range")
            if not CFD_ZC_MIN_MV <= self.cfd_zero_cross_mV[i] <= CFD_ZC_MAX_MV:
                out.append(f"CFD zero cross ch{i} {self.cfd_zero_cross_mV[i]} mV out of range")
        return out


def pack_get_config(settings: DeviceSettingsWire, resolution_fs: int) -> bytes:
    return settings.pack() + struct.pack("<I", resolution_fs)


def unpack_get_config(data: bytes) -> tuple[DeviceSettingsWire, int]:
    _check_length("GET_CONFIG", data, _GET_CONFIG.size)
    fields = _GET_CONFIG.unpack(bytes(data))
    return DeviceSettingsWire.unpack(bytes(data[: _SETTINGS.size])), int(fields[-1])


_START_CLOCK = struct.Struct("<Q")
START_CLOCK_SIZE = _START_CLOCK.size


def pack_start_clock(tick: int) -> bytes:
    return _START_CLOCK.pack(tick)


def unpack_start_clock(data: bytes) -> int:
    _check_length("START_CLOCK", data, _START_CLOCK.size)
    return int(_START_CLOCK.unpack(bytes(data))[0])


def pack_start(acquisition_time_ms: int) -> bytes:
    return _START.pack(acquisition_time_ms)


def unpack_start(data: bytes) -> int:
    _check_length("START", data, _START.size)
    return int(_START.unpack(bytes(data))[0])


@dataclass(frozen=True)
class Status:
    """STATUS reply: flags and counters since START."""

    flags: int
    fifo_fill_records: int
    records_produced: int
    records_lost: int
    elapsed_ticks: int

    SIZE = _STATUS.size

    @property
    def active(self) -> bool:
        return bool(self.flags & FLAG_ACTIVE)

    @property
    def fifo_full(self) -> bool:
        return bool(self.flags & FLAG_FIFOFULL)

    @property
    def acquisition_done(self) -> bool:
        return bool(self.flags & FLAG_CTC_DONE)

    def pack(self) -> bytes:
        return _STATUS.pack(
            self.flags,
            self.fifo_fill_records,
            self.records_produced,
            self.records_lost,
            self.elapsed_ticks,
        )

    @classmethod
    def unpack(cls, data: bytes) -> Status:
        _check_length("STATUS", data, _STATUS.size)
        return cls(*_STATUS.unpack(bytes(data)))


def _check_length(what: str, data: bytes, size: int) -> None:
    if len(data) != size:
        raise DeviceError(f"TDC {what} reply has {len(data)} bytes, expected {size}")


# --- T2 codec (the pure one lives in probing.t2codec) ------------------------------------


@dataclass(frozen=True)
class DecodedT2:
    """Decoded T2 records of one chunk.

    Attributes
    ----------
    ticks : int64[N]
        Absolute photon times in ticks since the start of the measurement.
    channels : uint8[N]
        Input channel of each photon.
    marker_ticks : int64[M]
        Absolute marker times (low 4 tick bits cleared, as the hardware leaves them).
    marker_bits : uint8[M]
        Marker lines of each marker record.
    n_overflows : int
        Overflow (wrap) records in the chunk.
    time_reached : int
        Device time the stream so far proves has passed (ticks): the latest record's
        time or the last wrap, whichever is later.
    """

    ticks: np.ndarray
    channels: np.ndarray
    marker_ticks: np.ndarray
    marker_bits: np.ndarray
    n_overflows: int
    time_reached: int = 0


class T2Decoder:
    """Stateful PicoHarp T2 decoder of a device stream: uint32 records to absolute ticks.

    The decoder keeps the accumulated overflow correction across chunks, so records may
    be fed in arbitrary pieces; a record no PicoHarp can produce is a device fault.
    """

    def __init__(self) -> None:
        self.overflow_ticks = 0
        self.records_decoded = 0
        self.time_reached = 0

    def decode(self, words: np.ndarray) -> DecodedT2:
        """Decode a chunk of records.

        Parameters
        ----------
        words : uint32[K]
            Raw records in arrival order.

        Raises
        ------
        DeviceError
            A record names a channel that a PicoHarp cannot produce (5..14).
        """
        words = np.asarray(words, dtype=np.uint32)
        f = split_t2(words, self.overflow_ticks)
        photon = f.photon
        bad = np.flatnonzero(photon & (f.channel > MAX_INPUT_CHANNEL))
        if bad.size:
            i = int(bad[0])
            raise DeviceError(
                f"corrupt T2 record {words[i]:#010x} (channel {f.channel[i]}) at record "
                f"{self.records_decoded + i} of the stream"
            )
        marker_ticks = f.time[f.marker] & ~np.int64(0xF)
        last = int(f.time[photon].max()) if photon.any() else 0
        if marker_ticks.size:  # a marker's low 4 bits are its lines: its time is the floor
            last = max(last, int(marker_ticks.max()))
        self.time_reached = max(self.time_reached, f.overflow_end, last)
        out = DecodedT2(
            ticks=f.time[photon],
            channels=f.channel[photon],
            marker_ticks=marker_ticks,
            marker_bits=f.bits[f.marker],
            n_overflows=f.n_overflows,
            time_reached=self.time_reached,
        )
        self.overflow_ticks = f.overflow_end
        self.records_decoded += int(words.size)
        return out
