"""Device wiring: the TDC, the galvos and the simulated lab behind them, from one config."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from fluxprobe.drivers import (
    Galvo,
    GalvoLimits,
    SimulatedGalvo,
    SimulatedTdc,
    SimulatedTdcConfig,
    Tdc,
    connect_galvo,
    connect_tdc,
)
from fluxprobe.drivers.tdc import TdcSettings
from fluxprobe.errors import DeviceDisconnected, DeviceError, DeviceTimeout, InputError

from .config import LabConfig, parse_lab_config

if TYPE_CHECKING:
    from fluxprobe.drivers.sim_lab import LabPhotonSource
    from fluxprobe.probing.simulate.lab import LabScene

__all__ = ["Lab", "fault_kind"]

log = logging.getLogger(__name__)

#: the galvo protocol carries 1e-4 degree; a simulated lab further away did not follow
_FOLLOW_TOLERANCE_DEG = 6e-5


def fault_kind(exc: BaseException) -> str:
    """The ``events`` kind a device fault is recorded as in a store."""
    if isinstance(exc, DeviceDisconnected):
        return "usb_disconnect"
    if isinstance(exc, DeviceTimeout):
        return "device_timeout"
    return "device_error"


class Lab:
    """The open devices of a lab: a TDC, optionally the galvos, the simulated scene.

    Parameters
    ----------
    config : LabConfig or mapping, optional
        Devices and wiring (:mod:`fluxprobe.lab.config`); None: the simulated lab.
    need_galvo : bool
        Open the galvo controller (a command that never moves may skip it).

    Attributes
    ----------
    tdc : drivers.Tdc
        Connected and configured.
    galvo : drivers.Galvo or None
    source : drivers.sim_lab.LabPhotonSource or None
        The simulated lab's photons (simulated TDC only).
    scene : probing.simulate.lab.LabScene or None
    settings : drivers.TdcSettings
        Settings in force.
    position : (float, float)
        Last galvo position reached, degrees.

    Raises
    ------
    InputError
        An invalid config.
    DeviceError
        A device cannot be opened (every device opened before is closed again).
    """

    def __init__(
        self, config: LabConfig | dict[str, Any] | None = None, *, need_galvo: bool = True
    ) -> None:
        from fluxprobe.drivers.sim_lab import LabPhotonSource
        from fluxprobe.probing.simulate.lab import lab_scene

        cfg = parse_lab_config(config)
        sim_tdc = cfg.tdc if isinstance(cfg.tdc, SimulatedTdcConfig) else None
        if cfg.scan_markers is not None and sim_tdc is not None and not sim_tdc.paced:
            raise InputError(
                "scan_markers on the simulated TDC need it paced (its clock must be the wall "
                "clock the galvo controller pulses on): drop --fast / paced: false"
            )
        self.config = cfg
        self._tdc: Tdc | None = None
        self.galvo: Galvo | None = None
        self.source: LabPhotonSource | None = None
        self.scene: LabScene | None = None
        self.galvo_identity: str | None = None
        self.galvo_limits: GalvoLimits | None = None
        self.position = (0.0, 0.0)
        self.moves = 0
        self.filter = "none"
        if cfg.simulated_tdc:
            self.scene = lab_scene(cfg.scene)
            # a marker-timed scan is one measurement: the lab's clock is the TDC's at every
            # position, as in a real lab (else each pixel starts at an unrelated lab time)
            phase = "random" if cfg.scan_markers is None else "continuous"
            self.source = LabPhotonSource(self.scene, start_phase=phase)
            if cfg.scan_markers is not None:  # those inputs carry the controller's cable
                sm = cfg.scan_markers
                self.source.marker_mask = 0xF & ~(sm.pixel_bit | sm.line_bit)
        self.use_filter(cfg.filter)
        try:
            tdc_cfg = cfg.tdc
            if cfg.simulated_tdc:
                tdc_cfg = tdc_cfg.model_copy(update={"lab_scene": None})
            self._tdc = connect_tdc(tdc_cfg, source=self.source)
            faults = cfg.faults  # parse_lab_config allows them on simulated devices only
            if faults.usb_disconnect_after_records is not None:
                assert isinstance(self._tdc, SimulatedTdc)
                self._tdc.device.disconnect_after_records = cfg.faults.usb_disconnect_after_records
            self.settings: TdcSettings = self.tdc.configure(cfg.tdc_settings)
            if need_galvo:
                self.galvo = connect_galvo(
                    cfg.galvo, listener=self._listener(), marker_output=self._marker_output()
                )
                # cached: a status query must not talk to the controller while a scan does
                self.galvo_identity = self.galvo.identify()
                self.galvo_limits = self.galvo.limits()
        except BaseException:
            self.close()
            raise

    @property
    def tdc(self) -> Tdc:
        """The TDC, connected and configured."""
        if self._tdc is None:
            raise DeviceError("no TDC is open")
        return self._tdc

    def _listener(self) -> Callable[[float, float], None] | None:
        if self.source is not None and self.config.simulated_galvo:
            return self.source.set_position
        return None

    def _marker_output(self) -> Callable[[bool], None] | None:
        """The simulated galvo's marker pulses into the simulated TDC's marker inputs
        (the cable of ``scan_markers``), or None."""
        sm = self.config.scan_markers
        if sm is None or not (self.config.simulated_galvo and self.config.simulated_tdc):
            return None
        assert isinstance(self.tdc, SimulatedTdc)  # simulated_tdc: connect_tdc made one
        device = self.tdc.device

        def pulse(line_start: bool) -> None:
            device.pulse_marker(sm.pixel_bit | (sm.line_bit if line_start else 0))

        return pulse

    # --- facts ---------------------------------------------------------------------------
    @property
    def simulated_tdc(self) -> bool:
        return self.config.simulated_tdc

    @property
    def simulated_galvo(self) -> bool:
        return self.config.simulated_galvo

    @property
    def resolution_s(self) -> float:
        return self.tdc.resolution_s

    @property
    def dead_time_s(self) -> float | None:
        """Detector dead time of the simulated lab (None: unknown for real devices)."""
        return self.scene.detector.dead_time_s if self.scene is not None else None

    def use_filter(self, name: str | None) -> None:
        """Measure through colour filter ``name`` from now on (the simulated scene renders
        through it; for real devices it is what the stores record).

        Raises
        ------
        InputError
            An unknown filter, or a colour filter on a simulated scene without colours.
        """
        from fluxprobe.errors import SceneError
        from fluxprobe.probing.simulate.lab import filter_name

        try:  # the scene checks the name (and its colours); real devices: the name alone
            if self.scene is not None:
                self.scene.set_filter(name)
                f = self.scene.filter
            else:
                f = filter_name(name)
        except SceneError as exc:
            raise InputError(str(exc)) from None
        self.filter = f

    def default_ranges(
        self,
    ) -> tuple[tuple[float, ...], tuple[float, ...]] | tuple[None, None]:
        """The simulated scene's galvo ranges ``(x_range, y_range)``, or (None, None)."""
        if self.scene is None:
            return None, None
        return tuple(self.scene.x_range_deg), tuple(self.scene.y_range_deg)

    def status(self) -> dict[str, Any]:
        """What the devices are, their settings and where the galvos point (JSON)."""
        tdc: dict[str, Any] = {
            "kind": self.config.tdc.kind,
            "class": type(self.tdc).__name__,
            "resolution_s": self.tdc.resolution_s,
            "settings": self.settings.model_dump(mode="json"),
        }
        if self.scene is not None:
            tdc["lab_scene"] = self.scene.name
            tdc["dead_time_s"] = self.scene.detector.dead_time_s
            tdc["x_range_deg"] = list(self.scene.x_range_deg)
            tdc["y_range_deg"] = list(self.scene.y_range_deg)
        out = {"tdc": tdc}
        lim = self.galvo_limits
        if self.galvo is not None and lim is not None:  # read when the galvo was opened
            out["galvo"] = {
                "kind": self.config.galvo.kind,
                "identity": self.galvo_identity,
                "position_deg": list(self.position),
                "limits_deg": [lim.x_min_deg, lim.x_max_deg, lim.y_min_deg, lim.y_max_deg],
            }
        return out

    def scene_metadata(self) -> dict[str, Any] | None:
        """The simulated scene a store's ``scene`` attribute names (None: real devices)."""
        if self.scene is None:
            return None
        from fluxprobe.probing.simulate.lab import UniformLab

        md = {
            "lab": self.scene.name,
            "seed": self.scene.seed,
            "start_phase": None if self.source is None else self.source.start_phase,
            "filter": self.scene.filter,
        }
        if isinstance(self.scene, UniformLab):
            md["scene"] = self.scene.scene.model_dump(mode="json")
        return md

    def metadata(self, **extra: object) -> dict[str, Any]:
        """A store's ``device``, ``dead_time_s`` and ``scene`` attributes, plus ``extra``."""
        return {
            "device": self.status(),
            "dead_time_s": self.dead_time_s,
            "scene": self.scene_metadata(),
            "filter": self.filter,
            **extra,
        }

    # --- actions -------------------------------------------------------------------------
    def configure(self, settings: dict[str, Any]) -> TdcSettings:
        """Merge ``settings`` (None values: keep) into the TDC settings in force."""
        merged = {
            **self.settings.model_dump(),
            **{k: v for k, v in settings.items() if v is not None},
        }
        self.settings = self.tdc.configure(merged)
        return self.settings

    def point(self, position: tuple[float, float] | None) -> None:
        """Before a single-point acquisition: move there, or (no galvo) aim the lab there.

        None keeps the galvos where they are (the simulated lab without a galvo looks at
        the origin).
        """
        if position is not None:
            if self.galvo is None:
                raise DeviceError("no galvo is open to move to a position")
            self.move(*position)
        elif self.galvo is None and self.source is not None:
            self.source.set_position(*self.position)

    def move(self, x: float, y: float, settle_s: float = 0.0, timeout_s: float = 2.0) -> None:
        """Move the galvos, wait until settled (+ ``settle_s``), check the lab follows.

        Raises
        ------
        DeviceError
            The controller failed or timed out; the simulated lab did not follow.
        """
        if self.galvo is None:
            raise DeviceError("no galvo is open to move")
        silent_after = self.config.faults.galvo_silent_after_moves
        if silent_after is not None and self.moves >= silent_after:
            assert isinstance(self.galvo, SimulatedGalvo)  # faults: simulated devices only
            self.galvo.controller.silent = True
        self.galvo.move_and_settle(x, y, timeout_s=timeout_s)
        self.moves += 1
        self.position = (float(x), float(y))
        if settle_s > 0:
            time.sleep(settle_s)
        if self.source is not None and self.simulated_galvo:
            px, py = self.source.position
            if abs(px - x) > _FOLLOW_TOLERANCE_DEG or abs(py - y) > _FOLLOW_TOLERANCE_DEG:
                raise DeviceError(f"simulated lab did not follow the galvo to ({x:g}, {y:g}) deg")

    def close(self) -> None:
        """Close every open device (errors while closing after a fault are logged)."""
        for dev in (self.galvo, self._tdc):
            if dev is not None:
                try:
                    dev.close()
                except Exception as exc:  # closing after a fault must not mask the fault
                    log.debug("closing %s: %s", type(dev).__name__, exc)

    def __enter__(self) -> Lab:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
