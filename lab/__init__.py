"""The lab layer: device wiring and the runs that use devices and stores, written once.

``fluxprobe acquire`` / ``fluxprobe scan`` and the daemon's device worker are thin callers
of this package, so the stores they write for the same devices, scene and request are the
same.  It sits above :mod:`fluxprobe.storage` and :mod:`fluxprobe.drivers` and below the
server and the command line.

Lab config (JSON or YAML; every section optional, an empty or absent file is the
simulated lab on the "fan" scene)::

    tdc:          {kind: simulated | usb | phlib, ...}    # drivers.connect_tdc configs
    galvo:        {kind: simulated | serial, ...}         # drivers.connect_galvo configs
    tdc_settings: {sync_divider: 1, cfd_level_mV: [100, 100], ...}   # drivers.TdcSettings
    faults:       {usb_disconnect_after_records: 100000,  # simulated devices only
                   galvo_silent_after_moves: 10}
    lab_scene:    fan | bottle | tones | FILE             # the simulated lab's scene
    scan_markers: {pixel_input: 4, line_input: 2}         # galvo markers on TDC inputs

The same file is ``fluxprobe acquire --config FILE`` / ``fluxprobe scan --config FILE``
and a valid ``fluxprobe serve --config FILE`` (the daemon's settings carry these sections
under the same names, next to its own).  A section without ``kind`` is the simulated
device.

Public names: :class:`LabConfig`, :func:`load_lab_config`, :func:`parse_lab_config`,
:class:`Lab` (the open devices), :func:`run_acquisition` (with its
:class:`AcquisitionRequest`), :func:`run_scan` (with its :class:`ScanRequest`; both with
:class:`StoreOptions`), :class:`RunControl` (stop / pause / abort from another thread),
:class:`RunResult`,
:class:`AcquisitionProgress`, :class:`PixelProgress`.
"""

from .acquisition import run_acquisition
from .config import (
    LAB_SECTIONS,
    Faults,
    LabConfig,
    ScanMarkers,
    load_lab_config,
    parse_lab_config,
)
from .devices import Lab, fault_kind
from .runs import (
    DETECTOR_CHANNEL,
    SYNC_CHANNEL,
    AcquisitionProgress,
    AcquisitionRequest,
    PixelProgress,
    RunControl,
    RunResult,
    ScanRequest,
    StoreOptions,
)
from .scan import run_scan

__all__ = [
    "DETECTOR_CHANNEL",
    "LAB_SECTIONS",
    "SYNC_CHANNEL",
    "AcquisitionProgress",
    "AcquisitionRequest",
    "Faults",
    "Lab",
    "LabConfig",
    "PixelProgress",
    "RunControl",
    "RunResult",
    "ScanMarkers",
    "ScanRequest",
    "StoreOptions",
    "fault_kind",
    "load_lab_config",
    "parse_lab_config",
    "run_acquisition",
    "run_scan",
]
