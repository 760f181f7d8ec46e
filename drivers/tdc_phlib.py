"""Real PicoHarp 300 through PicoQuant's PHLib (``libph300.so`` / ``phlib64.dll``), via ctypes.

The function signatures are those of PHLib **3.0** (``phlib.h``, December 2013, shipped
with the PicoHarp 300 software 3.0.0.x): every getter returns an ``int`` error code (0 =
OK, negative = error, text from ``PH_GetErrorString``) and writes its result through a
pointer.  The only pre-3.0 calls supported are the CFD setters: where the library lacks
``PH_SetInputCFD(devidx, channel, level_mV, zc_mV)`` the driver calls the 2.x pair
``PH_SetCFDLevel(devidx, channel, level_mV)`` and ``PH_SetCFDZeroCross(devidx, channel,
zc_mV)``; 2.x libraries differ elsewhere too (``PH_SetRange`` instead of
``PH_SetBinning``, getters returning values), so a library older than 3.0 must provide
those 3.0 entry points or is refused with a one-line error naming the missing symbol.

Sequence: ``PH_GetLibraryVersion``, ``PH_OpenDevice`` (first index 0..7 that opens, or the
one with the requested serial), ``PH_Initialize(dev, MODE_T2)``, ``PH_Calibrate``; then
``PH_SetSyncDiv``, CFD setters, ``PH_SetBinning``, the marker inputs
(``PH_SetMarkerEdges``, ``PH_SetMarkerEnable``), ``PH_GetResolution``; ``PH_StartMeas``,
repeated ``PH_GetFlags`` / ``PH_ReadFiFo(dev, buffer, TTREADMAX, &nactual)`` /
``PH_CTCStatus``, ``PH_StopMeas``, ``PH_CloseDevice``.

Loss accounting.  The PicoHarp reports a FIFO overrun only as the ``FLAG_FIFOFULL``
(0x0003) flag, not how many records it dropped: the batch says ``fifo_overrun`` and
``stats.loss_exact`` becomes false.  A failed USB transfer inside PHLib
(``ERROR_USB_BULKRD_FAIL`` / ``ERROR_USB_VCMD_FAIL``) is a disconnect.  The PicoHarp has
no input-enable call; disabled channels are discarded by the driver.

Markers.  The four TTL marker inputs M1..M4 arrive as T2 special records (channel 0xF)
whose low 4 time bits are the marker lines (bit i = M(i+1)); the decoder returns them as
``marker_ticks`` (low 4 bits cleared) and ``marker_bits``.  A scan controller wired to
them (``drivers/firmware``, docs/hardware.md) marks every pixel start on the TDC's clock.

Timeouts.  ``read_events`` polls the FIFO until ``timeout_s``; the PHLib calls themselves
are synchronous C calls that PHLib bounds internally (USB transfer timeouts), which
Python cannot interrupt.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import os
import time
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from fluxprobe.errors import DeviceDisconnected, DeviceError, InputError

from . import picoharp_protocol as php
from .tdc import AcquisitionStats, EventBatch, Tdc, TdcSettings, acquisition_time_ms, parse_settings

__all__ = ["PhlibTdc", "find_phlib"]

logger = logging.getLogger(__name__)

MODE_T2 = 2
MAXDEVNUM = 8
FLAG_FIFOFULL = 0x0003  # PHLib 3.0 phdefin.h, T-modes
FLAG_SYSERROR = 0x0100
ERROR_DEVICE_OPEN_FAIL = -1
ERROR_USB_VCMD_FAIL = -36
ERROR_USB_BULKRD_FAIL = -37
_DISCONNECT_CODES = {ERROR_USB_VCMD_FAIL, ERROR_USB_BULKRD_FAIL}

_CANDIDATES = (
    "/usr/local/lib64/ph300/libph300.so",
    "/usr/local/lib/ph300/libph300.so",
    "/usr/local/lib64/ph300/phlib.so",
    "/usr/local/lib/ph300/phlib.so",
    "/opt/picoquant/ph300/libph300.so",
)

_c_int_p = ctypes.POINTER(ctypes.c_int)
_c_double_p = ctypes.POINTER(ctypes.c_double)
_SIGNATURES: dict[str, list] = {
    "PH_GetLibraryVersion": [ctypes.c_char_p],
    "PH_GetErrorString": [ctypes.c_char_p, ctypes.c_int],
    "PH_OpenDevice": [ctypes.c_int, ctypes.c_char_p],
    "PH_CloseDevice": [ctypes.c_int],
    "PH_Initialize": [ctypes.c_int, ctypes.c_int],
    "PH_Calibrate": [ctypes.c_int],
    "PH_SetSyncDiv": [ctypes.c_int, ctypes.c_int],
    "PH_SetInputCFD": [ctypes.c_int, ctypes.c_int, ctypes.c_int, ctypes.c_int],
    "PH_SetCFDLevel": [ctypes.c_int, ctypes.c_int, ctypes.c_int],
    "PH_SetCFDZeroCross": [ctypes.c_int, ctypes.c_int, ctypes.c_int],
    "PH_SetBinning": [ctypes.c_int, ctypes.c_int],
    "PH_GetResolution": [ctypes.c_int, _c_double_p],
    "PH_GetBaseResolution": [ctypes.c_int, _c_double_p, _c_int_p],
    "PH_StartMeas": [ctypes.c_int, ctypes.c_int],
    "PH_StopMeas": [ctypes.c_int],
    "PH_CTCStatus": [ctypes.c_int, _c_int_p],
    "PH_GetFlags": [ctypes.c_int, _c_int_p],
    "PH_ReadFiFo": [ctypes.c_int, ctypes.POINTER(ctypes.c_uint), ctypes.c_int, _c_int_p],
    "PH_SetMarkerEdges": [ctypes.c_int] * 5,
    "PH_SetMarkerEnable": [ctypes.c_int] * 5,
}
_REQUIRED = (
    "PH_GetLibraryVersion",
    "PH_GetErrorString",
    "PH_OpenDevice",
    "PH_CloseDevice",
    "PH_Initialize",
    "PH_SetSyncDiv",
    "PH_SetBinning",
    "PH_GetResolution",
    "PH_StartMeas",
    "PH_StopMeas",
    "PH_CTCStatus",
    "PH_GetFlags",
    "PH_ReadFiFo",
    "PH_SetMarkerEdges",
)


def find_phlib(library_path: str | os.PathLike | None = None) -> str:
    """Path of PHLib: ``library_path``, else ``$FLUXPROBE_PHLIB``, else the installer's paths.

    Raises
    ------
    DeviceError
        No PHLib found (one line saying where we looked).
    """
    for cand in (library_path, os.environ.get("FLUXPROBE_PHLIB")):
        if cand:
            if not Path(cand).is_file():
                raise DeviceError(f"PHLib not found at {cand}")
            return str(cand)
    for cand in _CANDIDATES:
        if Path(cand).is_file():
            return cand
    found = ctypes.util.find_library("ph300")
    if found:
        return found
    raise DeviceError(
        "PicoQuant PHLib (libph300.so) not found: install it or set library_path / FLUXPROBE_PHLIB"
    )


class PhlibTdc(Tdc):
    """PicoHarp 300 in T2 mode through PHLib.

    Parameters
    ----------
    library_path : path, optional
        PHLib shared library (see :func:`find_phlib`).
    device_index : int, optional
        PHLib device index 0..7; None opens the first that opens (or matches ``serial``).
    serial : str, optional
        Open the device with this serial number.
    poll_interval_s : float
        Sleep between empty FIFO reads.
    """

    def __init__(
        self,
        *,
        library_path: str | os.PathLike | None = None,
        device_index: int | None = None,
        serial: str | None = None,
        poll_interval_s: float = 0.001,
    ) -> None:
        if device_index is not None and not 0 <= device_index < MAXDEVNUM:
            raise InputError(f"device_index {device_index} not in 0..{MAXDEVNUM - 1}")
        self.library_path = library_path
        self.device_index = device_index
        self.serial = serial
        self.poll_interval_s = float(poll_interval_s)
        self._lib: ctypes.CDLL | None = None
        self._dev: int | None = None
        self._buf = (ctypes.c_uint * php.TTREADMAX)()
        self._decoder = php.T2Decoder()
        self._started = self._finished = self._overrun_seen = self._disconnected = False
        self.library_version = ""
        self.device_serial = ""
        self.resolution_s = php.BASE_RESOLUTION_S
        self.bin_resolution_s = php.BASE_RESOLUTION_S
        self.settings: TdcSettings | None = None
        self.stats = AcquisitionStats(loss_exact=True)

    # --- ctypes plumbing --------------------------------------------------------------

    def _load(self) -> ctypes.CDLL:
        path = find_phlib(self.library_path)
        loader = ctypes.WinDLL if os.name == "nt" else ctypes.CDLL  # type: ignore[attr-defined]
        try:
            lib = loader(path)
        except OSError as exc:
            raise DeviceError(f"cannot load PHLib {path}: {exc}") from exc
        for name, argtypes in _SIGNATURES.items():
            fn = getattr(lib, name, None)
            if fn is not None:
                fn.argtypes = argtypes
                fn.restype = ctypes.c_int
        missing = [n for n in _REQUIRED if not hasattr(lib, n)]
        if missing:
            raise DeviceError(f"PHLib {path} lacks {missing[0]} (PHLib 3.0 API required)")
        return lib

    def _error_text(self, code: int) -> str:
        buf = ctypes.create_string_buffer(64)
        assert self._lib is not None
        if self._lib.PH_GetErrorString(buf, code) < 0:
            return f"error {code}"
        return buf.value.decode("ascii", "replace").strip() or f"error {code}"

    def _call(self, name: str, *args: object) -> None:
        if self._lib is None:
            raise DeviceError("PicoHarp is not connected (call connect first)")
        code = getattr(self._lib, name)(*args)
        if code < 0:
            text = f"PHLib {name} failed: {self._error_text(code)} ({code})"
            if code in _DISCONNECT_CODES:
                raise self._on_disconnect(text)
            raise DeviceError(text)

    def _on_disconnect(self, text: str) -> DeviceDisconnected:
        self._disconnected = True
        self.stats.disconnected = True
        self.stats.loss_exact = False
        msg = (
            f"PicoHarp disconnected: {text}; {self.stats.records_read} records received "
            "and delivered, records still in the device are lost (count unknown)"
        )
        logger.info(msg)  # raised below: the caller reports it once
        out = DeviceDisconnected(msg)
        out.records_received = self.stats.records_read  # type: ignore[attr-defined]
        out.records_lost = None  # type: ignore[attr-defined]
        return out

    def _dev_idx(self) -> int:
        if self._disconnected:
            raise DeviceDisconnected("PicoHarp is disconnected")
        if self._dev is None:
            raise DeviceError("PicoHarp is not connected (call connect first)")
        return self._dev

    # --- Tdc interface ------------------------------------------------------------------

    def connect(self) -> None:
        if self._dev is not None:
            return
        self._lib = self._load()
        ver = ctypes.create_string_buffer(16)
        self._call("PH_GetLibraryVersion", ver)
        self.library_version = ver.value.decode("ascii", "replace")
        indices = range(MAXDEVNUM) if self.device_index is None else [self.device_index]
        serial = ctypes.create_string_buffer(16)
        for i in indices:
            if self._lib.PH_OpenDevice(i, serial) != 0:
                continue
            sn = serial.value.decode("ascii", "replace")
            if self.serial is None or sn == self.serial:
                self._dev, self.device_serial = i, sn
                break
            self._lib.PH_CloseDevice(i)
        if self._dev is None:
            want = f" with serial {self.serial}" if self.serial else ""
            raise DeviceError(f"no PicoHarp 300{want} could be opened through PHLib")
        try:
            self._call("PH_Initialize", self._dev, MODE_T2)
            if hasattr(self._lib, "PH_Calibrate"):
                self._call("PH_Calibrate", self._dev)
            if hasattr(self._lib, "PH_GetBaseResolution"):
                res, steps = ctypes.c_double(), ctypes.c_int()
                self._call(
                    "PH_GetBaseResolution", self._dev, ctypes.byref(res), ctypes.byref(steps)
                )
                self.resolution_s = res.value * 1e-12
        except DeviceError:
            self.close()
            raise
        logger.info(
            "opened PicoHarp %s (device %d) with PHLib %s",
            self.device_serial,
            self._dev,
            self.library_version,
        )

    def configure(self, settings: TdcSettings | Mapping | None = None) -> TdcSettings:
        s = parse_settings(settings)
        dev = self._dev_idx()
        self._call("PH_SetSyncDiv", dev, s.sync_divider)
        for ch in range(php.N_CHANNELS):
            level, zc = s.cfd_level_mV[ch], s.cfd_zero_cross_mV[ch]
            if hasattr(self._lib, "PH_SetInputCFD"):
                self._call("PH_SetInputCFD", dev, ch, level, zc)
            elif hasattr(self._lib, "PH_SetCFDLevel") and hasattr(self._lib, "PH_SetCFDZeroCross"):
                self._call("PH_SetCFDLevel", dev, ch, level)
                self._call("PH_SetCFDZeroCross", dev, ch, zc)
            else:
                raise DeviceError("PHLib has neither PH_SetInputCFD nor PH_SetCFDLevel")
        self._call("PH_SetBinning", dev, s.binning)
        self._configure_markers(dev, s)
        res = ctypes.c_double()
        self._call("PH_GetResolution", dev, ctypes.byref(res))
        self.bin_resolution_s = res.value * 1e-12
        self.settings = s
        logger.info("PicoHarp configured: %s (bin %g s)", s, self.bin_resolution_s)
        return s

    def _configure_markers(self, dev: int, s: TdcSettings) -> None:
        """Marker inputs M1..M4: active edges (``PH_SetMarkerEdges``, 1 = rising) and which
        are recorded (``PH_SetMarkerEnable``, PHLib 3.0)."""
        self._call("PH_SetMarkerEdges", dev, *(int(r) for r in s.marker_rising))
        if hasattr(self._lib, "PH_SetMarkerEnable"):
            self._call("PH_SetMarkerEnable", dev, *(int(e) for e in s.marker_enabled))
        elif not all(s.marker_enabled):
            raise DeviceError(
                f"PHLib {self.library_version} cannot disable marker inputs "
                "(PH_SetMarkerEnable is PHLib 3.0): enable all four"
            )

    def start(self, acquisition_time_s: float | None = None) -> None:
        ms = acquisition_time_ms(acquisition_time_s)
        if self.settings is None:
            self.configure()
        self._call("PH_StartMeas", self._dev_idx(), ms)
        self.start_tick = None  # T2 time tags restart at every PH_StartMeas: no device clock
        self._decoder = php.T2Decoder()
        self.stats = AcquisitionStats()
        self._started, self._finished, self._overrun_seen = True, False, False

    def read_events(self, max_records: int | None = None, timeout_s: float = 1.0) -> EventBatch:
        if not self._started:
            raise DeviceError("PicoHarp read_events before start")
        if not timeout_s > 0:
            raise InputError(f"timeout_s must be > 0, got {timeout_s}")
        if self._finished:
            return EventBatch.empty(self.resolution_s, finished=True)
        dev = self._dev_idx()
        deadline = time.monotonic() + timeout_s
        flags, ctc, nactual = ctypes.c_int(), ctypes.c_int(), ctypes.c_int()
        overrun = False
        while True:
            self._call("PH_GetFlags", dev, ctypes.byref(flags))
            if flags.value & FLAG_SYSERROR:
                raise DeviceError("PicoHarp reports a hardware error (FLAG_SYSERROR)")
            if flags.value & FLAG_FIFOFULL and not self._overrun_seen:
                self._overrun_seen = overrun = True
                self.stats.loss_exact = False
                logger.error("PicoHarp FIFO overrun: records lost (count unknown)")
            self._call("PH_CTCStatus", dev, ctypes.byref(ctc))
            self._call("PH_ReadFiFo", dev, self._buf, php.TTREADMAX, ctypes.byref(nactual))
            n = nactual.value
            if n or ctc.value or time.monotonic() >= deadline:
                break
            time.sleep(self.poll_interval_s)
        words = np.ctypeslib.as_array(self._buf)[:n]
        dec = self._decoder.decode(words)
        ticks, channels = dec.ticks, dec.channels
        if self.settings is not None and not all(self.settings.channels_enabled):
            keep = np.isin(
                channels, [i for i, on in enumerate(self.settings.channels_enabled) if on]
            )
            ticks, channels = ticks[keep], channels[keep]
        finished = n == 0 and bool(ctc.value)
        batch = EventBatch(
            ticks=ticks,
            channels=channels,
            marker_ticks=dec.marker_ticks,
            marker_bits=dec.marker_bits,
            resolution_s=self.resolution_s,
            records=n,
            overflows=dec.n_overflows,
            fifo_overrun=overrun,
            finished=finished,
            time_reached_ticks=dec.time_reached,
        )
        self.stats.add(batch)
        self._finished = finished
        return batch

    def stop(self) -> AcquisitionStats:
        if self._dev is not None and not self._disconnected:
            self._call("PH_StopMeas", self._dev)
        return self.stats

    def close(self) -> None:
        dev, self._dev = self._dev, None
        if dev is not None and self._lib is not None:
            code = self._lib.PH_CloseDevice(dev)
            if code < 0:
                logger.warning("PH_CloseDevice: %s", self._error_text(code))
