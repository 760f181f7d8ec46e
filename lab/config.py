"""The lab config: one typed file format for the CLI (``--config``) and the daemon.

See the package docstring (:mod:`fluxprobe.lab`) for the format.  Every section is
optional; an empty config is the simulated lab (the "fan" scene).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from fluxprobe.drivers.connect import (
    GalvoConfig,
    SimulatedGalvoConfig,
    SimulatedTdcConfig,
    TdcConfig,
)
from fluxprobe.drivers.tdc import TdcSettings, one_line
from fluxprobe.errors import InputError

__all__ = [
    "Faults",
    "LabConfig",
    "LAB_SECTIONS",
    "ScanMarkers",
    "load_lab_config",
    "parse_lab_config",
]

DEFAULT_SCENE = "fan"


class Faults(BaseModel):
    """Faults injected into the simulated devices (tests, demos)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    usb_disconnect_after_records: int | None = Field(
        None, ge=0, description="the simulated TDC unplugs after this many records"
    )
    galvo_silent_after_moves: int | None = Field(
        None, ge=0, description="the simulated galvo stops answering after this many moves"
    )

    @property
    def any(self) -> bool:
        return self.usb_disconnect_after_records is not None or (
            self.galvo_silent_after_moves is not None
        )


class ScanMarkers(BaseModel):
    """The galvo controller's marker outputs, cabled to the TDC's marker inputs.

    With this section a scan is one continuous TDC measurement: the controller pulses its
    pixel marker when a move has settled (``drivers/firmware``, docs/hardware.md), and
    each pixel is the dwell from its marker on, so every pixel's start is a tick of the
    TDC's one clock (:mod:`fluxprobe.lab.marker_timing`).  The defaults (pixel on M4,
    line on M2) leave M1 and M3 to the simulated fan lab's chopper and divided laser
    sync; in the simulated lab the scene's own markers on the galvo's inputs are not
    recorded (those inputs carry the controller's cable).
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    pixel_input: int = Field(
        4, ge=1, le=4, description="TDC marker input M1..M4 of the pixel marker"
    )
    line_input: int | None = Field(
        2, ge=1, le=4, description="TDC marker input of the line marker (None: not cabled)"
    )
    timeout_s: float = Field(
        1.0, gt=0, description="longest wait, beyond the dwell, for a pixel's marker"
    )

    @model_validator(mode="after")
    def _distinct(self) -> ScanMarkers:
        if self.line_input is not None and self.line_input == self.pixel_input:
            raise ValueError(f"pixel and line markers share input M{self.pixel_input}")
        return self

    @property
    def pixel_bit(self) -> int:
        return 1 << (self.pixel_input - 1)

    @property
    def line_bit(self) -> int:
        return 0 if self.line_input is None else 1 << (self.line_input - 1)


class LabConfig(BaseModel):
    """The devices of a lab and how they are wired.

    Attributes
    ----------
    tdc : TdcConfig
        ``drivers.connect_tdc`` config (``kind`` simulated, usb or phlib).
    galvo : GalvoConfig
        ``drivers.connect_galvo`` config (``kind`` simulated or serial).
    tdc_settings : TdcSettings
        Measurement settings applied when the TDC opens.
    faults : Faults
        Simulated devices only.
    lab_scene : str or None
        Simulated lab scene (a name such as ``fan``, ``bottle``, ``tones``, or a scene
        file) whose photons the simulated TDC records; None: ``tdc.lab_scene`` or "fan".
    filter : {"none", "red", "green", "blue"}
        The colour filter in front of the SPAD (a scan's ``filter`` overrides it for that
        scan).  The simulated lab renders its scene through it (the fan scenes have
        colours); with real devices it is recorded in the stores as said.
    scan_markers : ScanMarkers or None
        The galvo controller's pixel/line markers on the TDC's marker inputs: scans are
        then cut from one continuous measurement at the pixel markers (None: one
        measurement per pixel).
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    tdc: TdcConfig = Field(default_factory=SimulatedTdcConfig)
    galvo: GalvoConfig = Field(default_factory=SimulatedGalvoConfig)
    tdc_settings: TdcSettings = Field(default_factory=TdcSettings)
    faults: Faults = Field(default_factory=Faults)
    lab_scene: str | None = None
    filter: Literal["none", "red", "green", "blue"] = "none"
    scan_markers: ScanMarkers | None = None

    @field_validator("tdc", "galvo", mode="before")
    @classmethod
    def _simulated_by_default(cls, v: Any) -> Any:
        if v is None:
            return {"kind": "simulated"}
        if isinstance(v, Mapping) and "kind" not in v:
            return {"kind": "simulated", **v}
        return v

    @property
    def simulated_tdc(self) -> bool:
        return self.tdc.kind == "simulated"

    @property
    def simulated_galvo(self) -> bool:
        return self.galvo.kind == "simulated"

    @property
    def scene(self) -> str | None:
        """The simulated lab scene in force (None for a real TDC)."""
        if not self.simulated_tdc:
            return None
        return self.lab_scene or getattr(self.tdc, "lab_scene", None) or DEFAULT_SCENE

    def with_overrides(self, *, scene: str | None = None, paced: bool | None = None) -> LabConfig:
        """This config with a command's ``--scene`` / ``--fast`` applied.

        Raises
        ------
        InputError
            A scene or pacing for a TDC that is not simulated.
        """
        cfg = self
        if scene is not None:
            if not self.simulated_tdc:
                raise InputError(
                    "--scene applies to the simulated lab only (the config names a "
                    f"{self.tdc.kind!r} TDC)"
                )
            cfg = cfg.model_copy(update={"lab_scene": scene})
        if paced is not None and paced != getattr(self.tdc, "paced", True):
            if not self.simulated_tdc:
                raise InputError("--fast applies to the simulated TDC only")
            cfg = cfg.model_copy(update={"tdc": cfg.tdc.model_copy(update={"paced": paced})})
        return cfg


