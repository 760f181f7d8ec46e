"""Errors of the HTTP API, shared by the server (which raises them) and the client.

They extend the project's tree (:mod:`probing.errors`) so that a script catching
``FluxprobeError`` catches remote failures too::

    FluxprobeError
    └── ApiError                      an HTTP request failed (``status_code``)
        ├── AuthenticationError       401: no token, unknown or revoked token
        ├── PermissionDenied          403: the token's role may not do this
        ├── NotFound                  404: no such dataset, job, scan, ...
        ├── Conflict                  409: state forbids it (hardware lease held, busy)
        └── ServerError               5xx without a more precise class

Errors of the domain (``InputError`` → 422, ``DeviceError`` → 503, ...) travel by name:
the server puts the class name in the body's ``error`` field and :mod:`client.http`
raises the same class from :mod:`probing.errors` (or from here).  ``LimitExceeded`` is the
422 of a request that would exceed a configured limit; it carries the server's
``estimate``.
"""

from __future__ import annotations

from probing.errors import FluxprobeError, PlanError

__all__ = [
    "ApiError",
    "AuthenticationError",
    "PermissionDenied",
    "NotFound",
    "Conflict",
    "ServerError",
    "LimitExceeded",
]


class ApiError(FluxprobeError):
    """An HTTP request to a fluxprobe server failed."""

    status_code = 500

    def __init__(self, message: str = "", *, status_code: int | None = None,
                 estimate: dict | None = None) -> None:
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


class ServerError(ApiError):
    status_code = 500


class LimitExceeded(PlanError):
    """A request would exceed a configured limit (HTTP 422); ``estimate`` says by how much."""

    status_code = 422

    def __init__(self, message: str = "", *, estimate: dict | None = None, **_: object) -> None:
        super().__init__(message)
        self.estimate = estimate
