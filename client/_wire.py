"""How the clients talk HTTP: error responses to the project's exceptions, responses to
typed results, the pieces of an upload form and the WebSocket URL."""

from __future__ import annotations

from collections.abc import Awaitable, Callable, Mapping
from pathlib import Path
from typing import Any, Concatenate, Generic, ParamSpec, TypeVar, overload

import httpx
from pydantic import BaseModel

import fluxprobe.errors as _perr
from fluxprobe import errors as _cerr
from fluxprobe.contract import API_PREFIX

__all__ = ["raise_for_error"]

M = TypeVar("M", bound=BaseModel)
T = TypeVar("T")
P = ParamSpec("P")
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
    exc: _perr.FluxprobeError
    if issubclass(cls, (_cerr.ApiError, _cerr.LimitExceeded)):
        exc = cls(detail, status_code=resp.status_code, estimate=body.get("estimate"))
    else:
        exc = cls(detail)
        exc.status_code = resp.status_code  # type: ignore[attr-defined]  # the answer's, kept
    raise exc


def _clean(d: Mapping[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in d.items() if v is not None}


def _upload_form(
    path: str | Path,
    resolution_s: float | str | None,
    exposure_s: float | None,
    filename: str | None,
) -> tuple[str, dict[str, str]]:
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


@overload
def _parse(model: None, resp: httpx.Response) -> None: ...
@overload
def _parse(model: type[T], resp: httpx.Response) -> T: ...
def _parse(model: type[T] | None, resp: httpx.Response) -> T | None:
    raise_for_error(resp)
    if model is None:
        return None
    if model is bytes:
        return resp.content  # type: ignore[return-value]  # T is bytes here
    from pydantic import TypeAdapter

    return TypeAdapter(model).validate_python(resp.json())


class Call(Generic[T]):
    """One request of an endpoint: method, path, the type of its answer (None: no body)
    and httpx's keyword arguments; a client sends it (:class:`endpoint`)."""

    @overload
    def __init__(
        self: Call[None], method: str, path: str, model: None = None, **kw: Any
    ) -> None: ...
    @overload
    def __init__(self, method: str, path: str, model: type[T], **kw: Any) -> None: ...
    def __init__(self, method: str, path: str, model: type[T] | None = None, **kw: Any) -> None:
        self.method, self.path, self.model, self.kw = method, path, model, kw


class SyncSender:
    """A client that sends a :class:`Call` and returns its answer."""

    def _send(self, call: Call[T]) -> T:  # pragma: no cover - the clients implement it
        raise NotImplementedError


class AsyncSender:
    """A client that sends a :class:`Call` and returns an awaitable of its answer."""

    async def _send(self, call: Call[T]) -> T:  # pragma: no cover - the clients implement it
        raise NotImplementedError


class endpoint(Generic[P, T]):  # noqa: N801 - used as a decorator, like property
    """An endpoint written once for both clients: the decorated method builds its
    :class:`Call`; on a :class:`SyncSender` the bound method returns the answer, on an
    :class:`AsyncSender` an awaitable of it (the type checker sees both)."""

    def __init__(self, build: Callable[Concatenate[Any, P], Call[T]]) -> None:
        self.build = build
        self.__doc__ = build.__doc__
        self.__name__ = build.__name__

    @overload
    def __get__(self, obj: None, owner: type | None = None) -> endpoint[P, T]: ...
    @overload
    def __get__(self, obj: SyncSender, owner: type | None = None) -> Callable[P, T]: ...
    @overload
    def __get__(self, obj: AsyncSender, owner: type | None = None) -> Callable[P, Awaitable[T]]: ...
    def __get__(self, obj: SyncSender | AsyncSender | None, owner: type | None = None) -> object:
        if obj is None:
            return self
        build, send = self.build, obj._send

        def call(*args: P.args, **kwargs: P.kwargs) -> object:
            return send(build(obj, *args, **kwargs))

        call.__name__, call.__doc__ = self.__name__, self.__doc__
        return call


def _ws_url(base_url: str, ticket: str) -> str:
    u = httpx.URL(base_url)
    scheme = "wss" if u.scheme == "https" else "ws"
    return (
        str(u.copy_with(scheme=scheme, path=API_PREFIX + "/ws", query=None)) + f"?ticket={ticket}"
    )