LAB_SECTIONS = tuple(LabConfig.model_fields)


def parse_lab_config(
    data: Mapping[str, Any] | LabConfig | None, what: str = "lab config"
) -> LabConfig:
    """Validate a mapping of lab sections into a :class:`LabConfig`.

    Empty sections (None or ``{}``) mean their defaults; a section without ``kind`` is
    the simulated device.

    Raises
    ------
    InputError
        Unknown sections or invalid fields, in one line.
    """
    if isinstance(data, LabConfig):
        return data
    if data is None:
        return LabConfig()
    if not isinstance(data, Mapping):
        raise InputError(f"{what} must be a mapping with sections {list(LAB_SECTIONS)}")
    bad = sorted(set(data) - set(LAB_SECTIONS))
    if bad:
        raise InputError(f"{what}: unknown section(s) {bad}; known: {list(LAB_SECTIONS)}")
    clean: dict[str, Any] = {}
    for key, value in data.items():
        if value is None or (isinstance(value, Mapping) and not value):
            continue
        clean[key] = value
    try:
        cfg = LabConfig.model_validate(clean)
    except ValidationError as exc:
        raise InputError(one_line(exc, what)) from None
    if cfg.faults.any and not (cfg.simulated_tdc and cfg.simulated_galvo):
        raise InputError(f"{what}: 'faults' apply to simulated devices only")
    if cfg.lab_scene is not None and not cfg.simulated_tdc:
        raise InputError(f"{what}: 'lab_scene' applies to the simulated TDC only")
    sm = cfg.scan_markers
    if sm is not None:
        for name, m in (("pixel_input", sm.pixel_input), ("line_input", sm.line_input)):
            if m is not None and not cfg.tdc_settings.marker_enabled[m - 1]:
                raise InputError(
                    f"{what}: scan_markers.{name} is M{m}, which tdc_settings.marker_enabled "
                    "turns off"
                )
    return cfg


def load_lab_config(path: str | Path | None) -> LabConfig:
    """Read a lab config file (JSON or YAML); None: the simulated lab.

    Raises
    ------
    InputError
        Unreadable file, unknown sections, invalid fields.
    """
    if path is None:
        return LabConfig()
    from fluxprobe.probing.mapping_file import read_mapping

    data = read_mapping(path, what="config", empty_ok=True)
    return parse_lab_config(data or None, what=f"config {str(path)!r}")
