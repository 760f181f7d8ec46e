"""Connection configs and the factories that pick a backend: ``connect_tdc``, ``connect_galvo``.

A config is a small pydantic model or the equivalent dict, discriminated by ``kind``;
without one (or without a ``kind``) the simulated device is used, so the daemon, the CLI
and the tests come up on the simulated lab with no flags.

=========  ===========================================================================
TDC kind   backend
=========  ===========================================================================
simulated  :class:`~drivers.tdc_usb.UsbTdc` over pyusb on a simulated PicoHarp
           (:mod:`drivers.sim_usb`) fed by a photon source
usb        :class:`~drivers.tdc_usb.UsbTdc` over libusb (a device speaking the protocol
           of :mod:`drivers.picoharp_protocol`)
phlib      :class:`~drivers.tdc_phlib.PhlibTdc`, a real PicoHarp 300 through PHLib
=========  ===========================================================================

=============  =======================================================================
galvo kind     backend
=============  =======================================================================
simulated      :class:`~drivers.galvo_serial.SerialGalvo` on a pty served by
               :class:`~drivers.sim_galvo.SimulatedGalvoController`
serial         :class:`~drivers.galvo_serial.SerialGalvo` on a real serial port
=============  =======================================================================
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Annotated, Any, Literal, TypeVar, cast

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError

from fluxprobe.errors import InputError

from . import picoharp_protocol as php
from .galvo import Galvo, GalvoLimits
from .galvo_serial import SerialGalvo
from .photon_source import PhotonSource, PoissonSource
from .sim_galvo import SimulatedGalvoController
from .sim_usb import SimulatedPicoHarp, SimulatedUsbBackend
from .tdc import Tdc, one_line
from .tdc_phlib import PhlibTdc
from .tdc_usb import UsbTdc

__all__ = [
    "SimulatedTdcConfig",
    "UsbTdcConfig",
    "PhlibTdcConfig",
    "SimulatedGalvoConfig",
    "SerialGalvoConfig",
    "TdcConfig",
    "GalvoConfig",
    "SimulatedTdc",
    "SimulatedGalvo",
    "connect_tdc",
    "connect_galvo",
]


class _Config(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class SimulatedTdcConfig(_Config):
    """Simulated PicoHarp behind the pyusb path (default Poisson source)."""

    kind: Literal["simulated"] = "simulated"
    rate_cps: float = Field(1e5, ge=0, description="Poisson rate when no source is given")
    lab_scene: str | None = Field(
        None,
        description="lab scene name or scene file for the photons (drivers.sim_lab); "
        "None: Poisson at rate_cps",
    )
    resolution_s: float = Field(php.BASE_RESOLUTION_S, gt=0)
    seed: int = 0
    paced: bool = True
    fifo_capacity_records: int = Field(1 << 21, ge=1024)
    serial: str = "SIM00001"
    read_chunk_records: int = Field(php.TTREADMAX, ge=128, le=1 << 22)
    command_timeout_s: float = Field(1.0, gt=0)
    free_running_clock: bool = Field(
        True,
        description="answer START_CLOCK; False: each measurement's ticks stand alone, as a "
        "PicoHarp 300 behind PHLib",
    )


class UsbTdcConfig(_Config):
    """A TDC speaking fluxprobe's USB protocol, through libusb."""

    kind: Literal["usb"]
    vendor_id: int = Field(php.VENDOR_ID, ge=0, le=0xFFFF)
    product_id: int = Field(php.PRODUCT_ID, ge=0, le=0xFFFF)
    serial: str | None = None
    read_chunk_records: int = Field(php.TTREADMAX, ge=128, le=1 << 22)
    command_timeout_s: float = Field(1.0, gt=0)


class PhlibTdcConfig(_Config):
    """A real PicoHarp 300 through PicoQuant's PHLib."""

    kind: Literal["phlib"]
    library_path: str | None = None
    device_index: int | None = Field(None, ge=0, le=7)
    serial: str | None = None


class SimulatedGalvoConfig(_Config):
    """Simulated galvo controller on a pseudo-terminal."""

    kind: Literal["simulated"] = "simulated"
    limits_deg: tuple[float, float, float, float] = (-10.0, 10.0, -10.0, 10.0)
    settle_base_s: float = Field(0.002, ge=0)
    settle_per_deg_s: float = Field(0.0005, ge=0)
    timeout_s: float = Field(0.5, gt=0)
    retries: int = Field(2, ge=0, le=10)


class SerialGalvoConfig(_Config):
    """A FLUXGALVO controller on a serial port."""

    kind: Literal["serial"]
    port: str
    baudrate: int = Field(115200, gt=0)
    timeout_s: float = Field(0.5, gt=0)
    retries: int = Field(2, ge=0, le=10)


TdcConfig = Annotated[
    SimulatedTdcConfig | UsbTdcConfig | PhlibTdcConfig, Field(discriminator="kind")
]
GalvoConfig = Annotated[SimulatedGalvoConfig | SerialGalvoConfig, Field(discriminator="kind")]
_C = TypeVar("_C")
_TDC: TypeAdapter[TdcConfig] = TypeAdapter(TdcConfig)
_GALVO: TypeAdapter[GalvoConfig] = TypeAdapter(GalvoConfig)


