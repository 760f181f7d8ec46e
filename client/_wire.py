"""How the clients talk HTTP: error responses to the project's exceptions, responses to
typed results, the pieces of an upload form and the WebSocket URL."""

from __future__ import annotations

from pathlib import Path
from typing import Any, TypeVar

import httpx
from pydantic import BaseModel, TypeAdapter

import fluxprobe.errors as _perr
from fluxprobe import errors as _cerr
from fluxprobe.contract import API_PREFIX

__all__ = ["raise_for_error"]

M = TypeVar("M", bound=BaseModel)
_FINAL_RUN = ("complete", "failed", "aborted", "interrupted")
_FINAL_JOB = ("done", "failed", "cancelled")
_BY_STATUS = {
    401: _cerr.AuthenticationError,
    403: _cerr.PermissionDenied,
    404: _cerr.NotFound,
    409: _cerr.Conflict,
    413: _cerr.PayloadTooLarge,
}


def raise_for_error(resp: httpx.Response) -> None:
    """Raise the project's exception for an error response (no-op below 400)."""
    if resp.status_code < 400:
        return
    try:
        body = resp.json()
    except ValueError:
        body = {"detail": resp.text.strip()[:200] or resp.reason_phrase}
    detail = str(body.get("detail", "")) or resp.reason_phrase
    name = body.get("error") or ""
    cls = getattr(_cerr, name, None) or getattr(_perr, name, None)
    if not (isinstance(cls, type) and issubclass(cls, _perr.FluxprobeError)):
        cls = _BY_STATUS.get(
            resp.status_code, _cerr.ServerError if resp.status_code >= 500 else _cerr.ApiError
        )
    if issubclass(cls, (_cerr.ApiError, _cerr.LimitExceeded)):
        exc = cls(detail, status_code=resp.status_code, estimate=body.get("estimate"))
    else:
        exc = cls(detail)
        exc.status_code = resp.status_code
    raise exc


def _clean(d: dict) -> dict:
    return {k: v for k, v in d.items() if v is not None}


def _upload_form(
    path, resolution_s: float | str | None, exposure_s: float | None, filename: str | None
) -> tuple[str, dict]:
    """The file name and the text fields of an upload (``POST /datasets``)."""
    fields = {}
    if resolution_s is not None:
        fields["resolution_s"] = (
            resolution_s if isinstance(resolution_s, str) else repr(float(resolution_s))
        )
    if exposure_s is not None:
        fields["exposure_s"] = repr(float(exposure_s))
    return filename or Path(path).name, fields


_UPLOAD_TIMEOUT = httpx.Timeout(30.0, read=600.0)  # the daemon imports before it answers


def _parse(model: Any, resp: httpx.Response) -> Any:
    raise_for_error(resp)
    if model is None:
        return None
    if model is bytes:
        return resp.content

    return TypeAdapter(model).validate_python(resp.json())


def _ws_url(base_url: str, ticket: str) -> str:
    u = httpx.URL(base_url)
    scheme = "wss" if u.scheme == "https" else "ws"
    return (
        str(u.copy_with(scheme=scheme, path=API_PREFIX + "/ws", query=None)) + f"?ticket={ticket}"
    )
