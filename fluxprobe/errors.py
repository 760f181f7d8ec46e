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
    │   └── DiskFull                     no space left where data is written (507)
    ├── DeviceError (RuntimeError)       hardware and driver faults
    │   ├── DeviceTimeout
    │   └── DeviceDisconnected
    ├── Cancelled                        a long operation was stopped by the user
    └── ApiError                         an HTTP request failed (``status_code``)
        ├── AuthenticationError          401: no token, unknown or revoked token
        ├── PermissionDenied             403: the token's role may not do this
        ├── NotFound                     404: no such dataset, job, scan, ...
        ├── Conflict                     409: state forbids it (hardware lease held, busy)
        ├── PayloadTooLarge              413: an upload beyond the daemon's size limit
        └── ServerError                  5xx without a more precise class

``LimitExceeded`` (a ``PlanError``) is the 422 of a request that would exceed a
configured limit; it carries the server's ``estimate``.  Errors of the domain travel over
HTTP by class name: the server puts the name in the body's ``error`` field and
:mod:`fluxprobe.client` raises the same class from this module.
"""

from __future__ import annotations

from typing import Any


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


class DiskFull(StorageError):
    """No space is left on the disk that data is written to (``ENOSPC``, ``SQLITE_FULL``).

    The daemon answers 507 with the reason; what was committed before stays readable.
    """


def is_disk_full(exc: BaseException | None) -> bool:
    """Whether ``exc`` or an exception it was raised from is a full disk.

    Recognises :class:`DiskFull`, ``OSError`` with ``errno`` ENOSPC or EDQUOT and
    SQLite's ``SQLITE_FULL`` ("database or disk is full"), following ``__cause__`` and
    ``__context__``.
    """
    import errno

    seen = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if isinstance(exc, DiskFull):
            return True
        if isinstance(exc, OSError) and exc.errno in (errno.ENOSPC, errno.EDQUOT):
            return True
        code = getattr(exc, "sqlite_errorcode", None)
        if code is not None and code & 0xFF == 13:  # SQLITE_FULL
            return True
        exc = exc.__cause__ or exc.__context__
    return False


class DeviceError(FluxprobeError, RuntimeError):
    """A hardware device or its driver failed."""


class DeviceTimeout(DeviceError):
    """A device did not answer in time."""


class DeviceDisconnected(DeviceError):
    """A device went away (unplugged, powered off)."""


class Cancelled(FluxprobeError):
    """A long-running operation was cancelled."""


class ApiError(FluxprobeError):
    """An HTTP request to a fluxprobe server failed."""

    status_code = 500

    def __init__(
        self,
        message: str = "",
        *,
        status_code: int | None = None,
        estimate: dict[str, Any] | None = None,
    ) -> None:
        super().__init__(message)
        if status_code is not None:
            self.status_code = status_code
        self.estimate = estimate


class AuthenticationError(ApiError):
    status_code = 401


class PermissionDenied(ApiError):
    status_code = 403


class NotFound(ApiError):
    status_code = 404


class Conflict(ApiError):
    status_code = 409


class PayloadTooLarge(ApiError):
    status_code = 413


class ServerError(ApiError):
    status_code = 500


class LimitExceeded(PlanError):
    """A request would exceed a configured limit (HTTP 422); ``estimate`` says by how much."""

    status_code = 422

    def __init__(
        self, message: str = "", *, estimate: dict[str, Any] | None = None, **_: object
    ) -> None:
        super().__init__(message)
        self.estimate = estimate
