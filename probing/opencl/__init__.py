"""Direct-sum probing kernels on OpenCL devices (GPUs, PoCL on CPUs), behind an adapter.

``import probing.opencl`` does not import pyopencl; that happens when a device is opened.
The device is chosen by one setting, ``FLUXPROBE_OPENCL_DEVICE`` (see
:mod:`probing.opencl.adapter`).  When OpenCL is unusable, :func:`available` is falsy with
the reason and :func:`default_engine` returns the numpy engine with the same interface.

Kernel sources (``*.cl``) live next to this file.
"""

from .adapter import DEVICE_ENV, Availability, DeviceInfo, available, list_devices
from .engine import PRECISIONS, OpenCLEngine
from .errors import KernelBuildError, OpenCLError, OpenCLUnavailable
from .fallback import NumpyEngine, default_engine, require_available

__all__ = [
    "DEVICE_ENV",
    "PRECISIONS",
    "Availability",
    "DeviceInfo",
    "KernelBuildError",
    "NumpyEngine",
    "OpenCLEngine",
    "OpenCLError",
    "OpenCLUnavailable",
    "available",
    "default_engine",
    "list_devices",
    "require_available",
]
