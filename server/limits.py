"""Limits on what a client may make the daemon read and hold (issue 14, finding 4).

* :class:`BodyLimit` — an ASGI middleware: a request whose ``Content-Length`` exceeds the
  limit gets 413 before a byte of its body is read (and before authentication: the
  body would be read first); a body without a length (chunked) is counted as it streams
  and refused the moment it passes the limit.  One limit (``max_request_bytes``, 1 MiB by
  default) for every route; routes that stream their own body under their own limit
  (``POST /datasets``: ``max_upload_bytes``, :mod:`server.uploads`) are named in
  ``own_limit``.
  The same middleware gives a body ``body_timeout_s`` to arrive (408, connection
  closed): whole, from its headers, for every route; piece by piece for uploads.
* :class:`HeaderTimeoutH11` — uvicorn's h11 protocol with a deadline for a request's
  headers (``header_timeout_s``): a connection that opens, or finishes a response, and
  does not complete the next request's headers in time is closed.  Uvicorn itself times
  out only idle keep-alive connections, so slow-header clients could hold sockets forever.
* :func:`uvicorn_config` — the uvicorn configuration ``fluxprobe serve`` runs with.
"""

from __future__ import annotations

import asyncio
import json
from collections.abc import Iterable
from typing import TYPE_CHECKING

import uvicorn
from starlette.exceptions import HTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send
from uvicorn.protocols.http.h11_impl import H11Protocol

if TYPE_CHECKING:
    import h11
    from uvicorn.protocols.http.h11_impl import RequestResponseCycle

    from .settings import Settings

__all__ = ["BodyLimit", "HeaderTimeoutH11", "uvicorn_config"]


class _BodyTimeout(HTTPException):
    """Raised from ``receive`` when a request body does not arrive in time (408)."""

    def __init__(self, text: str) -> None:
        super().__init__(408, text)


class _TooLarge(HTTPException):
    """Raised from ``receive`` when a streamed body passes the limit (an HTTPException, so
    FastAPI's body parsing re-raises it and the handlers answer 413)."""

    def __init__(self, limit: int) -> None:
        super().__init__(413, _too_large_text(limit))


def _too_large_text(limit: int) -> str:
    return f"request body larger than the limit of {limit} bytes (max_request_bytes)"


async def _answer(send: Send, status: int, detail: str, error: str) -> None:
    body = json.dumps({"detail": detail, "error": error}).encode()
    await send(
        {
            "type": "http.response.start",
            "status": status,
            "headers": [
                (b"content-type", b"application/json"),
                (b"content-length", str(len(body)).encode()),
                (b"connection", b"close"),
            ],
        }
    )
    await send({"type": "http.response.body", "body": body})


