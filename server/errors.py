"""Our exception tree → HTTP status codes, in one place (STYLE 8).

Every error answer has the body ``{"detail": one line, "error": class name,
"estimate"?: {...}}``; :mod:`client.http` maps ``error`` back to the same class.
"""

from __future__ import annotations

import logging
import re

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from fluxprobe.contract_jobs import error_line
from fluxprobe.errors import (
    ApiError,
    Cancelled,
    DeviceDisconnected,
    DeviceError,
    DeviceTimeout,
    DiskFull,
    FluxprobeError,
    InputError,
    NumericalError,
    StorageError,
    is_disk_full,
)

__all__ = ["status_of", "install_handlers", "allowed_methods"]

log = logging.getLogger(__name__)

#: most specific first
STATUS: list[tuple[type[BaseException], int]] = [
    (ApiError, 0),  # its own status_code
    (InputError, 422),
    (NumericalError, 422),
    (Cancelled, 409),
    (DeviceTimeout, 504),
    (DeviceDisconnected, 503),
    (DeviceError, 503),
    (DiskFull, 507),
    (StorageError, 500),
    (FluxprobeError, 500),
]


def status_of(exc: BaseException) -> int:
    """The HTTP status of an error; 507 for anything a full disk caused."""
    if is_disk_full(exc):
        return 507
    for cls, code in STATUS:
        if isinstance(exc, cls):
            return code or int(getattr(exc, "status_code", 500))
    return 500


def _line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def _body(exc: BaseException, detail: str | None = None) -> dict:
    body = {"detail": detail or _line(exc), "error": type(exc).__name__}
    est = getattr(exc, "estimate", None)
    if est is not None:
        body["estimate"] = est
    return body


def allowed_methods(request: Request) -> str:
    """The methods the OpenAPI document gives the request's path (``Allow`` of a 405).

    Starlette's own ``Allow`` names only the methods of the first route that matched the
    path, while one path may have several routes (``GET`` and ``POST /scans``).
    """
    path = request.url.path
    best: tuple[int, set[str]] | None = None  # the most literal template wins
    for template, ops in request.app.openapi().get("paths", {}).items():
        pattern = "^" + re.sub(r"\\{[^/]+?\\}", "[^/]+", re.escape(template)) + "$"
        if re.match(pattern, path):
            n_params = template.count("{")
            if best is None or n_params < best[0]:
                best = (n_params, {m.upper() for m in ops})
    return ", ".join(sorted(best[1])) if best else ""


def install_handlers(app: FastAPI) -> None:
    @app.exception_handler(FluxprobeError)
    async def _ours(request: Request, exc: FluxprobeError) -> JSONResponse:
        code = status_of(exc)
        if code >= 500:
            log.warning("%s %s -> %d: %s", request.method, request.url.path, code, _line(exc))
        body = _body(exc)
        if code == 507:  # e.g. a StorageError whose cause was ENOSPC
            body["error"] = "DiskFull"
        return JSONResponse(body, status_code=code)

    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, exc: RequestValidationError) -> JSONResponse:
        return JSONResponse(
            {"detail": error_line(exc.errors()), "error": "InputError"},
            status_code=422,
        )

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        name = {
            401: "AuthenticationError",
            403: "PermissionDenied",
            404: "NotFound",
            405: "ApiError",
            409: "Conflict",
            413: "PayloadTooLarge",
        }.get(exc.status_code, "ApiError")
        headers = dict(getattr(exc, "headers", None) or {})
        if exc.status_code == 405:
            headers["Allow"] = allowed_methods(request) or headers.get("Allow", "")
        return JSONResponse(
            {"detail": str(exc.detail), "error": name}, status_code=exc.status_code, headers=headers
        )

    @app.exception_handler(Exception)
    async def _other(request: Request, exc: Exception) -> JSONResponse:
        if is_disk_full(exc):  # an OSError from a file write, e.g. an upload's
            log.error("%s %s -> 507: %s", request.method, request.url.path, _line(exc))
            return JSONResponse(
                {"detail": f"the data disk is full: {_line(exc)}", "error": "DiskFull"},
                status_code=507,
            )
        log.exception("unhandled error in %s %s", request.method, request.url.path)
        return JSONResponse(
            {"detail": f"internal error ({type(exc).__name__})", "error": "ServerError"},
            status_code=500,
        )