def _parse(adapter: TypeAdapter[_C], config: object, what: str) -> _C:
    if isinstance(config, BaseModel):  # a config model, as the signatures ask
        return cast(_C, config)
    if config is None:
        config = {}
    if not isinstance(config, Mapping):
        raise InputError(f"{what} config must be a mapping, got {type(config).__name__}")
    data = dict(config)
    data.setdefault("kind", "simulated")
    try:
        return adapter.validate_python(data)
    except ValidationError as exc:
        raise InputError(one_line(exc, f"{what} config")) from None


class SimulatedTdc(UsbTdc):
    """:class:`UsbTdc` on a simulated bus; ``device`` is the simulated PicoHarp."""

    def __init__(self, device: SimulatedPicoHarp, **kw: Any) -> None:
        super().__init__(backend=SimulatedUsbBackend(device), serial=device.serial, **kw)
        self.device = device


class SimulatedGalvo(SerialGalvo):
    """:class:`SerialGalvo` on a pty; owns ``controller`` and stops it on close."""

    def __init__(self, controller: SimulatedGalvoController, **kw: Any) -> None:
        super().__init__(controller.start().port, **kw)
        self.controller = controller

    def close(self) -> None:
        super().close()
        self.controller.stop()


def connect_tdc(
    config: TdcConfig | Mapping | None = None, *, source: PhotonSource | None = None
) -> Tdc:
    """Connect the TDC a config names.

    Parameters
    ----------
    config : model or dict, optional
        ``{"kind": "simulated" | "usb" | "phlib", ...}``; None: simulated.
    source : PhotonSource, optional
        Photon source of a simulated TDC (default: Poisson at ``rate_cps``).

    Returns
    -------
    Tdc
        Connected, not yet configured.

    Raises
    ------
    InputError
        Invalid config (one line naming the bad fields).
    DeviceError
        The device cannot be found or opened.
    """
    cfg = _parse(_TDC, config, "TDC")
    if isinstance(cfg, SimulatedTdcConfig):
        if source is not None:
            src = source
        elif cfg.lab_scene is not None:
            from fluxprobe.probing.simulate.lab import lab_scene

            from .sim_lab import LabPhotonSource

            src = LabPhotonSource(lab_scene(cfg.lab_scene))
        else:
            src = PoissonSource(cfg.rate_cps, cfg.resolution_s, cfg.seed)
        device = SimulatedPicoHarp(
            src,
            paced=cfg.paced,
            fifo_capacity_records=cfg.fifo_capacity_records,
            serial=cfg.serial,
            free_running_clock=cfg.free_running_clock,
        )
        tdc: Tdc = SimulatedTdc(
            device,
            read_chunk_records=cfg.read_chunk_records,
            command_timeout_s=cfg.command_timeout_s,
        )
    elif source is not None:
        raise InputError(f"a photon source only applies to a simulated TDC, not {cfg.kind!r}")
    elif isinstance(cfg, UsbTdcConfig):
        tdc = UsbTdc(
            vendor_id=cfg.vendor_id,
            product_id=cfg.product_id,
            serial=cfg.serial,
            read_chunk_records=cfg.read_chunk_records,
            command_timeout_s=cfg.command_timeout_s,
        )
    else:
        assert isinstance(cfg, PhlibTdcConfig)
        tdc = PhlibTdc(
            library_path=cfg.library_path, device_index=cfg.device_index, serial=cfg.serial
        )
    tdc.connect()
    return tdc


def connect_galvo(
    config: GalvoConfig | Mapping | None = None,
    *,
    listener: Callable[[float, float], None] | None = None,
    marker_output: Callable[[bool], None] | None = None,
) -> Galvo:
    """Connect the galvo controller a config names.

    Parameters
    ----------
    config : model or dict, optional
        ``{"kind": "simulated" | "serial", ...}``; None: simulated.
    listener : callable, optional
        Simulated controller only: called as ``listener(x_deg, y_deg)`` once a move has
        settled (e.g. a photon source's ``set_position``).
    marker_output : callable, optional
        Simulated controller only: called as ``marker_output(line_start)`` once a move
        has settled (its pixel and line marker pulses, e.g. into a simulated TDC's marker
        inputs).

    Raises
    ------
    InputError
        Invalid config.
    DeviceError
        The port cannot be opened or does not answer as a FLUXGALVO controller.
    """
    cfg = _parse(_GALVO, config, "galvo")
    if isinstance(cfg, SimulatedGalvoConfig):
        controller = SimulatedGalvoController(
            limits=GalvoLimits(*cfg.limits_deg),
            settle_base_s=cfg.settle_base_s,
            settle_per_deg_s=cfg.settle_per_deg_s,
            listener=listener,
            marker_output=marker_output,
        )
        galvo: Galvo = SimulatedGalvo(controller, timeout_s=cfg.timeout_s, retries=cfg.retries)
    else:
        if listener is not None or marker_output is not None:
            raise InputError("a position listener only applies to a simulated galvo")
        assert isinstance(cfg, SerialGalvoConfig)
        galvo = SerialGalvo(
            cfg.port, baudrate=cfg.baudrate, timeout_s=cfg.timeout_s, retries=cfg.retries
        )
    try:
        galvo.connect()
    except Exception:
        galvo.close()
        raise
    return galvo
