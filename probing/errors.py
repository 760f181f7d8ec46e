"""The project's exception tree.

Every error that a user can cause or that the hardware can raise derives from
:class:`FluxprobeError`; the CLI prints ``str(exc)`` as one line and exits
non-zero, the server maps each class to an HTTP status in one place.

::

    FluxprobeError
    ├── InputError (ValueError)          bad arguments, bad streams, bad files
    │   ├── StreamError                  malformed timestamp stream
    │   ├── AliasingError                frequency above 1/(2Q) (Proposition 2)
    │   ├── PlanError                    malformed or oversized scan plan
    │   └── SceneError                   malformed simulator scene
    ├── NumericalError (ArithmeticError) ill-conditioned systems that cannot be degraded
    ├── StorageError (OSError)           unreadable / corrupt stores and files
    ├── DeviceError (RuntimeError)       hardware and driver faults
    │   ├── DeviceTimeout
    │   └── DeviceDisconnected
    └── Cancelled                        a long operation was stopped by the user
"""

from __future__ import annotations


class FluxprobeError(Exception):
    """Base class of every fluxprobe error."""


class InputError(FluxprobeError, ValueError):
    """An argument, stream, plan or file content is invalid."""


class StreamError(InputError):
    """A timestamp stream is malformed (names the problem and the first bad index)."""


class AliasingError(InputError):
    """A frequency lies above the Nyquist limit 1/(2Q) of the stream's tick (Proposition 2)."""


class PlanError(InputError):
    """A scan plan (bands, steps, windows) is malformed or exceeds a limit."""


class SceneError(InputError):
    """A simulator scene description is malformed."""


class NumericalError(FluxprobeError, ArithmeticError):
    """A computation could not produce a trustworthy result."""


class StorageError(FluxprobeError, OSError):
    """A store or file cannot be read or written."""


class DeviceError(FluxprobeError, RuntimeError):
    """A hardware device or its driver failed."""


class DeviceTimeout(DeviceError):
    """A device did not answer in time."""


class DeviceDisconnected(DeviceError):
    """A device went away (unplugged, powered off)."""


class Cancelled(FluxprobeError):
    """A long-running operation was cancelled."""
