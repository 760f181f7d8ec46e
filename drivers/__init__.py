"""Instrument drivers: the TDC (USB / PHLib) and the galvo mirrors (serial), real and simulated.

Everything above ``drivers/`` uses this surface only: the factories pick a backend from a
config, and the interfaces hide which one it is.  Nothing outside ``drivers/`` imports
``usb`` or ``serial``::

    tdc = connect_tdc({"kind": "simulated", "rate_cps": 1e6, "paced": False})
    tdc.configure({"sync_divider": 1, "cfd_level_mV": (100, 80)})
    events, stats = tdc.acquire(0.5)        # events.ticks: int64, stats.complete: bool
    galvo = connect_galvo()                 # simulated controller on a pty
    galvo.move_and_settle(1.5, -2.0)        # degrees

The reference galvo controller firmware (MicroPython for a Raspberry Pi Pico with a
DAC8552, ``drivers/firmware/``) ships as data files, not as modules: it imports
MicroPython's ``machine``.  :func:`firmware_dir` says where they are installed.
"""

from pathlib import Path

from fluxprobe.errors import DeviceDisconnected, DeviceError, DeviceTimeout, InputError

from .connect import (
    GalvoConfig,
    PhlibTdcConfig,
    SerialGalvoConfig,
    SimulatedGalvo,
    SimulatedGalvoConfig,
    SimulatedTdc,
    SimulatedTdcConfig,
    TdcConfig,
    UsbTdcConfig,
    connect_galvo,
    connect_tdc,
)
from .galvo import Galvo, GalvoLimits
from .photon_source import ArraySource, PhotonSource, PoissonSource
from .sim_galvo import SimulatedGalvoController
from .sim_usb import SimulatedPicoHarp, SimulatedUsbBackend
from .tdc import AcquisitionStats, EventBatch, Tdc, TdcSettings

__all__ = [
    "firmware_dir",
    "connect_tdc",
    "connect_galvo",
    "Tdc",
    "TdcSettings",
    "EventBatch",
    "AcquisitionStats",
    "Galvo",
    "GalvoLimits",
    "PhotonSource",
    "PoissonSource",
    "ArraySource",
    "TdcConfig",
    "SimulatedTdcConfig",
    "UsbTdcConfig",
    "PhlibTdcConfig",
    "GalvoConfig",
    "SimulatedGalvoConfig",
    "SerialGalvoConfig",
    "SimulatedTdc",
    "SimulatedGalvo",
    "SimulatedPicoHarp",
    "SimulatedUsbBackend",
    "SimulatedGalvoController",
    "DeviceError",
    "DeviceTimeout",
    "DeviceDisconnected",
    "InputError",
]


def firmware_dir() -> Path:
    """The folder of the installed galvo controller firmware (``main.py``, ``galvo_hw.py``:
    copy both to the board, see docs/hardware.md)."""
    return Path(__file__).resolve().parent / "firmware"