class BodyLimit:
    """Refuse request bodies over ``max_bytes`` with 413, before reading them, and bodies
    that arrive too slowly with 408.

    Parameters
    ----------
    app : ASGI app
    max_bytes : int
        Largest request body, bytes, of every route but those in ``own_limit``.
    own_limit : iterable of (method, path)
        Routes that enforce their own (larger) limit while streaming their body.
    body_timeout_s : float, optional
        A body (of every route but those in ``own_limit``) must arrive whole within this
        many seconds of its request's headers; the bodies of ``own_limit`` routes (large
        uploads) may take longer, but each piece must come within this many seconds of
        the previous one.  ``None``: no deadline.
    """

    def __init__(
        self,
        app: ASGIApp,
        max_bytes: int,
        own_limit: Iterable[tuple[str, str]] = (),
        body_timeout_s: float | None = None,
    ) -> None:
        self.app = app
        self.max_bytes = int(max_bytes)
        self.own_limit = {(m.upper(), p) for m, p in own_limit}
        self.body_timeout_s = body_timeout_s

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        own = (scope["method"], scope["path"]) in self.own_limit
        limit = None if own else self.max_bytes
        if limit is not None:
            declared = None
            for k, v in scope.get("headers", ()):
                if k == b"content-length":
                    declared = v
            if declared is not None:
                if not declared.strip().isdigit():
                    await _answer(send, 400, "invalid Content-Length header", "InputError")
                    return
                if int(declared) > limit:
                    await _answer(send, 413, _too_large_text(limit), "PayloadTooLarge")
                    return
        loop = asyncio.get_running_loop()
        timeout = self.body_timeout_s
        deadline = None if timeout is None or own else loop.time() + timeout
        seen = 0
        started = cut = body_done = False

        async def limited_receive() -> Message:
            nonlocal seen, cut, body_done
            if body_done or timeout is None:  # e.g. a streamed response awaiting disconnect
                msg = await receive()
            else:
                wait = timeout if deadline is None else max(0.0, deadline - loop.time())
                try:
                    msg = await asyncio.wait_for(receive(), wait)
                except asyncio.TimeoutError:
                    cut = True
                    raise _BodyTimeout(_slow_text(timeout, own)) from None
            if msg["type"] == "http.request":
                body_done = not msg.get("more_body", False)
                seen += len(msg.get("body", b""))
                if limit is not None and seen > limit:
                    cut = True
                    raise _TooLarge(limit)
            return msg

        async def tracked_send(msg: Message) -> None:
            nonlocal started
            if msg["type"] == "http.response.start":
                started = True
                if cut:  # close the connection after the answer: read no more of the body
                    msg = {**msg, "headers": [*msg.get("headers", ()), (b"connection", b"close")]}
            await send(msg)

        try:
            await self.app(scope, limited_receive, tracked_send)
        except _TooLarge:
            if started:
                raise
            assert limit is not None  # only a limit raises _TooLarge
            await _answer(send, 413, _too_large_text(limit), "PayloadTooLarge")
        except _BodyTimeout as exc:
            if started:
                raise
            await _answer(send, 408, exc.detail, "RequestTimeout")


def _slow_text(timeout_s: float, gap: bool) -> str:
    what = "a piece of the request body" if gap else "the request body"
    return f"{what} did not arrive within {timeout_s:g} s (body_timeout_s)"


class HeaderTimeoutH11(H11Protocol):
    """h11 protocol that closes a connection whose request headers take too long."""

    header_timeout_s = 10.0  # set per server by uvicorn_config (a subclass)

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        self._arm_header_timer()

    def on_response_complete(self) -> None:
        super().on_response_complete()
        if not self.transport.is_closing():
            self._arm_header_timer()

    def connection_lost(self, exc: Exception | None) -> None:
        timer = getattr(self, "_header_timer", None)
        if timer is not None:
            timer.cancel()
        super().connection_lost(exc)

    def _arm_header_timer(self) -> None:
        old = getattr(self, "_header_timer", None)
        if old is not None:
            old.cancel()
        cycle = self.cycle
        self._header_timer = self.loop.call_later(
            self.header_timeout_s, self._header_deadline, cycle
        )

    def handle_websocket_upgrade(self, event: h11.Request) -> None:
        self._header_timer.cancel()  # the connection is a WebSocket's now
        super().handle_websocket_upgrade(event)

    def _header_deadline(self, cycle: RequestResponseCycle) -> None:
        if self.cycle is cycle and not self.transport.is_closing():
            self.transport.close()  # no complete request headers within the deadline


def uvicorn_config(app: ASGIApp, settings: Settings) -> uvicorn.Config:
    """The :class:`uvicorn.Config` of ``fluxprobe serve`` for ``settings``."""
    protocol = type(
        "HeaderTimeoutH11", (HeaderTimeoutH11,), {"header_timeout_s": settings.header_timeout_s}
    )
    return uvicorn.Config(
        app,
        host=settings.host,
        port=settings.port,
        http=protocol,
        timeout_keep_alive=max(1, round(settings.keep_alive_timeout_s)),
        timeout_graceful_shutdown=max(1, round(settings.shutdown_timeout_s)),
        h11_max_incomplete_event_size=64 * 1024,
        log_level=settings.log_level.lower(),
        access_log=False,
        log_config=None,
        ssl_certfile=str(settings.ssl_certfile) if settings.ssl_certfile else None,
        ssl_keyfile=str(settings.ssl_keyfile) if settings.ssl_keyfile else None,
    )
